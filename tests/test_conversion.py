"""Conversions against SciPy and hand-computed values: axis-angle, matrices, ZXZ Euler, orders."""

import numpy as np
import pytest
import torch
from helpers import DEVICES, DTYPES, REGIMES, assert_close, np_hamilton, quaternions, scipy_rotation, t, unit_axes
from scipy.spatial.transform import Rotation

import quatbatch as qb


def same_rotation(q, q_ref, dtype):
    """q and q_ref (unit, (n, 4)) are the same rotation: equal up to sign, elementwise."""
    q = q.double().cpu().numpy()
    sign = np.sign(np.sum(q * q_ref, axis=-1, keepdims=True))
    assert_close(torch.from_numpy(q * sign).to(dtype), q_ref, factor=2, scale=1.0)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_from_axis_angle_matches_scipy(rng, device, dtype):
    n = 1000
    axis = unit_axes(rng, n) * rng.uniform(0.01, 100, size=(n, 1))
    angle = rng.uniform(-2 * np.pi, 2 * np.pi, size=n)
    a, th = t(axis, dtype, device), t(angle, dtype, device)
    a64, th64 = a.double().cpu().numpy(), th.double().cpu().numpy()
    ref = Rotation.from_rotvec(a64 / np.linalg.norm(a64, axis=-1, keepdims=True) * th64[:, None]).as_quat(
        scalar_first=True
    )
    q = qb.from_axis_angle(a, th)
    same_rotation(q, ref, dtype)
    # and it is the note's formula exactly, sign included: w = cos(t/2)
    assert_close(q[:, 0], np.cos(th64 / 2), scale=1.0)


def test_from_axis_angle_hand_values_and_degenerate_rows():
    axis = torch.tensor([[0.0, 0, 3], [0, 0, 0], [0, 0, 0], [1, 0, 0]], dtype=torch.float64)
    angle = torch.tensor([np.pi, 0.0, 1.0, np.pi / 2], dtype=torch.float64)
    q = qb.from_axis_angle(axis, angle)
    torch.testing.assert_close(q[0], torch.tensor([0.0, 0, 0, 1], dtype=torch.float64), atol=1e-15, rtol=0)
    torch.testing.assert_close(q[1], torch.tensor([1.0, 0, 0, 0], dtype=torch.float64))  # zero angle, zero axis
    assert torch.isnan(q[2]).all()  # zero axis, nonzero angle
    s = np.sqrt(0.5)
    torch.testing.assert_close(q[3], torch.tensor([s, s, 0, 0], dtype=torch.float64))
    # a Python number angle broadcasts against the axes
    torch.testing.assert_close(qb.from_axis_angle(axis[[0]], np.pi), q[[0]])


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("regime", REGIMES)
def test_to_axis_angle_matches_scipy(rng, device, dtype, regime):
    q = t(quaternions(rng, 1000, regime), dtype, device)
    q64 = q.double().cpu().numpy()
    axis, angle = qb.to_axis_angle(q)
    rotvec = scipy_rotation(q64).as_rotvec()
    ref_angle = np.linalg.norm(rotvec, axis=-1)
    assert_close(angle, ref_angle, scale=np.pi, factor=10 if dtype == torch.float32 else 1)
    assert (angle >= 0).all() and (angle <= np.pi).all()
    assert_close(axis.norm(dim=-1), np.ones(1000), scale=1.0)
    assert_close(axis * angle[:, None], rotvec, scale=np.pi, factor=10 if dtype == torch.float32 else 1)
    # the round trip gives back the same rotation
    same_rotation(qb.from_axis_angle(axis, angle), q64 / np.linalg.norm(q64, axis=-1, keepdims=True), dtype)


def test_to_axis_angle_identity_and_zero():
    axis, angle = qb.to_axis_angle(torch.tensor([[2.0, 0, 0, 0], [0, 0, 0, 0], [-1, 0, 0, 0]]))
    torch.testing.assert_close(axis[0], torch.tensor([1.0, 0, 0]))
    assert angle[0] == 0 and angle[2] == 0
    assert torch.isnan(axis[1]).all() and torch.isnan(angle[1])


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize(
    ("regime", "assume_unit"),
    # assume_unit is documented as wrong for non-unit input, so it is checked on unit input only
    [(r, False) for r in REGIMES] + [(r, True) for r in REGIMES if r != "non_unit"],
)
def test_to_matrix_matches_scipy(rng, device, dtype, regime, assume_unit):
    q = t(quaternions(rng, 1000, regime), dtype, device)
    m = qb.to_matrix(q, assume_unit=assume_unit)
    assert m.shape == (1000, 3, 3)
    assert_close(m, scipy_rotation(q.double().cpu().numpy()).as_matrix(), scale=1.0, factor=2)


def test_to_matrix_hand_value():
    # 90 degrees about z: x -> y, y -> -x
    s = np.sqrt(0.5)
    m = qb.to_matrix(torch.tensor([s, 0, 0, s], dtype=torch.float64))
    torch.testing.assert_close(m, torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=torch.float64))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("regime", REGIMES)
@pytest.mark.parametrize("assume_valid", [False, True])
def test_from_matrix_matches_scipy_at_every_angle(rng, device, dtype, regime, assume_valid):
    q_ref = quaternions(rng, 1000, regime)
    q_ref = q_ref / np.linalg.norm(q_ref, axis=-1, keepdims=True)
    m = t(scipy_rotation(q_ref).as_matrix(), dtype, device)
    q = qb.from_matrix(m, assume_valid=assume_valid)
    assert (q[:, 0] >= 0).all()
    ref = scipy_rotation(q_ref).as_quat(canonical=True, scalar_first=True)
    # canonical SciPy also has w >= 0, so the two agree elementwise except where w ~ 0
    same_rotation(q, ref, dtype)
    assert_close(qb.to_matrix(q), m.double().cpu().numpy(), scale=1.0, factor=4)


@pytest.mark.parametrize("dtype", DTYPES)
def test_from_matrix_assume_valid_skips_only_the_orthogonalisation(rng, dtype):
    # on rotation matrices both paths give the same quaternion (to rounding); on a scaled one only
    # the default finds the rotation, and assume_valid leaves a reflection's row finite, unchecked
    r = t(scipy_rotation(quaternions(rng, 500)).as_matrix(), dtype)
    valid = qb.from_matrix(r, assume_valid=True)
    assert_close(valid, qb.from_matrix(r).double().cpu().numpy(), scale=1.0, factor=8)
    scaled = 2.0 * r[:3]
    assert_close(qb.from_matrix(scaled), valid[:3].double().numpy(), scale=1.0, factor=8)
    assert not torch.allclose(qb.from_matrix(scaled, assume_valid=True), valid[:3], atol=1e-2)
    reflection = -r[:1]
    assert torch.isnan(qb.from_matrix(reflection)).all()
    assert torch.isfinite(qb.from_matrix(reflection, assume_valid=True)).all()
    with pytest.raises(TypeError, match="assume_valid"):
        qb.from_matrix(r, assume_valid=1)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_from_euler_zxz_matches_scipy_extrinsic(rng, device, dtype):
    angles = rng.uniform(-np.pi, np.pi, size=(1000, 3))
    angles[:, 1] = rng.uniform(0, np.pi, size=1000)
    a = t(angles, dtype, device)
    a64 = a.double().cpu().numpy()
    q = qb.from_euler_zxz(a[:, 0], a[:, 1], a[:, 2])
    same_rotation(q, Rotation.from_euler("zxz", a64).as_quat(scalar_first=True), dtype)


@pytest.mark.parametrize("dtype", DTYPES)
def test_from_euler_zxz_is_z_then_x_then_z_about_fixed_axes(rng, dtype):
    # the note's formula equals the product qz(psi) qx(theta) qz(phi): phi first, all fixed axes
    phi, theta, psi = (rng.uniform(-np.pi, np.pi, size=200) for _ in range(3))
    z, x = np.array([0.0, 0, 1]), np.array([1.0, 0, 0])

    def about(axis, angle):
        return np.concatenate([np.cos(angle / 2)[:, None], np.sin(angle / 2)[:, None] * axis], -1)

    expected = np_hamilton(np_hamilton(about(z, psi), about(x, theta)), about(z, phi))
    q = qb.from_euler_zxz(t(phi, dtype), t(theta, dtype), t(psi, dtype))
    assert_close(q, expected, scale=1.0, factor=2)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("regime", REGIMES)
def test_to_euler_zxz_round_trips(rng, device, dtype, regime):
    q = t(quaternions(rng, 1000, regime), dtype, device)
    e = qb.to_euler_zxz(q)
    assert (e[:, 1] >= 0).all() and (e[:, 1] <= np.pi).all()
    assert (e[:, [0, 2]].abs() <= np.pi + 1e-6).all()
    q64 = q.double().cpu().numpy()
    same_rotation(
        qb.from_euler_zxz(e[:, 0], e[:, 1], e[:, 2]), q64 / np.linalg.norm(q64, axis=-1, keepdims=True), dtype
    )


@pytest.mark.parametrize("dtype", DTYPES)
def test_to_euler_zxz_matches_scipy_away_from_gimbal_lock(rng, dtype):
    q = quaternions(rng, 1000)
    e_ref = scipy_rotation(q).as_euler("zxz")
    keep = (e_ref[:, 1] > 1e-3) & (e_ref[:, 1] < np.pi - 1e-3)  # there the angles are unique
    e = qb.to_euler_zxz(t(q[keep], dtype))
    assert_close(e, e_ref[keep], scale=np.pi, factor=1000 if dtype == torch.float32 else 10)


def test_to_euler_zxz_at_gimbal_lock():
    # theta = 0: only phi + psi is determined; theta = pi: only psi - phi
    q = qb.from_euler_zxz(
        torch.tensor([0.3, 0.3], dtype=torch.float64),
        torch.tensor([0.0, np.pi], dtype=torch.float64),
        torch.tensor([0.5, 0.5], dtype=torch.float64),
    )
    e = qb.to_euler_zxz(q)
    torch.testing.assert_close(e[0, 0] + e[0, 2], torch.tensor(0.8, dtype=torch.float64))
    torch.testing.assert_close(e[1, 2] - e[1, 0], torch.tensor(0.2, dtype=torch.float64))
    torch.testing.assert_close(e[:, 1], torch.tensor([0.0, np.pi], dtype=torch.float64))


def test_component_orders():
    q = torch.tensor([[1.0, 2, 3, 4]])
    torch.testing.assert_close(qb.wxyz_to_xyzw(q), torch.tensor([[2.0, 3, 4, 1]]))
    torch.testing.assert_close(qb.xyzw_to_wxyz(torch.tensor([[2.0, 3, 4, 1]])), q)
    # agrees with SciPy's storage
    r = Rotation.from_quat([0.1, 0.2, 0.3, 0.9])  # xyzw
    torch.testing.assert_close(qb.xyzw_to_wxyz(torch.tensor(r.as_quat())), torch.tensor(r.as_quat(scalar_first=True)))


@pytest.mark.parametrize("dtype", DTYPES)
def test_random_is_unit_and_uniform(dtype):
    g = torch.Generator().manual_seed(0)
    q = qb.random((200, 500), dtype=dtype, generator=g)
    assert q.shape == (200, 500, 4) and q.dtype == dtype
    torch.testing.assert_close(q.norm(dim=-1), torch.ones(200, 500, dtype=dtype))
    # uniform on S^3: each component has mean 0 and variance 1/4, and w^2 has mean 1/4
    flat = q.reshape(-1, 4).double()
    torch.testing.assert_close(flat.mean(0), torch.zeros(4, dtype=torch.float64), atol=0.01, rtol=0)
    torch.testing.assert_close((flat**2).mean(0), torch.full((4,), 0.25, dtype=torch.float64), atol=0.01, rtol=0)
    # the rotation angle of a uniform rotation has density (1 - cos t)/pi on [0, pi]: mean pi/2 + 2/pi
    _, angle = qb.to_axis_angle(q.reshape(-1, 4).double())
    assert abs(angle.mean().item() - (np.pi / 2 + 2 / np.pi)) < 0.01
    # reproducible with a generator
    torch.testing.assert_close(
        qb.random(3, generator=torch.Generator().manual_seed(1)),
        qb.random(3, generator=torch.Generator().manual_seed(1)),
    )
