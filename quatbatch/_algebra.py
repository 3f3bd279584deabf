"""Quaternion algebra: the note's product, conjugate, norms and inverse, batched.

Convention (here and in every Args line): a quaternion is a ``(..., 4)`` float tensor, scalar
first, ``(w, x, y, z) = w + i x + j y + k z``, Hamilton's ``i^2 = j^2 = k^2 = ijk = -1``.
"""

from __future__ import annotations

import torch

from . import _checks
from ._autograd import call


def _quat(name: str, q) -> torch.Tensor:
    return _checks.tensor(name, q, (4,))


def multiply(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``p q``: rotating by the result rotates by ``q`` first, then by ``p``.

    Formula (the note): ``pq = (p0 q0 - pv.qv) + (p0 qv + q0 pv + pv x qv)``.

    Args:
        p: ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``.
        q: ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``; batch shapes broadcast.

    Returns:
        ``(..., 4)`` tensor of the broadcast batch shape.

    Raises:
        ValueError: a last dimension other than 4, or batch shapes that do not broadcast.
        TypeError: a non-float dtype, or ``p`` and ``q`` of different dtypes or devices.

    Example:
        >>> i, j = torch.tensor([0., 1, 0, 0]), torch.tensor([0., 0, 1, 0])
        >>> multiply(i, j)  # i j = k
        tensor([0., 0., 0., 1.])
    """
    p, q = _quat("p", p), _quat("q", q)
    _checks.same_dtype_device([("p", p), ("q", q)])
    _checks.broadcast([("p", p.shape[:-1]), ("q", q.shape[:-1])])
    return call("multiply", p, q)


def conjugate(q: torch.Tensor) -> torch.Tensor:
    """The conjugate ``q* = w - (x, y, z)``.

    Args:
        q: ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``.

    Returns:
        ``(..., 4)`` tensor.
    """
    return call("conjugate", _quat("q", q))


def norm_squared(q: torch.Tensor) -> torch.Tensor:
    """The note's squared norm ``|q| = w^2 + x^2 + y^2 + z^2``.

    Args:
        q: ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``.

    Returns:
        ``(...)`` tensor (the last dimension reduced).
    """
    return call("norm_squared", _quat("q", q))


def norm(q: torch.Tensor) -> torch.Tensor:
    """The Euclidean length ``sqrt(w^2 + x^2 + y^2 + z^2)`` (gradient 0 at q = 0).

    Args:
        q: ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``.

    Returns:
        ``(...)`` tensor.
    """
    return call("norm", _quat("q", q))


def inverse(q: torch.Tensor) -> torch.Tensor:
    """The inverse ``q^-1 = q* / |q|`` (conjugate over squared norm), so ``q q^-1 = 1``.

    Args:
        q: ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``.

    Returns:
        ``(..., 4)`` tensor; NaN in the rows where ``q`` is zero.
    """
    return call("inverse", _quat("q", q))


def normalize(q: torch.Tensor) -> torch.Tensor:
    """The unit quaternion ``q / sqrt(|q|)``.

    Args:
        q: ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``.

    Returns:
        ``(..., 4)`` tensor; NaN in the rows where ``q`` is zero.
    """
    return call("normalize", _quat("q", q))
