"""Rotation vectors against SciPy's from_rotvec / as_rotvec (near 0, at 1e-8, near and at pi) and
the 6D maps against pytorch3d's formulas (re-implemented here in plain torch), with gradients."""

import numpy as np
import pytest
import torch
from helpers import DEVICES, DTYPES, REGIMES, TOL, assert_close, quaternions, scipy_rotation, t, unit_axes
from scipy.spatial.transform import Rotation

import quatbatch as qb


def rotvecs(rng, n, lengths):
    """(n, 3) rotation vectors with random axes and the given lengths (cycled)."""
    return unit_axes(rng, n) * np.resize(np.asarray(lengths, dtype=np.float64), n)[:, None]


LENGTHS = {
    "zero": [0.0],
    "tiny": [1e-300, 1e-30, 1e-12, 1e-8],
    "small": [1e-6, 1e-4, 9.99e-3, 1.001e-2, 0.1],
    "moderate": np.linspace(0.2, 3.0, 15),
    "near_pi": [np.pi - 1e-7, np.pi - 1e-9, np.pi, np.pi + 1e-9],
    "beyond_pi": [4.0, 7.0, 20.0],
}


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("lengths", list(LENGTHS), ids=list(LENGTHS))
def test_from_rotvec_matches_scipy(rng, device, dtype, lengths):
    v = t(rotvecs(rng, 300, LENGTHS[lengths]), dtype, device)
    ref = Rotation.from_rotvec(v.double().cpu().numpy()).as_quat(scalar_first=True)
    # elementwise, sign included (both are (cos(t/2), sin(t/2) v/t), even beyond pi)
    assert_close(qb.from_rotvec(v), ref, scale=1.0, factor=2)


def test_from_rotvec_random_lengths(rng):
    v = t(rng.normal(scale=2.0, size=(1000, 3)), torch.float64)
    assert_close(qb.from_rotvec(v), Rotation.from_rotvec(v.numpy()).as_quat(scalar_first=True), scale=1.0)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("regime", REGIMES)
def test_to_rotvec_matches_scipy(rng, device, dtype, regime):
    q = quaternions(rng, 500, regime) * rng.choice([-1.0, 1.0], size=(500, 1))
    q = t(q, dtype, device)
    ref = scipy_rotation(q.double().cpu().numpy()).as_rotvec()
    got = qb.to_rotvec(q)
    # near pi the rotation vector's length is pi to rounding, in either dtype
    assert_close(got, ref, scale=np.pi, factor=4)
    assert (got.double().norm(dim=-1) <= np.pi * (1 + 2 * TOL[dtype])).all()


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("lengths", ["tiny", "small", "moderate", "near_pi"])
def test_to_rotvec_at_pinned_angles(rng, dtype, lengths):
    v = rotvecs(rng, 300, LENGTHS[lengths])
    q = t(Rotation.from_rotvec(v).as_quat(scalar_first=True), dtype)
    ref = scipy_rotation(q.double().numpy()).as_rotvec()
    assert_close(qb.to_rotvec(q), ref, scale=max(float(np.abs(ref).max()), 1e-300), factor=4)


def test_to_rotvec_exactly_pi_follows_scipys_sign():
    # w = 0: SciPy makes the first nonzero of x, y, z positive before taking the logarithm
    q = torch.tensor(
        [[0.0, -0.6, 0.8, 0.0], [0.0, 0.0, -0.6, 0.8], [0.0, 0.0, 0.0, -1.0], [-0.0, 0.6, 0.8, 0.0]],
        dtype=torch.float64,
    )
    ref = scipy_rotation(q.numpy()).as_rotvec()
    torch.testing.assert_close(qb.to_rotvec(q), torch.from_numpy(ref), rtol=1e-15, atol=1e-15)


def test_rotvec_hand_values_and_degenerate_rows():
    h = np.sqrt(0.5)
    q = qb.from_rotvec(torch.tensor([[0.0, 0, np.pi / 2], [0, 0, 0]], dtype=torch.float64))
    torch.testing.assert_close(q, torch.tensor([[h, 0, 0, h], [1, 0, 0, 0]], dtype=torch.float64))
    v = qb.to_rotvec(torch.tensor([[h, 0, 0, h], [-h, 0, 0, -h], [2, 0, 0, 0], [0, 0, 0, 0]], dtype=torch.float64))
    torch.testing.assert_close(
        v[:3], torch.tensor([[0, 0, np.pi / 2], [0, 0, np.pi / 2], [0, 0, 0]], dtype=torch.float64)
    )
    assert torch.isnan(v[3]).all()


@pytest.mark.parametrize("dtype", DTYPES)
def test_rotvec_round_trip(rng, dtype):
    v = t(rotvecs(rng, 500, np.concatenate([LENGTHS[k] for k in ("zero", "tiny", "small", "moderate")])), dtype)
    assert_close(qb.to_rotvec(qb.from_rotvec(v)), v.double().numpy(), scale=np.pi, factor=4)


# -------------------------------------------------------------------------------------------
# 6D: pytorch3d's rotation_6d_to_matrix / matrix_to_rotation_6d, re-implemented in plain torch
# (pytorch3d/transforms/rotation_conversions.py), without its eps clamp (which only matters for
# degenerate input)
# -------------------------------------------------------------------------------------------


def p3d_rotation_6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / a1.norm(dim=-1, keepdim=True)
    b2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = b2 / b2.norm(dim=-1, keepdim=True)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-2)


def p3d_matrix_to_rotation_6d(matrix: torch.Tensor) -> torch.Tensor:
    batch_dim = matrix.size()[:-2]
    return matrix[..., :2, :].clone().reshape(batch_dim + (6,))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_matrix_from_6d_matches_pytorch3d(rng, device, dtype):
    x = t(rng.normal(size=(1000, 6)), dtype, device)
    ref = p3d_rotation_6d_to_matrix(x.double().cpu())
    m = qb.matrix_from_6d(x)
    assert m.shape == (1000, 3, 3)
    # Gram-Schmidt divides by |a2 - (b1.a2) b1|: rows with a2 nearly parallel to a1 are
    # ill-conditioned, so each row is compared relative to its own condition
    cond = (x[:, :3].double().cpu().norm(dim=-1) * x[:, 3:].double().cpu().norm(dim=-1)) / torch.linalg.cross(
        x[:, :3].double().cpu(), x[:, 3:].double().cpu()
    ).norm(dim=-1)
    err = (m.double().cpu() - ref).abs().amax((-2, -1))
    assert (err <= 8 * TOL[dtype] * cond).all()
    # a rotation: orthonormal rows, determinant 1
    eye = torch.eye(3, dtype=torch.float64)
    good = cond < 10
    torch.testing.assert_close(
        (m.double().cpu().mT @ m.double().cpu())[good], eye.expand(int(good.sum()), 3, 3), rtol=0, atol=20 * TOL[dtype]
    )


@pytest.mark.parametrize("dtype", DTYPES)
def test_matrix_to_6d_matches_pytorch3d_and_round_trips(rng, dtype):
    m = qb.to_matrix(t(quaternions(rng, 500), dtype))
    assert torch.equal(qb.matrix_to_6d(m), p3d_matrix_to_rotation_6d(m))
    assert_close(qb.matrix_from_6d(qb.matrix_to_6d(m)), m.double().numpy(), scale=1.0, factor=4)
    general = t(rng.normal(size=(50, 3, 3)), dtype)
    assert torch.equal(qb.matrix_to_6d(general), p3d_matrix_to_rotation_6d(general))


def test_matrix_from_6d_degenerate_rows_are_nan():
    # a1 = 0; a2 = 0; a2 a multiple of a1 with no rounding in a2 - (b1.a2) b1
    x = torch.tensor(
        [[0.0, 0, 0, 1, 0, 0], [1, 2, 3, 0, 0, 0], [1, 0, 0, 3, 0, 0], [1, 0, 0, 0, 1, 0]], dtype=torch.float64
    )
    m = qb.matrix_from_6d(x)
    assert torch.isnan(m[:3]).all()
    torch.testing.assert_close(m[3], torch.eye(3, dtype=torch.float64))


# -------------------------------------------------------------------------------------------
# Gradients
# -------------------------------------------------------------------------------------------


def _gradcheck(f, *inputs, forward=False):
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-7, rtol=1e-5, check_forward_ad=forward)


def test_gradcheck(rng):
    for lengths in ("small", "moderate", "beyond_pi"):
        v = torch.tensor(rotvecs(rng, 5, LENGTHS[lengths]), dtype=torch.float64, requires_grad=True)
        _gradcheck(qb.from_rotvec, v, forward=lengths == "moderate")
    for regime in ("uniform", "near_identity", "non_unit"):
        q = quaternions(rng, 5, regime) * rng.choice([-1.0, 1.0], size=(5, 1))
        if regime == "non_unit":
            q = quaternions(rng, 5) * rng.uniform(0.5, 2, size=(5, 1))
        _gradcheck(qb.to_rotvec, torch.tensor(q, dtype=torch.float64, requires_grad=True), forward=regime == "uniform")
    _gradcheck(
        qb.matrix_from_6d, torch.tensor(rng.normal(size=(5, 6)), dtype=torch.float64, requires_grad=True), forward=True
    )
    _gradcheck(qb.matrix_to_6d, torch.tensor(rng.normal(size=(5, 3, 3)), dtype=torch.float64, requires_grad=True))


@pytest.mark.parametrize("dtype", DTYPES)
def test_6d_gradients_match_plain_torch(rng, dtype):
    x = t(rng.normal(size=(200, 6)), dtype).requires_grad_()
    g = t(rng.normal(size=(200, 3, 3)), dtype)
    (got,) = torch.autograd.grad(qb.matrix_from_6d(x), x, g)
    x64 = x.detach().double().requires_grad_()
    (want,) = torch.autograd.grad(p3d_rotation_6d_to_matrix(x64), x64, g.double())
    good = (
        torch.linalg.cross(x64[:, :3], x64[:, 3:]).norm(dim=-1)
        > 0.3 * x64[:, :3].norm(dim=-1) * x64[:, 3:].norm(dim=-1)
    ).detach()
    torch.testing.assert_close(
        got.double()[good], want[good], rtol=20 * TOL[dtype], atol=20 * TOL[dtype] * float(want.abs().max())
    )


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("length", [0.0, 1e-8, np.pi - 1e-6, np.pi])
def test_no_nan_value_or_gradient_at_pinned_lengths(rng, dtype, length):
    v = t(rotvecs(rng, 4, [length]), dtype).requires_grad_()
    q = qb.from_rotvec(v)
    (gv,) = torch.autograd.grad(q, v, torch.ones_like(q))
    assert torch.isfinite(q).all() and torch.isfinite(gv).all()
    qq = q.detach().clone().requires_grad_()
    back = qb.to_rotvec(qq)
    (gq,) = torch.autograd.grad(back, qq, torch.ones_like(back))
    assert torch.isfinite(back).all() and torch.isfinite(gq).all()
    if length == 0.0:
        # exact there: dq/dv = (0, I/2) and d(rotvec)/du = 2 I at the identity
        torch.testing.assert_close(gv, torch.full_like(gv, 0.5))
        torch.testing.assert_close(gq[:, 1:], torch.full_like(gq[:, 1:], 2.0))


def test_compile_fullgraph(rng):
    torch._dynamo.reset()
    v = torch.tensor(rng.normal(size=(8, 3)), dtype=torch.float64, requires_grad=True)
    x = torch.tensor(rng.normal(size=(8, 6)), dtype=torch.float64, requires_grad=True)

    def f(v, x):
        return qb.to_rotvec(qb.from_rotvec(v)).sum() + qb.matrix_to_6d(qb.matrix_from_6d(x)).sum()

    out, ref = torch.compile(f, fullgraph=True, backend="aot_eager")(v, x), f(v, x)
    torch.testing.assert_close(out, ref)
    for g, h in zip(torch.autograd.grad(out, (v, x)), torch.autograd.grad(ref, (v, x))):
        torch.testing.assert_close(g, h)


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (
            lambda: qb.from_rotvec(torch.zeros(4)),
            ValueError,
            r"Expected `rotvec` to have shape \(\.\.\., 3\), got \(4,\)",
        ),
        (
            lambda: qb.to_rotvec(torch.zeros(2, 3)),
            ValueError,
            r"Expected `q` to have shape \(\.\.\., 4\), got \(2, 3\)",
        ),
        (
            lambda: qb.matrix_from_6d(torch.zeros(5)),
            ValueError,
            r"Expected `x` to have shape \(\.\.\., 6\), got \(5,\)",
        ),
        (
            lambda: qb.matrix_to_6d(torch.zeros(3, 4)),
            ValueError,
            r"Expected `matrix` to have shape \(\.\.\., 3, 3\), got \(3, 4\)",
        ),
        (
            lambda: qb.from_rotvec(torch.zeros(3, dtype=torch.int32)),
            TypeError,
            r"Expected `rotvec` to be float32 or float64, got torch.int32",
        ),
    ],
)
def test_errors(call, error, match):
    with pytest.raises(error, match=match):
        call()
