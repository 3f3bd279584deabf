"""Warp runtime glue: initialisation, devices and streams, torch -> Warp arrays, launches.

Everything here is on the hot path of every call, so it keeps the Python work short: one
``wp.from_torch`` per operand (zero-copy), cached streams, and on the CPU a thread pool that runs
disjoint slices of one launch at once (Warp's ctypes call releases the GIL; a CPU launch is
otherwise one serial loop).
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import torch
import warp as wp

# Before wp.init(): keep Warp's banner and module-load lines out of users' logs.
wp.config.log_level = wp.LOG_WARNING

_init_lock = threading.Lock()
_initialised = False


def ensure_init() -> None:
    """Initialise Warp once (it must run before ``wp.device_from_torch``)."""
    global _initialised
    if not _initialised:
        with _init_lock:
            if not _initialised:
                wp.init()
                _initialised = True


# -------------------------------------------------------------------------------------------
# Threads (CPU only)
# -------------------------------------------------------------------------------------------

_num_threads: int | None = None
_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_pool_lock = threading.Lock()

#: below this many elements per thread, splitting a CPU launch costs more than it saves
#: (each extra launch is ~10 us of Python and ctypes work)
MIN_ELEMENTS_PER_THREAD = 1 << 15


def set_num_threads(n: int | None) -> None:
    """Set how many CPU threads a quatbatch launch may use (``None``: torch's thread count).

    Args:
        n: a positive thread count, or ``None`` to follow ``torch.get_num_threads()``.

    Raises:
        ValueError: if ``n`` is not a positive integer or ``None``.
    """
    global _num_threads
    if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
        raise ValueError(f"Expected `n` to be a positive int or None, got {n!r}.")
    _num_threads = n


def get_num_threads() -> int:
    """The CPU thread count quatbatch launches use (torch's, unless ``set_num_threads`` set one)."""
    return _num_threads if _num_threads is not None else torch.get_num_threads()


def _thread_pool(n: int) -> ThreadPoolExecutor:
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < n:
            if _pool is not None:
                _pool.shutdown(wait=False)
            _pool = ThreadPoolExecutor(max_workers=n, thread_name_prefix="quatbatch")
            _pool_size = n
        return _pool


def _reset_pool_after_fork() -> None:  # a forked child must not reuse the parent's workers
    global _pool, _pool_size
    _pool, _pool_size = None, 0


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_reset_pool_after_fork)


# -------------------------------------------------------------------------------------------
# Devices, streams, arrays
# -------------------------------------------------------------------------------------------

_devices: dict[torch.device, wp.context.Device] = {}
_streams: dict[tuple[int, int], wp.Stream] = {}


def warp_device(device: torch.device) -> wp.context.Device:
    dev = _devices.get(device)
    if dev is None:
        ensure_init()
        dev = _devices[device] = wp.device_from_torch(device)
    return dev


def warp_stream(device: torch.device) -> wp.Stream | None:
    """Warp's view of torch's current stream on a CUDA device (cached: building one per call
    costs more than the launch), so work is ordered with the caller's torch work without a sync."""
    if device.type != "cuda":
        return None
    ts = torch.cuda.current_stream(device)
    key = (ts.device_index, ts.cuda_stream)
    stream = _streams.get(key)
    if stream is None:
        ensure_init()
        stream = _streams[key] = wp.stream_from_torch(ts)
    return stream


def scalar_type(dtype: torch.dtype):
    return wp.float64 if dtype == torch.float64 else wp.float32


def flat_array(t: torch.Tensor) -> wp.array:
    """A 1-D scalar Warp array over the storage span a (contiguous or strided) tensor reads."""
    ensure_init()
    if t.is_contiguous():
        t = t.reshape(-1)
    else:
        span = 1 + sum((s - 1) * st for s, st in zip(t.shape, t.stride()) if s > 0)
        t = t.as_strided((span,), (1,))
    return wp.from_torch(t, dtype=scalar_type(t.dtype), requires_grad=False)


def typed_array(t: torch.Tensor, wp_type) -> wp.array:
    """A Warp array of vector/matrix/scalar elements over ``t`` (zero-copy, strides kept)."""
    ensure_init()
    return wp.from_torch(t, dtype=wp_type, requires_grad=False)


# -------------------------------------------------------------------------------------------
# Launches
# -------------------------------------------------------------------------------------------


def launch(
    kernel: wp.Kernel,
    n: int,
    inputs: Sequence,
    device: torch.device,
    *,
    start_index: int | None = None,
    adj_inputs: Sequence | None = None,
) -> None:
    """Launch ``kernel`` over ``n`` threads on ``device``.

    On the CPU, when ``start_index`` names the kernel's thread-offset argument, the range is cut
    into disjoint slices run concurrently by up to ``get_num_threads()`` threads. On CUDA the launch
    goes on torch's current stream. ``adj_inputs`` makes it an adjoint launch (Warp's generated
    backward), whose adjoint buffers accumulate and so must start zeroed.
    """
    if n == 0:
        return
    wdev = warp_device(device)
    stream = warp_stream(device)
    kwargs = dict(device=wdev, stream=stream, record_tape=False)
    if adj_inputs is not None:
        kwargs.update(adjoint=True, adj_inputs=list(adj_inputs))

    threads = 1
    if device.type == "cpu" and start_index is not None:
        threads = max(1, min(get_num_threads(), n // MIN_ELEMENTS_PER_THREAD))
    if threads == 1:
        wp.launch(kernel, dim=n, inputs=list(inputs), **kwargs)
        return

    step = math.ceil(n / threads)
    jobs = []
    for s in range(0, n, step):
        args = list(inputs)
        args[start_index] = s
        jobs.append((min(step, n - s), args))
    pool = _thread_pool(threads)
    futures = [pool.submit(wp.launch, kernel, dim=m, inputs=a, **kwargs) for m, a in jobs[1:]]
    wp.launch(kernel, dim=jobs[0][0], inputs=jobs[0][1], **kwargs)  # this thread takes a slice too
    for f in futures:
        f.result()
