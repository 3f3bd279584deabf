"""torch.compile(fullgraph=True) traces the custom ops with no graph break, forward and backward."""

import pytest
import torch
from conftest import DEVICES, METHODS

import quatbatch as qb


def pipeline(q, v, axis, angle, method):
    r = qb.multiply(qb.normalize(q), qb.from_axis_angle(axis, angle))
    out = qb.rotate(r, v, method=method) + qb.rotate_frame(q, v, method=method)
    return out + qb.apply_matrix(qb.to_matrix(q), v) + qb.rotate_axis_angle(axis, angle, v)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("backend", ["aot_eager", "inductor"])
def test_compile_fullgraph_forward_and_backward(device, method, backend):
    torch._dynamo.reset()
    g = torch.Generator(device="cpu").manual_seed(0)
    q = torch.randn(64, 4, generator=g, dtype=torch.float64).to(device).requires_grad_()
    v = torch.randn(64, 3, generator=g, dtype=torch.float64).to(device).requires_grad_()
    axis = torch.randn(64, 3, generator=g, dtype=torch.float64).to(device)
    angle = torch.randn(64, generator=g, dtype=torch.float64).to(device)
    compiled = torch.compile(pipeline, fullgraph=True, backend=backend)
    out = compiled(q, v, axis, angle, method)
    gq, gv = torch.autograd.grad(out.pow(2).sum(), (q, v))
    ref = pipeline(q, v, axis, angle, method)
    rq, rv = torch.autograd.grad(ref.pow(2).sum(), (q, v))
    torch.testing.assert_close(out, ref)
    torch.testing.assert_close(gq, rq)
    torch.testing.assert_close(gv, rv)


def test_compile_dynamic_shapes():
    torch._dynamo.reset()
    f = torch.compile(lambda q, v: qb.rotate(q, v), fullgraph=True, dynamic=True)
    for n in (5, 17, 33):
        q, v = qb.random(n, dtype=torch.float64), torch.randn(n, 3, dtype=torch.float64)
        torch.testing.assert_close(f(q, v), qb.rotate(q, v))


def test_opcheck_rotate_points():
    q, v = torch.randn(8, 4, requires_grad=True), torch.randn(8, 3, requires_grad=True)
    for form in ("sandwich", "matrix_unit"):
        torch.library.opcheck(torch.ops.quatbatch.rotate_points.default, (q, v, form, False))
    torch.library.opcheck(torch.ops.quatbatch.multiply.default, (q, q))
