"""Pose gradients: gradcheck in float64 on every pose op (each transform form), forward mode on
some, no NaN gradient at the identity, a zero translation or a half turn, and
torch.compile(fullgraph=True) tracing every pose function forward and backward."""

from __future__ import annotations

import pytest
import torch
from helpers import DEVICES, METHODS, quaternions

import quatbatch as qb
from quatbatch import _pose


def _q(rng, n, device="cpu"):
    """Non-unit quaternions of moderate length (finite differences stay accurate)."""
    q = quaternions(rng, n) * rng.uniform(0.5, 2.0, size=(n, 1))
    return torch.tensor(q, dtype=torch.float64, device=device, requires_grad=True)


def _v(rng, shape, device="cpu", scale=1.0):
    return torch.tensor(rng.normal(scale=scale, size=shape), dtype=torch.float64, device=device, requires_grad=True)


def _gradcheck(f, *inputs, forward=False):
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-7, rtol=1e-5, check_forward_ad=forward)


LAST_ROW = torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=torch.float64)


def _homogeneous(top):
    """(..., 3, 4) -> (..., 4, 4) with the last row (0, 0, 0, 1): finite differences must not move
    the last row (that is a ValueError, or NaN rows), so the checks differentiate the top rows."""
    return torch.cat([top, LAST_ROW.to(top.device).expand(top.shape[:-2] + (1, 4))], -2)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("assume_unit", [False, True])
@pytest.mark.parametrize("inverse", [False, True], ids=["transform", "transform_inverse"])
@pytest.mark.parametrize("layout", ["paired", "shared", "broadcast"])
def test_gradcheck_transform_every_form(rng, device, method, assume_unit, inverse, layout):
    f = qb.transform_inverse if inverse else qb.transform
    n = {"paired": 6, "shared": 1, "broadcast": 2}[layout]
    q, tr = _q(rng, n, device), _v(rng, (n, 3), device)
    x = _v(rng, {"paired": (6, 3), "shared": (6, 3), "broadcast": (1, 3, 3)}[layout], device)
    if layout == "shared":
        q, tr = q[0].detach().requires_grad_(), tr[0].detach().requires_grad_()
    if layout == "broadcast":  # (2, 1) x (2, 1) x (1, 3): the pose's gradients summed over points
        q, tr = q[:, None].detach().requires_grad_(), tr[:, None].detach().requires_grad_()
    _gradcheck(lambda a, b, c: f(a, b, c, method=method, assume_unit=assume_unit), q, tr, x, forward=layout == "paired")


@pytest.mark.parametrize("device", DEVICES)
def test_gradcheck_group_and_conversions(rng, device):
    q1, q2 = _q(rng, 5, device), _q(rng, 5, device)
    t1, t2 = _v(rng, (5, 3), device), _v(rng, (5, 3), device)
    _gradcheck(qb.compose_poses, q1, t1, q2, t2, forward=True)
    _gradcheck(qb.compose_poses, q1[:1].detach().requires_grad_(), t1, q2, t2[:1].detach().requires_grad_())
    _gradcheck(qb.invert_pose, q1, t1, forward=True)
    _gradcheck(qb.pose_to_matrix, q1, t1, forward=True)
    _gradcheck(qb.to_dual_quaternion, q1, t1, forward=True)
    _gradcheck(qb.to_warp_transform, q1, t1)
    _gradcheck(qb.from_warp_transform, _v(rng, (5, 7), device))
    dq, dq2 = _v(rng, (5, 8), device), _v(rng, (5, 8), device)  # any nonzero real part
    _gradcheck(qb.from_dual_quaternion, dq, forward=True)
    _gradcheck(qb.dual_quaternion_multiply, dq, dq2)
    _gradcheck(qb.dual_quaternion_transform, dq, _v(rng, (5, 3), device), forward=True)
    _gradcheck(qb.dual_quaternion_transform, dq[:1].detach().requires_grad_(), _v(rng, (4, 5, 3), device))


@pytest.mark.parametrize("device", DEVICES)
def test_gradcheck_homogeneous_matrices(rng, device):
    top = _v(rng, (5, 3, 4), device)  # any affine block
    x = _v(rng, (5, 3), device)
    _gradcheck(lambda a, b: qb.apply_homogeneous(_homogeneous(a), b), top, x, forward=True)
    _gradcheck(lambda a, b: qb.apply_homogeneous(_homogeneous(a), b), top[0].detach().requires_grad_(), x)
    # pose_from_matrix near rotations on each of from_matrix's four branches (w, x, y or z largest),
    # slightly skewed (the polar factor's gradient), and a large translation
    for axis_q in ([0.9, 0.1, 0.2, 0.3], [0.1, 0.9, 0.2, 0.3], [0.1, 0.2, 0.9, 0.3], [0.1, 0.2, 0.3, 0.9]):
        q = torch.tensor(axis_q, dtype=torch.float64, device=device)
        m = qb.pose_to_matrix(q, torch.tensor([1.0, -20.0, 3.0], dtype=torch.float64, device=device))
        skew = 0.01 * torch.randn(3, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(1)).to(device)
        top = (m[:3] + skew).detach().requires_grad_()
        _gradcheck(lambda a: qb.pose_from_matrix(_homogeneous(a)), top)


SPECIAL = {
    "identity": [1.0, 0.0, 0.0, 0.0],
    "half_turn": [0.0, 1.0, 0.0, 0.0],
    "near_identity": [1.0, 1e-8, -2e-8, 1e-8],
    "scaled_identity": [3.0, 0.0, 0.0, 0.0],
}


@pytest.mark.parametrize("special", list(SPECIAL))
def test_no_nan_gradients_at_special_poses(special):
    """The identity, a half turn, near the identity, with a zero translation and the origin as
    a point: every gradient finite, and (where the map is the identity) the exact Jacobian."""
    q = torch.tensor(SPECIAL[special], dtype=torch.float64, requires_grad=True)
    tr = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    x = torch.tensor([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]], dtype=torch.float64, requires_grad=True)
    dq = qb.to_dual_quaternion(q, tr).detach().requires_grad_()
    top = qb.pose_to_matrix(q, tr).detach()[:3].requires_grad_()
    outputs = [
        *(qb.transform(q, tr, x, method=m) for m in METHODS),
        *(qb.transform_inverse(q, tr, x, method=m) for m in METHODS),
        *qb.compose_poses(q, tr, q, tr),
        *qb.invert_pose(q, tr),
        qb.pose_to_matrix(q, tr),
        *qb.pose_from_matrix(_homogeneous(top)),
        qb.to_dual_quaternion(q, tr),
        *qb.from_dual_quaternion(dq),
        qb.dual_quaternion_multiply(dq, dq),
        qb.dual_quaternion_transform(dq, x),
        qb.to_warp_transform(q, tr),
    ]
    for i, out in enumerate(outputs):
        grads = torch.autograd.grad(out.sum(), (q, tr, x, dq, top), allow_unused=True, retain_graph=True)
        for g in grads:
            assert g is None or torch.isfinite(g).all(), f"output {i}: {g}"
    # at the identity, d transform / d t = I and d transform / d x = I
    if special in ("identity", "scaled_identity"):
        gt, gx = torch.autograd.grad(qb.transform(q, tr, x)[1, 1], (tr, x))
        torch.testing.assert_close(gt, torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64))
        torch.testing.assert_close(gx[1], torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64))


def test_transform_quaternion_gradient_is_orthogonal_to_q(rng):
    """The pose depends on q/|q| only, so dL/dq . q = 0 (raw 4-vectors train as in rotate)."""
    q, tr, x = _q(rng, 50), _v(rng, (50, 3)), _v(rng, (50, 3))
    for f in (qb.transform, qb.transform_inverse):
        for method in METHODS:
            (gq,) = torch.autograd.grad(f(q, tr, x, method=method).pow(2).sum(), (q,))
            torch.testing.assert_close((gq * q).sum(-1), torch.zeros(50, dtype=torch.float64), atol=1e-12, rtol=0)


def test_the_gradchecks_above_reach_every_declared_pose_op():
    """The declarations this file's gradchecks reach: every transform form, and the rest. (The
    value checks' per-row flags are piecewise constant, so not differentiated: they are
    tested in tests/test_pose.py.)"""
    pose_ops = {op.name for op in vars(_pose).values() if isinstance(op, _pose.Op)}
    pose_ops |= {op.name for op in _pose.TRANSFORM.values()}
    pose_ops -= {_pose.HOMOGENEOUS_ROW_FLAGS.name, _pose.ZERO_REAL_PART_FLAGS.name}
    assert len(_pose.TRANSFORM) == 12  # 3 methods x assume_unit x (transform, inverse)
    assert pose_ops == {op.name for op in _pose.TRANSFORM.values()} | {
        "compose_poses",
        "invert_pose",
        "pose_to_matrix",
        "pose_from_matrix",
        "apply_homogeneous",
        "to_dual_quaternion",
        "from_dual_quaternion",
        "dual_quaternion_multiply",
        "dual_quaternion_transform",
        "from_warp_transform",
        "to_warp_transform",
    }


def _pipeline(q, tr, x, dq, top, method):
    m = _homogeneous(top)
    qc, tc = qb.compose_poses(q, tr, *qb.invert_pose(q.flip(0), tr.flip(0)))
    out = qb.transform(qc, tc, x, method=method) + qb.transform_inverse(q, tr, x, method=method)
    out = out + qb.apply_homogeneous(m, x) + qb.dual_quaternion_transform(dq, x)
    qm, tm = qb.pose_from_matrix(qb.pose_to_matrix(q, tr) + 0 * m)
    qd, td = qb.from_dual_quaternion(qb.dual_quaternion_multiply(dq, qb.to_dual_quaternion(q, tr)))
    qw, tw = qb.from_warp_transform(qb.to_warp_transform(q, tr))
    extra = (qm + qd + qw).sum(-1, keepdim=True) + tm + td + tw + qb.pose_from_matrix(m)[1]
    return out + extra


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("backend", ["aot_eager", "inductor"])
def test_compile_fullgraph_forward_and_backward(rng, device, method, backend):
    torch._dynamo.reset()
    q, tr, x = _q(rng, 16, device), _v(rng, (16, 3), device), _v(rng, (16, 3), device)
    dq = qb.to_dual_quaternion(q, tr).detach().requires_grad_()
    top = qb.pose_to_matrix(q, tr).detach()[:, :3].requires_grad_()
    inputs = (q, tr, x, dq, top)
    compiled = torch.compile(_pipeline, fullgraph=True, backend=backend)
    out = compiled(*inputs, method)
    got = torch.autograd.grad(out.pow(2).sum(), inputs)
    ref = _pipeline(*inputs, method)
    want = torch.autograd.grad(ref.pow(2).sum(), inputs)
    torch.testing.assert_close(out, ref)
    for g, w in zip(got, want):
        torch.testing.assert_close(g, w)


def test_compile_half_precision_transform():
    torch._dynamo.reset()
    q, tr, x = qb.random(32).half(), torch.randn(32, 3).half(), torch.randn(32, 3).half()
    f = torch.compile(lambda q, tr, x: qb.transform(q, tr, x) + qb.transform_inverse(q, tr, x), fullgraph=True)
    torch.testing.assert_close(f(q, tr, x), qb.transform(q, tr, x) + qb.transform_inverse(q, tr, x))
