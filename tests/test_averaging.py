"""mean (Markley) against SciPy's Rotation.mean and align (Horn) against Rotation.align_vectors,
with weights, over batches of sets; sign and scale invariance, NaN sets, gradients (finite where the
answer is unique, noise-free data and identical rotations included), compile, vmap, errors."""

import numpy as np
import pytest
import torch
from helpers import DEVICES, DTYPES, TOL, assert_close, quaternions, scipy_rotation, t
from scipy.spatial.transform import Rotation

import quatbatch as qb


def canonical(q):
    """SciPy's canonical sign: w > 0, or w = 0 and the first nonzero component positive."""
    q = np.asarray(q, dtype=np.float64)
    first = np.take_along_axis(q, np.argmax(q != 0, axis=-1)[..., None], -1)
    return q * np.where(first < 0, -1.0, 1.0)


def scipy_means(q, w=None):
    """Rotation.mean of each set q[b] (b over the leading dimensions), with weights w[b]."""
    flat = q.reshape(-1, q.shape[-2], 4)
    ws = None if w is None else np.broadcast_to(w, q.shape[:-1]).reshape(-1, q.shape[-2])
    out = [scipy_rotation(s).mean(None if ws is None else ws[i]).as_quat(scalar_first=True) for i, s in enumerate(flat)]
    return canonical(np.array(out).reshape(q.shape[:-2] + (4,)))


def scipy_alignments(a, b, w=None):
    """Rotation.align_vectors(b, a, w) of each set (q minimising sum w |R(q) a - b|^2)."""
    fa, fb = a.reshape(-1, a.shape[-2], 3), b.reshape(-1, b.shape[-2], 3)
    ws = None if w is None else np.broadcast_to(w, a.shape[:-1]).reshape(-1, a.shape[-2])
    out = [
        Rotation.align_vectors(fb[i], fa[i], None if ws is None else ws[i])[0].as_quat(scalar_first=True)
        for i in range(len(fa))
    ]
    return canonical(np.array(out).reshape(a.shape[:-2] + (4,)))


def concentrated(rng, shape, spread=0.5):
    """Rotations scattered by about ``spread`` radians around one random rotation per set, of
    random sign and length: a well-conditioned mean (the eigenvalue gap stays large)."""
    n = int(np.prod(shape[:-1]))
    center = np.repeat(quaternions(rng, int(np.prod(shape[:-2]))), shape[-2], axis=0)
    noise = Rotation.from_rotvec(rng.normal(scale=spread, size=(n, 3)))
    q = (scipy_rotation(center) * noise).as_quat(scalar_first=True)
    q = q * rng.choice([-1.0, 1.0], size=(n, 1)) * np.exp(rng.uniform(-1, 1, size=(n, 1)))
    return q.reshape(shape)


# -------------------------------------------------------------------------------------------
# mean
# -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("weighted", [False, True], ids=["unweighted", "weighted"])
def test_mean_matches_scipy(rng, device, dtype, weighted):
    q = t(concentrated(rng, (20, 7, 4)), dtype, device)
    w = t(rng.uniform(0, 2, size=(20, 7)), dtype, device) if weighted else None
    got = qb.mean(q, w)
    assert got.shape == (20, 4) and got.dtype == dtype
    want = scipy_means(q.double().cpu().numpy(), None if w is None else w.double().cpu().numpy())
    assert_close(got, want, scale=1.0, factor=10)
    assert (got[:, 0] >= 0).all()


@pytest.mark.parametrize("dtype", DTYPES)
def test_mean_of_uniform_rotations_matches_scipy(rng, dtype):
    # spread over the whole sphere: the gap between the top eigenvalues is smaller, so the float32
    # tolerance scales with 1/gap (float64 keeps 1e-12 relative)
    q64 = quaternions(rng, 30 * 12).reshape(30, 12, 4)
    w = rng.uniform(0, 1, size=(30, 12))
    q = t(q64, dtype)
    want = scipy_means(q.double().numpy(), w)
    m = np.einsum("bni,bnj,bn->bij", q.double().numpy(), q.double().numpy(), w)
    lam = np.linalg.eigvalsh(m)
    gap = ((lam[:, 3] - lam[:, 2]) / lam[:, 3])[:, None]
    got = qb.mean(q, t(w, dtype)).double().numpy()
    assert (np.abs(got - want) <= 10 * TOL[dtype] / gap).all()


def test_mean_is_invariant_to_signs_scale_and_order(rng):
    q = t(concentrated(rng, (5, 9, 4)), torch.float64)
    w = t(rng.uniform(0, 1, size=(5, 9)), torch.float64)
    m = qb.mean(q, w)
    flips = t(rng.choice([-1.0, 1.0], size=(5, 9, 1)) * rng.uniform(0.1, 10, size=(5, 9, 1)), torch.float64)
    torch.testing.assert_close(qb.mean(q * flips, w), m, rtol=0, atol=1e-14)
    perm = torch.from_numpy(rng.permutation(9))
    torch.testing.assert_close(qb.mean(q[:, perm], w[:, perm]), m, rtol=0, atol=1e-14)
    # weights scale-free
    torch.testing.assert_close(qb.mean(q, 3 * w), m, rtol=0, atol=1e-14)


def test_mean_hand_values_and_broadcast_weights(rng):
    h = np.sqrt(0.5)
    q = torch.tensor([[1.0, 0, 0, 0], [h, 0, 0, h]], dtype=torch.float64)  # 0 and 90 degrees about z
    c, s = np.cos(np.pi / 8), np.sin(np.pi / 8)
    torch.testing.assert_close(qb.mean(q), torch.tensor([c, 0, 0, s], dtype=torch.float64))
    # a zero weight drops its rotation; one set of weights for a batch of sets
    torch.testing.assert_close(qb.mean(q, torch.tensor([0.0, 1.0], dtype=torch.float64)), q[1])
    qs = t(concentrated(rng, (4, 6, 4)), torch.float64)
    w = t(rng.uniform(0, 1, 6), torch.float64)
    torch.testing.assert_close(qb.mean(qs, w), qb.mean(qs, w.expand(4, 6)))
    # several weightings of one set
    ws = t(rng.uniform(0, 1, size=(3, 6)), torch.float64)
    many = qb.mean(qs[0], ws)
    assert many.shape == (3, 4)
    torch.testing.assert_close(many[2], qb.mean(qs[0], ws[2]))
    # identical rotations: that rotation, canonical
    q0 = t(quaternions(rng, 1), torch.float64)
    torch.testing.assert_close(
        qb.mean((-q0).expand(5, 4)), torch.from_numpy(canonical(q0.numpy()[0])), rtol=0, atol=1e-15
    )


def test_mean_nan_sets_and_the_others_unaffected(rng):
    q = t(concentrated(rng, (4, 3, 4)), torch.float64)
    q[1, 2] = 0.0  # a zero quaternion in set 1
    q[2, 0, 1] = float("nan")  # a NaN in set 2
    w = torch.ones(4, 3, dtype=torch.float64)
    w[3] = 0.0  # set 3 has no weight
    m = qb.mean(q, w)
    assert torch.isfinite(m[0]).all() and torch.isnan(m[1:]).all()
    torch.testing.assert_close(m[0], qb.mean(q[0]))
    assert torch.isnan(qb.mean(torch.zeros(2, 0, 4))).all()  # an empty set
    assert qb.mean(torch.zeros(0, 3, 4)).shape == (0, 4)  # no sets


@pytest.mark.parametrize("device", DEVICES)
def test_gradcheck_mean(rng, device):
    q = torch.tensor(concentrated(rng, (3, 5, 4)), dtype=torch.float64, device=device, requires_grad=True)
    w = torch.tensor(rng.uniform(0.5, 1.5, size=(3, 5)), dtype=torch.float64, device=device, requires_grad=True)
    assert torch.autograd.gradcheck(qb.mean, (q, w), eps=1e-6, atol=1e-7, rtol=1e-5, check_forward_ad=True)
    assert torch.autograd.gradcheck(lambda x: qb.mean(x), (q,), eps=1e-6, atol=1e-7, rtol=1e-5)


@pytest.mark.parametrize("dtype", DTYPES)
def test_mean_gradient_finite_for_identical_rotations(rng, dtype):
    # M = n q q^T: three equal (zero) eigenvalues below the top one; eigh's own backward gives NaN
    for q0 in (torch.tensor([1.0, 0, 0, 0], dtype=dtype), t(quaternions(rng, 1)[0], dtype)):
        q = q0.expand(6, 4).clone().requires_grad_()
        m = qb.mean(q)
        (g,) = torch.autograd.grad(m, q, torch.linspace(-1, 1, 4, dtype=dtype))
        assert torch.isfinite(m).all() and torch.isfinite(g).all()
    if dtype == torch.float64:
        q = t(quaternions(rng, 1), dtype).expand(4, 4).clone().requires_grad_()
        assert torch.autograd.gradcheck(qb.mean, (q,), eps=1e-6, atol=1e-7, rtol=1e-5)


# -------------------------------------------------------------------------------------------
# align
# -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("weighted", [False, True], ids=["unweighted", "weighted"])
def test_align_matches_scipy(rng, device, dtype, weighted):
    a = rng.normal(size=(20, 8, 3))
    truth = quaternions(rng, 20)
    b = scipy_rotation(np.repeat(truth, 8, axis=0)).apply(a.reshape(-1, 3)).reshape(20, 8, 3) + 0.1 * rng.normal(
        size=(20, 8, 3)
    )
    source, target = t(a, dtype, device), t(b, dtype, device)
    w = t(rng.uniform(0, 2, size=(20, 8)), dtype, device) if weighted else None
    got = qb.align(source, target, w)
    assert got.shape == (20, 4) and got.dtype == dtype
    want = scipy_alignments(
        source.double().cpu().numpy(), target.double().cpu().numpy(), None if w is None else w.double().cpu().numpy()
    )
    assert_close(got, want, scale=1.0, factor=10)


def test_align_random_pairs_match_scipy(rng):
    a, b = rng.normal(size=(50, 5, 3)), rng.normal(size=(50, 5, 3))
    got = qb.align(t(a, torch.float64), t(b, torch.float64)).numpy()
    assert_close(torch.from_numpy(got), scipy_alignments(a, b), scale=1.0, factor=100)


@pytest.mark.parametrize("dtype", DTYPES)
def test_align_noise_free_recovers_the_rotation(rng, dtype):
    truth = t(quaternions(rng, 10), dtype)
    a = t(rng.normal(size=(10, 6, 3)), dtype)
    b = qb.rotate(truth[:, None], a)
    got = qb.align(a, b)
    assert_close(got, canonical(truth.double().numpy()), scale=1.0, factor=20)
    # minimises the weighted squared error: rotating by it reaches the targets
    assert_close(qb.rotate(got[:, None], a), b.double().numpy(), factor=50)


def test_align_broadcasts_one_source_set_against_many_targets(rng):
    a = t(rng.normal(size=(6, 3)), torch.float64)
    truth = t(quaternions(rng, 4), torch.float64)
    b = qb.rotate(truth[:, None], a)  # (4, 6, 3)
    got = qb.align(a, b)
    assert got.shape == (4, 4)
    torch.testing.assert_close(got, torch.from_numpy(canonical(truth.numpy())), rtol=0, atol=1e-13)
    w = t(rng.uniform(0, 1, 6), torch.float64)
    torch.testing.assert_close(qb.align(a, b, w), got, rtol=0, atol=1e-13)


def test_align_hand_value_and_nan_sets():
    h = np.sqrt(0.5)
    a = torch.tensor([[1.0, 0, 0], [0, 1, 0]], dtype=torch.float64)
    b = torch.tensor([[0.0, 1, 0], [-1, 0, 0]], dtype=torch.float64)  # 90 degrees about z
    torch.testing.assert_close(qb.align(a, b), torch.tensor([h, 0, 0, h], dtype=torch.float64))
    sets = torch.stack([a, a, a])
    targets = torch.stack([b, b.nan_to_num().fill_(float("nan")), b])
    w = torch.tensor([[1.0, 1], [1, 1], [0, 0]], dtype=torch.float64)
    r = qb.align(sets, targets, w)
    torch.testing.assert_close(r[0], torch.tensor([h, 0, 0, h], dtype=torch.float64))
    assert torch.isnan(r[1:]).all()


@pytest.mark.parametrize("device", DEVICES)
def test_gradcheck_align(rng, device):
    kw = dict(dtype=torch.float64, device=device, requires_grad=True)
    a = torch.tensor(rng.normal(size=(3, 5, 3)), **kw)
    b = torch.tensor(rng.normal(size=(3, 5, 3)), **kw)
    w = torch.tensor(rng.uniform(0.5, 1.5, size=(3, 5)), **kw)
    assert torch.autograd.gradcheck(qb.align, (a, b, w), eps=1e-6, atol=1e-7, rtol=1e-5, check_forward_ad=True)


@pytest.mark.parametrize("dtype", DTYPES)
def test_align_gradient_on_noise_free_data(rng, dtype):
    # Horn's N(M) for exact data has eigenvalues (l, l', l', ...) below the top one that may
    # coincide: the gradient is still finite, and (float64) correct
    truth = t(quaternions(rng, 1), dtype)[0]
    a = t(rng.normal(size=(5, 3)), dtype).requires_grad_()
    b = qb.rotate(truth, a.detach()).requires_grad_()
    q = qb.align(a, b)
    ga, gb = torch.autograd.grad(q, (a, b), torch.linspace(-1, 1, 4, dtype=dtype))
    assert torch.isfinite(q).all() and torch.isfinite(ga).all() and torch.isfinite(gb).all()
    if dtype == torch.float64:
        assert torch.autograd.gradcheck(
            qb.align, (a.detach().requires_grad_(), b.detach().requires_grad_()), eps=1e-6, atol=1e-7, rtol=1e-5
        )


# -------------------------------------------------------------------------------------------
# torch integration and errors
# -------------------------------------------------------------------------------------------


def test_compile_fullgraph_and_vmap(rng):
    torch._dynamo.reset()
    q = torch.tensor(concentrated(rng, (3, 5, 4)), dtype=torch.float64, requires_grad=True)
    a = torch.tensor(rng.normal(size=(3, 5, 3)), dtype=torch.float64, requires_grad=True)
    b = torch.tensor(rng.normal(size=(3, 5, 3)), dtype=torch.float64)
    w = torch.tensor(rng.uniform(0, 1, size=(3, 5)), dtype=torch.float64)

    def f(q, a, b, w):
        return qb.mean(q, w) + qb.align(a, b, w) + qb.mean(q)

    out, ref = torch.compile(f, fullgraph=True, backend="aot_eager")(q, a, b, w), f(q, a, b, w)
    torch.testing.assert_close(out, ref)
    for g, h in zip(torch.autograd.grad(out.sum(), (q, a)), torch.autograd.grad(ref.sum(), (q, a))):
        torch.testing.assert_close(g, h)
    # a negative weight under compile: NaN in its set (the values cannot be read while tracing)
    bad = w.clone()
    bad[1, 2] = -1.0
    torch._dynamo.reset()
    r = torch.compile(lambda q, w: qb.mean(q, w), fullgraph=True, backend="aot_eager")(q.detach(), bad)
    assert torch.isfinite(r[[0, 2]]).all() and torch.isnan(r[1]).all()
    # vmap over the sets gives the batched call
    torch.testing.assert_close(torch.func.vmap(qb.mean)(q.detach(), w), qb.mean(q.detach(), w))
    torch.testing.assert_close(torch.func.vmap(qb.align)(a.detach(), b, w), qb.align(a.detach(), b, w))


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (
            lambda: qb.mean(torch.randn(4)),
            ValueError,
            r"Expected `q` to have shape \(\.\.\., N, 4\): a set along its second-last dimension, got \(4,\)",
        ),
        (lambda: qb.mean(torch.randn(5, 3)), ValueError, r"Expected `q` to have shape \(\.\.\., 4\), got \(5, 3\)"),
        (
            lambda: qb.mean(torch.randn(5, 4), torch.rand(4)),
            ValueError,
            r"Batch shapes do not broadcast: `q` \(5,\), `weights` \(4,\)",
        ),
        (
            lambda: qb.mean(torch.randn(5, 4), torch.tensor([1.0, 2, -0.5, 1, 1])),
            ValueError,
            r"Expected `weights` to be non-negative, got a smallest value of -0.5",
        ),
        (
            lambda: qb.mean(torch.randn(5, 4), torch.rand(5).double()),
            TypeError,
            r"Expected `q` and `weights` to have the same dtype, got torch.float32 and torch.float64",
        ),
        (
            lambda: qb.mean(torch.randn(5, 4), [1.0] * 5),
            TypeError,
            r"Expected `weights` to be a torch.Tensor, got list",
        ),
        (
            lambda: qb.align(torch.randn(3), torch.randn(3)),
            ValueError,
            r"Expected `source` to have shape \(\.\.\., N, 3\)",
        ),
        (
            lambda: qb.align(torch.randn(4, 3), torch.randn(5, 3)),
            ValueError,
            r"Batch shapes do not broadcast: `source` \(4,\), `target` \(5,\)",
        ),
        (
            lambda: qb.align(torch.randn(4, 2), torch.randn(4, 2)),
            ValueError,
            r"Expected `source` to have shape \(\.\.\., 3\), got \(4, 2\)",
        ),
        (
            lambda: qb.align(torch.randn(4, 3), torch.randn(4, 3), -torch.ones(4)),
            ValueError,
            r"Expected `weights` to be non-negative, got a smallest value of -1",
        ),
    ],
)
def test_errors(call, error, match):
    with pytest.raises(error, match=match):
        call()
