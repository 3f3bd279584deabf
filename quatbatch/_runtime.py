"""Warp runtime glue: initialisation, devices, CPU threads, and running a plan's launches.

Torch-free: the fronts pass data pointers. Everything here is on the hot path of every call, so
it keeps the Python work short: recorded launches whose descriptors are rewritten in place
(``_compat.RecordedLaunch``), and on the CPU a thread pool that runs the chunks of one launch at
once (Warp's ctypes call releases the GIL; a CPU launch is otherwise one serial loop).
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor

import warp as wp

from ._compat import RecordedLaunch
from ._plan import Plan

_init_lock = threading.Lock()
_initialised = False


@contextlib.contextmanager
def quiet_warp() -> Iterator[None]:
    """Warp's banner and module-load lines kept out of the user's log while quatbatch initialises
    Warp or builds a kernel, without changing the user's own Warp settings."""
    before = wp.config.log_level
    wp.config.log_level = max(before, wp.LOG_WARNING)
    try:
        yield
    finally:
        wp.config.log_level = before


def ensure_init() -> None:
    """Initialise Warp once (it must run before any device lookup)."""
    global _initialised
    if not _initialised:
        with _init_lock:
            if not _initialised:
                with quiet_warp():
                    wp.init()
                _initialised = True


_devices: dict[str, object] = {}


def warp_device(name: str):
    """Warp's device for ``"cpu"`` or ``"cuda:N"``."""
    dev = _devices.get(name)
    if dev is None:
        ensure_init()
        dev = _devices[name] = wp.get_device(name)
    return dev


# -------------------------------------------------------------------------------------------
# Threads (CPU only)
# -------------------------------------------------------------------------------------------

_num_threads: int | None = None


def _default_threads() -> int:
    torch = sys.modules.get("torch")
    if torch is not None:
        return torch.get_num_threads()
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def set_num_threads(n: int | None) -> None:
    """Set how many CPU threads one quatbatch launch may use.

    Args:
        n: a positive thread count, or ``None`` for the default: torch's thread count when torch
            is loaded, else the number of CPUs this process may run on.

    Raises:
        ValueError: if ``n`` is not a positive integer or ``None``.
    """
    global _num_threads
    if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
        raise ValueError(f"Expected `n` to be a positive int or None, got {n!r}.")
    _num_threads = n


def get_num_threads() -> int:
    """The CPU thread count quatbatch launches use (see :func:`set_num_threads`)."""
    return _num_threads if _num_threads is not None else _default_threads()


_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_pool_lock = threading.Lock()


def _thread_pool(n: int) -> ThreadPoolExecutor:
    """A pool of at least ``n`` workers. A larger one replaces it without shutting the old one
    down: another thread may be submitting to it right now (its idle workers exit once it is
    garbage collected)."""
    global _pool, _pool_size
    pool = _pool
    if pool is not None and _pool_size >= n:
        return pool
    with _pool_lock:
        if _pool is None or _pool_size < n:
            _pool = ThreadPoolExecutor(max_workers=n, thread_name_prefix="quatbatch")
            _pool_size = n
        return _pool


def _reset_pool_after_fork() -> None:  # a forked child must not reuse the parent's workers
    global _pool, _pool_size
    _pool, _pool_size = None, 0


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_reset_pool_after_fork)


# -------------------------------------------------------------------------------------------
# Launches
# -------------------------------------------------------------------------------------------

#: a kernel's first launch builds or loads its Warp module: one thread at a time
_record_lock = threading.Lock()


class _Recorded(threading.local):
    """Recorded launches per calling thread (concurrent callers never share one: a launch is
    rewritten per call), keyed by kernel, device and chunk slot."""

    def __init__(self):
        self.cache: dict = {}


_recorded = _Recorded()


class Prepared:
    """A plan with everything its launches need, ready to run on new pointers (shared by every
    thread: the recorded launches it uses are looked up per calling thread)."""

    __slots__ = ("device", "itemsize", "kernel", "keys", "n_adj", "n_arrays", "one", "plan", "scalar")

    def __init__(self, plan: Plan, kernel, device, scalar, itemsize: int, n_adj: int = 0):
        self.plan, self.kernel, self.device, self.scalar, self.itemsize = plan, kernel, device, scalar, itemsize
        self.n_adj = n_adj
        self.n_arrays = len(plan.pieces[0][0].offsets) - n_adj if plan.pieces else 0
        self.keys = [[(kernel, device.alias, launch.slot, n_adj) for launch in piece] for piece in plan.pieces]
        # the common case: one launch, at the arrays' own pointers
        self.one = plan.pieces[0][0] if len(plan.pieces) == 1 and len(plan.pieces[0]) == 1 else None

    def _launcher(self, key, launch) -> RecordedLaunch:
        cache = _recorded.cache
        f = cache.get(key)
        if f is None:
            with _record_lock, quiet_warp():
                f = cache[key] = RecordedLaunch(
                    self.kernel, self.device, self.scalar, self.n_arrays, launch.values, self.n_adj
                )
        return f

    def __call__(self, ptrs: Sequence[int], stream=None) -> None:
        """Run the launches over arrays at ``ptrs`` (bytes; inputs, outputs, then adjoint arrays),
        on ``stream`` on CUDA; the chunks of a piece run on the thread pool."""
        one = self.one
        if one is not None:
            f = _recorded.cache.get(self.keys[0][0]) or self._launcher(self.keys[0][0], one)
            f(ptrs, one.lengths, one.n, one.values, stream)
            return
        itemsize = self.itemsize
        for piece, keys in zip(self.plan.pieces, self.keys):
            calls = []
            for launch, key in zip(piece, keys):
                f = self._launcher(key, launch)
                calls.append((f, [p + o * itemsize for p, o in zip(ptrs, launch.offsets)], launch))
            if len(calls) == 1:
                f, chunk_ptrs, launch = calls[0]
                f(chunk_ptrs, launch.lengths, launch.n, launch.values, stream)
                continue
            pool = _thread_pool(len(calls))
            futures = [pool.submit(f, p, c.lengths, c.n, c.values, None) for f, p, c in calls[1:]]
            f, chunk_ptrs, launch = calls[0]
            f(chunk_ptrs, launch.lengths, launch.n, launch.values, None)  # this thread takes one too
            for fut in futures:
                fut.result()
