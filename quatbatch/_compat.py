"""Every use of another library's internals, in one place, each behind a feature check.

quatbatch leans on a few private attributes where the public path costs more than the work
itself (a 64-point rotation takes a few microseconds; ``wp.launch`` re-packs every argument for
~45 us). Each one is listed in ``INTERNALS`` with what it is for; when a new release moves one,
its check fails, the public path takes over (slower, still correct), and ``tests/test_compat.py``
fails naming the internal and the installed version, so the change is seen in one test rather
than in a user's call.

Sections: Warp (launch replay), torch (transform and mode detection), plyfile (header parsing).
"""

from __future__ import annotations

import ctypes
import importlib.metadata
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, BinaryIO

import warp as wp


@dataclass(frozen=True)
class Internal:
    """One private attribute relied on: which library, what, why, and whether it is there."""

    library: str
    name: str
    purpose: str
    check: Callable[[], bool]


INTERNALS: list[Internal] = []


def _internal(library: str, name: str, purpose: str):
    def register(check: Callable[[], bool]) -> Callable[[], bool]:
        INTERNALS.append(Internal(library, name, purpose, check))
        return check

    return register


def missing_internals() -> list[str]:
    """The internals whose feature check fails with the installed versions."""
    out = []
    for item in INTERNALS:
        try:
            ok = item.check()
        except Exception:
            ok = False
        if not ok:
            out.append(f"{item.library}: {item.name} ({item.purpose})")
    return out


# =============================================================================================
# Warp: replaying a recorded launch with new pointers
# =============================================================================================


@_internal("warp", "array.__ctype__()", "the array descriptor struct, rewritten in place per call")
def _has_ctype() -> bool:
    d = wp.array(ptr=0, dtype=wp.float32, shape=(0,), device="cpu").__ctype__()
    return all(hasattr(d, f) for f in ("data", "shape", "strides", "ndim"))


@wp.kernel(enable_backward=False)
def _probe(x: wp.array(dtype=float), value: float):  # type: ignore[valid-type]
    x[wp.tid()] = value


@_internal("warp", "Launch.params, Launch.hooks, Kernel.adj.args", "calling a CPU kernel's entry point directly")
def _has_cpu_entry() -> bool:
    launch = RecordedLaunch(_probe, wp.get_device("cpu"), wp.float32, 1, [1.0])
    if launch.cmd is None or launch.cpu_call is None:
        return False
    import numpy as np

    x = np.zeros(4, dtype=np.float32)
    launch([x.ctypes.data], [4], 4, [2.5])
    return bool((x == 2.5).all())


_DESCRIPTOR: Any = None


def _descriptor_type():
    global _DESCRIPTOR
    if _DESCRIPTOR is None:
        _DESCRIPTOR = type(wp.array(ptr=0, dtype=wp.float32, shape=(0,), device="cpu").__ctype__())
    return _DESCRIPTOR


class RecordedLaunch:
    """A launch of ``kernel`` whose arguments are flat 1-D arrays (pointers and lengths) followed
    by plain values, replayed with new pointers, lengths, values and thread count per call.

    Fast path: ``wp.launch(record_cmd=True)`` once, then the array descriptors it holds are
    rewritten in place (data pointer, length) and, on the CPU, the compiled entry point is called
    with argument structs kept across calls (Warp's own replay rebuilds one per call, ~6 us).
    Fallback (an internal missing): ``wp.launch`` with ``wp.array(ptr=...)`` views, per call.
    """

    def __init__(self, kernel, device, scalar, n_arrays: int, values: Sequence, n_adjoint_arrays: int = 0):
        self.kernel, self.device, self.scalar = kernel, device, scalar
        self.n_arrays, self.n_adj = n_arrays, n_adjoint_arrays
        self.itemsize = wp.types.type_size_in_bytes(scalar)
        self.values: Sequence | None = None
        self.lengths: Sequence | None = None
        self.dim = -1
        self.cmd: Any = None  # Warp's Launch (an internal: its attributes are read in a try)
        self.cpu_call: list[Any] | None = None
        try:
            if not _has_ctype():
                return
            self._record(values)
        except Exception:  # an internal moved: the public path below serves every call
            self.cmd = None

    # --- fast path -----------------------------------------------------------------------------

    def _record(self, values):
        empty = wp.array(ptr=0, dtype=self.scalar, shape=(0,), device=self.device)
        kwargs: dict[str, Any] = {}
        if self.n_adj:
            kwargs = dict(adjoint=True, adj_inputs=[empty] * self.n_adj + [None] * len(values))
        self.cmd = wp.launch(
            self.kernel,
            dim=1,
            inputs=[empty] * self.n_arrays + list(values),
            device=self.device,
            record_tape=False,
            record_cmd=True,
            **kwargs,
        )
        self.values, self.dim = values, 1
        descriptor = _descriptor_type()
        self.slots = []  # (adjoint, argument index, descriptor)
        for adjoint, count in ((False, self.n_arrays), (True, self.n_adj)):
            for i in range(count):
                d = descriptor()
                d.ndim = 1
                d.strides[0] = self.itemsize
                self.cmd.set_param_at_index_from_ctype(i, d, adjoint=adjoint)
                self.slots.append((adjoint, i, d))
        if self.device.is_cpu:
            self._direct_cpu_call()

    def _direct_cpu_call(self):
        cmd = self.cmd
        try:
            labels = [a.label for a in cmd.kernel.adj.args]
            func = cmd.hooks.backward if self.n_adj else cmd.hooks.forward
            params = cmd.params
        except AttributeError:
            return
        n = len(labels)
        structs = []
        for offset in (0, n) if self.n_adj else (0,):
            fields = [(labels[i], type(params[1 + offset + i])) for i in range(n)]
            struct = type("QuatbatchKernelArgs", (ctypes.Structure,), {"_fields_": fields})()
            for i in range(n):
                setattr(struct, labels[i], params[1 + offset + i])
            structs.append(struct)
        # the descriptors to rewrite are now the structs' embedded fields
        self.slots = [(a, i, getattr(structs[int(a)], labels[i])) for a, i, _ in self.slots]
        self.labels, self.struct, self.func = labels, structs[0], func
        self.cpu_call = [ctypes.byref(s) for s in structs]

    def __call__(self, ptrs: Sequence[int], lengths: Sequence[int], dim: int, values: Sequence, stream=None) -> None:
        """Launch ``dim`` threads over arrays at ``ptrs`` (bytes) of ``lengths`` scalars (the
        adjoint arrays follow the primal ones in both lists), then ``values``."""
        cmd = self.cmd
        if cmd is None:
            return self._public_launch(ptrs, lengths, dim, values, stream)
        if lengths is self.lengths:  # the same plan as last time: only the pointers change
            for (_adjoint, _i, d), ptr in zip(self.slots, ptrs):
                d.data = ptr
        else:
            for (_adjoint, _i, d), ptr, length in zip(self.slots, ptrs, lengths):
                d.data = ptr
                d.shape[0] = length
            self.lengths = lengths
        if values is not self.values:
            for j, value in enumerate(values):
                i = self.n_arrays + j
                cmd.set_param_at_index(i, value)
                if self.cpu_call is not None:
                    setattr(self.struct, self.labels[i], cmd.params[1 + i])
            self.values = values
        if dim != self.dim:
            cmd.set_dim(dim)
            self.dim = dim
        if self.cpu_call is None:
            cmd.launch(stream)
        else:
            self.func(ctypes.byref(cmd.params[0]), *self.cpu_call)

    # --- public path ---------------------------------------------------------------------------

    def _public_launch(self, ptrs, lengths, dim, values, stream):
        arrays = [
            wp.array(ptr=p, dtype=self.scalar, shape=(n,), device=self.device, copy=False)
            for p, n in zip(ptrs, lengths)
        ]
        primal, adj = arrays[: self.n_arrays], arrays[self.n_arrays :]
        kwargs: dict[str, Any] = {}
        if self.n_adj:
            kwargs = dict(adjoint=True, adj_inputs=adj + [None] * len(values))
        wp.launch(
            self.kernel,
            dim=dim,
            inputs=primal + list(values),
            device=self.device,
            stream=stream,
            record_tape=False,
            **kwargs,
        )


# =============================================================================================
# torch: is anything active that the direct (no-dispatcher) path would bypass?
# =============================================================================================


def _torch():
    import torch  # only the torch front calls these: quatbatch.numpy never imports torch

    return torch


@_internal("torch", "torch._C._are_functorch_transforms_active", "skipping the dispatcher outside torch.func")
def _has_functorch_check() -> bool:
    return callable(getattr(_torch()._C, "_are_functorch_transforms_active", None))


@_internal("torch", "torch._C._len_torch_dispatch_stack", "skipping the dispatcher outside dispatch modes")
def _has_dispatch_stack() -> bool:
    return callable(getattr(_torch()._C, "_len_torch_dispatch_stack", None))


@_internal("torch", "torch._C._is_torch_function_mode_enabled", "skipping the dispatcher outside function modes")
def _has_function_mode() -> bool:
    return callable(getattr(_torch()._C, "_is_torch_function_mode_enabled", None))


@_internal("torch", "torch.autograd.forward_ad._current_level", "noticing dual tensors (forward-mode AD)")
def _has_forward_level() -> bool:
    return isinstance(getattr(_torch().autograd.forward_ad, "_current_level", None), int)


def transforms_or_modes_check() -> Callable[[], bool]:
    """A function answering "is a functorch transform, dispatch mode, function mode or forward-AD
    level active?" (then a call must go through the dispatcher or the autograd Function). If the
    internals are missing it always answers True: every call then takes the dispatcher's path."""
    torch = _torch()
    if not (_has_functorch_check() and _has_dispatch_stack() and _has_function_mode() and _has_forward_level()):
        return lambda: True
    functorch = torch._C._are_functorch_transforms_active
    dispatch = torch._C._len_torch_dispatch_stack
    function_mode = torch._C._is_torch_function_mode_enabled
    forward_ad = torch.autograd.forward_ad

    def active() -> bool:
        return bool(functorch() or dispatch() or function_mode() or forward_ad._current_level >= 0)

    return active


def functorch_check() -> Callable[[], bool]:
    """ "Is a torch.func transform active?" (always True if the internal is missing: every call
    then takes the traceable path)."""
    if not _has_functorch_check():
        return lambda: True
    return _torch()._C._are_functorch_transforms_active


def forward_ad_check() -> Callable[[], bool]:
    """ "Is a forward-mode AD level open (dual tensors may be about)?" (True if unknown)."""
    if not _has_forward_level():
        return lambda: True
    forward_ad = _torch().autograd.forward_ad
    return lambda: forward_ad._current_level >= 0


# =============================================================================================
# plyfile: reading a header without its data
# =============================================================================================


@_internal("plyfile", "PlyData._parse_header", "parsing a PLY header without reading its elements")
def _has_ply_header_parser() -> bool:
    import plyfile

    return callable(getattr(getattr(plyfile, "PlyData", None), "_parse_header", None))


def _plyfile_version() -> str:
    try:
        return importlib.metadata.version("plyfile")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - installed without metadata
        return "(unknown version)"


def parse_ply_header(stream: BinaryIO):
    """Parse a PLY header from ``stream`` with plyfile's own parser, without reading any data.

    Uses ``plyfile.PlyData._parse_header`` (private, the same from plyfile 1.0 to 1.1): the public
    ``PlyData.read`` would also parse every element (a Python loop per face for list properties)
    only for quatbatch to copy those bytes. ``stream`` is left just after ``end_header``.

    Args:
        stream: a binary stream at the start of the file.

    Returns:
        A ``plyfile.PlyData`` whose elements carry names, counts and properties but no data.

    Raises:
        plyfile.PlyHeaderParseError: the header is malformed (plyfile's own message).
        RuntimeError: this plyfile has no such parser, or it returned something else: an
            incompatible plyfile release, named in the message.
    """
    import plyfile

    parse = getattr(getattr(plyfile, "PlyData", None), "_parse_header", None)
    if not callable(parse):
        raise RuntimeError(
            f"plyfile {_plyfile_version()} has no PlyData._parse_header, the header parser quatbatch "
            "reads PLY files with (plyfile 1.0 to 1.1 have it); install plyfile>=1.0,<2"
        )
    ply = parse(stream)
    if not isinstance(ply, plyfile.PlyData) or not all(
        hasattr(e, "count") and hasattr(e, "properties") for e in getattr(ply, "elements", None) or ()
    ):
        raise RuntimeError(
            f"plyfile {_plyfile_version()}: PlyData._parse_header returned {type(ply).__name__}, not the "
            "PlyData of elements quatbatch expects (plyfile 1.0 to 1.1); install plyfile>=1.0,<2"
        )
    return ply
