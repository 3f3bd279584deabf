"""Regression tests for the failures a hostile review found in the library's core (the command
line's and Dask's are in test_cli.py, test_io.py and test_dask.py). Each failed before its fix."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
import torch
import torch.autograd.forward_ad as fwAD
from helpers import DEVICES, METHODS, assert_close, quaternions, scipy_rotation
from scipy.spatial.transform import Rotation

import quatbatch as qb
from quatbatch import _plan

# ---------------------------------------------------------------------------------------------
# 1. One quaternion or matrix that is a non-contiguous view
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("assume_unit", [False, True])
def test_a_single_quaternion_that_is_a_column_of_a_wider_tensor(rng, device, method, assume_unit):
    q = torch.tensor(quaternions(rng, 1)[0], device=device)
    wide = torch.full((4, 5), 9.0, dtype=torch.float64, device=device)
    wide[:, 2] = q  # the column is the quaternion; its components are 5 apart
    v = torch.tensor(rng.normal(size=(7, 3)), device=device)
    for f, rot in ((qb.rotate, scipy_rotation(q.cpu())), (qb.rotate_frame, scipy_rotation(q.cpu()).inv())):
        assert_close(f(wide[:, 2], v, method=method, assume_unit=assume_unit), rot.apply(v.cpu().numpy()))
    # and its gradients, in both arguments
    wg = wide.clone().requires_grad_()
    vg = v.clone().requires_grad_()
    gq, gv = torch.autograd.grad(qb.rotate(wg[:, 2], vg, method=method).sum(), (wg, vg))
    qc, vc = q.clone().requires_grad_(), v.clone().requires_grad_()
    rq, rv = torch.autograd.grad(qb.rotate(qc, vc, method=method).sum(), (qc, vc))
    torch.testing.assert_close(gq[:, 2], rq)
    assert (gq[:, [0, 1, 3, 4]] == 0).all()
    torch.testing.assert_close(gv, rv)


@pytest.mark.parametrize("device", DEVICES)
def test_apply_matrix_with_a_non_contiguous_matrix_view(rng, device):
    r = torch.tensor(scipy_rotation(quaternions(rng, 1)[0]).as_matrix(), device=device)
    wide = torch.zeros(3, 3, 2, dtype=torch.float64, device=device)
    wide[..., 0] = r
    v = torch.tensor(rng.normal(size=(5, 3)), device=device)
    assert_close(qb.apply_matrix(wide[..., 0], v), (v @ r.T).cpu())
    assert_close(qb.apply_matrix(r.T.contiguous().T, v), (v @ r.T).cpu())


# ---------------------------------------------------------------------------------------------
# 2. Forward-mode AD with dual tensors
# ---------------------------------------------------------------------------------------------


def _reference_rotate(q, v):
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    r = torch.stack(
        [
            torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            torch.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            torch.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )
    return (r @ v[..., None])[..., 0]


@pytest.mark.parametrize("method", METHODS)
def test_dual_tensors_carry_their_tangent(rng, method):
    q = torch.tensor(quaternions(rng, 6, "non_unit"))
    v = torch.tensor(rng.normal(size=(6, 3)))
    tq, tv = torch.randn_like(q), torch.randn_like(v)
    with fwAD.dual_level():
        out = qb.rotate(fwAD.make_dual(q, tq), fwAD.make_dual(v, tv), method=method)
        tangent = fwAD.unpack_dual(out).tangent
    assert tangent is not None
    _, expected = torch.func.jvp(_reference_rotate, (q, v), (tq, tv))
    torch.testing.assert_close(tangent, expected)
    jac = torch.autograd.functional.jacobian(
        lambda a: qb.rotate(a, v, method=method), q, vectorize=True, strategy="forward-mode"
    )
    torch.testing.assert_close(jac, torch.autograd.functional.jacobian(lambda a: _reference_rotate(a, v), q))


#: name -> (function of quaternion arguments, their count)
_FORWARD_AD_CALLS = {
    "multiply": (qb.multiply, 2),
    "normalize": (qb.normalize, 1),
    "inverse": (qb.inverse, 1),
    "norm": (qb.norm, 1),
    "to_matrix": (qb.to_matrix, 1),
    "to_axis_angle": (lambda a: qb.to_axis_angle(a)[1], 1),
    "to_euler_zxz": (qb.to_euler_zxz, 1),
    "rotate_frame": (lambda a, b: qb.rotate_frame(a, b[:, :3]), 2),
}


@pytest.mark.parametrize("name", sorted(_FORWARD_AD_CALLS))
def test_gradcheck_with_forward_ad(rng, name):
    f, n_args = _FORWARD_AD_CALLS[name]
    args = [torch.tensor(quaternions(rng, 4, "non_unit") * 0.9, requires_grad=True) for _ in range(n_args)]
    assert torch.autograd.gradcheck(f, args, check_forward_ad=True, eps=1e-6, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# 4. from_matrix of a scaled or otherwise non-orthogonal matrix: the nearest rotation
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_from_matrix_of_scaled_and_skewed_matrices_is_the_nearest_rotation(rng, dtype):
    q = quaternions(rng, 200)
    r = scipy_rotation(q).as_matrix()
    expected = Rotation.from_matrix(r).as_matrix()
    for scale in (2.0, 1e-3, 1e3):
        got = qb.from_matrix(torch.tensor(r * scale, dtype=dtype))
        assert_close(qb.to_matrix(got), expected, dtype=dtype, factor=4)
    skewed = r + 0.05 * rng.normal(size=r.shape)
    nearest = Rotation.from_matrix(skewed).as_matrix()  # SciPy: the polar factor, U V^T
    assert_close(qb.to_matrix(qb.from_matrix(torch.tensor(skewed, dtype=dtype))), nearest, dtype=dtype, factor=8)
    far = rng.normal(size=(200, 3, 3))
    far[np.linalg.det(far) < 0] *= -1
    got = qb.to_matrix(qb.from_matrix(torch.tensor(far, dtype=dtype)))
    assert_close(got, Rotation.from_matrix(far).as_matrix(), dtype=dtype, factor=100)


def test_from_matrix_of_a_reflection_or_a_singular_matrix_is_nan_in_that_row(rng):
    m = scipy_rotation(quaternions(rng, 4)).as_matrix()
    m[1] = -m[1]  # det -1
    m[2] = 0.0
    q = qb.from_matrix(torch.tensor(m))
    assert torch.isnan(q[1]).all() and torch.isnan(q[2]).all()
    assert not torch.isnan(q[[0, 3]]).any()


# ---------------------------------------------------------------------------------------------
# 5. Broadcasts of more than 2^31 scalars
# ---------------------------------------------------------------------------------------------


def _covers(plan: _plan.Plan, n: int) -> None:
    """The pieces of a plan tile [0, n) in order, and no array of any launch exceeds the limit."""
    position = 0
    for piece in plan.pieces:
        for launch in piece:
            assert launch.n <= _plan.LIMIT and all(length <= _plan.LIMIT for length in launch.lengths)
        first = piece[0]
        assert first.offsets[-1] == position * 3  # the output's offset: pieces are contiguous ranges
        position += sum(launch.n for launch in piece)
    assert position == n


@pytest.mark.parametrize(
    ("q_shape", "v_shape"),
    [
        ((26000, 1, 4), (1, 28000, 3)),  # the reported case: 2.2e9 output scalars
        ((3, 1, 1, 4), (1, 40000, 20000, 3)),  # a single row that does not fit: cut along the next dim
        ((1, 4), (800_000_000, 3)),  # paired-shared, 2.4e9 scalars of points
    ],
)
def test_plans_of_huge_broadcasts_stay_below_int32_offsets(q_shape, v_shape):
    from quatbatch._rotation import ROTATE

    op = ROTATE["rodrigues", False, False]
    strides = [tuple(_c(q_shape)), tuple(_c(v_shape))]
    plan = _plan.make_plan(op.input_names, op.input_kinds, op.outputs, (q_shape, v_shape), tuple(strides), 2, True)
    n = math.prod(torch.broadcast_shapes(q_shape[:-1], v_shape[:-1]))
    assert plan.n == n and len(plan.pieces) > 1
    _covers(plan, n)


def _c(shape):
    out, step = [], 1
    for s in reversed(shape):
        out.append(step)
        step *= s
    return reversed(out)


def _available_bytes() -> int:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


@pytest.mark.skipif(_available_bytes() < 14 * 2**30, reason="needs 14 GiB of free memory for a 8.7 GB result")
def test_a_broadcast_of_more_than_2_31_scalars_is_right():
    g = torch.Generator().manual_seed(5)
    qb.rotate(qb.random((3, 1)), torch.randn(1, 5, 3))  # an earlier broadcast call in the process
    q = qb.random((26000, 1), generator=g)
    v = torch.randn(1, 28000, 3, generator=g)
    out = torch.empty(26000, 28000, 3)
    qb.rotate(q, v, out=out)
    rows = torch.tensor([0, 1, 12345, 25564, 25565, 25999])  # either side of the piece boundary
    for r in rows:
        torch.testing.assert_close(out[r], qb.rotate(q[r], v[0]), rtol=0, atol=0)
    del out


# ---------------------------------------------------------------------------------------------
# 6. Threads: a larger pool replacing a smaller one while other threads submit to it
# ---------------------------------------------------------------------------------------------


def test_concurrent_calls_while_the_thread_count_grows():
    errors = []
    q = qb.random(300_000, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    v = torch.randn(300_000, 3, dtype=torch.float64)
    expected = qb.rotate(q, v)

    def work(k):
        try:
            for i in range(6):
                qb.set_num_threads(2 + (k + i) % 7)
                n = 70_000 + 40_000 * ((k + i) % 5)
                torch.testing.assert_close(qb.rotate(q[:n], v[:n]), expected[:n], rtol=0, atol=0)
        except Exception as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(8)]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        qb.set_num_threads(None)
    assert not errors, errors[0]


# ---------------------------------------------------------------------------------------------
# 8. Errors that name the argument
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (
            lambda: qb.rotate(qb.random(2), torch.ones(2, 3), method=["sandwich"]),
            ValueError,
            r"Expected `method` to be one of 'sandwich', 'rodrigues', 'matrix', got \['sandwich'\]",
        ),
        (
            lambda: qb.rotate(torch.eye(4)[:1].to_sparse(), torch.ones(1, 3)),
            TypeError,
            r"Expected `q` to be a dense tensor, got layout torch.sparse_coo",
        ),
        (lambda: qb.random(True), TypeError, r"Expected `shape` to be an int or a tuple of ints, got True"),
        (lambda: qb.random((2, "3")), TypeError, r"Expected `shape` to be an int or a tuple of ints, got \(2, '3'\)"),
    ],
)
def test_errors_name_the_argument(call, error, match):
    with pytest.raises(error, match=match):
        call()


def test_numpy_integers_and_floats_are_numbers():
    assert qb.random(np.int64(3)).shape == (3, 4)
    assert qb.random((np.int32(2), 3)).shape == (2, 3, 4)
    axis = torch.tensor([0.0, 0.0, 1.0])
    for angle in (np.float32(0.5), np.float64(0.5), 0.5, np.int64(0)):
        expected = qb.from_axis_angle(axis, torch.tensor(float(angle)))
        torch.testing.assert_close(qb.from_axis_angle(axis, angle), expected)


# ---------------------------------------------------------------------------------------------
# 14. to_axis_angle at tiny angles: the axis stays unit
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("dtype", "half_angle"), [(torch.float64, 1e-160), (torch.float32, 1e-20)])
def test_to_axis_angle_at_tiny_angles_keeps_a_unit_axis(rng, dtype, half_angle):
    u = rng.normal(size=(20, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    q = torch.tensor(np.concatenate([np.ones((20, 1)), half_angle * u], -1), dtype=dtype)
    axis, angle = qb.to_axis_angle(q)
    eps = torch.finfo(dtype).eps
    torch.testing.assert_close(axis.norm(dim=-1), torch.ones(20, dtype=dtype), rtol=2 * eps, atol=0)
    torch.testing.assert_close(axis, torch.tensor(u, dtype=dtype), rtol=4 * eps, atol=4 * eps)
    torch.testing.assert_close(angle, torch.full((20,), 2 * half_angle, dtype=dtype), rtol=4 * eps, atol=0)
    torch.testing.assert_close(
        qb.norm(q * half_angle), torch.full((20,), half_angle, dtype=dtype), rtol=4 * eps, atol=0
    )
