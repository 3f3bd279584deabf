"""torch.compile(fullgraph=True) traces the custom ops with no graph break, forward and backward."""

import pytest
import torch
from helpers import DEVICES, METHODS

# _api declares every op (`import quatbatch` is lazy): without it OPS is empty when this file is
# collected alone, and opcheck would be parametrised over nothing
import quatbatch as qb
from quatbatch import _api, _op, _torch  # noqa: F401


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


def _sample(kind, shape, g):
    """Valid values of one operand kind: unit quaternions, rotation matrices, rigid 4x4 matrices
    (last row 0 0 0 1), the rest normal."""
    if kind.shape == (4,):
        return qb.random(shape, dtype=torch.float64, generator=g)
    if kind.shape == (3, 3):
        return qb.to_matrix(qb.random(shape, dtype=torch.float64, generator=g))
    if kind.shape == (4, 4):
        q = qb.random(shape, dtype=torch.float64, generator=g)
        return qb.pose_to_matrix(q, torch.randn(shape + (3,), dtype=torch.float64, generator=g))
    return torch.randn(shape + kind.shape, dtype=torch.float64, generator=g)


@pytest.mark.parametrize("op", list(_op.OPS.values()), ids=lambda op: op.name)
@pytest.mark.parametrize("layout", ["paired", "broadcast"])
def test_opcheck_every_custom_op(op, layout):
    """torch.library.opcheck (schema, fake tensors, autograd registration, AOT dispatch) on the
    forward and the backward custom op of every declared op."""
    g = torch.Generator().manual_seed(0)
    shapes = [(6,)] * len(op.inputs) if layout == "paired" else [(2, 1)] + [(3,)] * (len(op.inputs) - 1)
    if op.name == "uniform_rotation":  # its domain: uniform numbers in [0, 1)
        args = [torch.rand(shapes[0] + (3,), dtype=torch.float64, generator=g).requires_grad_()]
    else:
        args = [_sample(k, s, g).requires_grad_() for k, s in zip(op.input_kinds, shapes)]
    compiled = _torch.compiled(op)
    torch.library.opcheck(compiled.forward, tuple(args))
    batch = torch.broadcast_shapes(*(s for s in shapes))
    grads = [torch.randn(tuple(batch) + k.shape, dtype=torch.float64, generator=g) for k in op.outputs]
    needs = [True] * len(args)
    torch.library.opcheck(compiled.backward, (*[a.detach() for a in args], *grads, *needs))
