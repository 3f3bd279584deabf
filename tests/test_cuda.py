"""CUDA-only behaviour: torch's current stream is honoured without a device-wide sync.

(Every other test runs on CUDA too through the ``device`` parameter; these skip without a GPU.)
"""

import time

import pytest
import torch

import quatbatch as qb

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")


def _inputs(n=1 << 20, dtype=torch.float32):
    g = torch.Generator(device="cpu").manual_seed(0)
    q = qb.random(n, dtype=dtype, generator=g).cuda()
    v = torch.randn(n, 3, dtype=dtype, generator=g).cuda()
    return q, v


@pytest.mark.parametrize("method", ["sandwich", "rodrigues", "matrix"])
def test_side_stream_is_ordered_with_torch_work(method):
    q, v = _inputs()
    expected = qb.rotate(q, 2 * v, method=method)
    side = torch.cuda.Stream()
    side.wait_stream(torch.cuda.current_stream())
    with torch.cuda.stream(side):
        v2 = 2 * v  # produced on the side stream just before the op reads it
        out = qb.rotate(q, v2, method=method)
        back = qb.rotate_frame(q, out, method=method)
    side.synchronize()
    torch.testing.assert_close(out, expected)
    torch.testing.assert_close(back, 2 * v, rtol=1e-5, atol=1e-5)


def test_launch_does_not_synchronise_the_device():
    q, v = _inputs()
    qb.rotate(q, v)  # compile and warm up
    qv = q.clone().requires_grad_()
    qb.rotate(qv, v).sum().backward()
    torch.cuda.synchronize()
    busy = torch.cuda.Stream()
    side = torch.cuda.Stream()
    with torch.cuda.stream(busy):
        torch.cuda._sleep(int(2e9))  # ~1 s of GPU time on another stream
    start = time.perf_counter()
    with torch.cuda.stream(side):
        out = qb.rotate(q, v)
        qb.rotate(qv, v).sum().backward()
    host_seconds = time.perf_counter() - start
    assert not busy.query()  # the sleep is still running: nothing waited for it
    side.synchronize()
    assert host_seconds < 0.5
    torch.testing.assert_close(out, qb.rotate(q.cpu(), v.cpu()).cuda(), rtol=1e-5, atol=1e-5)
    torch.cuda.synchronize()


def test_gradients_on_the_side_stream():
    q, v = _inputs(4096, torch.float64)
    q.requires_grad_()
    side = torch.cuda.Stream()
    side.wait_stream(torch.cuda.current_stream())
    with torch.cuda.stream(side):
        qb.rotate(q, v).pow(2).sum().backward()
    side.synchronize()
    qc = q.detach().cpu().requires_grad_()
    qb.rotate(qc, v.cpu()).pow(2).sum().backward()
    torch.testing.assert_close(q.grad.cpu(), qc.grad)


def _captured(fn):
    """``fn`` captured into a CUDA graph after a warm-up on a side stream (torch's recipe: the
    warm-up builds the Warp module and records quatbatch's launch command outside the capture)."""
    side = torch.cuda.Stream()
    side.wait_stream(torch.cuda.current_stream())
    with torch.cuda.stream(side):
        fn()
    torch.cuda.current_stream().wait_stream(side)
    graph = torch.cuda.CUDAGraph()
    with torch.cuda.graph(graph):
        result = fn()
    return graph, result


@pytest.mark.parametrize("method", ["sandwich", "rodrigues", "matrix"])
@pytest.mark.parametrize("n", [64, 100_000])
def test_cuda_graph_capture_and_replay(method, n):
    """A captured qb.rotate replays on new values copied into the same tensors (both into out=
    and into a fresh output, which the graph's private pool keeps)."""
    q, v = _inputs(n)
    out = torch.empty_like(v)
    one = q[:1].clone()

    def step():
        qb.rotate(q, v, method=method, out=out)
        return qb.rotate(q, v, method=method), qb.rotate_frame(one, v, method=method)

    graph, (fresh, frame) = _captured(step)
    q2, v2 = _inputs(n)
    q2, v2 = q2.flip(0).contiguous(), (3 * v2).contiguous()
    q.copy_(q2)
    v.copy_(v2)
    one.copy_(q2[:1])
    graph.replay()
    torch.cuda.synchronize()
    expected = qb.rotate(q2.cpu(), v2.cpu(), method=method).cuda()
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(fresh, expected, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(
        frame, qb.rotate_frame(q2[:1].cpu(), v2.cpu(), method=method).cuda(), rtol=1e-5, atol=1e-5
    )


def test_cuda_graph_of_a_training_step():
    """Forward and backward captured together (a training step in a graph)."""
    q, v = _inputs(4096)
    q.requires_grad_()
    g = torch.randn_like(v)

    def step():
        return torch.autograd.grad(qb.rotate(q, v), (q,), g)[0]

    graph, grad = _captured(step)
    with torch.no_grad():
        q.mul_(2.0)  # a non-unit q: the gradient of the rotation of q/|q| scales by 1/|q|
    graph.replay()
    torch.cuda.synchronize()
    qc = q.detach().cpu().requires_grad_()
    (expected,) = torch.autograd.grad(qb.rotate(qc, v.cpu()), (qc,), g.cpu())
    torch.testing.assert_close(grad.cpu(), expected, rtol=1e-5, atol=1e-5)
