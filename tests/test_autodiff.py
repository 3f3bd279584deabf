"""Gradients: gradcheck in float64 for every op and method, float32 against a plain-torch
reference, broadcast reductions, and no NaN gradients at a zero angle or at the identity."""

import functools

import numpy as np
import pytest
import torch
from helpers import DEVICES, METHODS, quaternions

import quatbatch as qb


def _q(rng, n, device="cpu"):
    """Non-unit quaternions of moderate length: finite differences with eps = 1e-6 stay accurate
    (at |q| = 1e-3 the third derivative ~ 1/|q|^3 swamps them)."""
    q = quaternions(rng, n) * rng.uniform(0.5, 2.0, size=(n, 1))
    return torch.tensor(q, dtype=torch.float64, device=device, requires_grad=True)


def _v(rng, shape, device="cpu", scale=1.0):
    return torch.tensor(rng.normal(scale=scale, size=shape), dtype=torch.float64, device=device, requires_grad=True)


def _gradcheck(f, *inputs):
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-7, rtol=1e-5)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("assume_unit", [False, True])
@pytest.mark.parametrize("frame", [False, True], ids=["rotate", "rotate_frame"])
@pytest.mark.parametrize("layout", ["paired", "shared", "broadcast"])
def test_gradcheck_rotate(rng, device, method, assume_unit, frame, layout):
    f = qb.rotate_frame if frame else qb.rotate
    q = _q(rng, {"paired": 6, "shared": 1, "broadcast": 2}[layout], device=device)
    v = _v(rng, {"paired": (6, 3), "shared": (6, 3), "broadcast": (1, 3, 3)}[layout], device=device)
    if layout == "shared":
        q = q[0].detach().requires_grad_()
    if layout == "broadcast":
        q = q[:, None].detach().requires_grad_()  # (2, 1, 4) with (1, 3, 3)
    _gradcheck(lambda a, b: f(a, b, method=method, assume_unit=assume_unit), q, v)


@pytest.mark.parametrize("device", DEVICES)
def test_gradcheck_elementwise_ops(rng, device):
    q, p = _q(rng, 5, device=device), _q(rng, 5, device=device)
    for f in (qb.conjugate, qb.norm_squared, qb.norm, qb.inverse, qb.normalize, qb.to_matrix):
        _gradcheck(f, q)
    _gradcheck(lambda a: qb.to_matrix(a, assume_unit=True), q)
    _gradcheck(qb.multiply, p, q)
    _gradcheck(qb.multiply, p[:1].detach().requires_grad_(), q)  # broadcast: gradient summed
    _gradcheck(qb.to_axis_angle, q)
    _gradcheck(qb.to_euler_zxz, q)
    axis, angle = _v(rng, (5, 3), device), _v(rng, (5,), device)
    _gradcheck(qb.from_axis_angle, axis, angle)
    _gradcheck(qb.from_axis_angle, axis, _v(rng, (), device))
    _gradcheck(qb.from_euler_zxz, angle, _v(rng, (5,), device), _v(rng, (1,), device))
    _gradcheck(qb.rotate_axis_angle, axis, angle, _v(rng, (5, 3), device))
    _gradcheck(qb.rotate_axis_angle, axis[:1].detach().requires_grad_(), angle, _v(rng, (2, 5, 3), device))
    _gradcheck(qb.apply_matrix, _v(rng, (5, 3, 3), device), _v(rng, (5, 3), device))
    _gradcheck(qb.apply_matrix, _v(rng, (3, 3), device), _v(rng, (5, 3), device))
    # from_matrix on matrices near each of its four branches (w, x, y or z largest)
    for axis_q in ([0.9, 0.1, 0.2, 0.3], [0.1, 0.9, 0.2, 0.3], [0.1, 0.2, 0.9, 0.3], [0.1, 0.2, 0.3, 0.9]):
        m = qb.to_matrix(torch.tensor(axis_q, dtype=torch.float64, device=device)).detach().requires_grad_()
        _gradcheck(qb.from_matrix, m)
        _gradcheck(functools.partial(qb.from_matrix, assume_valid=True), m)


def _reference_rotate(q, v):
    """Plain torch: normalise, build the matrix, multiply (independent of the kernels)."""
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    m = torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(q.shape[:-1] + (3, 3))  # fmt: skip
    return (m @ v[..., None])[..., 0]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("frame", [False, True], ids=["rotate", "rotate_frame"])
def test_float32_gradients_match_plain_torch(rng, device, method, frame):
    n = 4096
    q = torch.tensor(quaternions(rng, n, "non_unit"), dtype=torch.float32, device=device, requires_grad=True)
    v = torch.tensor(rng.normal(size=(n, 3)), dtype=torch.float32, device=device, requires_grad=True)
    g = torch.tensor(rng.normal(size=(n, 3)), dtype=torch.float32, device=device)
    out = (qb.rotate_frame if frame else qb.rotate)(q, v, method=method)
    gq, gv = torch.autograd.grad(out, (q, v), g)

    q64 = q.detach().double().requires_grad_()
    v64 = v.detach().double().requires_grad_()
    qr = q64 * torch.tensor([1.0, -1, -1, -1], dtype=torch.float64, device=device) if frame else q64
    rq, rv = torch.autograd.grad(_reference_rotate(qr, v64), (q64, v64), g.double())
    # relative to each row's own gradient size (|dL/dq| scales like 1/|q|)
    row = rq.norm(dim=-1, keepdim=True)
    torch.testing.assert_close((gq.double() / row), (rq / row), rtol=0, atol=2e-5)
    torch.testing.assert_close(gv.double(), rv, rtol=0, atol=2e-5 * float(rv.abs().max()))


@pytest.mark.parametrize("device", DEVICES)
def test_broadcast_gradients_are_summed_to_input_shapes(rng, device):
    q = _q(rng, 2, device=device)[:, None].detach().requires_grad_()  # (2, 1, 4)
    v = _v(rng, (1, 7, 3), device)
    qb.rotate(q, v).pow(2).sum().backward()
    q2 = q.detach().expand(2, 7, 4).clone().requires_grad_()
    v2 = v.detach().expand(2, 7, 3).clone().requires_grad_()
    qb.rotate(q2, v2).pow(2).sum().backward()
    torch.testing.assert_close(q.grad, q2.grad.sum(1, keepdim=True))
    torch.testing.assert_close(v.grad, v2.grad.sum(0, keepdim=True))


@pytest.mark.parametrize("device", DEVICES)
def test_no_nan_gradients_at_zero_angle_and_identity(device):
    kw = dict(dtype=torch.float64, device=device)
    # zero angle, with a nonzero axis and with a zero axis
    axis = torch.tensor([[0.0, 0, 1], [0, 0, 0]], **kw, requires_grad=True)
    angle = torch.zeros(2, **kw, requires_grad=True)
    qb.from_axis_angle(axis, angle).sum().backward()
    assert torch.isfinite(axis.grad).all() and torch.isfinite(angle.grad).all()
    # d q / d angle at 0 is (0, n/2): exact for the nonzero axis
    torch.testing.assert_close(angle.grad[0], torch.tensor(0.5, **kw))
    p = torch.ones(2, 3, **kw, requires_grad=True)
    qb.rotate_axis_angle(axis, angle, p).sum().backward()
    assert torch.isfinite(p.grad).all() and torch.isfinite(angle.grad).all()
    # the identity quaternion through every op
    for f in (
        lambda q: qb.to_axis_angle(q)[0].sum() + qb.to_axis_angle(q)[1].sum(),
        lambda q: qb.to_euler_zxz(q).sum(),
        lambda q: qb.rotate(q, torch.ones(3, **kw)).sum(),
        lambda q: qb.rotate(q, torch.ones(3, **kw), method="matrix").sum(),
        lambda q: qb.to_matrix(q).sum(),
        lambda q: qb.normalize(q).sum(),
        lambda q: qb.norm(q - q.detach()).sum(),  # norm at exactly zero
    ):
        q = torch.tensor([1.0, 0, 0, 0], **kw, requires_grad=True)
        f(q).backward()
        assert torch.isfinite(q.grad).all()
    # gimbal lock at theta = pi as well
    q = qb.from_euler_zxz(torch.tensor(0.3, **kw), torch.tensor(np.pi, **kw), torch.tensor(0.1, **kw))
    q = q.detach().requires_grad_()
    qb.to_euler_zxz(q).sum().backward()
    assert torch.isfinite(q.grad).all()
