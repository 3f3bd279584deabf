"""Calling quatbatch from several Python threads at once, first calls included."""

import subprocess
import sys
import textwrap

import torch

import quatbatch as qb

# Run in a fresh interpreter: the race being guarded against (two threads building the same Warp
# kernel, after which Warp cannot find one of the two among its module's kernel hashes) only
# exists before a process has built its kernels. The compiled modules on disk are reused, so this
# costs an interpreter start, not a compilation.
SCRIPT = textwrap.dedent(
    """
    import threading, torch, quatbatch as qb
    qb.rotate(torch.randn(4), torch.randn(300, 3))
    barrier, errors = threading.Barrier(8), []
    def first_call(i):
        barrier.wait()
        try:
            q, v = torch.randn(300, 4), torch.randn(300, 3)
            # every thread makes the same first calls at once: the worst case for the race
            qb.rotate(q, v, method="sandwich")
            qb.rotate_frame(q, v, method="matrix", assume_unit=True)
            qb.to_matrix(q)
            qb.multiply(q, q)
        except Exception as e:
            errors.append(repr(e))
    threads = [threading.Thread(target=first_call, args=(i,)) for i in range(8)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    print("errors:", errors)
    """
)


def test_concurrent_first_calls_from_threads():
    for _ in range(3):
        out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        assert "errors: []" in out.stdout, out.stdout


def test_concurrent_calls_agree_with_serial_ones():
    import concurrent.futures

    g = torch.Generator().manual_seed(0)
    qs = [qb.random(50_000, generator=g) for _ in range(6)]
    vs = [torch.randn(50_000, 3, generator=g) for _ in range(6)]
    serial = [qb.rotate(q, v) for q, v in zip(qs, vs)]
    with concurrent.futures.ThreadPoolExecutor(6) as pool:
        threaded = list(pool.map(qb.rotate, qs, vs))
    for a, b in zip(serial, threaded):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_matrix_kernels_take_the_bare_index_and_agree_across_threads():
    # the 3x3 matrix ops vectorise through LLVM's interleaved groups of 9 scalars
    # (engine.INTERLEAVE_FLAG) with the bare thread index, each CPU thread over its own slice: any
    # thread count gives the same bits, and the chunk edges (300,001 is odd) lose nothing
    import warp as wp

    from quatbatch._rotation import APPLY_MATRIX
    from quatbatch.kernels.engine import CONTIGUOUS, kernel_source

    assert "p = wp.tid()\n" in kernel_source(APPLY_MATRIX.spec((CONTIGUOUS, CONTIGUOUS), wp.float32))
    g = torch.Generator().manual_seed(1)
    q, v = qb.random(300_001, generator=g), torch.randn(300_001, 3, generator=g)
    m = qb.to_matrix(q)
    results = {}
    for threads in (1, 4):
        qb.set_num_threads(threads)
        try:
            results[threads] = (qb.to_matrix(q), qb.apply_matrix(m, v), qb.from_matrix(m, assume_valid=True))
        finally:
            qb.set_num_threads(None)
    for four, one in zip(results[4], results[1]):
        torch.testing.assert_close(four, one, rtol=0, atol=0)
    torch.testing.assert_close(results[1][1], torch.einsum("nij,nj->ni", m.double(), v.double()).float())
