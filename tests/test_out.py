"""out=: writing into a caller's buffer, rotating in place, and every refusal."""

import pytest
import torch
from helpers import DEVICES, METHODS

import quatbatch as qb


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("frame", [False, True], ids=["rotate", "rotate_frame"])
def test_out_matches_the_functional_result(device, method, frame):
    g = torch.Generator().manual_seed(1)
    f = qb.rotate_frame if frame else qb.rotate
    q = qb.random(300, dtype=torch.float64, generator=g).to(device) * 2.0
    v = torch.randn(300, 3, dtype=torch.float64, generator=g).to(device)
    for qq, vv in ((q, v), (q[0], v), (q[:, None][:10], v[None, :7])):  # paired, shared, broadcast
        expected = f(qq, vv, method=method)
        out = torch.full_like(expected, float("nan"))
        result = f(qq, vv, method=method, out=out)
        assert result is out
        torch.testing.assert_close(out, expected, rtol=0, atol=0)
    in_place = v.clone()
    assert f(q, in_place, method=method, out=in_place) is in_place
    torch.testing.assert_close(in_place, f(q, v, method=method), rtol=0, atol=0)
    m = qb.to_matrix(q)
    out = torch.empty_like(v)
    torch.testing.assert_close(qb.apply_matrix(m, v, out=out), qb.apply_matrix(m, v), rtol=0, atol=0)


def test_out_under_no_grad_and_torch_compile():
    q, v = qb.random(64), torch.randn(64, 3)
    out = torch.empty(64, 3)
    with torch.no_grad():
        qb.rotate(q.requires_grad_(), v, out=out)
    torch.testing.assert_close(out, qb.rotate(q.detach(), v))
    torch._dynamo.reset()
    compiled = torch.compile(lambda q, v, o: qb.rotate(q, v, out=o), fullgraph=True)
    o2 = torch.zeros(64, 3)
    compiled(q.detach(), v, o2)
    torch.testing.assert_close(o2, out)


@pytest.mark.parametrize(
    ("make_out", "error", "match"),
    [
        (lambda v: v.tolist(), TypeError, r"Expected `out` to be a torch.Tensor, got list"),
        (
            lambda v: torch.empty(5, 3, dtype=torch.float64),
            TypeError,
            r"Expected `out` to be torch.float32 on cpu like the inputs, got torch.float64 on cpu",
        ),
        (lambda v: torch.empty(4, 3), ValueError, r"Expected `out` to have shape \(5, 3\), got \(4, 3\)"),
        (lambda v: torch.empty(3, 5).T, ValueError, r"Expected `out` to be contiguous, got strides \(1, 5\)"),
    ],
)
def test_out_refusals(make_out, error, match):
    q, v = torch.randn(5, 4), torch.randn(5, 3)
    with pytest.raises(error, match=match):
        qb.rotate(q, v, out=make_out(v))


def test_out_overlap_and_autograd_refusals():
    q, v = torch.randn(5, 4), torch.randn(6, 3)
    with pytest.raises(
        ValueError,
        match=r"Expected `out` not to overlap `points` \(only an input of the result.s own shape and layout, such as `out=points`",
    ):
        qb.rotate(q, v[1:], out=v[:5])  # shifted by one point: would read what it already wrote
    buffer = torch.randn(40)
    with pytest.raises(ValueError, match=r"Expected `out` not to overlap `q`"):
        qb.rotate(buffer[:20].view(5, 4), torch.randn(5, 3), out=buffer[5:20].view(5, 3))
    with pytest.raises(RuntimeError, match=r"out= is not differentiable"):
        qb.rotate(q.requires_grad_(), v[:5], out=torch.empty(5, 3))
