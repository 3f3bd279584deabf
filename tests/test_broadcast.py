"""Shapes: broadcasting by torch's rules, empty batches, strided and expanded inputs, no mutation."""

import itertools

import numpy as np
import pytest
import torch
from helpers import DEVICES, METHODS, assert_close, scipy_rotation

import quatbatch as qb

Q_SHAPES = [(4,), (1, 4), (5, 4), (2, 1, 4), (3, 1, 1, 4), (0, 4), (2, 3, 1, 5, 1, 4)]
V_SHAPES = [(3,), (5, 3), (1, 5, 3), (2, 5, 3), (4, 1, 5, 3), (0, 3), (1, 1, 3, 1, 5, 2, 3)]


def _broadcastable(a, b):
    try:
        torch.broadcast_shapes(a, b)
        return True
    except RuntimeError:
        return False


CASES = [(q, v) for q, v in itertools.product(Q_SHAPES, V_SHAPES) if _broadcastable(q[:-1], v[:-1])]


def _reference(q, v):
    """SciPy on explicitly broadcast copies (the thing quatbatch must not need)."""
    batch = torch.broadcast_shapes(q.shape[:-1], v.shape[:-1])
    qf = q.expand(batch + (4,)).reshape(-1, 4).numpy()
    vf = v.expand(batch + (3,)).reshape(-1, 3).numpy()
    if len(qf) == 0:
        return np.zeros(tuple(batch) + (3,))
    return scipy_rotation(qf).apply(vf).reshape(tuple(batch) + (3,))


@pytest.mark.parametrize(("q_shape", "v_shape"), CASES, ids=[f"q{q}-v{v}" for q, v in CASES])
@pytest.mark.parametrize("method", METHODS)
def test_rotate_broadcasts_like_torch(rng, q_shape, v_shape, method):
    q = torch.from_numpy(rng.normal(size=q_shape))
    v = torch.from_numpy(rng.normal(size=v_shape))
    out = qb.rotate(q, v, method=method)
    assert out.shape == torch.broadcast_shapes(q_shape[:-1], v_shape[:-1]) + (3,)
    assert_close(out, _reference(q, v), scale=float(v.abs().max()) if v.numel() else 1.0)
    frame = qb.rotate_frame(q, out, method=method)
    if out.numel():
        assert_close(frame, v.expand_as(frame).numpy(), factor=8)


@pytest.mark.parametrize(
    ("p_shape", "q_shape"),
    [((4,), (7, 4)), ((2, 1, 4), (1, 5, 4)), ((0, 4), (1, 4)), ((3, 1, 2, 1, 1, 4), (5, 1, 1, 3, 4))],
)
def test_elementwise_ops_broadcast(rng, p_shape, q_shape):
    p = torch.from_numpy(rng.normal(size=p_shape))
    q = torch.from_numpy(rng.normal(size=q_shape))
    out = qb.multiply(p, q)
    batch = torch.broadcast_shapes(p_shape[:-1], q_shape[:-1])
    assert out.shape == batch + (4,)
    # against the same op on materialised copies
    ref = qb.multiply(p.expand(batch + (4,)).contiguous(), q.expand(batch + (4,)).contiguous())
    torch.testing.assert_close(out, ref, rtol=0, atol=0)
    axis = torch.from_numpy(rng.normal(size=p_shape[:-1] + (3,)))
    angle = torch.from_numpy(rng.normal(size=q_shape[:-1]))
    qa = qb.from_axis_angle(axis, angle)
    assert qa.shape == batch + (4,)


@pytest.mark.parametrize("device", DEVICES)
def test_empty_batches(device):
    for f in (qb.normalize, qb.to_matrix, qb.to_euler_zxz, qb.conjugate):
        assert f(torch.empty(0, 4, device=device)).shape[0] == 0
    assert qb.rotate(torch.empty(0, 4, device=device), torch.empty(0, 3, device=device)).shape == (0, 3)
    assert qb.rotate(torch.randn(4, device=device), torch.empty(2, 0, 3, device=device)).shape == (2, 0, 3)
    axis, angle = qb.to_axis_angle(torch.empty(0, 4, device=device))
    assert axis.shape == (0, 3) and angle.shape == (0,)
    q = torch.empty(0, 4, device=device, requires_grad=True)
    v = torch.empty(0, 3, device=device, requires_grad=True)
    qb.rotate(q, v).sum().backward()
    assert q.grad.shape == (0, 4) and v.grad.shape == (0, 3)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", METHODS)
def test_strided_and_expanded_inputs_are_read_in_place(rng, device, method):
    q_big = torch.from_numpy(rng.normal(size=(20, 9))).to(device)
    v_big = torch.from_numpy(rng.normal(size=(3, 20))).to(device)
    q = q_big[:, 2:6]  # row stride 9
    v = v_big.T  # components not contiguous: (20, 3) with strides (1, 20)
    ref = _reference(q.cpu().contiguous(), v.cpu().contiguous())
    assert_close(qb.rotate(q, v, method=method), ref)
    assert_close(qb.rotate(q[::2], v[::2], method=method), ref[::2])
    q1 = q[:1].expand(20, 4)  # stride 0
    assert_close(qb.rotate(q1, v, method=method), _reference(q1.cpu().contiguous(), v.cpu().contiguous()))
    m = qb.to_matrix(q)
    assert_close(qb.apply_matrix(m.transpose(-1, -2).contiguous().transpose(-1, -2), v), ref)


@pytest.mark.parametrize("device", DEVICES)
def test_inputs_are_never_modified(rng, device):
    q = torch.from_numpy(rng.normal(size=(50, 4))).to(device)
    v = torch.from_numpy(rng.normal(size=(50, 3))).to(device)
    q0, v0 = q.clone(), v.clone()
    for method in METHODS:
        qb.rotate(q, v, method=method)
        qb.rotate_frame(q, v, method=method, assume_unit=True)
    for f in (qb.normalize, qb.inverse, qb.conjugate, qb.to_matrix, qb.to_axis_angle, qb.to_euler_zxz):
        f(q)
    qb.multiply(q, q)
    qb.from_matrix(qb.to_matrix(q))
    qr, vr = q.clone().requires_grad_(), v.clone().requires_grad_()
    qb.rotate(qr, vr).sum().backward()
    torch.testing.assert_close(q, q0, rtol=0, atol=0)
    torch.testing.assert_close(v, v0, rtol=0, atol=0)
    torch.testing.assert_close(qr.detach(), q0, rtol=0, atol=0)


def test_large_batch_uses_threads_and_matches_single_thread(rng, monkeypatch):
    import threading

    from quatbatch import _compat

    ran_on: list[int] = []
    launch = _compat.RecordedLaunch.__call__

    def recording(self, *args, **kwargs):  # which threads run the launches
        ran_on.append(threading.get_ident())
        return launch(self, *args, **kwargs)

    monkeypatch.setattr(_compat.RecordedLaunch, "__call__", recording)
    n = 300_000  # several slices of the CPU launch
    q = torch.from_numpy(rng.normal(size=(n, 4))).float()
    v = torch.from_numpy(rng.normal(size=(n, 3))).float()
    try:
        qb.set_num_threads(1)
        one = [qb.rotate(q, v, method=m) for m in METHODS]
        threads_one = set(ran_on)
        ran_on.clear()
        qb.set_num_threads(4)
        four = [qb.rotate(q, v, method=m) for m in METHODS]
        launches_four, threads_four = list(ran_on), set(ran_on)
    finally:
        qb.set_num_threads(None)
    assert threads_one == {threading.get_ident()}  # one thread: the caller's
    # four slices per call, run by the caller and pool workers (an idle worker may take two)
    assert len(launches_four) == 4 * len(METHODS)
    assert threading.get_ident() in threads_four and len(threads_four) >= 2
    assert qb.get_num_threads() == torch.get_num_threads()
    for a, b in zip(one, four):
        torch.testing.assert_close(a, b, rtol=0, atol=0)  # disjoint slices: bitwise equal
