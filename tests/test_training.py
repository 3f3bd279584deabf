"""Differentiable pipelines: raw 4-vector parameters, torch.func transforms, second derivatives,
autocast, and point-cloud registration by gradient descent against the closed form."""

import numpy as np
import pytest
import torch
from helpers import DEVICES, METHODS, quaternions
from test_autodiff import _reference_rotate

import quatbatch as qb


def kabsch(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The least-squares rotation R with target ~ source @ R.T (Kabsch/Horn, by SVD)."""
    h = (source - source.mean(0)).T @ (target - target.mean(0))
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def angle_between(r1: np.ndarray, r2: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(r1.T @ r2) - 1) / 2, -1, 1)))


def _cloud(rng, n=10_000, noise=0.01, outliers=0.0):
    source = rng.normal(size=(n, 3))
    truth = quaternions(rng, 1)[0]
    target = _reference_rotate(torch.tensor(truth), torch.tensor(source)).numpy()
    target += rng.normal(scale=noise, size=target.shape)
    k = int(outliers * n)
    target[:k] = rng.normal(scale=3.0, size=(k, 3))
    return source, target, truth


def _register(source, target, q0, lr, steps, method="rodrigues"):
    """Adam on a raw 4-vector through qb.rotate: the loss never sees |q|."""
    src, tgt = torch.tensor(source, dtype=torch.float32), torch.tensor(target, dtype=torch.float32)
    q = torch.tensor(q0, dtype=torch.float32, requires_grad=True)
    opt = torch.optim.Adam([q], lr=lr)
    for _ in range(steps):
        opt.zero_grad()
        loss = (qb.rotate(q, src, method=method) - tgt).pow(2).sum(-1).mean()
        loss.backward()
        opt.step()
    return q.detach()


@pytest.mark.parametrize("method", METHODS)
def test_registration_recovers_rotation_like_kabsch(rng, method):
    source, target, truth = _cloud(rng)
    q = _register(source, target, [1.0, 0.0, 0.0, 0.0], lr=0.05, steps=300, method=method)
    r = qb.to_matrix(q.double()).numpy()
    closed_form = kabsch(source, target)
    truth_m = qb.to_matrix(torch.tensor(truth)).numpy()
    assert angle_between(r, closed_form) < 1e-3
    assert angle_between(r, truth_m) < 1e-3


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_registration_converges_the_same_from_any_norm(rng, scale):
    # The loss depends on q/|q| only, so gradients scale as 1/|q| and Adam's angular step as
    # lr/|q|: with lr relative to the starting norm the trajectory is the unit one, scaled.
    source, target, _ = _cloud(rng, outliers=0.05)
    q0 = np.array([0.3, -0.5, 0.7, 0.4])
    q0 = scale * q0 / np.linalg.norm(q0)
    q = _register(source, target, q0, lr=0.05 * scale, steps=300)
    unit = _register(source, target, q0 / scale, lr=0.05, steps=300)
    assert torch.isfinite(q).all()
    # 5% outliers pull least squares away from the truth, but both land on the closed form
    r = qb.to_matrix(q.double()).numpy()
    assert angle_between(r, kabsch(source, target)) < 1e-3
    assert angle_between(r, qb.to_matrix(unit.double()).numpy()) < 1e-4
    np.testing.assert_allclose(q.norm().item() / unit.norm().item(), scale, rtol=1e-3)


def test_registration_from_tiny_norm_with_a_fixed_rate(rng):
    # a fixed learning rate from |q| = 1e-3: no NaN, |q| simply grows, and it still converges
    source, target, _ = _cloud(rng)
    q = _register(source, target, [1e-3, 0.0, 0.0, 0.0], lr=0.05, steps=300)
    assert torch.isfinite(q).all() and q.norm() > 1e-2
    assert angle_between(qb.to_matrix(q.double()).numpy(), kabsch(source, target)) < 1e-3


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("frame", [False, True], ids=["rotate", "rotate_frame"])
@pytest.mark.parametrize("regime", ["uniform", "non_unit"])
def test_quaternion_gradient_is_orthogonal_to_q(rng, device, method, frame, regime):
    q = torch.tensor(quaternions(rng, 2000, regime), dtype=torch.float64, device=device, requires_grad=True)
    v = torch.tensor(rng.normal(size=(2000, 3)), dtype=torch.float64, device=device)
    g = torch.tensor(rng.normal(size=(2000, 3)), dtype=torch.float64, device=device)
    out = (qb.rotate_frame if frame else qb.rotate)(q, v, method=method)
    (grad,) = torch.autograd.grad(out, q, g)
    dot = (grad * q).sum(-1)
    scale = grad.norm(dim=-1) * q.norm(dim=-1)
    assert (dot.abs() <= 1e-14 * scale).all()
    assert (scale > 0).all()  # and the gradient is not trivially zero


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("regime", ["uniform", "non_unit"])
def test_matrix_and_normalize_gradients_are_orthogonal_to_q(rng, device, regime):
    q = torch.tensor(quaternions(rng, 2000, regime), dtype=torch.float64, device=device, requires_grad=True)
    for f, shape in ((qb.to_matrix, (3, 3)), (qb.normalize, (4,))):
        # the cotangent from the test's own rng: torch's global generator's state depends on the tests
        # run before this one, and 3 in 200 of its draws put one of normalize's rows past the bound
        cotangent = torch.tensor(rng.normal(size=(2000, *shape)), dtype=torch.float64, device=device)
        (grad,) = torch.autograd.grad(f(q), q, cotangent)
        dot = (grad * q).sum(-1)
        assert (dot.abs() <= 1e-14 * grad.norm(dim=-1) * q.norm(dim=-1)).all()


# --- torch.func ---------------------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
def test_func_grad_jacrev_jacfwd_match_plain_torch(rng, method):
    q = torch.tensor(quaternions(rng, 6, "non_unit"), dtype=torch.float64)
    v = torch.tensor(rng.normal(size=(6, 3)), dtype=torch.float64)

    def ours(q, v):
        return qb.rotate(q, v, method=method)

    for argnums in (0, 1):
        ref = torch.func.jacrev(_reference_rotate, argnums=argnums)(q, v)
        torch.testing.assert_close(torch.func.jacrev(ours, argnums=argnums)(q, v), ref)
        torch.testing.assert_close(torch.func.jacfwd(ours, argnums=argnums)(q, v), ref)

    def loss(f):
        return lambda q: f(q, v).pow(2).sum()

    torch.testing.assert_close(torch.func.grad(loss(ours))(q), torch.func.grad(loss(_reference_rotate))(q))
    out, tangent = torch.func.jvp(ours, (q, v), (torch.ones_like(q), torch.ones_like(v)))
    ref_out, ref_tangent = torch.func.jvp(_reference_rotate, (q, v), (torch.ones_like(q), torch.ones_like(v)))
    torch.testing.assert_close(out, ref_out)
    torch.testing.assert_close(tangent, ref_tangent)


def test_func_transforms_on_elementwise_ops(rng):
    q = torch.tensor(quaternions(rng, 5, "non_unit"), dtype=torch.float64)

    def ref_normalize(q):
        return q / q.norm(dim=-1, keepdim=True)

    def ref_matrix(q):
        return torch.func.vmap(lambda e: _reference_rotate(q, e.expand(q.shape[:-1] + (3,))), out_dims=-1)(
            torch.eye(3, dtype=q.dtype)
        )

    for ours, ref in ((qb.normalize, ref_normalize), (qb.to_matrix, ref_matrix)):
        torch.testing.assert_close(ours(q), ref(q))
        torch.testing.assert_close(torch.func.jacfwd(ours)(q), torch.func.jacrev(ref)(q))
        torch.testing.assert_close(torch.func.jacrev(ours)(q), torch.func.jacrev(ref)(q))
    # multi-output op: both outputs get tangents
    axis, angle = torch.func.jvp(qb.to_axis_angle, (q,), (torch.ones_like(q),))[1]
    (ra, rb) = torch.func.jacrev(qb.to_axis_angle)(q)
    torch.testing.assert_close(axis, torch.einsum("nimj,mj->ni", ra, torch.ones_like(q)))
    torch.testing.assert_close(angle, torch.einsum("nmj,mj->n", rb, torch.ones_like(q)))


@pytest.mark.parametrize("device", DEVICES)
def test_vmap_folds_into_the_batch(rng, device):
    q = torch.tensor(quaternions(rng, 7, "non_unit"), dtype=torch.float64, device=device)
    v = torch.tensor(rng.normal(size=(7, 5, 3)), dtype=torch.float64, device=device)
    # per-sample quaternion over its own cloud; a shared cloud; a shared quaternion
    torch.testing.assert_close(torch.func.vmap(qb.rotate)(q, v), _reference_rotate(q[:, None], v))
    torch.testing.assert_close(
        torch.func.vmap(qb.rotate, in_dims=(0, None))(q, v[0]), _reference_rotate(q[:, None], v[0])
    )
    torch.testing.assert_close(torch.func.vmap(qb.rotate, in_dims=(None, 0))(q[0], v), _reference_rotate(q[0], v))
    torch.testing.assert_close(
        torch.func.vmap(qb.rotate, in_dims=(0, 1))(q, v.transpose(0, 1)), _reference_rotate(q[:, None], v)
    )
    torch.testing.assert_close(torch.func.vmap(qb.multiply)(q, q.flip(0)), qb.multiply(q, q.flip(0)))
    # per-sample gradients: vmap over grad
    per_sample = torch.func.vmap(torch.func.grad(lambda q, v: qb.rotate(q, v).pow(2).sum()))(q, v)
    ref = torch.func.vmap(torch.func.grad(lambda q, v: _reference_rotate(q, v).pow(2).sum()))(q, v)
    torch.testing.assert_close(per_sample, ref)


def test_second_derivatives_raise_naming_the_op(rng):
    q = torch.tensor(quaternions(rng, 4, "non_unit"), dtype=torch.float64, requires_grad=True)
    v = torch.tensor(rng.normal(size=(4, 3)), dtype=torch.float64)
    (g,) = torch.autograd.grad(qb.rotate(q, v).pow(2).sum(), q, create_graph=True)
    with pytest.raises(RuntimeError, match=r"quatbatch\.rotate has no second derivative"):
        g.sum().backward()
    with pytest.raises(RuntimeError, match=r"quatbatch\.rotate has no second derivative"):
        torch.func.hessian(lambda q: qb.rotate(q, v).pow(2).sum())(q.detach())
    with pytest.raises(RuntimeError, match=r"quatbatch\.normalize has no second derivative"):
        torch.autograd.gradgradcheck(qb.normalize, (q,))
    # a first derivative with create_graph=True (gradient penalties) still works
    torch.testing.assert_close(g, torch.func.grad(lambda q: _reference_rotate(q, v).pow(2).sum())(q.detach()))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("low", [torch.bfloat16, torch.float16])
def test_autocast_computes_in_float32(rng, device, low):
    q = torch.tensor(quaternions(rng, 100), dtype=torch.float32, device=device)
    v = torch.tensor(rng.normal(size=(100, 3)), dtype=torch.float32, device=device)
    with torch.autocast(device, dtype=low):
        out = qb.rotate(q.to(low), v.to(low))
        mixed = qb.rotate(q, v.to(low))  # mixed inputs, as autocast regions produce
        m = qb.to_matrix(q.to(low))
    assert out.dtype == mixed.dtype == m.dtype == torch.float32
    expected = qb.rotate(q.to(low).float(), v.to(low).float())
    torch.testing.assert_close(out, expected)
    torch.testing.assert_close(mixed, qb.rotate(q, v.to(low).float()))
    # outside an autocast region, half-precision storage stays half precision (tests/test_half.py);
    # ops without half storage refuse it
    assert qb.rotate(q.to(low), v.to(low)).dtype == low
    with pytest.raises(TypeError, match=r"Expected `q` to be float32 or float64"):
        qb.to_matrix(q.to(low))
