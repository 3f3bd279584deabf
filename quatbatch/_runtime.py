"""Warp runtime glue: initialisation, devices and streams, torch -> Warp arrays, launches.

Everything here is on the hot path of every call, so it keeps the Python work short: one
``wp.from_torch`` per operand (zero-copy), cached streams, and on the CPU a thread pool that runs
disjoint slices of one launch at once (Warp's ctypes call releases the GIL; a CPU launch is
otherwise one serial loop).
"""

from __future__ import annotations

import ctypes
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
#: Warp's array descriptor struct (data, grad, ndim, shape, strides), taken from what
#: ``wp.from_torch(..., return_ctype=True)`` returns rather than from Warp's private modules
_array_t = None


def ensure_init() -> None:
    """Initialise Warp once (it must run before ``wp.device_from_torch``)."""
    global _initialised, _array_t
    if not _initialised:
        with _init_lock:
            if not _initialised:
                wp.init()
                _array_t = type(wp.from_torch(torch.zeros(1), requires_grad=False, return_ctype=True))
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
        indexed = device
        if device.type == "cuda" and device.index is None:  # "cuda": the current device
            indexed = torch.device("cuda", torch.cuda.current_device())
        dev = _devices[device] = wp.device_from_torch(indexed)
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


#: torch dtype -> the Warp scalar type of its storage
_SCALAR_TYPES = {
    torch.float32: wp.float32,
    torch.float64: wp.float64,
    torch.float16: wp.float16,
    torch.bfloat16: wp.bfloat16,
}


def scalar_type(dtype: torch.dtype):
    return _SCALAR_TYPES[dtype]


def _element_dims(wp_type) -> int:
    """0 for a scalar element, 1 for a vector, 2 for a matrix."""
    return len(getattr(wp_type, "_shape_", ()))


#: how an array argument's descriptor is rewritten per call (the third field of the tuples below)
GENERAL, FLAT, ROWS = 0, 1, 2


def flat(t: torch.Tensor) -> tuple:
    """A kernel argument: the 1-D scalar array over the storage a tensor reads (its span, for a
    strided tensor), for the flat-array kernels."""
    if not t.is_contiguous():
        span = 1 + sum((s - 1) * st for s, st in zip(t.shape, t.stride()) if s > 0)
        t = t.as_strided((span,), (1,))
    return (t, scalar_type(t.dtype), FLAT)


def typed(t: torch.Tensor, wp_type) -> tuple:
    """A kernel argument: ``t`` as an array of Warp ``wp_type`` elements (its trailing
    dimensions are the element), with its own strides (0 along broadcast dimensions)."""
    rows = t.dim() == 1 + _element_dims(wp_type) and t.is_contiguous()
    return (t, wp_type, ROWS if rows else GENERAL)


def _warp_array(arg) -> wp.array:
    t, wp_type, mode = arg
    return wp.from_torch(t.reshape(-1) if mode == FLAT else t, dtype=wp_type, requires_grad=False)


# -------------------------------------------------------------------------------------------
# Launches
# -------------------------------------------------------------------------------------------


class _Command:
    """A recorded ``wp.Launch`` replayed with new arguments.

    ``wp.launch`` re-infers the overload and re-packs every argument on each call (~45 us here,
    more than a 64-point rotation takes). A replay instead rewrites, in place, the array
    descriptors (data pointer, shape, byte strides) the command already holds, and re-packs the
    trailing non-array values only when the caller passes a different list of them.
    """

    def __init__(self, kernel, arrays, values, adj_arrays, wdev):
        ensure_init()
        inputs = [_warp_array(a) for a in arrays] + list(values)
        kwargs = {}
        if adj_arrays is not None:
            adj = [_warp_array(a) for a in adj_arrays] + [None] * len(values)
            kwargs = dict(adjoint=True, adj_inputs=adj)
        self.cmd = wp.launch(kernel, dim=1, inputs=inputs, device=wdev, record_tape=False, record_cmd=True, **kwargs)
        # The recorded arrays would keep the first call's tensors alive; they only serve Warp's
        # graph-capture relocation, which quatbatch does not use.
        self.cmd.fwd_args = self.cmd.adj_args = None
        self.n_arrays = len(arrays)
        self.values = None  # the list of values last packed
        self.dim = None
        self.slots = []  # (adjoint, index, descriptor struct installed there, mode)
        for adjoint, group in ((False, arrays), (True, adj_arrays or ())):
            for i, a in enumerate(group):
                d = _array_t()
                if a[2] == FLAT:  # 1-D, contiguous: only the pointer and the length change
                    d.ndim = 1
                    d.strides[0] = a[0].element_size()
                elif a[2] == ROWS:  # contiguous elements, one per row: likewise
                    d.ndim = 1
                    d.strides[0] = a[0].stride(0) * a[0].element_size()
                self.cmd.set_param_at_index_from_ctype(i, d, adjoint=adjoint)
                self.slots.append((adjoint, i, d, a[2]))
        self.cpu_call = self._direct_cpu_call(adj_arrays is not None) if wdev.is_cpu else None

    def _direct_cpu_call(self, adjoint: bool):
        """On the CPU, call the compiled entry point with argument structs kept across calls.

        Warp's own replay (``Launch.launch`` -> ``invoke``) rebuilds a ctypes struct of every
        argument per call (~6 us); here the structs are built once, in Warp's own layout (one
        field per kernel argument, typed as the packed parameter), and the array descriptors
        rewritten in place are the structs' own fields. Returns None, and the command falls back
        to ``Launch.launch``, if this Warp's command objects look different.
        """
        cmd = self.cmd
        try:
            labels = [a.label for a in cmd.kernel.adj.args]
            func = cmd.hooks.backward if adjoint else cmd.hooks.forward
            params = cmd.params
        except AttributeError:
            return None
        n = len(labels)
        structs = []
        for offset in (0, n) if adjoint else (0,):
            fields = [(labels[i], type(params[1 + offset + i])) for i in range(n)]
            struct = type("QuatbatchKernelArgs", (ctypes.Structure,), {"_fields_": fields})()
            for i in range(n):
                setattr(struct, labels[i], params[1 + offset + i])
            structs.append(struct)
        # the descriptors to rewrite are now the structs' embedded fields
        self.slots = [(a, i, getattr(structs[a], labels[i]), f) for a, i, _, f in self.slots]
        self.labels, self.struct, self.func = labels, structs[0], func
        return [ctypes.byref(s) for s in structs]

    def bind(self, arrays, values, adj_arrays, dim):
        """Point the command at this call's arrays, values and thread count."""
        for adjoint, i, d, recorded in self.slots:
            t, wp_type, mode = adj_arrays[i] if adjoint else arrays[i]
            d.data = t.data_ptr()
            if mode == recorded == FLAT:  # a flat kernel's argument: only the length changes
                d.shape[0] = t.numel()
                continue
            if mode == ROWS:  # contiguous rows of one element each (the row stride may differ)
                d.ndim = 1
                d.shape[0] = t.shape[0]
                d.strides[0] = t.stride(0) * t.element_size()
                continue
            nd = t.dim() - _element_dims(wp_type)
            item = t.element_size()
            d.ndim = nd
            for j in range(nd):
                d.shape[j] = t.shape[j]
                d.strides[j] = t.stride(j) * item
        if values is not self.values:
            for j, value in enumerate(values):
                i = self.n_arrays + j
                self.cmd.set_param_at_index(i, value)
                if self.cpu_call is not None:
                    setattr(self.struct, self.labels[i], self.cmd.params[1 + i])
            self.values = values
        if dim != self.dim:
            self.cmd.set_dim(dim)
            self.dim = dim

    def launch(self, stream=None):
        if self.cpu_call is None:
            self.cmd.launch(stream)
        else:
            self.func(ctypes.byref(self.cmd.params[0]), *self.cpu_call)


#: a kernel's first launch builds or loads its Warp module: one thread at a time
_record_lock = threading.Lock()


def _recorded(cache, key, kernel, arrays, values, adj_arrays, wdev) -> _Command:
    with _record_lock:
        cmd = cache[key] = _Command(kernel, arrays, values, adj_arrays, wdev)
    return cmd


class _Commands(threading.local):
    """Recorded commands per calling thread (concurrent callers never share one), keyed by
    kernel, device, the first array's element type (which fixes the overload), adjointness and
    CPU slice slot."""

    def __init__(self):
        self.cache: dict = {}


_commands = _Commands()


def _slice(arg, k, s, m):
    """The part of an array argument that threads [s, s + m) own, k leading entries each."""
    if k is None:
        return arg
    t, wp_type, mode = arg
    if mode == FLAT:  # flat arguments may be handed over unflattened: k counts scalars
        t = t.reshape(-1)
    return (t[s * k : (s + m) * k], wp_type, mode)


def launch(
    kernel: wp.Kernel,
    dim,
    arrays: Sequence,
    device: torch.device,
    *,
    values: Sequence = (),
    split: Sequence | None = None,
    start_index: int | None = None,
    adj_arrays: Sequence | None = None,
) -> None:
    """Launch ``kernel`` over ``dim`` threads (an int, or a tuple for multi-dimensional kernels).

    The kernel's arguments are ``arrays`` (built by ``flat`` or ``typed``), then ``values``
    (scalars, Warp vectors). Passing the very same ``values`` object as the previous call skips
    re-packing them. On the CPU a 1-D launch can be cut into disjoint slices that up to
    ``get_num_threads()`` threads run at once: ``split`` gives, per array, how many leading entries
    one thread owns (the array is sliced per chunk; ``adj_arrays`` alike), or None where every
    chunk reads the whole array; ``start_index`` instead names a thread-offset entry of ``values``,
    for kernels whose indexing cannot be sliced. On CUDA the launch goes on torch's current
    stream. ``adj_arrays`` makes it an adjoint launch (Warp's generated backward); its buffers
    accumulate, so they must start zeroed.
    """
    n = math.prod(dim) if type(dim) is tuple else dim
    if n == 0:
        return
    cpu = device.type == "cpu"
    threads = 1
    if cpu and n >= 2 * MIN_ELEMENTS_PER_THREAD and (split is not None or start_index is not None):
        threads = max(1, min(get_num_threads(), n // MIN_ELEMENTS_PER_THREAD))
    cache = _commands.cache
    if threads == 1:
        key = (kernel, device, arrays[0][1], adj_arrays is not None, 0)
        cmd = cache.get(key)
        if cmd is None:
            cmd = _recorded(cache, key, kernel, arrays, values, adj_arrays, warp_device(device))
        cmd.bind(arrays, values, adj_arrays, dim)
        cmd.launch(None if cpu else warp_stream(device))
        return
    wdev = warp_device(device)

    step = math.ceil(n / threads)
    cmds = []
    for slot, s in enumerate(range(0, n, step)):
        m = min(step, n - s)
        chunk, adj_chunk, chunk_values = arrays, adj_arrays, values
        if split is not None:
            chunk = [_slice(a, k, s, m) for a, k in zip(arrays, split)]
            if adj_arrays is not None:
                adj_chunk = [_slice(a, k, s, m) for a, k in zip(adj_arrays, split)]
        if start_index is not None:
            chunk_values = list(values)
            chunk_values[start_index] = s
        key = (kernel, device, arrays[0][1], adj_arrays is not None, slot)
        cmd = cache.get(key)
        if cmd is None:
            cmd = _recorded(cache, key, kernel, chunk, chunk_values, adj_chunk, wdev)
        cmd.bind(chunk, chunk_values, adj_chunk, m)
        cmds.append(cmd)
    pool = _thread_pool(threads)
    futures = [pool.submit(c.launch) for c in cmds[1:]]
    cmds[0].launch()  # this thread takes a slice too
    for f in futures:
        f.result()


# -------------------------------------------------------------------------------------------
# Skipping the dispatcher for plain eager calls
# -------------------------------------------------------------------------------------------


def eager_fast_path(*tensors: torch.Tensor) -> bool:
    """True when a call can run its implementation directly instead of through the torch
    custom op: no autograd needed, no tracing/compiling, no functorch transform or dispatch or
    function mode active, plain tensors on a real device. The custom op's dispatch alone costs
    ~10 us, as much as the whole 64-point rotation; everything else still goes through it."""
    if torch.compiler.is_compiling():  # first: Dynamo folds it, and cannot trace the rest
        return False
    grad = torch.is_grad_enabled()
    for t in tensors:
        if type(t) is not torch.Tensor or (grad and t.requires_grad) or t.is_meta:
            return False
    return not (
        torch._C._are_functorch_transforms_active()
        or torch._C._len_torch_dispatch_stack()
        or torch._C._is_torch_function_mode_enabled()
    )
