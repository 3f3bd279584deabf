"""The numpy front: every declared op (``_op``) on numpy arrays, on the CPU, without torch.

One call: validate (typed errors naming the argument, as the torch front words them), look up
the plan of these shapes and strides (``_plan``, cached), allocate the outputs, and launch the same
Warp kernels as the torch front on the arrays' memory (zero-copy). Not differentiable: numpy has
no autograd.

Differences that numpy itself imposes: strides are in bytes (a stride that is not a multiple of
the item size, as in a structured array's field, is copied first), strides may be negative (such
an operand is copied first), and byte orders other than the machine's are converted (a copy).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import warp as wp

from . import _plan, _runtime
from ._op import Op
from ._public import Front
from .kernels.engine import elementwise_kernel

_SCALARS = {np.dtype(np.float32): wp.float32, np.dtype(np.float64): wp.float64, np.dtype(np.float16): wp.float16}
_DTYPE_TEXT = {False: "float32 or float64", True: "float16, float32 or float64"}


def validate(op: Op, args: Sequence) -> list[np.ndarray]:
    """The inputs of ``op`` checked one by one, each error naming its argument: numpy arrays of a
    floating dtype ``op`` supports (native byte order; others are converted), one dtype for all."""
    out = []
    for name, a in zip(op.input_names, args):
        if not isinstance(a, np.ndarray):
            raise TypeError(f"Expected `{name}` to be a numpy.ndarray, got {type(a).__name__}.")
        dtype = a.dtype
        if not dtype.isnative:
            a = a.astype(dtype.newbyteorder("="))
        if a.dtype not in _SCALARS or (a.dtype == np.float16 and not op.half):
            raise TypeError(f"Expected `{name}` to be {_DTYPE_TEXT[op.half]}, got {dtype}.")
        out.append(a)
    n0, t0 = op.input_names[0], out[0]
    for name, a in zip(op.input_names[1:], out[1:]):
        if a.dtype != t0.dtype:
            raise TypeError(f"Expected `{n0}` and `{name}` to have the same dtype, got {t0.dtype} and {a.dtype}.")
    return out


def _element_strides(a: np.ndarray) -> tuple[int, ...] | None:
    """Strides in elements, or None when a byte stride is not a whole number of elements."""
    size = a.itemsize
    if any(s % size for s in a.strides):
        return None
    return tuple(s // size for s in a.strides)


_plans: dict[tuple, _runtime.Prepared | _plan.Plan] = {}
_MAX_PLANS = 4096


def _entry(op: Op, args: Sequence[np.ndarray]) -> _runtime.Prepared | _plan.Plan:
    threads = _runtime.get_num_threads()
    strides = [_element_strides(a) for a in args]
    if any(s is None for s in strides):  # copy those, then plan the copies
        prepare = tuple(None if s is not None else "contiguous" for s in strides)
        return _plan.Plan((), 0, (), (), (), prepare)
    key = (op, args[0].dtype, threads, *[(a.shape, s) for a, s in zip(args, strides)])
    entry = _plans.get(key)
    if entry is None:
        plan = _plan.make_plan(
            op.input_names,
            op.input_kinds,
            op.outputs,
            tuple(a.shape for a in args),
            tuple(strides),  # type: ignore[arg-type]
            threads,
            True,
        )
        if plan.prepare is not None:
            entry = plan
        else:
            scalar = _SCALARS[args[0].dtype]
            kernel = elementwise_kernel(op.spec(plan.modes, scalar)) if plan.n else None
            entry = _runtime.Prepared(plan, kernel, _runtime.warp_device("cpu"), scalar, args[0].itemsize)
        if len(_plans) >= _MAX_PLANS:
            _plans.clear()
        _plans[key] = entry
    return entry


def _prepared(args, plan: _plan.Plan, kinds) -> list[np.ndarray]:
    out = []
    for a, how, kind in zip(args, plan.prepare or (), kinds):
        if how == "contiguous":
            a = np.ascontiguousarray(a)
        elif how == "expand":
            a = np.ascontiguousarray(np.broadcast_to(a, plan.batch + kind.shape))
        out.append(a)
    return out


def _outputs(op: Op, out) -> list:
    if len(op.outputs) == 1:
        return [out]
    if not isinstance(out, (tuple, list)) or len(out) != len(op.outputs):
        raise TypeError(f"Expected `out` to be a tuple of {len(op.outputs)} arrays, got {type(out).__name__}.")
    return list(out)


def _check_out(op: Op, outs, shapes, args, spans) -> None:
    """``out=``: writeable C-contiguous arrays of the result's shape and dtype that overlap no
    input, except an input of their own kind and layout (``out=points`` rotates in place)."""
    like = args[0]
    for o, shape, kind in zip(outs, shapes, op.outputs):
        if not isinstance(o, np.ndarray):
            raise TypeError(f"Expected `out` to be a numpy.ndarray, got {type(o).__name__}.")
        if o.dtype != like.dtype:
            raise TypeError(f"Expected `out` to be {like.dtype} like the inputs, got {o.dtype}.")
        if o.shape != tuple(shape):
            raise ValueError(f"Expected `out` to have shape {tuple(shape)}, got {o.shape}.")
        if not o.flags.c_contiguous:
            raise ValueError(f"Expected `out` to be contiguous, got strides {o.strides}.")
        if not o.flags.writeable:
            raise ValueError("Expected `out` to be writeable, got a read-only array.")
        if o.size == 0:
            continue
        o0 = o.ctypes.data
        o1 = o0 + o.nbytes
        for (name, k), a, span in zip(op.inputs, args, spans):
            a0 = a.ctypes.data
            if span == 0 or not (o0 < a0 + span * a.itemsize and a0 < o1):
                continue
            if not (k == kind and a0 == o0 and a.shape == o.shape and a.strides == o.strides):
                raise ValueError(
                    f"Expected `out` not to overlap `{name}` (only an input of the result's own shape and "
                    "layout, such as `out=points`, may share memory)."
                )


def run(op: Op, args: Sequence, out=None):
    """Call ``op`` on ``args`` (validated here), into ``out`` if given; returns the result (a
    tuple for several outputs)."""
    args = validate(op, args)
    entry = _entry(op, args)
    if isinstance(entry, _plan.Plan):  # copies first (see Plan.prepare), then the plan of the copies
        args = _prepared(args, entry, op.input_kinds)
        entry = _entry(op, args)
    if isinstance(entry, _plan.Plan):
        raise AssertionError(f"{op.name}: the copies still need copying")  # cannot happen
    plan = entry.plan
    if out is None:
        outs = [np.empty(s, dtype=args[0].dtype) for s in plan.out_shapes]
    else:
        outs = _outputs(op, out)
        _check_out(op, outs, plan.out_shapes, args, plan.input_spans)
    if plan.n:
        entry([a.ctypes.data for a in args] + [o.ctypes.data for o in outs])
    if out is not None:
        return out
    return outs[0] if len(outs) == 1 else tuple(outs)


class NumpyFront(Front):
    """Arrays are numpy arrays, on the CPU."""

    array_type = np.ndarray
    an_array = "a numpy.ndarray"

    run = staticmethod(run)

    @staticmethod
    def scalar(value: float, like: np.ndarray) -> np.ndarray:
        return np.asarray(value, dtype=like.dtype if like.dtype.kind == "f" else np.float64)

    # --- the array operations of the reductions (quatbatch._averaging), as the torch front's ---

    @staticmethod
    def concat(parts: list, axis: int) -> np.ndarray:
        return np.concatenate(parts, axis)

    @staticmethod
    def nonnegative(name: str, x: np.ndarray) -> np.ndarray:
        """``x`` itself, or a ValueError naming ``name`` and quoting its smallest entry."""
        if x.size and bool((x < 0).any()):
            raise ValueError(f"Expected `{name}` to be non-negative, got a smallest value of {float(x.min()):g}.")
        return x

    @staticmethod
    def top_eigenvector(a: np.ndarray) -> np.ndarray:
        """The unit eigenvector of the largest eigenvalue of each symmetric ``a[..., :, :]``
        (``numpy.linalg.eigh``), the first nonzero component positive; NaN where ``a`` has a
        non-finite entry or is all zeros (see ``TorchFront.top_eigenvector``)."""
        bad = ~np.isfinite(a).all((-1, -2)) | (a == 0).all((-1, -2))
        safe = np.where(bad[..., None, None], np.eye(a.shape[-1], dtype=a.dtype), a)
        _, vec = np.linalg.eigh(safe)
        v = vec[..., -1]
        first = np.take_along_axis(v, (v != 0).argmax(-1)[..., None], -1)
        v = v * np.where(first < 0, -1.0, 1.0).astype(v.dtype) + 0.0  # no negative zero
        return np.where(bad[..., None], np.nan, v).astype(a.dtype)

    @staticmethod
    def reject_rows(name: str, value, flags: Op, expected: str, part: tuple = ()) -> None:
        """The torch front's value check (see ``TorchFront.reject_rows``): run the declared op
        ``flags`` on ``value`` and raise a ValueError naming the first bad row."""
        if not isinstance(value, np.ndarray):
            return  # run() of the op itself names the type error
        bad = run(flags, (value,))
        if bad.size and bad.any():
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            got = tuple(float(x) for x in np.asarray(value[index][part]).reshape(-1))
            raise ValueError(f"Expected `{name}` to have {expected}, got {got} at index {index}.")


FRONT = NumpyFront()
