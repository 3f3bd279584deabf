"""Uniform random rotations, for tests, benchmarks and users."""

from __future__ import annotations

import torch

from ._public import batch_shape


def random(
    shape=(),
    *,
    dtype: torch.dtype = torch.float32,
    device=None,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Uniformly distributed random unit quaternions (Shoemake's method).

    With ``u1, u2, u3`` uniform on [0, 1): ``(sqrt(u1) cos(2 pi u3), sqrt(1-u1) sin(2 pi u2),
    sqrt(1-u1) cos(2 pi u2), sqrt(u1) sin(2 pi u3))``, uniform on the unit 3-sphere.

    Args:
        shape: batch shape (an int or a tuple of ints); the result is ``shape + (4,)``.
        dtype: ``torch.float32`` or ``torch.float64``.
        device: the device (default: torch's default device).
        generator: a ``torch.Generator`` for reproducible draws.

    Returns:
        ``(*shape, 4)`` tensor, scalar first ``(w, x, y, z)``.

    Raises:
        TypeError: a shape that is not ints (``True`` included), or another dtype.
        ValueError: a negative size.
    """
    shape = batch_shape(shape)
    if dtype not in (torch.float32, torch.float64):
        raise TypeError(f"Expected `dtype` to be float32 or float64, got {dtype}.")
    u = torch.rand(shape + (3,), dtype=dtype, device=device, generator=generator)
    a, b = torch.sqrt(1 - u[..., 0]), torch.sqrt(u[..., 0])
    t2, t3 = 2 * torch.pi * u[..., 1], 2 * torch.pi * u[..., 2]
    return torch.stack([b * torch.cos(t3), a * torch.sin(t2), a * torch.cos(t2), b * torch.sin(t3)], dim=-1)
