"""Uniform random rotations on the torch front, for tests, benchmarks and users."""

from __future__ import annotations

import torch

from . import _torch
from ._algebra import UNIFORM_ROTATION
from ._public import batch_shape


def random(
    shape=(),
    *,
    dtype: torch.dtype = torch.float32,
    device=None,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Uniformly distributed random unit quaternions (Shoemake's method).

    With ``u0, u1, u2`` uniform on [0, 1): ``(sqrt(u0) cos(2 pi u2), sqrt(1-u0) sin(2 pi u1),
    sqrt(1-u0) cos(2 pi u1), sqrt(u0) sin(2 pi u2))``, uniform on the unit 3-sphere.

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

    Example:
        >>> q = random((2, 3), generator=torch.Generator().manual_seed(0))
        >>> q.shape, bool(torch.allclose(norm(q), torch.ones(2, 3)))
        (torch.Size([2, 3, 4]), True)
    """
    shape = batch_shape(shape)
    if dtype not in (torch.float32, torch.float64):
        raise TypeError(f"Expected `dtype` to be float32 or float64, got {dtype}.")
    u = torch.rand(shape + (3,), dtype=dtype, device=device, generator=generator)
    return _torch.direct(UNIFORM_ROTATION, [u])[0]
