"""Validation at the public boundary: typed errors that name the argument and quote what came in.

Never ``assert`` (gone under ``python -O``, wrong exception type, no shape in the message).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

SUPPORTED_DTYPES = (torch.float32, torch.float64)
METHODS = ("sandwich", "rodrigues", "matrix")

_TRAILING_TEXT = {(): "(...)", (3,): "(..., 3)", (4,): "(..., 4)", (3, 3): "(..., 3, 3)"}


def _autocast_dtype(device_type: str):
    """float32 if an autocast region for ``device_type`` is active, else None."""
    try:
        return torch.float32 if torch.is_autocast_enabled(device_type) else None
    except (TypeError, RuntimeError):  # device types autocast does not know
        return None


def tensor(name: str, value, trailing: tuple[int, ...]) -> torch.Tensor:
    """``value`` as a float32/float64 tensor whose shape ends in ``trailing``, or a typed error.

    Inside an autocast region, half and bfloat16 inputs are computed in float32 (the kernels'
    narrowest type), and the result is float32.
    """
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"Expected `{name}` to be a torch.Tensor, got {type(value).__name__}.")
    if value.dtype not in SUPPORTED_DTYPES:
        if value.dtype in (torch.float16, torch.bfloat16) and _autocast_dtype(value.device.type) is not None:
            value = value.float()
        else:
            raise TypeError(f"Expected `{name}` to be float32 or float64, got {value.dtype}.")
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
