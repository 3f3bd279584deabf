"""Half-precision storage (float16, bfloat16) in transform and transform_inverse: computed in
float32 inside the kernel, rounded once to the storage type on the way out (as tests/test_half.py
checks for rotate).

The reference is float64 on the *rounded* inputs (what the kernel reads), so each element may
differ from it by the final rounding (half an ulp of the element) plus float32 arithmetic (a few
float32 eps of the magnitudes involved, |x| + |t|): the bound is one ulp of each element plus 16
float32 eps of |x| + |t|.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import DEVICES, METHODS, quaternions
from scipy.spatial.transform import RigidTransform, Rotation

import quatbatch as qb

HALVES = [pytest.param(torch.float16, id="f16"), pytest.param(torch.bfloat16, id="bf16")]


def _ulp(x: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    info = torch.finfo(dtype)
    mag = x.abs().clamp_min(info.tiny)
    return torch.exp2(torch.floor(torch.log2(mag))) * info.eps


def _assert_within_ulp(actual: torch.Tensor, expected, sizes, dtype):
    assert actual.dtype == dtype
    a = actual.detach().to("cpu", torch.float64)
    e = torch.as_tensor(expected, dtype=torch.float64)
    bound = _ulp(e, dtype) + 16 * torch.finfo(torch.float32).eps * torch.as_tensor(sizes)[..., None]
    worst = float(((a - e).abs() / bound).max())
    assert worst <= 1.0, f"error up to {worst:.2f} of the bound (1 ulp + float32 rounding)"


def _inputs(rng, n, dtype, device):
    def make(x):
        return torch.tensor(x, dtype=torch.float64).to(device, dtype)

    return make(quaternions(rng, n)), make(rng.normal(scale=3.0, size=(n, 3))), make(rng.normal(scale=3.0, size=(n, 3)))


def _np(x):
    return x.to("cpu", torch.float64).numpy()


def _reference(q, tr, x, inverse=False):
    tf = RigidTransform.from_components(_np(tr), Rotation.from_quat(_np(q), scalar_first=True))
    sizes = np.linalg.norm(_np(x), axis=-1) + np.linalg.norm(_np(tr), axis=-1)
    return tf.apply(_np(x), inverse=inverse), sizes


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", HALVES)
@pytest.mark.parametrize("method", METHODS)
def test_transform_and_inverse_within_an_ulp(rng, device, dtype, method):
    q, tr, x = _inputs(rng, 2000, dtype, device)
    expected, sizes = _reference(q, tr, x)
    _assert_within_ulp(qb.transform(q, tr, x, method=method), expected, sizes, dtype)
    expected, sizes = _reference(q, tr, x, inverse=True)
    # x - t is rounded to float32 first: its size enters as |x| + |t| too
    _assert_within_ulp(qb.transform_inverse(q, tr, x, method=method), expected, sizes, dtype)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", HALVES)
@pytest.mark.parametrize("method", METHODS)
def test_unit_shortcuts_on_rounded_unit_quaternions(rng, device, dtype, method):
    """assume_unit on a q rounded to half: |q| - 1 is up to an ulp, and the unit shortcuts give
    |q|^2 R x (sandwich, vector form) or I + 2w[u]x + 2[u]x^2 (matrix) exactly as polynomials."""
    q, tr, x = _inputs(rng, 1000, dtype, device)
    q64 = q.double()
    q = (q64 / q64.norm(dim=-1, keepdim=True)).to(dtype)
    qn, tn, xn = _np(q), _np(tr), _np(x)
    w, u = qn[:, :1], qn[:, 1:]
    if method == "matrix":
        uv = np.cross(u, xn)
        rotated = xn + 2 * w * uv + 2 * np.cross(u, uv)
    else:
        rotated = Rotation.from_quat(qn, scalar_first=True).apply(xn) * (qn * qn).sum(-1, keepdims=True)
    sizes = np.linalg.norm(xn, axis=-1) + np.linalg.norm(tn, axis=-1)
    _assert_within_ulp(qb.transform(q, tr, x, method=method, assume_unit=True), rotated + tn, sizes, dtype)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", HALVES)
def test_shared_pose_broadcast_and_out(rng, device, dtype):
    q, tr, x = _inputs(rng, 300, dtype, device)
    expected, sizes = _reference(q[7].expand(300, 4), tr[7].expand(300, 3), x)
    _assert_within_ulp(qb.transform(q[7], tr[7], x), expected, sizes, dtype)
    qs, ts, xs = q[:5, None], tr[:5, None], x[:60][None]  # (5, 1) x (5, 1) x (1, 60): strided
    expected, sizes = _reference(
        qs.expand(5, 60, 4).reshape(-1, 4), ts.expand(5, 60, 3).reshape(-1, 3), xs.expand(5, 60, 3).reshape(-1, 3)
    )
    out = qb.transform(qs, ts, xs)
    assert out.shape == (5, 60, 3)
    _assert_within_ulp(out.reshape(-1, 3), expected, sizes, dtype)
    buffer = torch.empty_like(x)
    assert qb.transform_inverse(q, tr, x, out=buffer) is buffer
    torch.testing.assert_close(buffer, qb.transform_inverse(q, tr, x), rtol=0, atol=0)
    before = x.clone()
    qb.transform(q, tr, x, out=x)  # in place
    torch.testing.assert_close(x, qb.transform(q, tr, before), rtol=0, atol=0)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", HALVES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("inverse", [False, True], ids=["transform", "transform_inverse"])
def test_backward_matches_float32_on_the_rounded_inputs(rng, device, dtype, method, inverse):
    """The half backward is the float32 backward of the same (rounded) numbers, rounded once."""
    f = qb.transform_inverse if inverse else qb.transform
    q, tr, x = _inputs(rng, 400, dtype, device)
    g = torch.tensor(rng.normal(size=(400, 3)), dtype=torch.float64).to(device, dtype)
    halves = [a.clone().requires_grad_() for a in (q, tr, x)]
    got = torch.autograd.grad(f(*halves, method=method), halves, g)
    assert all(h.dtype == dtype for h in got)
    floats = [a.float().requires_grad_() for a in (q, tr, x)]
    want = torch.autograd.grad(f(*floats, method=method), floats, g.float())
    for half, ref in zip(got, want):
        size = ref.detach().norm(dim=-1) + 1e-30
        _assert_within_ulp(half.cpu(), ref.detach().cpu().double(), size.cpu().double() * 4, dtype)


@pytest.mark.parametrize("dtype", HALVES)
def test_shared_pose_gradient_sums_in_float32(rng, dtype):
    q, tr, x = _inputs(rng, 1000, dtype, "cpu")
    one_q, one_t = q[3].clone().requires_grad_(), tr[3].clone().requires_grad_()
    g = torch.ones_like(x)
    gq, gt = torch.autograd.grad(qb.transform(one_q, one_t, x), (one_q, one_t), g)
    q32, t32 = q[3].float().requires_grad_(), tr[3].float().requires_grad_()
    rq, rt = torch.autograd.grad(qb.transform(q32, t32, x.float()), (q32, t32), g.float())
    assert gq.dtype == gt.dtype == dtype
    terms = qb.transform(q32.detach(), t32.detach(), x.float()).abs().sum()
    tol = float(torch.finfo(dtype).eps) * (float(terms) + float(rq.abs().max()))
    torch.testing.assert_close(gq.float(), rq, rtol=0, atol=tol)
    torch.testing.assert_close(gt.float(), rt, rtol=0, atol=0)  # 1000 ones: exact in any of them


def test_the_other_pose_ops_refuse_half_precision():
    q, tr = qb.random(3).half(), torch.randn(3, 3).half()
    with pytest.raises(TypeError, match=r"Expected `q` to be float32 or float64, got torch.float16"):
        qb.pose_to_matrix(q, tr)
    with pytest.raises(TypeError, match=r"Expected `dq` to be float32 or float64, got torch.bfloat16"):
        qb.dual_quaternion_transform(torch.randn(3, 8).bfloat16(), tr.bfloat16())
    with pytest.raises(
        TypeError, match=r"Expected `q` and `t` to have the same dtype, got torch.float16 and torch.float32"
    ):
        qb.transform(q, tr.float(), tr)
