"""Validation at the public boundary: typed errors that name the argument and quote what came in.

Never ``assert`` (gone under ``python -O``, wrong exception type, no shape in the message).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

SUPPORTED_DTYPES = (torch.float32, torch.float64)
#: half-precision storage, accepted where ``half=True`` (the point transforms): computed in float32
#: inside the kernel, returned in the input's dtype
HALF_DTYPES = (torch.float16, torch.bfloat16)
METHODS = ("sandwich", "rodrigues", "matrix")

_TRAILING_TEXT = {(): "(...)", (3,): "(..., 3)", (4,): "(..., 4)", (3, 3): "(..., 3, 3)"}


def _autocast_dtype(device_type: str):
    """float32 if an autocast region for ``device_type`` is active, else None."""
    try:
        return torch.float32 if torch.is_autocast_enabled(device_type) else None
    except (TypeError, RuntimeError):  # device types autocast does not know
        return None


def tensor(name: str, value, trailing: tuple[int, ...], *, half: bool = False) -> torch.Tensor:
    """``value`` as a float tensor whose shape ends in ``trailing``, or a typed error.

    float32 and float64 everywhere; float16 and bfloat16 storage where ``half`` (the point
    transforms, which compute in float32 and return the input's dtype). Inside an autocast
    region, half and bfloat16 inputs are computed in float32 and the result is float32
    (autocast's rule for precision-sensitive ops), ``half`` or not.
    """
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"Expected `{name}` to be a torch.Tensor, got {type(value).__name__}.")
    if value.dtype not in SUPPORTED_DTYPES:
        if value.dtype in HALF_DTYPES and _autocast_dtype(value.device.type) is not None:
            value = value.float()
        elif not (half and value.dtype in HALF_DTYPES):
            allowed = "float16, bfloat16, float32 or float64" if half else "float32 or float64"
            raise TypeError(f"Expected `{name}` to be {allowed}, got {value.dtype}.")
    k = len(trailing)
    if value.dim() < k or tuple(value.shape[value.dim() - k :]) != trailing:
        raise ValueError(f"Expected `{name}` to have shape {_TRAILING_TEXT[trailing]}, got {tuple(value.shape)}.")
    return value


def scalar_tensor(name: str, value, like: torch.Tensor) -> torch.Tensor:
    """A tensor of angles: a tensor is validated, a Python number becomes one on ``like``."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return torch.tensor(float(value), dtype=like.dtype, device=like.device)
    return tensor(name, value, ())


def same_dtype_device(named: Sequence[tuple[str, torch.Tensor]]) -> None:
    """All tensors share one dtype and one device, or a TypeError naming both sides."""
    (n0, t0), rest = named[0], named[1:]
    for n, t in rest:
        if t.dtype != t0.dtype:
            raise TypeError(f"Expected `{n0}` and `{n}` to have the same dtype, got {t0.dtype} and {t.dtype}.")
        if t.device != t0.device:
            raise TypeError(f"Expected `{n0}` and `{n}` on the same device, got {t0.device} and {t.device}.")


def broadcast(named: Sequence[tuple[str, torch.Size]]) -> torch.Size:
    """The broadcast of the named batch shapes, or a ValueError quoting them all."""
    first = named[0][1]
    if all(s == first for _, s in named[1:]):
        return first  # the common case, without torch.broadcast_shapes' ~10 us
    try:
        return torch.broadcast_shapes(*(s for _, s in named))
    except RuntimeError:
        shapes = ", ".join(f"`{n}` {tuple(s)}" for n, s in named)
        raise ValueError(f"Batch shapes do not broadcast: {shapes}.") from None


def method(value) -> str:
    if value not in METHODS:
        raise ValueError(f"Expected `method` to be one of {', '.join(map(repr, METHODS))}, got {value!r}.")
    return value


def flag(name: str, value) -> bool:
    if not isinstance(value, bool):
        raise TypeError(f"Expected `{name}` to be a bool, got {type(value).__name__}.")
    return value


def _byte_range(t: torch.Tensor) -> tuple[int, int]:
    start = t.data_ptr()
    span = 1 + sum((s - 1) * st for s, st in zip(t.shape, t.stride()) if s > 0) if t.numel() else 0
    return start, start + span * t.element_size()


def _overlaps(a: torch.Tensor, b: torch.Tensor) -> bool:
    if a.numel() == 0 or b.numel() == 0 or a.device != b.device:
        return False
    (a0, a1), (b0, b1) = _byte_range(a), _byte_range(b)
    return a0 < b1 and b0 < a1


def out_tensor(out, shape: tuple[int, ...], like: torch.Tensor, inputs: Sequence[tuple[str, torch.Tensor]]):
    """Validate an ``out=`` argument: a contiguous tensor of the result's shape, dtype and device,
    while no input requires grad."""
    if not isinstance(out, torch.Tensor):
        raise TypeError(f"Expected `out` to be a torch.Tensor, got {type(out).__name__}.")
    if out.dtype != like.dtype or out.device != like.device:
        raise TypeError(
            f"Expected `out` to be {like.dtype} on {like.device} like the inputs, got {out.dtype} on {out.device}."
        )
    if tuple(out.shape) != tuple(shape):
        raise ValueError(f"Expected `out` to have shape {tuple(shape)}, got {tuple(out.shape)}.")
    if not out.is_contiguous():
        raise ValueError(f"Expected `out` to be contiguous, got strides {out.stride()}.")
    if torch.is_grad_enabled() and (out.requires_grad or any(t.requires_grad for _, t in inputs)):
        raise RuntimeError(
            "out= is not differentiable: call without out= when an input requires grad (or under torch.no_grad())."
        )
    return out


def out_disjoint(out: torch.Tensor, inputs: Sequence[tuple[str, torch.Tensor]]) -> None:
    """Before a kernel writes ``out`` directly: it overlaps no input, except that it may be
    exactly the points (rotation in place: each point is read before its result is written, by
    the same thread)."""
    for name, t in inputs:
        same = t.data_ptr() == out.data_ptr() and t.shape == out.shape and t.stride() == out.stride()
        if _overlaps(out, t) and not (name == "points" and same):
            raise ValueError(f"Expected `out` not to overlap `{name}` (only `out=points` itself may share memory).")
