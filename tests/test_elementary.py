"""The polynomial elementary functions of kernels/elementary.py against numpy, over wide ranges, in
float32 and float64 (they replace the C library's in the hot kernels, so their accuracy is pinned
here directly, not only through the functions that use them)."""

from typing import Any

import numpy as np
import pytest
import torch
import warp as wp
from helpers import DTYPES

from quatbatch import _torch
from quatbatch._op import Op
from quatbatch.kernels import elementary
from quatbatch.kernels.types import QUAT, VEC3


@wp.func
def _probe(v: Any):
    s, c = elementary.sin_cos(v[2])
    ay = wp.abs(v[0])
    ax = wp.abs(v[1])
    return wp.vector(elementary.arctan2(v[0], v[1]), s, c, elementary.arctan_ratio(wp.min(ax, ay), wp.max(ax, ay)))


#: an op of the test's own (not declared: it is no part of the library), run by the engine
PROBE = Op("test_elementary_probe", (("v", VEC3),), (QUAT,), _probe)


@wp.func
def _probe_first_quadrant(v: Any):
    ay = wp.abs(v[0])
    ax = wp.abs(v[1])
    f = elementary.arctan2_first_quadrant
    return wp.vector(f(ay, ax), f(ax, ay), v[2])


#: the first-quadrant atan2 both ways round (the angles of lengths in to_rotvec, to_euler, ...)
PROBE_FIRST_QUADRANT = Op("test_elementary_probe_first_quadrant", (("v", VEC3),), (VEC3,), _probe_first_quadrant)

#: the largest error allowed, in units of the dtype's rounding unit (measured: 1.3 at most)
ULPS = 2


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize(
    ("span", "trig_ulps"),
    # beyond |x| = 4096 pi/2 the reduction's k times the first part of pi/2 is no longer exact in
    # float32 (measured: 8 ulps at 1e5)
    [(1.0, ULPS), (50.0, ULPS), (4000.0, ULPS), (1e5, 16)],
)
def test_against_numpy(rng, dtype, span, trig_ulps):
    n = 200_000
    v = rng.normal(size=(n, 3)) * np.exp(rng.uniform(-20, 20, size=(n, 1)))  # atan2 over magnitudes
    v[:, 2] = rng.uniform(-span, span, n)  # sin and cos over a range of periods
    v[:5, :2] = [[0.0, 1.0], [1.0, 0.0], [-1.0, 0.0], [0.0, -1.0], [-1.0, -1.0]]  # the axes
    x = torch.tensor(v, dtype=dtype)
    got = _torch.run(PROBE, (x,)).double().numpy()
    xd = x.double().numpy()
    eps = float(torch.finfo(dtype).eps)
    np.testing.assert_allclose(got[:, 0], np.arctan2(xd[:, 0], xd[:, 1]), rtol=ULPS * eps, atol=ULPS * eps)
    # sin and cos, of the argument as rounded to the dtype
    np.testing.assert_allclose(got[:, 1], np.sin(xd[:, 2]), rtol=0, atol=trig_ulps * eps)
    np.testing.assert_allclose(got[:, 2], np.cos(xd[:, 2]), rtol=0, atol=trig_ulps * eps)
    ratio = np.minimum(np.abs(xd[:, 0]), np.abs(xd[:, 1])) / np.maximum(np.abs(xd[:, 0]), np.abs(xd[:, 1]))
    np.testing.assert_allclose(got[:, 3], np.arctan(ratio), rtol=ULPS * eps, atol=0)
    first = _torch.run(PROBE_FIRST_QUADRANT, (x,)).double().numpy()
    ay, ax = np.abs(xd[:, 0]), np.abs(xd[:, 1])
    np.testing.assert_allclose(first[:, 0], np.arctan2(ay, ax), rtol=ULPS * eps, atol=ULPS * eps)
    np.testing.assert_allclose(first[:, 1], np.arctan2(ax, ay), rtol=ULPS * eps, atol=ULPS * eps)


def test_exact_points():
    x = torch.tensor([[0.0, 1.0, 0.0], [1.0, 1.0, np.pi / 2], [1.0, -1.0, np.pi]], dtype=torch.float64)
    got = _torch.run(PROBE, (x,)).numpy()
    np.testing.assert_allclose(got[:, 0], [0.0, np.pi / 4, 3 * np.pi / 4], rtol=1e-16, atol=1e-16)
    np.testing.assert_allclose(got[:, 1], [0.0, 1.0, np.sin(np.pi)], rtol=0, atol=1e-16)
    np.testing.assert_allclose(got[:, 2], [1.0, np.cos(np.pi / 2), -1.0], rtol=0, atol=1e-16)
    assert got[0, 3] == 0.0 and got[1, 3] == pytest.approx(np.pi / 4, rel=1e-16)
