"""pytest's own hooks: the ``rng`` fixture and the hypothesis profile. The shared helpers (devices,
dtypes, tolerances, input regimes, the numpy oracle) live in ``helpers.py``."""

from __future__ import annotations

import os
import zlib

import numpy as np
import pytest


@pytest.fixture
def rng(request) -> np.random.Generator:
    """Fresh inputs per test, reproducible per test id."""
    return np.random.default_rng(zlib.crc32(request.node.nodeid.encode()))


# hypothesis (tests/test_properties.py): the "ci" profile is loaded unless HYPOTHESIS_PROFILE names
# another. No deadline (a first call compiles Warp kernels); print_blob so that any failure comes
# with the @reproduce_failure line that replays it; 100 examples a test keep that file near 70 s on
# two cores (its deterministic sweep is half of that).
try:
    from hypothesis import HealthCheck, settings
except ImportError:  # only the property suite needs it (the dev extra installs it)
    settings = None
if settings is not None:
    settings.register_profile(
        "ci", deadline=None, max_examples=100, print_blob=True, suppress_health_check=[HealthCheck.too_slow]
    )
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
