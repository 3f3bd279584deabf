"""``quatbatch.dask.rotate``: block by block on Dask arrays, against ``qb.rotate`` in float64.

Needs the ``dask`` extra (the ``dev`` extra brings it, and ``distributed`` for the cluster test).
"""

from __future__ import annotations

import logging
import os

import numpy as np
import pytest
import torch
from helpers import TOL, quaternions

import quatbatch as qb

da = pytest.importorskip("dask.array")
qd = pytest.importorskip("quatbatch.dask")


def reference(q, points, frame=False):
    """float64, by the library itself on the whole array at once."""
    rotate = qb.rotate_frame if frame else qb.rotate
    q64, p64 = (torch.tensor(np.asarray(a, dtype=np.float64)) for a in (q, points))
    return rotate(q64, p64).numpy()


def assert_close(actual, expected, dtype):
    scale = float(np.abs(expected).max())
    tol = TOL[torch.float32 if dtype == np.float32 else torch.float64]
    np.testing.assert_allclose(np.asarray(actual, np.float64), expected, rtol=tol, atol=tol * scale)


@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["f32", "f64"])
@pytest.mark.parametrize("frame", [False, True], ids=["active", "frame"])
@pytest.mark.parametrize("per_point", [False, True], ids=["one-q", "q-per-point"])
def test_rotate_matches_the_library(rng, dtype, frame, per_point):
    points = rng.normal(scale=3.0, size=(1000, 3)).astype(dtype)
    q = quaternions(rng, 1000 if per_point else 1, "non_unit")
    q = q if per_point else q[0]
    lazy = qd.rotate(
        da.from_array(points, chunks=(300, 3)), da.from_array(q, chunks=(250, 4)) if per_point else q, frame=frame
    )
    assert lazy.chunks == ((300, 300, 300, 100), (3,))  # the points' chunks, whatever q's were
    assert lazy.dtype == dtype
    out = lazy.compute(scheduler="threads")
    assert out.dtype == dtype and out.shape == points.shape
    assert_close(out, reference(q, points, frame), dtype)


def test_threaded_scheduler_first_calls_of_new_variants(rng):
    """Blocks on several threads, each variant's first call among them (Warp's first launch of a
    kernel variant is not safe from two threads at once; the adapter serialises its calls)."""
    points = rng.normal(size=(4_000, 3)).astype(np.float32)
    q = quaternions(rng, 4_000).astype(np.float32)
    x, qx = da.from_array(points, chunks=250), da.from_array(q, chunks=(250, 4))
    for method in ("sandwich", "rodrigues", "matrix"):
        for frame in (False, True):
            out = qd.rotate(x, qx, method=method, frame=frame).compute(scheduler="threads", num_workers=4)
            assert_close(out, reference(q, points, frame), np.float32)


@pytest.mark.parametrize("method", ["sandwich", "rodrigues", "matrix"])
def test_methods_and_batch_shapes(rng, method):
    """(..., 3) points chunked on two axes, quaternions broadcast along the first."""
    points = rng.normal(size=(20, 30, 3))
    q = quaternions(rng, 30)  # (30, 4): one per column, broadcast over the 20 rows
    lazy = qd.rotate(da.from_array(points, chunks=(7, 11, 3)), q, method=method)
    assert lazy.chunks == ((7, 7, 6), (11, 11, 8), (3,))
    assert_close(lazy.compute(scheduler="sync"), reference(np.broadcast_to(q, (20, 30, 4)), points), np.float64)


def test_numpy_points_and_unchunked_last_axis(rng):
    points = rng.normal(size=(50, 3))
    q = quaternions(rng, 1)[0]
    assert_close(qd.rotate(points, q).compute(), reference(q, points), np.float64)
    split = da.from_array(points, chunks=(10, 1))  # the last axis in three chunks: rechunked
    assert_close(qd.rotate(split, torch.as_tensor(q)).compute(), reference(q, points), np.float64)


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (
            lambda p, q: qd.rotate(p[:, :2], q),
            ValueError,
            r"Expected `points` to have shape \(\.\.\., 3\), got \(40, 2\)",
        ),
        (lambda p, q: qd.rotate(p, q[:, :3]), ValueError, r"Expected `q` to have shape \(\.\.\., 4\), got \(40, 3\)"),
        (
            lambda p, q: qd.rotate(p, q[:7]),
            ValueError,
            r"Expected the batch shape of `q` \(7, 4\) to broadcast to that of `points` \(40, 3\)",
        ),
        (
            lambda p, q: qd.rotate(p.astype(np.int32), q),
            TypeError,
            r"Expected `points` to be float32 or float64, got int32",
        ),
        (
            lambda p, q: qd.rotate(p, q, method="slerp"),
            ValueError,
            r"Expected `method` to be one of 'sandwich', 'rodrigues', 'matrix', got 'slerp'",
        ),
        (lambda p, q: qd.rotate(p, q, frame=1), TypeError, r"Expected `frame` to be a bool, got int"),
        (lambda p, q: qd.rotate(p, q, assume_unit="yes"), TypeError, r"Expected `assume_unit` to be a bool, got str"),
        # what q holds, at the call rather than silently (None became NaN, complex lost its imaginary part)
        (
            lambda p, q: qd.rotate(p, "1,0,0,0"),
            TypeError,
            r"^Expected `q` to be an array of quaternions \(numpy, torch, Dask or nested sequences of numbers\), "
            r"got str '1,0,0,0'\.$",
        ),
        (lambda p, q: qd.rotate(p, None), TypeError, r"^Expected `q` to be an array of quaternions .*, got None\.$"),
        (
            lambda p, q: qd.rotate(p, [1.0, None, 0.0, 0.0]),
            TypeError,
            r"^Expected `q` to hold real numbers, got None at q\[1\]\.$",
        ),
        (
            lambda p, q: qd.rotate(p, [[1, 0, 0, 0], [0.5, 0.5, "0.5", 0.5]]),
            TypeError,
            r"^Expected `q` to hold real numbers, got strings \(<U\d+\)\.$",
        ),
        (
            lambda p, q: qd.rotate(p, np.array([1 + 2j, 0, 0, 0])),
            TypeError,
            r"^Expected `q` to hold real numbers, got complex numbers \(complex128\)\.$",
        ),
        (
            lambda p, q: qd.rotate(p, [1 + 2j, 0, 0, 0]),
            TypeError,
            r"^Expected `q` to hold real numbers, got complex numbers \(complex128\)\.$",
        ),
        (
            lambda p, q: qd.rotate(p, torch.tensor([1, 0, 0, 0], dtype=torch.complex64)),
            TypeError,
            r"^Expected `q` to hold real numbers, got complex numbers \(complex64\)\.$",
        ),
        (
            lambda p, q: qd.rotate(p, da.from_array(np.array([1j, 0, 0, 0]))),
            TypeError,
            r"^Expected `q` to hold real numbers, got complex numbers \(complex128\)\.$",
        ),
        (
            lambda p, q: qd.rotate(p, [True, False, False, False]),
            TypeError,
            r"^Expected `q` to hold real numbers, got booleans \(bool\)\.$",
        ),
        (
            lambda p, q: qd.rotate(p, [[1, 0, 0, 0], [1, 0, 0]]),
            ValueError,
            r"^Expected `q` to be an array of shape \(\.\.\., 4\), got a nested sequence that is not one ",
        ),
        # the device, at the call rather than on some worker
        (
            lambda p, q: qd.rotate(p, q, device="tpu"),
            ValueError,
            r"^Expected `device` to be 'cpu', 'cuda' or 'cuda:N', got 'tpu'\.$",
        ),
        (
            lambda p, q: qd.rotate(p, q, device="meta"),
            ValueError,
            r"^Expected `device` to be 'cpu', 'cuda' or 'cuda:N', got 'meta'\.$",
        ),
        (
            lambda p, q: qd.rotate(p, q, device=torch.device("meta")),
            ValueError,
            r"^Expected `device` to be 'cpu', 'cuda' or 'cuda:N', got device\(type='meta'\)\.$",
        ),
        (
            lambda p, q: qd.rotate(p, q, device=0),
            TypeError,
            r"^Expected `device` to be a str or torch\.device, got int 0\.$",
        ),
    ],
    ids=[
        "points-shape",
        "q-shape",
        "q-batch",
        "points-dtype",
        "method",
        "frame",
        "assume_unit",
        "q-str",
        "q-None",
        "q-holding-None",
        "q-holding-a-str",
        "q-complex-numpy",
        "q-complex-list",
        "q-complex-torch",
        "q-complex-dask",
        "q-bool",
        "q-ragged",
        "device-tpu",
        "device-meta",
        "device-torch-meta",
        "device-int",
    ],
)
def test_errors_are_raised_when_the_graph_is_built(rng, call, error, match):
    points = da.from_array(rng.normal(size=(40, 3)), chunks=10)
    q = quaternions(rng, 40)
    with pytest.raises(error, match=match):
        call(points, q)


def test_integer_quaternions_are_numbers_like_any_other(rng):
    points = rng.normal(size=(20, 3))
    out = qd.rotate(da.from_array(points, chunks=7), [0, 0, 0, 2]).compute()  # a half turn about z
    np.testing.assert_allclose(out, points * [-1, -1, 1], rtol=0, atol=1e-15)


@pytest.mark.parametrize("q_shape", [(4,), (1, 4)], ids=["q-(4,)", "q-(1,4)"])
def test_unknown_chunk_sizes_with_one_quaternion(rng, q_shape):
    """Points selected by a mask have unknown chunk sizes (nan): one quaternion, shared by every
    block, needs none of them (it failed with "'float' object cannot be interpreted as an integer")."""
    points = rng.normal(size=(1000, 3))
    x = da.from_array(points, chunks=(300, 3))
    selected = x[x[:, 0] > 0]
    assert np.isnan(selected.shape[0])
    q = quaternions(rng, 1, "non_unit").reshape(q_shape)
    lazy = qd.rotate(selected, q)
    assert len(lazy.chunks[0]) == 4 and all(np.isnan(c) for c in lazy.chunks[0])  # still unknown, lazily
    assert lazy.chunks[1] == (3,) and lazy.dtype == np.float64
    out = lazy.compute()
    assert_close(out, reference(q.reshape(4), points[points[:, 0] > 0]), np.float64)


def test_unknown_chunk_sizes_along_an_axis_q_does_not_vary_on(rng):
    """(rows, 30, 3) points with the rows selected by a mask, one quaternion per column: q
    broadcasts along the unknown axis, so it still aligns with the blocks."""
    points = rng.normal(size=(20, 30, 3))
    x = da.from_array(points, chunks=(7, 11, 3))
    keep = points[:, 0, 0] > 0
    q = quaternions(rng, 30)
    out = qd.rotate(x[da.from_array(keep, chunks=7)], q).compute()
    assert_close(out, reference(np.broadcast_to(q, (int(keep.sum()), 30, 4)), points[keep]), np.float64)


@pytest.mark.parametrize("which", ["points", "q", "both"])
def test_unknown_chunk_sizes_where_a_quaternion_per_point_cannot_be_aligned(rng, which):
    points = rng.normal(size=(100, 3))
    q = quaternions(rng, 100)
    x, qx = da.from_array(points, chunks=30), da.from_array(q, chunks=(30, 4))
    mask = x[:, 0] > 0
    p_in = x[mask] if which in ("points", "both") else x
    q_in = qx[mask] if which in ("q", "both") else q
    name = "q" if which == "q" else "points"
    with pytest.raises(
        ValueError,
        match=rf"^Expected `{name}` to have known chunk sizes along axis 0, where `q` has one quaternion per point, "
        r"got \(nan, nan, nan, nan\); call \.compute_chunk_sizes\(\) on it first, or pass one quaternion of shape "
        r"\(4,\)\.$",
    ):
        qd.rotate(p_in, q_in)


def test_on_a_local_cluster_of_two_worker_processes(rng):
    """Blocks rotated in two worker processes on loopback (the block function and the module
    must pickle and import there), against the library in this process."""
    distributed = pytest.importorskip("distributed")
    points = rng.normal(scale=3.0, size=(20_000, 3))
    q = quaternions(rng, 20_000)
    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        pids = set(client.run(os.getpid).values())
        assert len(pids) == 2 and os.getpid() not in pids  # two processes, not this one
        x = da.from_array(points, chunks=(2_500, 3))
        single = client.compute(qd.rotate(x, q[0], method="matrix"))
        per_point = client.compute(qd.rotate(x, da.from_array(q, chunks=(5_000, 4)), frame=True))
        single, per_point = single.result(), per_point.result()
    assert_close(single, reference(q[0], points), np.float64)
    assert_close(per_point, reference(q, points, frame=True), np.float64)


def test_cpu_blocks_never_import_torch():
    """On the CPU the blocks go through quatbatch.numpy: neither the module nor its tasks import
    torch (checked in a fresh process, against a float64 numpy oracle)."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(
        """
        import sys
        import numpy as np
        import dask.array as da
        import quatbatch.dask as qd
        points = np.arange(30.0).reshape(10, 3)
        out = qd.rotate(da.from_array(points, chunks=(4, 3)), [0.0, 0.0, 0.0, 1.0]).compute(scheduler="threads")
        assert np.allclose(out, points * [-1, -1, 1], rtol=0, atol=1e-13), out  # a half turn about z
        print("torch" in sys.modules)
        """
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"
