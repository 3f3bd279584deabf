"""Shared test helpers: devices, dtypes, tolerances, input regimes, and a float64 numpy oracle.

Test modules import these by name (``from helpers import ...``); ``conftest.py`` keeps only what
pytest itself uses (the ``rng`` fixture, the hypothesis profile).

The oracle is SciPy's ``Rotation`` (scalar_first=True, so none of quatbatch's own conversions are
involved) plus short numpy formulas written here, independently of the kernels.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

HAS_CUDA = torch.cuda.is_available()

DEVICES = [
    pytest.param("cpu", id="cpu"),
    pytest.param("cuda", id="cuda", marks=pytest.mark.skipif(not HAS_CUDA, reason="no CUDA device")),
]
DTYPES = [pytest.param(torch.float32, id="f32"), pytest.param(torch.float64, id="f64")]
METHODS = ["sandwich", "rodrigues", "matrix"]

#: elementwise tolerance per dtype, relative to the size of the values compared
TOL = {torch.float32: 1e-5, torch.float64: 1e-12}

REGIMES = ["uniform", "identity", "near_identity", "near_pi", "non_unit"]


def unit_axes(rng, n):
    a = rng.normal(size=(n, 3))
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def quaternions(rng, n, regime="uniform"):
    """(n, 4) float64 quaternions, scalar first, from one of the regimes jaxlie and roma test."""
    if regime == "uniform":
        q = rng.normal(size=(n, 4))
        return q / np.linalg.norm(q, axis=-1, keepdims=True)
    if regime == "identity":
        return np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    if regime in ("near_identity", "near_pi"):
        t = rng.uniform(1e-8, 1e-6, size=n)
        angle = t if regime == "near_identity" else np.pi - t
        axis = unit_axes(rng, n)
        return np.concatenate([np.cos(angle / 2)[:, None], np.sin(angle / 2)[:, None] * axis], axis=-1)
    if regime == "non_unit":
        q = quaternions(rng, n, "uniform")
        return q * np.exp(rng.uniform(np.log(1e-3), np.log(1e3), size=(n, 1)))
    raise ValueError(regime)


def points(rng, n):
    return rng.normal(scale=3.0, size=(n, 3))


def t(x, dtype, device="cpu"):
    return torch.as_tensor(np.asarray(x), dtype=dtype, device=device)


def scipy_rotation(q_wxyz) -> Rotation:
    return Rotation.from_quat(np.asarray(q_wxyz, dtype=np.float64), scalar_first=True)


def np_hamilton(p, q):
    """Component-wise Hamilton product, written out from i^2 = j^2 = k^2 = ijk = -1."""
    p0, p1, p2, p3 = np.moveaxis(p, -1, 0)
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
            p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
            p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
            p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
        ],
        axis=-1,
    )


def assert_close(actual: torch.Tensor, expected, dtype=None, scale=None, factor=1.0):
    """Elementwise comparison with the dtype's tolerance, relative to the values' magnitude."""
    dtype = dtype or actual.dtype
    expected = torch.as_tensor(np.asarray(expected), dtype=torch.float64)
    actual64 = actual.detach().to("cpu", torch.float64)
    if scale is None:
        scale = float(expected.abs().max()) if expected.numel() else 1.0
    tol = TOL[dtype] * factor
    torch.testing.assert_close(actual64, expected, rtol=tol, atol=tol * max(scale, 1e-300))
