"""The three rotation forms, the frame rotation and the axis-angle form against SciPy in float64."""

import numpy as np
import pytest
import torch
from helpers import (
    DEVICES,
    DTYPES,
    METHODS,
    REGIMES,
    assert_close,
    points,
    quaternions,
    scipy_rotation,
    t,
    unit_axes,
)
from scipy.spatial.transform import Rotation

import quatbatch as qb


def _inputs(rng, n, regime, dtype, device):
    q = t(quaternions(rng, n, regime), dtype, device)
    v = t(points(rng, n), dtype, device)
    return q, v, q.double().cpu().numpy(), v.double().cpu().numpy()


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("regime", REGIMES)
def test_rotate_matches_scipy(rng, device, dtype, method, regime):
    q, v, q64, v64 = _inputs(rng, 1000, regime, dtype, device)
    expected = scipy_rotation(q64).apply(v64)
    out = qb.rotate(q, v, method=method)
    assert out.dtype == dtype and out.device.type == device
    assert_close(out, expected)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("method", METHODS)
def test_rotate_frame_matches_scipy_inverse(rng, device, dtype, method):
    q, v, q64, v64 = _inputs(rng, 1000, "non_unit", dtype, device)
    assert_close(qb.rotate_frame(q, v, method=method), scipy_rotation(q64).inv().apply(v64))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("method", METHODS)
def test_unit_shortcuts_match_on_unit_input(rng, device, dtype, method):
    q, v, q64, v64 = _inputs(rng, 1000, "uniform", dtype, device)
    expected = scipy_rotation(q64).apply(v64)
    assert_close(qb.rotate(q, v, method=method, assume_unit=True), expected, factor=2)
    assert_close(qb.rotate_frame(q, v, method=method, assume_unit=True), scipy_rotation(q64).inv().apply(v64), factor=2)


@pytest.mark.parametrize("method", METHODS)
def test_unit_shortcuts_are_wrong_for_non_unit_input(method):
    # documented: assume_unit=True is the note's shortcut, valid only for |q| = 1
    q = torch.tensor([1.0, 1.0, 0.0, 0.0], dtype=torch.float64)  # 90 degrees about x, |q|^2 = 2
    v = torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
    expected = torch.tensor([1.0, -3.0, 2.0], dtype=torch.float64)
    torch.testing.assert_close(qb.rotate(q, v, method=method), expected)
    assert not torch.allclose(qb.rotate(q, v, method=method, assume_unit=True), expected)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_three_methods_agree(rng, device, dtype):
    q, v, _, _ = _inputs(rng, 2000, "non_unit", dtype, device)
    ref = qb.rotate(q.double(), v.double(), method="sandwich").cpu().numpy()
    for method in METHODS:
        assert_close(qb.rotate(q, v, method=method), ref)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("method", METHODS)
def test_ninety_degrees_about_z_sends_x_to_y(device, dtype, method):
    s = np.sqrt(0.5)
    q = t([s, 0, 0, s], dtype, device)
    out = qb.rotate(q, t([[1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype, device), method=method)
    assert_close(out, [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], scale=1.0)
    # and the frame rotation expresses x in the rotated frame: it points along -y' there
    assert_close(qb.rotate_frame(q, t([1, 0, 0], dtype, device), method=method), [0, -1, 0], scale=1.0)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("regime", ["uniform", "near_identity", "near_pi", "non_unit"])
def test_rotation_properties(rng, device, dtype, method, regime):
    q, v, _, v64 = _inputs(rng, 1000, regime, dtype, device)
    out = qb.rotate(q, v, method=method)
    # q and -q rotate alike
    assert_close(qb.rotate(-q, v, method=method), out.double().cpu().numpy(), scale=float(v.abs().max()))
    # rotation preserves length
    assert_close(out.norm(dim=-1), np.linalg.norm(v64, axis=-1), factor=4)
    # rotate_frame undoes rotate
    assert_close(qb.rotate_frame(q, out, method=method), v64, factor=4)
    # the matrix equivalence stated in rotate's docstring
    assert_close(out, (qb.to_matrix(q) @ v[..., None])[..., 0].double().cpu().numpy())


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_rotate_axis_angle_matches_scipy(rng, device, dtype):
    n = 1000
    axis = unit_axes(rng, n) * rng.uniform(0.1, 10, size=(n, 1))  # any nonzero length
    angle = rng.uniform(-2 * np.pi, 2 * np.pi, size=n)
    angle[:10] = rng.uniform(-1e-7, 1e-7, size=10)
    angle[10:20] = np.pi - rng.uniform(0, 1e-7, size=10)
    a, th, v = t(axis, dtype, device), t(angle, dtype, device), t(points(rng, n), dtype, device)
    a64, th64, v64 = (x.double().cpu().numpy() for x in (a, th, v))
    rotvec = a64 / np.linalg.norm(a64, axis=-1, keepdims=True) * th64[:, None]
    assert_close(qb.rotate_axis_angle(a, th, v), Rotation.from_rotvec(rotvec).apply(v64), factor=2)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_rotate_axis_angle_equals_quaternion_route(rng, device, dtype):
    # the note's closing form and its quaternion computes the same rotation
    n = 500
    axis, angle, v = (
        t(rng.normal(size=(n, 3)), dtype, device),
        t(rng.uniform(-4, 4, n), dtype, device),
        t(points(rng, n), dtype, device),
    )
    q = qb.from_axis_angle(axis, angle)
    assert_close(qb.rotate_axis_angle(axis, angle, v), qb.rotate(q, v).double().cpu().numpy(), factor=4)


def test_axis_angle_degenerate_rows():
    axis = torch.tensor([[0.0, 0, 0], [0, 0, 0], [0, 0, 2]])
    angle = torch.tensor([0.0, 1.0, np.pi / 2])
    v = torch.tensor([[1.0, 2, 3], [1, 2, 3], [1, 0, 0]])
    out = qb.rotate_axis_angle(axis, angle, v)
    torch.testing.assert_close(out[0], v[0])  # zero angle: identity, even with a zero axis
    assert torch.isnan(out[1]).all()  # zero axis, nonzero angle: NaN in that row only
    torch.testing.assert_close(out[2], torch.tensor([0.0, 1, 0]), atol=1e-6, rtol=0)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_apply_matrix(rng, device, dtype):
    q, v, q64, v64 = _inputs(rng, 1000, "uniform", dtype, device)
    m = qb.to_matrix(q)
    assert_close(qb.apply_matrix(m, v), scipy_rotation(q64).apply(v64))
    assert_close(qb.apply_matrix(m[0], v), scipy_rotation(q64[0]).apply(v64))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", METHODS)
def test_zero_quaternion_gives_nan_in_its_rows_only(device, method):
    q = torch.tensor([[1.0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]], device=device)
    v = torch.ones(3, 3, device=device)
    for f in (qb.rotate, qb.rotate_frame):
        out = f(q, v, method=method)
        assert torch.isnan(out[1]).all()
        assert torch.isfinite(out[[0, 2]]).all()
