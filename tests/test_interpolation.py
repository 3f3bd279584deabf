"""slerp, nlerp and interpolate_poses: against SciPy's Slerp and numpy formulas, the shorter arc,
broadcasting of s, gradients (gradcheck, and NaN-free at the special points), compile, errors."""

import numpy as np
import pytest
import torch
from helpers import DEVICES, DTYPES, TOL, assert_close, quaternions, scipy_rotation, t
from scipy.spatial.transform import Rotation, Slerp

import quatbatch as qb


def aligned(q, ref):
    """q (float64 numpy) with each row's sign matched to ref's (q and -q: one rotation)."""
    return q * np.where(np.sum(q * ref, axis=-1, keepdims=True) < 0, -1.0, 1.0)


def scipy_slerp(q0, q1, s):
    """SciPy's Slerp between each pair, at its own s, as (n, 4) scalar-first quaternions."""
    out = [
        Slerp([0.0, 1.0], Rotation.from_quat(np.stack([a, b]), scalar_first=True))(si).as_quat(scalar_first=True)
        for a, b, si in zip(q0, q1, s)
    ]
    return np.array(out)


def geodesic(q0, q1, s):
    """r0 exp(s log(r0^-1 r1)) by SciPy: slerp along the shorter arc for any s (extrapolation too)."""
    r0, r1 = scipy_rotation(q0), scipy_rotation(q1)
    return (r0 * Rotation.from_rotvec(s[:, None] * (r0.inv() * r1).as_rotvec())).as_quat(scalar_first=True)


def unit(q):
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_slerp_matches_scipy(rng, device, dtype):
    n = 500
    q0 = t(quaternions(rng, n, "non_unit"), dtype, device)
    q1 = t(quaternions(rng, n, "non_unit"), dtype, device)
    s = t(rng.uniform(0, 1, n), dtype, device)
    a, b, s64 = (x.double().cpu().numpy() for x in (q0, q1, s))
    ref = scipy_slerp(unit(a), unit(b), s64)
    got = qb.slerp(q0, q1, s)
    assert got.shape == (n, 4) and got.dtype == dtype
    assert_close(torch.from_numpy(aligned(got.double().cpu().numpy(), ref)), ref, dtype=dtype, scale=1.0)


@pytest.mark.parametrize(
    ("dtype", "regime"),
    [(d, r) for d in (torch.float32, torch.float64) for r in ("uniform", "near_identity")]
    + [(torch.float64, "near_pi")],
)
def test_slerp_extrapolates_along_the_shorter_arc(rng, dtype, regime):
    # q1 = q0 times a relative rotation of the regime's angle: near 0 (the series weights) or near
    # pi, where q0.q1 ~ 1e-7 decides the arc: in float32 rounding decides it, so float64 only
    n = 400
    q0 = quaternions(rng, n)
    q1 = (scipy_rotation(q0) * scipy_rotation(quaternions(rng, n, regime))).as_quat(scalar_first=True)
    q1 = q1 * rng.choice([-1.0, 1.0], size=(n, 1))  # either sign: the shorter arc is taken
    s = rng.uniform(-1.5, 2.5, n)
    a, b, sv = (t(x, dtype) for x in (q0, q1, s))
    ref = geodesic(*(x.double().numpy() for x in (a, b, sv)))
    got = qb.slerp(a, b, sv).double().numpy()
    assert_close(torch.from_numpy(aligned(got, ref)), ref, dtype=dtype, scale=1.0, factor=4)


@pytest.mark.parametrize("dtype", DTYPES)
def test_slerp_end_points_sign_and_speed(rng, dtype):
    n = 300
    q0 = t(quaternions(rng, n), dtype)
    q1 = t(quaternions(rng, n), dtype)
    zero, one = torch.zeros(n, dtype=dtype), torch.ones(n, dtype=dtype)
    torch.testing.assert_close(qb.slerp(q0, q1, zero), q0, rtol=0, atol=TOL[dtype])  # s = 0: q0 itself
    flip = torch.where((q0 * q1).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(dtype)
    torch.testing.assert_close(qb.slerp(q0, q1, one), flip * q1, rtol=0, atol=4 * TOL[dtype])  # s = 1: +-q1
    # -q1 is the same rotation: the same path, bit for bit
    s = t(rng.uniform(0, 1, n), dtype)
    assert torch.equal(qb.slerp(q0, q1, s), qb.slerp(q0, -q1, s))
    # the path starts at q0 and moves at constant speed: the angle to q0 is s times the whole angle
    q0d, q1d, sd = q0.double().numpy(), (flip * q1).double().numpy(), s.double().numpy()
    whole = 2 * np.arccos(np.clip(np.sum(q0d * q1d, -1), -1, 1))
    part = 2 * np.arccos(np.clip(np.sum(qb.slerp(q0, q1, s).double().numpy() * q0d, -1), -1, 1))
    np.testing.assert_allclose(part, sd * whole, atol=5e-3 if dtype == torch.float32 else 1e-7)
    # and not by more than a half turn: the shorter arc
    assert (whole <= np.pi + 1e-6).all()


def test_slerp_hand_values():
    h = np.sqrt(0.5)
    q0 = torch.tensor([1.0, 0, 0, 0], dtype=torch.float64)
    q1 = torch.tensor([0.0, 0, 0, 1], dtype=torch.float64)  # a half turn about z
    torch.testing.assert_close(qb.slerp(q0, q1, 0.5), torch.tensor([h, 0, 0, h], dtype=torch.float64))
    c, s = np.cos(np.pi / 8), np.sin(np.pi / 8)
    torch.testing.assert_close(qb.slerp(q0, q1, 0.25), torch.tensor([c, 0, 0, s], dtype=torch.float64))
    # a non-unit q stands for its rotation
    torch.testing.assert_close(qb.slerp(3 * q0, 0.5 * q1, 0.5), torch.tensor([h, 0, 0, h], dtype=torch.float64))


def test_slerp_broadcasts_s_against_the_quaternions(rng):
    q0, q1 = (t(quaternions(rng, 5), torch.float64) for _ in range(2))
    s = t(rng.uniform(0, 1, 7), torch.float64)
    # many s for one pair
    many = qb.slerp(q0[0], q1[0], s)
    assert many.shape == (7, 4)
    for k in range(7):
        torch.testing.assert_close(many[k], qb.slerp(q0[0], q1[0], s[k]))
    # one s per frame, and every pair at every s
    assert qb.slerp(q0, q1, s[:5]).shape == (5, 4)
    grid = qb.slerp(q0[:, None], q1[:, None], s)
    assert grid.shape == (5, 7, 4)
    torch.testing.assert_close(grid[3, 4], qb.slerp(q0[3], q1[3], s[4]))
    # a Python number
    torch.testing.assert_close(qb.slerp(q0, q1, 0.3), qb.slerp(q0, q1, torch.full((5,), 0.3, dtype=torch.float64)))


@pytest.mark.parametrize("dtype", DTYPES)
def test_nlerp_is_the_normalised_lerp_on_the_shorter_arc(rng, dtype):
    n = 400
    q0 = quaternions(rng, n, "non_unit")
    q1 = quaternions(rng, n, "non_unit")
    s = rng.uniform(-0.5, 1.5, n)
    a, b, sv = (t(x, dtype) for x in (q0, q1, s))
    u0, u1, s64 = unit(a.double().numpy()), unit(b.double().numpy()), sv.double().numpy()
    u1 = u1 * np.where(np.sum(u0 * u1, -1, keepdims=True) < 0, -1.0, 1.0)
    ref = unit((1 - s64)[:, None] * u0 + s64[:, None] * u1)
    assert_close(qb.nlerp(a, b, sv), ref, scale=1.0, factor=2)
    # it shares slerp's path: the same end points and the same great circle
    torch.testing.assert_close(qb.nlerp(a, b, 0.0), qb.slerp(a, b, 0.0), rtol=0, atol=2 * TOL[dtype])
    torch.testing.assert_close(qb.nlerp(a, b, 1.0), qb.slerp(a, b, 1.0), rtol=0, atol=4 * TOL[dtype])


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_interpolate_poses(rng, device, dtype):
    n = 300
    q0, q1 = (t(quaternions(rng, n), dtype, device) for _ in range(2))
    t0, t1 = (t(rng.normal(size=(n, 3)), dtype, device) for _ in range(2))
    s = t(rng.uniform(0, 1, n), dtype, device)
    q, tr = qb.interpolate_poses(q0, t0, q1, t1, s)
    torch.testing.assert_close(q, qb.slerp(q0, q1, s), rtol=0, atol=0)
    s64 = s.double().cpu().numpy()[:, None]
    assert_close(tr, (1 - s64) * t0.double().cpu().numpy() + s64 * t1.double().cpu().numpy())
    # exactly the end translations at s = 0 and 1
    assert torch.equal(qb.interpolate_poses(q0, t0, q1, t1, 0.0)[1], t0)
    assert torch.equal(qb.interpolate_poses(q0, t0, q1, t1, 1.0)[1], t1)
    # one pair of poses, many s (a trajectory)
    q, tr = qb.interpolate_poses(q0[0], t0[0], q1[0], t1[0], s)
    assert q.shape == (n, 4) and tr.shape == (n, 3)


def test_zero_quaternions_give_nan_rows_only():
    q0 = torch.tensor([[1.0, 0, 0, 0], [0, 0, 0, 0], [0.5, 0.5, 0.5, 0.5]])
    q1 = torch.tensor([[0.0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0]])
    for f in (qb.slerp, qb.nlerp):
        r = f(q0, q1, 0.3)
        assert torch.isfinite(r[0]).all() and torch.isnan(r[1:]).all()


# -------------------------------------------------------------------------------------------
# Gradients
# -------------------------------------------------------------------------------------------


def _gradcheck(f, *inputs, forward=False):
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-7, rtol=1e-5, check_forward_ad=forward)


def _pairs(rng, angle, n=4):
    """(q0, q1) of moderate non-unit lengths whose rotations are ``angle`` apart, any sign."""
    q0 = quaternions(rng, n, "uniform")
    rel = np.concatenate([np.full((n, 1), np.cos(angle / 2)), np.sin(angle / 2) * unit(rng.normal(size=(n, 3)))], -1)
    q1 = np.array(list((scipy_rotation(q0) * scipy_rotation(rel)).as_quat(scalar_first=True)))
    q1 = q1 * rng.choice([-1.0, 1.0], size=(n, 1)) * rng.uniform(0.5, 2, size=(n, 1))
    q0 = q0 * rng.uniform(0.5, 2, size=(n, 1))
    return (torch.tensor(x, dtype=torch.float64, requires_grad=True) for x in (q0, q1))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("angle", [0.0, 1e-7, 1e-3, 0.19, 0.21, 1.0, 2.5, 3.1])
def test_gradcheck_slerp_and_nlerp(rng, device, angle):
    # rotation angles 0.19 / 0.21: quaternion-space angles on either side of the series' 0.1
    q0, q1 = (x.detach().to(device).requires_grad_() for x in _pairs(rng, angle))
    s = torch.tensor([0.0, 0.3, 1.0, 1.7], dtype=torch.float64, device=device, requires_grad=True)
    _gradcheck(qb.slerp, q0, q1, s, forward=angle == 1.0)
    _gradcheck(qb.nlerp, q0, q1, s, forward=angle == 1.0)


def test_gradcheck_interpolate_poses_and_broadcast_s(rng):
    q0, q1 = _pairs(rng, 1.3)
    t0, t1 = (torch.tensor(rng.normal(size=(4, 3)), dtype=torch.float64, requires_grad=True) for _ in range(2))
    s = torch.tensor(rng.uniform(0, 1, 4), dtype=torch.float64, requires_grad=True)
    _gradcheck(qb.interpolate_poses, q0, t0, q1, t1, s, forward=True)
    # one pair, many s: the pair's gradient is summed over the s
    s7 = torch.tensor(rng.uniform(0, 1, 7), dtype=torch.float64, requires_grad=True)
    _gradcheck(qb.slerp, q0[0].detach().requires_grad_(), q1[0].detach().requires_grad_(), s7)


def _grads(f, *inputs):
    inputs = [x.detach().clone().requires_grad_() for x in inputs]
    out = f(*inputs)
    outs = out if isinstance(out, tuple) else (out,)
    cot = [torch.linspace(-1, 1, o.numel(), dtype=o.dtype).reshape(o.shape) for o in outs]
    return outs, torch.autograd.grad(outs, inputs, cot)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("case", ["identity", "q0 = q1", "q0 = -q1"])
@pytest.mark.parametrize("s", [0.0, 0.5, 1.0])
def test_no_nan_at_the_special_points(rng, dtype, case, s):
    q0 = torch.tensor([[1.0, 0, 0, 0]], dtype=dtype) if case == "identity" else t(quaternions(rng, 1), dtype)
    q1 = {"identity": q0, "q0 = q1": 2 * q0, "q0 = -q1": -q0}[case]
    sv = torch.tensor([s], dtype=dtype)
    tr = torch.ones(1, 3, dtype=dtype)
    for f, args in ((qb.slerp, (q0, q1, sv)), (qb.nlerp, (q0, q1, sv)), (qb.interpolate_poses, (q0, tr, q1, tr, sv))):
        outs, grads = _grads(f, *args)
        assert all(torch.isfinite(o).all() for o in outs), (f.__name__, outs)
        assert all(torch.isfinite(g).all() for g in grads), (f.__name__, grads)
        # the inputs are one rotation, so every s gives it
        torch.testing.assert_close(outs[0], q0 / q0.norm(dim=-1, keepdim=True), rtol=0, atol=4 * TOL[dtype])
    # and the gradient there is the limit of the gradients nearby (the weights tend to (1 - s, s))
    if case == "q0 = q1" and dtype == torch.float64:
        q0n, q1n = q0.clone(), q1.clone() + 1e-9 * torch.tensor([[0.0, 1, 0, 0]], dtype=dtype)
        _, at = _grads(qb.slerp, q0, q1, sv)
        _, near = _grads(qb.slerp, q0n, q1n, sv)
        for g, h in zip(at, near):
            torch.testing.assert_close(g, h, rtol=0, atol=1e-7)


# -------------------------------------------------------------------------------------------
# torch.compile and errors
# -------------------------------------------------------------------------------------------


def test_compile_fullgraph_forward_and_backward(rng):
    torch._dynamo.reset()
    q0, q1 = _pairs(rng, 1.0, n=6)
    t0 = torch.tensor(rng.normal(size=(6, 3)), dtype=torch.float64, requires_grad=True)
    s = torch.tensor(rng.uniform(0, 1, 6), dtype=torch.float64, requires_grad=True)

    def f(q0, q1, t0, s):
        q, tr = qb.interpolate_poses(q0, t0, q1, 2 * t0, s)
        return qb.slerp(q0, q1, s) + qb.nlerp(q0, q1, 0.5) + q, tr

    compiled = torch.compile(f, fullgraph=True, backend="aot_eager")
    out, ref = compiled(q0, q1, t0, s), f(q0, q1, t0, s)
    loss = sum(o.pow(2).sum() for o in out)
    ref_loss = sum(o.pow(2).sum() for o in ref)
    for g, h in zip(torch.autograd.grad(loss, (q0, q1, t0, s)), torch.autograd.grad(ref_loss, (q0, q1, t0, s))):
        torch.testing.assert_close(g, h)


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (
            lambda: qb.slerp(torch.randn(3), torch.randn(4), 0.5),
            ValueError,
            r"Expected `q0` to have shape \(\.\.\., 4\), got \(3,\)",
        ),
        (
            lambda: qb.slerp(torch.randn(2, 4), torch.randn(3, 4), 0.5),
            ValueError,
            r"Batch shapes do not broadcast: `q0` \(2,\), `q1` \(3,\), `s` \(\)",
        ),
        (
            lambda: qb.slerp(torch.randn(4), torch.randn(4), "half"),
            TypeError,
            r"Expected `s` to be a torch.Tensor or a real number, got str",
        ),
        (
            lambda: qb.nlerp(torch.randn(4), torch.randn(4).double(), 0.5),
            TypeError,
            r"Expected `q0` and `q1` to have the same dtype, got torch.float32 and torch.float64",
        ),
        (
            lambda: qb.slerp([1.0, 0, 0, 0], torch.randn(4), 0.5),
            TypeError,
            r"Expected `q0` to be a torch.Tensor, got list",
        ),
        (
            lambda: qb.interpolate_poses(torch.randn(4), torch.randn(4), torch.randn(4), torch.randn(3), 0.5),
            ValueError,
            r"Expected `t0` to have shape \(\.\.\., 3\), got \(4,\)",
        ),
    ],
)
def test_errors(call, error, match):
    with pytest.raises(error, match=match):
        call()
