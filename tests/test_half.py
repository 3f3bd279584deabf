"""Half-precision storage (float16, bfloat16) in the point transforms: computed in float32 inside
the kernel, rounded once to the storage type on the way out.

The reference is float64 on the *rounded* inputs (what the kernel actually reads), so each result
element may differ from it by the final rounding (half an ulp of the element) plus float32
arithmetic (a few float32 eps of the point's length): the bound checked is one ulp of each
element plus 16 float32 eps of its point's length.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import DEVICES, METHODS, quaternions, scipy_rotation

import quatbatch as qb

HALVES = [pytest.param(torch.float16, id="f16"), pytest.param(torch.bfloat16, id="bf16")]


def _ulp(x: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """The spacing of ``dtype`` at each |x| (float64), the subnormal spacing below the normal range."""
    info = torch.finfo(dtype)
    mag = x.abs().clamp_min(info.tiny)
    return torch.exp2(torch.floor(torch.log2(mag))) * info.eps


def _assert_within_ulp(actual: torch.Tensor, expected: torch.Tensor, lengths: torch.Tensor, dtype):
    assert actual.dtype == dtype
    a = actual.detach().to("cpu", torch.float64)
    e = torch.as_tensor(expected, dtype=torch.float64)
    bound = _ulp(e, dtype) + 16 * torch.finfo(torch.float32).eps * torch.as_tensor(lengths)[..., None]
    err = (a - e).abs()
    worst = float((err / bound).max())
    assert worst <= 1.0, f"error up to {worst:.2f} of the bound (1 ulp + float32 rounding)"


def _inputs(rng, n, dtype, device):
    q = torch.tensor(quaternions(rng, n), dtype=torch.float64).to(device, dtype)
    v = torch.tensor(rng.normal(scale=3.0, size=(n, 3)), dtype=torch.float64).to(device, dtype)
    return q, v


def _reference(q, v, frame=False):
    q64, v64 = q.to("cpu", torch.float64).numpy(), v.to("cpu", torch.float64).numpy()
    rot = scipy_rotation(q64)
    return (rot.inv() if frame else rot).apply(v64), np.linalg.norm(v64, axis=-1)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", HALVES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("assume_unit", [False, True], ids=["normalising", "unit"])
def test_rotate_and_rotate_frame_within_an_ulp(rng, device, dtype, method, assume_unit):
    q, v = _inputs(rng, 2000, dtype, device)
    if assume_unit:  # the unit shortcuts are exact only for |q| = 1, which rounding breaks
        q64 = q.double()
        q = (q64 / q64.norm(dim=-1, keepdim=True)).to(dtype)
        out = qb.rotate(q, v, method=method, assume_unit=True)
        # The unit shortcuts on the rounded q, whose |q| - 1 is up to an ulp: the sandwich and
        # vector forms give |q|^2 R v exactly as polynomials, the unit matrix I + 2w[u]x + 2[u]x^2.
        q64, v64 = q.to("cpu", torch.float64).numpy(), v.to("cpu", torch.float64).numpy()
        w, u = q64[:, :1], q64[:, 1:]
        if method == "matrix":
            uv = np.cross(u, v64)
            expected = v64 + 2 * w * uv + 2 * np.cross(u, uv)
        else:
            expected = scipy_rotation(q64).apply(v64) * (q64 * q64).sum(-1, keepdims=True)
        _assert_within_ulp(out, expected, np.linalg.norm(v64, axis=-1), dtype)
        return
    expected, lengths = _reference(q, v)
    _assert_within_ulp(qb.rotate(q, v, method=method), expected, lengths, dtype)
    expected, lengths = _reference(q, v, frame=True)
    _assert_within_ulp(qb.rotate_frame(q, v, method=method), expected, lengths, dtype)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", HALVES)
@pytest.mark.parametrize("method", METHODS)
def test_shared_and_broadcast_quaternions(rng, device, dtype, method):
    q, v = _inputs(rng, 300, dtype, device)
    one = q[7]
    expected, lengths = _reference(one.expand(300, 4), v)
    _assert_within_ulp(qb.rotate(one, v, method=method), expected, lengths, dtype)
    # (5, 1, 4) x (1, 60, 3): the strided layout
    qs, vs = q[:5, None], v[:60][None]
    expected, lengths = _reference(qs.expand(5, 60, 4).reshape(-1, 4), vs.expand(5, 60, 3).reshape(-1, 3))
    out = qb.rotate(qs, vs, method=method)
    assert out.shape == (5, 60, 3)
    _assert_within_ulp(out.reshape(-1, 3), expected, lengths, dtype)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", HALVES)
def test_apply_matrix_and_out(rng, device, dtype):
    q, v = _inputs(rng, 500, dtype, device)
    m = qb.to_matrix(q.double()).to(dtype)
    expected = np.einsum("nij,nj->ni", m.to("cpu", torch.float64).numpy(), v.to("cpu", torch.float64).numpy())
    lengths = np.linalg.norm(v.to("cpu", torch.float64).numpy(), axis=-1) * 2  # |R v| <= ||R|| |v|
    _assert_within_ulp(qb.apply_matrix(m, v), expected, lengths, dtype)
    out = torch.empty_like(v)
    assert qb.rotate(q, v, out=out) is out
    torch.testing.assert_close(out, qb.rotate(q, v), rtol=0, atol=0)
    before = v.clone()
    qb.rotate(q, v, out=v)  # in place
    torch.testing.assert_close(v, qb.rotate(q, before), rtol=0, atol=0)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", HALVES)
@pytest.mark.parametrize("method", METHODS)
def test_backward_matches_float32_on_the_rounded_inputs(rng, device, dtype, method):
    """The half backward is the float32 backward of the same (rounded) numbers, rounded once."""
    q, v = _inputs(rng, 400, dtype, device)
    g = torch.tensor(rng.normal(size=(400, 3)), dtype=torch.float64).to(device, dtype)
    qh, vh = q.clone().requires_grad_(), v.clone().requires_grad_()
    gq, gv = torch.autograd.grad(qb.rotate(qh, vh, method=method), (qh, vh), g)
    assert gq.dtype == gv.dtype == dtype
    q32, v32 = q.float().requires_grad_(), v.float().requires_grad_()
    rq, rv = torch.autograd.grad(qb.rotate(q32, v32, method=method), (q32, v32), g.float())
    for half, ref, scale in ((gq, rq, q32.detach().norm(dim=-1)), (gv, rv, v32.detach().norm(dim=-1))):
        # float32 arithmetic on the way: a few float32 eps of the gradient's own size
        size = ref.detach().norm(dim=-1) + 1e-30 * scale
        _assert_within_ulp(half.cpu(), ref.detach().cpu().double(), size.cpu().double() * 4, dtype)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", HALVES)
def test_shared_quaternion_gradient_sums_in_float32(rng, device, dtype):
    """One quaternion for many points: its gradient is a sum over the points, close to the float32
    sum (torch reduces half tensors with a float32 accumulator)."""
    q, v = _inputs(rng, 1000, dtype, device)
    one = q[3].clone().requires_grad_()
    g = torch.ones_like(v)
    (gq,) = torch.autograd.grad(qb.rotate(one, v), (one,), g)
    q32 = q[3].float().requires_grad_()
    (rq,) = torch.autograd.grad(qb.rotate(q32, v.float()), (q32,), g.float())
    assert gq.dtype == dtype
    # each of the 1000 terms is rounded once: their errors add up to at most 1000 half ulps of a
    # term, and the sum is rounded once more
    terms = qb.rotate(q32.detach(), v.float()).abs().sum()
    tol = float(torch.finfo(dtype).eps) * (float(terms) + float(rq.abs().max()))
    torch.testing.assert_close(gq.float(), rq, rtol=0, atol=tol)


def test_other_ops_refuse_half_precision():
    q = qb.random(3).half()
    with pytest.raises(TypeError, match=r"Expected `p` to be float32 or float64, got torch.float16"):
        qb.multiply(q, q)
    with pytest.raises(TypeError, match=r"Expected `q` to be float32 or float64, got torch.bfloat16"):
        qb.to_matrix(q.bfloat16())
