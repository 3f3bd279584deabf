"""Rigid transforms (poses) against SciPy's RigidTransform in float64, hand-computed cases, the
group laws, round trips, NaN rows, value checks and errors, out=, and Warp's own wp.transform."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import warp as wp
from helpers import DEVICES, DTYPES, METHODS, REGIMES, assert_close, np_hamilton, quaternions, t
from scipy.spatial.transform import RigidTransform, Rotation

import quatbatch as qb

N = 500
C, S = math.cos(math.pi / 4), math.sin(math.pi / 4)  # a quarter turn about z: (C, 0, 0, S)


def rigid(q, tr) -> RigidTransform:
    """SciPy's transform of the pose (q scalar first, any nonzero length: SciPy normalises it)."""
    q = np.asarray(q.detach().cpu().double() if isinstance(q, torch.Tensor) else q, dtype=np.float64)
    tr = np.asarray(tr.detach().cpu().double() if isinstance(tr, torch.Tensor) else tr, dtype=np.float64)
    return RigidTransform.from_components(tr, Rotation.from_quat(q, scalar_first=True))


def np64(x) -> np.ndarray:
    return x.detach().cpu().double().numpy()


def poses(rng, n, dtype, device, regime="uniform"):
    q = t(quaternions(rng, n, regime), dtype, device)
    return q, t(rng.normal(scale=3.0, size=(n, 3)), dtype, device)


def sign_free(a, ref, dtype, scale=1.0, factor=2.0):
    """a == ref up to the sign of each row (q and -q, dq and -dq: one rotation, one pose)."""
    a = np64(a)
    sign = np.where(np.sum(a * ref, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    assert_close(torch.from_numpy(a * sign), ref, dtype=dtype, scale=scale, factor=factor)


# -------------------------------------------------------------------------------------------
# Against SciPy's RigidTransform
# -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("regime", REGIMES)
def test_transform_and_inverse_match_scipy_apply(rng, device, dtype, method, regime):
    q, tr = poses(rng, N, dtype, device, regime)
    x = t(rng.normal(scale=3.0, size=(N, 3)), dtype, device)
    tf = rigid(q, tr)
    assert_close(qb.transform(q, tr, x, method=method), tf.apply(np64(x)), factor=4)
    assert_close(qb.transform_inverse(q, tr, x, method=method), tf.apply(np64(x), inverse=True), factor=4)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("method", METHODS)
def test_transform_unit_shortcuts_match_scipy_on_unit_quaternions(rng, dtype, method):
    q, tr = poses(rng, N, torch.float64, "cpu")
    q, tr = q.to(dtype), tr.to(dtype)
    x = t(rng.normal(scale=3.0, size=(N, 3)), dtype)
    tf = rigid(q, tr)
    assert_close(qb.transform(q, tr, x, method=method, assume_unit=True), tf.apply(np64(x)), factor=8)
    got = qb.transform_inverse(q, tr, x, method=method, assume_unit=True)
    assert_close(got, tf.apply(np64(x), inverse=True), factor=8)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_invert_pose_matches_scipy_inv(rng, device, dtype):
    q, tr = poses(rng, N, dtype, device, "non_unit")
    qi, ti = qb.invert_pose(q, tr)
    ref_t, ref_rot = rigid(q, tr).inv().as_components()
    assert_close(ti, ref_t, factor=4)
    sign_free(qi / qi.norm(dim=-1, keepdim=True), ref_rot.as_quat(scalar_first=True), dtype)
    # q^-1 is the true inverse q*/|q|^2, as `inverse`
    q64 = np64(q)
    assert_close(qi, q64 * [1, -1, -1, -1] / (q64 * q64).sum(-1, keepdims=True), factor=4)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_compose_poses_matches_scipy_product(rng, device, dtype):
    q1, t1 = poses(rng, N, dtype, device, "non_unit")
    q2, t2 = poses(rng, N, dtype, device)
    q, tr = qb.compose_poses(q1, t1, q2, t2)
    ref_t, ref_rot = (rigid(q1, t1) * rigid(q2, t2)).as_components()  # tf1 * tf2: tf2 first
    assert_close(tr, ref_t, factor=4)
    sign_free(q / q.norm(dim=-1, keepdim=True), ref_rot.as_quat(scalar_first=True), dtype)
    assert_close(q, np_hamilton(np64(q1), np64(q2)), factor=2)  # the plain product, not normalised


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("regime", REGIMES)
def test_pose_to_matrix_matches_scipy_as_matrix(rng, device, dtype, regime):
    q, tr = poses(rng, N, dtype, device, regime)
    assert_close(qb.pose_to_matrix(q, tr), rigid(q, tr).as_matrix(), factor=4)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("skew", [0.0, 1e-3, 0.3], ids=["rotation", "near_rotation", "skewed"])
def test_pose_from_matrix_matches_scipy_from_matrix(rng, device, dtype, skew):
    """Scaled and skewed blocks too: SciPy orthonormalises them (the polar factor), as from_matrix."""
    m = rigid(quaternions(rng, N), rng.normal(scale=3.0, size=(N, 3))).as_matrix()
    m[:, :3, :3] = m[:, :3, :3] * rng.uniform(0.5, 2.0, size=(N, 1, 1)) + skew * rng.normal(size=(N, 3, 3))
    m = m[np.linalg.det(m[:, :3, :3]) > 0.1]
    mt = t(m, dtype, device)
    q, tr = qb.pose_from_matrix(mt)
    ref_t, ref_rot = RigidTransform.from_matrix(np64(mt)).as_components()
    assert_close(tr, ref_t)
    sign_free(q, ref_rot.as_quat(scalar_first=True), dtype, factor=50 if skew == 0.3 else 4)
    assert (q[:, 0] >= 0).all()  # from_matrix's sign: w >= 0


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_apply_homogeneous_matches_scipy_apply_and_any_affine_block(rng, device, dtype):
    q, tr = poses(rng, N, dtype, device)
    x = t(rng.normal(scale=3.0, size=(N, 3)), dtype, device)
    m = t(rigid(q, tr).as_matrix(), dtype, device)
    assert_close(qb.apply_homogeneous(m, x), rigid(q, tr).apply(np64(x)), factor=4)
    # an affine block is applied as it stands: B x + c
    a = rng.normal(size=(N, 4, 4))
    a[:, 3] = [0, 0, 0, 1]
    at = t(a, dtype, device)
    a64 = np64(at)
    expected = np.einsum("nij,nj->ni", a64[:, :3, :3], np64(x)) + a64[:, :3, 3]
    assert_close(qb.apply_homogeneous(at, x), expected, factor=4)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("regime", REGIMES)
def test_to_dual_quaternion_matches_scipy_as_dual_quat(rng, device, dtype, regime):
    q, tr = poses(rng, N, dtype, device, regime)
    dq = qb.to_dual_quaternion(q, tr)
    sign_free(dq, rigid(q, tr).as_dual_quat(scalar_first=True), dtype, scale=3.0, factor=4)
    # the real part keeps q's own sign: it is q/|q|
    q64 = np64(q)
    assert_close(dq[:, :4], q64 / np.linalg.norm(q64, axis=-1, keepdims=True), scale=1.0, factor=2)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("unit", [True, False], ids=["unit", "unnormalised"])
def test_from_dual_quaternion_and_transform_match_scipy(rng, device, dtype, unit):
    """A unit dual quaternion, or one scaled and with a dual part not orthogonal to its real part
    (SciPy normalises both away)."""
    dq = rigid(quaternions(rng, N), rng.normal(scale=3.0, size=(N, 3))).as_dual_quat(scalar_first=True)
    if not unit:
        dq = dq * rng.uniform(0.2, 5.0, size=(N, 1))
        dq[:, 4:] += rng.normal(size=(N, 1)) * dq[:, :4]
    dqt = t(dq, dtype, device)
    tf = RigidTransform.from_dual_quat(np64(dqt), scalar_first=True)
    q, tr = qb.from_dual_quaternion(dqt)
    ref_t, ref_rot = tf.as_components()
    assert_close(tr, ref_t, factor=8)
    sign_free(q, ref_rot.as_quat(scalar_first=True), dtype)
    x = t(rng.normal(scale=3.0, size=(N, 3)), dtype, device)
    assert_close(qb.dual_quaternion_transform(dqt, x), tf.apply(np64(x)), factor=8)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_dual_quaternion_multiply_matches_scipy_product(rng, device, dtype):
    (q1, t1), (q2, t2) = poses(rng, N, dtype, device), poses(rng, N, dtype, device)
    a, b = qb.to_dual_quaternion(q1, t1), qb.to_dual_quaternion(q2, t2)
    ref = (rigid(q1, t1) * rigid(q2, t2)).as_dual_quat(scalar_first=True)
    sign_free(qb.dual_quaternion_multiply(a, b), ref, dtype, scale=6.0, factor=4)
    # and the dual product written out from e^2 = 0, on the inputs as they are
    a64, b64 = np64(a), np64(b)
    expected = np.concatenate(
        [
            np_hamilton(a64[:, :4], b64[:, :4]),
            np_hamilton(a64[:, :4], b64[:, 4:]) + np_hamilton(a64[:, 4:], b64[:, :4]),
        ],
        -1,
    )
    assert_close(qb.dual_quaternion_multiply(a, b), expected, factor=2)


# -------------------------------------------------------------------------------------------
# Hand-computed cases
# -------------------------------------------------------------------------------------------

QZ = [C, 0.0, 0.0, S]  # 90 degrees about z: x -> y, y -> -x


@pytest.mark.parametrize("method", METHODS)
def test_hand_computed_transforms(method):
    f = torch.float64
    q, tr = torch.tensor(QZ, dtype=f), torch.tensor([1.0, 2.0, 3.0], dtype=f)
    x = torch.tensor([[1.0, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=f)
    expected = torch.tensor([[1.0, 3, 3], [0, 2, 3], [1, 2, 4]], dtype=f)  # R x + t
    torch.testing.assert_close(qb.transform(q, tr, x, method=method), expected, atol=1e-15, rtol=0)
    torch.testing.assert_close(qb.transform_inverse(q, tr, expected, method=method), x, atol=1e-15, rtol=0)
    # R^-1 (x - t) of the origin: -R^-1 t = -(2, -1, 3)
    origin = torch.zeros(3, dtype=f)
    torch.testing.assert_close(qb.transform_inverse(q, tr, origin, method=method), torch.tensor([-2.0, 1, -3], dtype=f))
    # a non-unit quaternion is the same pose
    torch.testing.assert_close(qb.transform(5 * q, tr, x, method=method), expected, atol=1e-14, rtol=0)


def test_hand_computed_composition_and_inverse():
    f = torch.float64
    qz, one = torch.tensor(QZ, dtype=f), torch.tensor([1.0, 0, 0, 0], dtype=f)
    # pose 2 (translate by y) first, then pose 1 (turn about z, then translate by x):
    # t = R_z (0, 1, 0) + (1, 0, 0) = (-1, 0, 0) + (1, 0, 0) = 0
    q, tr = qb.compose_poses(qz, torch.tensor([1.0, 0, 0], dtype=f), one, torch.tensor([0.0, 1, 0], dtype=f))
    torch.testing.assert_close(q, qz)
    torch.testing.assert_close(tr, torch.zeros(3, dtype=f), atol=1e-15, rtol=0)
    # the inverse of (R_z, (1, 0, 0)): (R_z^-1, -R_z^-1 (1, 0, 0)) = (conj, (0, 1, 0))
    qi, ti = qb.invert_pose(qz, torch.tensor([1.0, 0, 0], dtype=f))
    torch.testing.assert_close(qi, torch.tensor([C, 0, 0, -S], dtype=f))
    torch.testing.assert_close(ti, torch.tensor([0.0, 1, 0], dtype=f), atol=1e-15, rtol=0)
    # a non-unit q: q^-1 = q*/|q|^2, the translation unchanged
    qi2, ti2 = qb.invert_pose(2 * qz, torch.tensor([1.0, 0, 0], dtype=f))
    torch.testing.assert_close(qi2, torch.tensor([C, 0, 0, -S], dtype=f) / 2)
    torch.testing.assert_close(ti2, ti, atol=1e-15, rtol=0)


def test_hand_computed_matrix_dual_quaternion_and_warp_layout():
    f = torch.float64
    qz, tr = torch.tensor(QZ, dtype=f), torch.tensor([1.0, 2.0, 3.0], dtype=f)
    m = torch.tensor([[0.0, -1, 0, 1], [1, 0, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]], dtype=f)
    torch.testing.assert_close(qb.pose_to_matrix(qz, tr), m, atol=1e-15, rtol=0)
    q, t2 = qb.pose_from_matrix(m)
    torch.testing.assert_close(q, qz)
    torch.testing.assert_close(t2, tr)
    # identity rotation: d = 1/2 (0, t)
    dq = qb.to_dual_quaternion(torch.tensor([1.0, 0, 0, 0], dtype=f), torch.tensor([2.0, 4, 6], dtype=f))
    torch.testing.assert_close(dq, torch.tensor([1.0, 0, 0, 0, 0, 1, 2, 3], dtype=f))
    # R_z with t = (0, 0, 2): d = 1/2 (0, 0, 0, 2)(C + S k) = k (C + S k) = -S + C k
    dq = qb.to_dual_quaternion(qz, torch.tensor([0.0, 0, 2], dtype=f))
    torch.testing.assert_close(dq, torch.tensor([C, 0, 0, S, -S, 0, 0, C], dtype=f))
    torch.testing.assert_close(
        qb.dual_quaternion_transform(dq, torch.tensor([1.0, 0, 0], dtype=f)), torch.tensor([0.0, 1, 2], dtype=f)
    )
    # Warp's layout: (px, py, pz, qx, qy, qz, qw)
    torch.testing.assert_close(qb.to_warp_transform(qz, tr), torch.tensor([1.0, 2, 3, 0, 0, S, C], dtype=f))
    torch.testing.assert_close(qb.to_warp_transform(4 * qz, tr), torch.tensor([1.0, 2, 3, 0, 0, S, C], dtype=f))
    q, t3 = qb.from_warp_transform(torch.tensor([1.0, 2, 3, 0, 0, 2 * S, 2 * C], dtype=f))
    torch.testing.assert_close(q, 2 * qz)  # as is: only reordered
    torch.testing.assert_close(t3, tr)
    # apply_homogeneous with an affine block diag(2, 3, 4) and c = (1, 1, 1)
    a = torch.tensor([[2.0, 0, 0, 1], [0, 3, 0, 1], [0, 0, 4, 1], [0, 0, 0, 1]], dtype=f)
    torch.testing.assert_close(
        qb.apply_homogeneous(a, torch.tensor([1.0, 1, 1], dtype=f)), torch.tensor([3.0, 4, 5], dtype=f)
    )


# -------------------------------------------------------------------------------------------
# Group laws and round trips
# -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_composition_is_associative_and_agrees_with_transform(rng, device, dtype):
    a, b, c = (poses(rng, N, dtype, device, "non_unit") for _ in range(3))
    left = qb.compose_poses(*qb.compose_poses(*a, *b), *c)
    right = qb.compose_poses(*a, *qb.compose_poses(*b, *c))
    for lhs, rhs in zip(left, right):
        assert_close(lhs, np64(rhs), factor=8)
    x = t(rng.normal(scale=3.0, size=(N, 3)), dtype, device)
    ab = qb.compose_poses(*a, *b)
    assert_close(qb.transform(*ab, x), np64(qb.transform(*a, qb.transform(*b, x))), factor=8)
    # the pose and its inverse compose to the identity, either way
    inv = qb.invert_pose(*a)
    for q, tr in (qb.compose_poses(*a, *inv), qb.compose_poses(*inv, *a)):
        assert_close(q / q.norm(dim=-1, keepdim=True), np.tile([1.0, 0, 0, 0], (N, 1)), scale=1.0, factor=4)
        assert_close(tr, np.zeros((N, 3)), scale=3.0, factor=8)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("regime", REGIMES)
def test_transform_inverse_undoes_transform(rng, device, dtype, method, regime):
    q, tr = poses(rng, N, dtype, device, regime)
    x = t(rng.normal(scale=3.0, size=(N, 3)), dtype, device)
    back = qb.transform_inverse(q, tr, qb.transform(q, tr, x, method=method), method=method)
    assert_close(back, np64(x), scale=9.0, factor=4)
    # and transform by the inverse pose is transform_inverse
    assert_close(qb.transform(*qb.invert_pose(q, tr), x), np64(qb.transform_inverse(q, tr, x)), scale=9.0, factor=4)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("regime", REGIMES)
def test_round_trips_through_matrix_dual_quaternion_and_warp(rng, device, dtype, regime):
    q, tr = poses(rng, N, dtype, device, regime)
    unit = np64(q) / np.linalg.norm(np64(q), axis=-1, keepdims=True)
    q2, t2 = qb.pose_from_matrix(qb.pose_to_matrix(q, tr))
    sign_free(q2, unit, dtype, factor=4)
    assert_close(t2, np64(tr))  # copied through, untouched
    q3, t3 = qb.from_dual_quaternion(qb.to_dual_quaternion(q, tr))
    assert_close(q3, unit, scale=1.0, factor=4)  # the same sign: q/|q| both ways
    assert_close(t3, np64(tr), factor=4)
    q4, t4 = qb.from_warp_transform(qb.to_warp_transform(q, tr))
    assert_close(q4, unit, scale=1.0, factor=2)
    torch.testing.assert_close(t4, tr, rtol=0, atol=0)
    # composition in dual quaternions is composition of poses
    p1, p2 = (q, tr), poses(rng, N, dtype, device)
    dq = qb.dual_quaternion_multiply(qb.to_dual_quaternion(*p1), qb.to_dual_quaternion(*p2))
    q5, t5 = qb.from_dual_quaternion(dq)
    qc, tc = qb.compose_poses(*p1, *p2)
    assert_close(t5, np64(tc), factor=8)
    sign_free(q5, np64(qc / qc.norm(dim=-1, keepdim=True)), dtype, factor=4)


@pytest.mark.parametrize("dtype", DTYPES)
def test_broadcasting_one_pose_for_many_points_and_a_grid(rng, dtype):
    q, tr = poses(rng, 4, dtype, "cpu")
    x = t(rng.normal(size=(6, 3)), dtype)
    got = qb.transform(q[:, None], tr[:1, None], x[None])  # (4, 1) x (1, 1) x (1, 6)
    assert got.shape == (4, 6, 3)
    expected = rigid(np.repeat(np64(q), 6, 0), np.tile(np64(tr[:1]), (24, 1))).apply(np.tile(np64(x), (4, 1)))
    assert_close(got.reshape(-1, 3), expected)
    torch.testing.assert_close(qb.transform(q[0], tr[0], x), qb.transform(q[:1].expand(6, 4), tr[:1].expand(6, 3), x))
    qc, tc = qb.compose_poses(q[:, None], tr[:, None], q[None], tr[None])
    assert qc.shape == (4, 4, 4) and tc.shape == (4, 4, 3)
    assert qb.pose_to_matrix(q[0], tr).shape == (4, 4, 4)
    assert qb.to_dual_quaternion(q, tr[0]).shape == (4, 8)
    assert qb.to_warp_transform(q[:, None], tr).shape == (4, 4, 7)
    empty = qb.transform(q[:0], tr[:0], x[:0])
    assert empty.shape == (0, 3)


# -------------------------------------------------------------------------------------------
# Degenerate rows: NaN in those rows only
# -------------------------------------------------------------------------------------------


def _with_zero_row(rng, dtype, k=2, n=5):
    q, tr = poses(rng, n, dtype, "cpu")
    q = q.clone()
    q[k] = 0
    return q, tr


def _nan_rows(x: torch.Tensor) -> list[int]:
    return [int(i) for i in torch.isnan(x.reshape(x.shape[0], -1)).any(-1).nonzero().flatten()]


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("method", METHODS)
def test_zero_quaternion_rows_are_nan_and_only_those(rng, dtype, method):
    q, tr = _with_zero_row(rng, dtype)
    x = t(rng.normal(size=(5, 3)), dtype)
    for out in (qb.transform(q, tr, x, method=method), qb.transform_inverse(q, tr, x, method=method)):
        assert _nan_rows(out) == [2]
        assert torch.isnan(out[2]).all()
    for out in (
        *qb.invert_pose(q, tr),
        qb.pose_to_matrix(q, tr),
        qb.to_dual_quaternion(q, tr),
        qb.to_warp_transform(q, tr),
    ):
        assert _nan_rows(out) == [2]
    qc, tc = qb.compose_poses(q, tr, q.flip(0), tr)  # row 2: q1 = 0 there
    assert _nan_rows(tc) == [2] and not torch.isnan(qc).any() and (qc[2] == 0).all()


@pytest.mark.parametrize("dtype", DTYPES)
def test_pose_from_matrix_nan_rows(rng, dtype):
    q, tr = poses(rng, 5, dtype, "cpu")
    m = qb.pose_to_matrix(q, tr).clone()
    m[1, :3, :3] = -m[1, :3, :3]  # a reflection: no nearest proper rotation
    m[3, :3, :3] = 0  # singular
    qq, tt = qb.pose_from_matrix(m)
    assert _nan_rows(qq) == [1, 3] and _nan_rows(tt) == [1, 3]
    torch.testing.assert_close(tt[[0, 2, 4]], tr[[0, 2, 4]])


def test_compiled_calls_skip_the_value_checks_and_give_nan_rows(rng):
    """Under torch.compile the values are not read (no graph break, no sync): the kernels write
    NaN into the rows that would have raised, and only those."""
    q, tr = poses(rng, 4, torch.float64, "cpu")
    m = qb.pose_to_matrix(q, tr).clone()
    m[1, 3, 2] = 0.5
    dq = qb.to_dual_quaternion(q, tr).clone()
    dq[2, :4] = 0
    x = torch.randn(4, 3, dtype=torch.float64)
    torch._dynamo.reset()

    def f(m, dq, x):
        return (
            qb.apply_homogeneous(m, x),
            *qb.pose_from_matrix(m),
            qb.dual_quaternion_transform(dq, x),
            *qb.from_dual_quaternion(dq),
        )

    applied, qm, tm, moved, qd, td = torch.compile(f, fullgraph=True)(m, dq, x)
    assert _nan_rows(applied) == _nan_rows(qm) == _nan_rows(tm) == [1]
    assert _nan_rows(moved) == _nan_rows(qd) == _nan_rows(td) == [2]
    torch.testing.assert_close(applied[[0, 2, 3]], qb.transform(q, tr, x)[[0, 2, 3]])
    # so does vmap (torch.func): the values are batched, not readable
    assert _nan_rows(torch.func.vmap(qb.apply_homogeneous)(m, x)) == [1]
    assert _nan_rows(torch.func.vmap(qb.dual_quaternion_transform)(dq, x)) == [2]


# -------------------------------------------------------------------------------------------
# Errors
# -------------------------------------------------------------------------------------------

Q, T3, X = torch.randn(5, 4), torch.randn(5, 3), torch.randn(5, 3)
M = qb.pose_to_matrix(qb.random(5), torch.randn(5, 3))
DQ = qb.to_dual_quaternion(qb.random(5), torch.randn(5, 3))


def _bad_row(m, index, row):
    m = m.clone()
    m[index][3] = torch.tensor(row)
    return m


def _zero_real(dq, index):
    dq = dq.clone()
    dq[index][:4] = 0
    return dq


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (
            lambda: qb.transform(Q, torch.randn(5, 4), X),
            ValueError,
            r"Expected `t` to have shape \(\.\.\., 3\), got \(5, 4\)",
        ),
        (
            lambda: qb.transform(Q, T3, torch.randn(5, 2)),
            ValueError,
            r"Expected `points` to have shape \(\.\.\., 3\), got \(5, 2\)",
        ),
        (
            lambda: qb.transform(torch.randn(5, 3), T3, X),
            ValueError,
            r"Expected `q` to have shape \(\.\.\., 4\), got \(5, 3\)",
        ),
        (
            lambda: qb.transform(Q, torch.randn(4, 3), X),
            ValueError,
            r"Batch shapes do not broadcast: `q` \(5,\), `t` \(4,\), `points` \(5,\)",
        ),
        (
            lambda: qb.transform(Q, T3, X, method="dual"),
            ValueError,
            r"Expected `method` to be one of 'sandwich', 'rodrigues', 'matrix', got 'dual'",
        ),
        (
            lambda: qb.transform_inverse(Q, T3, X, assume_unit=None),
            TypeError,
            r"Expected `assume_unit` to be a bool, got NoneType",
        ),
        (
            lambda: qb.transform(Q, T3.double(), X),
            TypeError,
            r"Expected `q` and `t` to have the same dtype, got torch.float32 and torch.float64",
        ),
        (lambda: qb.transform(Q, T3.numpy(), X), TypeError, r"Expected `t` to be a torch.Tensor, got ndarray"),
        (
            lambda: qb.compose_poses(Q, T3, Q, torch.randn(5, 4)),
            ValueError,
            r"Expected `t2` to have shape \(\.\.\., 3\), got \(5, 4\)",
        ),
        (
            lambda: qb.compose_poses(Q, T3, torch.randn(5), T3),
            ValueError,
            r"Expected `q2` to have shape \(\.\.\., 4\), got \(5,\)",
        ),
        (
            lambda: qb.compose_poses(Q.half(), T3.half(), Q.half(), T3.half()),
            TypeError,
            r"Expected `q1` to be float32 or float64, got torch.float16",
        ),
        (
            lambda: qb.invert_pose(Q, torch.randn(2, 3)),
            ValueError,
            r"Batch shapes do not broadcast: `q` \(5,\), `t` \(2,\)",
        ),
        (
            lambda: qb.pose_to_matrix(Q, torch.randn(5, 2)),
            ValueError,
            r"Expected `t` to have shape \(\.\.\., 3\), got \(5, 2\)",
        ),
        (
            lambda: qb.pose_from_matrix(torch.randn(5, 3, 4)),
            ValueError,
            r"Expected `matrix` to have shape \(\.\.\., 4, 4\), got \(5, 3, 4\)",
        ),
        (
            lambda: qb.pose_from_matrix(M.int()),
            TypeError,
            r"Expected `matrix` to be float32 or float64, got torch.int32",
        ),
        (
            lambda: qb.pose_from_matrix(_bad_row(M, 3, [0.0, 0.0, 0.5, 1.0])),
            ValueError,
            r"Expected `matrix` to have the last row \(0, 0, 0, 1\) in every 4x4 matrix, got \(0\.0, 0\.0, 0\.5, 1\.0\) at index \(3,\)\.",
        ),
        (
            lambda: qb.pose_from_matrix(_bad_row(M[0], (), [0.0, 0.0, 0.0, 2.0])),
            ValueError,
            r"last row \(0, 0, 0, 1\) in every 4x4 matrix, got \(0\.0, 0\.0, 0\.0, 2\.0\) at index \(\)\.",
        ),
        (
            lambda: qb.apply_homogeneous(_bad_row(M.reshape(5, 1, 4, 4), (2, 0), [0.0, float("nan"), 0.0, 1.0]), X),
            ValueError,
            r"Expected `matrix` to have the last row \(0, 0, 0, 1\) in every 4x4 matrix, got \(0\.0, nan, 0\.0, 1\.0\) at index \(2, 0\)\.",
        ),
        (
            lambda: qb.apply_homogeneous(torch.randn(4, 4, 4)[:, :3], X),
            ValueError,
            r"Expected `matrix` to have shape \(\.\.\., 4, 4\), got \(4, 3, 4\)",
        ),
        (
            lambda: qb.apply_homogeneous(M, torch.randn(5, 4)),
            ValueError,
            r"Expected `points` to have shape \(\.\.\., 3\), got \(5, 4\)",
        ),
        (
            lambda: qb.to_dual_quaternion(Q, torch.randn(5, 4)),
            ValueError,
            r"Expected `t` to have shape \(\.\.\., 3\), got \(5, 4\)",
        ),
        (
            lambda: qb.from_dual_quaternion(torch.randn(5, 7)),
            ValueError,
            r"Expected `dq` to have shape \(\.\.\., 8\), got \(5, 7\)",
        ),
        (
            lambda: qb.from_dual_quaternion(_zero_real(DQ, 4)),
            ValueError,
            r"Expected `dq` to have a nonzero real part \(its first 4 components\) in every dual quaternion, got \(0\.0, 0\.0, 0\.0, 0\.0, .*\) at index \(4,\)\.",
        ),
        (
            lambda: qb.dual_quaternion_transform(_zero_real(DQ, 1), X),
            ValueError,
            r"Expected `dq` to have a nonzero real part .* at index \(1,\)\.",
        ),
        (
            lambda: qb.dual_quaternion_transform(DQ, torch.randn(3, 3)),
            ValueError,
            r"Batch shapes do not broadcast: `dq` \(5,\), `points` \(3,\)",
        ),
        (
            lambda: qb.dual_quaternion_multiply(DQ, torch.randn(5, 4)),
            ValueError,
            r"Expected `b` to have shape \(\.\.\., 8\), got \(5, 4\)",
        ),
        (
            lambda: qb.from_warp_transform(torch.randn(5, 8)),
            ValueError,
            r"Expected `xform` to have shape \(\.\.\., 7\), got \(5, 8\)",
        ),
        (
            lambda: qb.to_warp_transform(torch.randn(5, 7), T3),
            ValueError,
            r"Expected `q` to have shape \(\.\.\., 4\), got \(5, 7\)",
        ),
        (
            lambda: qb.invert_pose(Q, T3, out=torch.empty(5, 4)),
            TypeError,
            r"Expected `out` to be a tuple of 2 tensors, got Tensor",
        ),
        (
            lambda: qb.invert_pose(Q, T3, out=(torch.empty(5, 4), torch.empty(5, 4))),
            ValueError,
            r"Expected `out` to have shape \(5, 3\), got \(5, 4\)",
        ),
    ],
)
def test_validation_errors(call, error, match):
    with pytest.raises(error, match=match):
        call()


def test_value_check_flags_and_nothing_written_when_a_check_fails():
    """The per-row flags behind the checks (1 = bad row), on every kind of bad row; and a check
    that fails raises before the op writes into out=."""
    from quatbatch import _pose

    m = M.clone()
    m[1, 3, 0] = -0.0  # still (0, 0, 0, 1): -0 == 0, as SciPy compares
    m[2, 3, 3] = 1 + 2**-20
    m[3, 3, 1] = float("nan")
    m[4, 3, 2] = float("inf")
    flags = _pose.HOMOGENEOUS_ROW_FLAGS
    torch.testing.assert_close(qb._torch.run(flags, (m,)), torch.tensor([0.0, 0, 1, 1, 1]))
    dq = DQ.clone()
    dq[0, :4] = 0
    dq[1, :4] = torch.tensor([0.0, -0.0, 0.0, 1e-30])  # tiny, not zero
    dq[2, :4] = torch.tensor([0.0, 0.0, float("nan"), 0.0])  # a NaN row, not a zero real part
    dq[3, :4] = -0.0
    flags = _pose.ZERO_REAL_PART_FLAGS
    torch.testing.assert_close(qb._torch.run(flags, (dq,)), torch.tensor([1.0, 0, 0, 1, 0]))
    points = X.clone()
    with pytest.raises(ValueError, match=r"at index \(2,\)"):
        qb.apply_homogeneous(m, points, out=points)
    with pytest.raises(ValueError, match=r"at index \(0,\)"):
        qb.dual_quaternion_transform(dq, points, out=points)
    torch.testing.assert_close(points, X, rtol=0, atol=0)  # untouched


def test_a_wrong_shape_is_reported_before_any_value_check():
    """The value checks leave malformed arguments to the shape and type checks."""
    with pytest.raises(TypeError, match=r"Expected `matrix` to be a torch.Tensor, got ndarray"):
        qb.pose_from_matrix(np.zeros((4, 4)))
    with pytest.raises(ValueError, match=r"Expected `dq` to have shape \(\.\.\., 8\), got \(2, 4\)"):
        qb.from_dual_quaternion(torch.zeros(2, 4))


# -------------------------------------------------------------------------------------------
# out=
# -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", METHODS)
def test_out_for_the_point_transforms_and_in_place(rng, device, method):
    q, tr = poses(rng, 300, torch.float64, device, "non_unit")
    x = t(rng.normal(size=(300, 3)), torch.float64, device)
    for f in (qb.transform, qb.transform_inverse):
        for args in ((q, tr, x), (q[0], tr[0], x), (q[:10, None], tr[None, :7], x[None, :7])):
            expected = f(*args, method=method)
            out = torch.full_like(expected, float("nan"))
            assert f(*args, method=method, out=out) is out
            torch.testing.assert_close(out, expected, rtol=0, atol=0)
        in_place = x.clone()
        assert f(q, tr, in_place, method=method, out=in_place) is in_place
        torch.testing.assert_close(in_place, f(q, tr, x, method=method), rtol=0, atol=0)


def test_out_for_every_other_pose_function(rng):
    q, tr = poses(rng, 50, torch.float64, "cpu")
    x = t(rng.normal(size=(50, 3)), torch.float64)
    m, dq, w = qb.pose_to_matrix(q, tr), qb.to_dual_quaternion(q, tr), qb.to_warp_transform(q, tr)
    calls = {
        "compose_poses": (qb.compose_poses, (q, tr, q.flip(0), tr.flip(0))),
        "invert_pose": (qb.invert_pose, (q, tr)),
        "pose_to_matrix": (qb.pose_to_matrix, (q, tr)),
        "pose_from_matrix": (qb.pose_from_matrix, (m,)),
        "apply_homogeneous": (qb.apply_homogeneous, (m, x)),
        "to_dual_quaternion": (qb.to_dual_quaternion, (q, tr)),
        "from_dual_quaternion": (qb.from_dual_quaternion, (dq,)),
        "dual_quaternion_multiply": (qb.dual_quaternion_multiply, (dq, dq.flip(0))),
        "dual_quaternion_transform": (qb.dual_quaternion_transform, (dq, x)),
        "from_warp_transform": (qb.from_warp_transform, (w,)),
        "to_warp_transform": (qb.to_warp_transform, (q, tr)),
    }
    for name, (f, args) in calls.items():
        expected = f(*args)
        if isinstance(expected, tuple):
            out = tuple(torch.full_like(e, float("nan")) for e in expected)
            assert f(*args, out=out) is out, name
            for o, e in zip(out, expected):
                torch.testing.assert_close(o, e, rtol=0, atol=0, msg=name)
        else:
            out = torch.full_like(expected, float("nan"))
            assert f(*args, out=out) is out, name
            torch.testing.assert_close(out, expected, rtol=0, atol=0, msg=name)
    # out= lists work as tuples do; composing in place into pose 1's own tensors
    q1, t1 = q.clone(), tr.clone()
    expected = qb.compose_poses(q, tr, q.flip(0), tr.flip(0))
    qb.compose_poses(q1, t1, q.flip(0), tr.flip(0), out=[q1, t1])
    torch.testing.assert_close(q1, expected[0], rtol=0, atol=0)
    torch.testing.assert_close(t1, expected[1], rtol=0, atol=0)


# -------------------------------------------------------------------------------------------
# Warp's own wp.transform: the layout and the group operations agree with Warp's
# -------------------------------------------------------------------------------------------


@wp.kernel
def _warp_ops(
    a: wp.array(dtype=wp.transformd),
    b: wp.array(dtype=wp.transformd),
    x: wp.array(dtype=wp.vec3d),
    moved: wp.array(dtype=wp.vec3d),
    product: wp.array(dtype=wp.transformd),
    inverted: wp.array(dtype=wp.transformd),
):
    i = wp.tid()
    moved[i] = wp.transform_point(a[i], x[i])
    product[i] = wp.transform_multiply(a[i], b[i])
    inverted[i] = wp.transform_inverse(a[i])


def test_warp_layout_matches_warps_transform_point_multiply_and_inverse(rng):
    n = 64
    (qa, ta), (qb_, tb) = poses(rng, n, torch.float64, "cpu", "non_unit"), poses(rng, n, torch.float64, "cpu")
    x = t(rng.normal(size=(n, 3)), torch.float64)
    wa, wb = qb.to_warp_transform(qa, ta), qb.to_warp_transform(qb_, tb)
    arrays = [wp.array(v.numpy(), dtype=wp.transformd) for v in (wa, wb)]
    xs = wp.array(x.numpy(), dtype=wp.vec3d)
    moved = wp.empty(n, dtype=wp.vec3d)
    product, inverted = wp.empty(n, dtype=wp.transformd), wp.empty(n, dtype=wp.transformd)
    wp.launch(_warp_ops, dim=n, inputs=[*arrays, xs], outputs=[moved, product, inverted], device="cpu")
    assert_close(torch.from_numpy(moved.numpy()), np64(qb.transform(qa, ta, x)), factor=8)
    qp, tp = qb.from_warp_transform(torch.from_numpy(product.numpy()))
    qc, tc = qb.compose_poses(qa, ta, qb_, tb)
    assert_close(tp, np64(tc), factor=8)
    sign_free(qp, np64(qc / qc.norm(dim=-1, keepdim=True)), torch.float64, factor=8)
    qi, ti = qb.from_warp_transform(torch.from_numpy(inverted.numpy()))
    qr, tr = qb.invert_pose(qa, ta)
    assert_close(ti, np64(tr), factor=8)
    sign_free(qi, np64(qr / qr.norm(dim=-1, keepdim=True)), torch.float64, factor=8)
