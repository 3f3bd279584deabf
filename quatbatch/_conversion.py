"""Conversions: axis-angle, rotation matrices, ZXZ Euler angles, and component orders.

Convention: quaternions ``(..., 4)`` scalar first ``(w, x, y, z)``; matrices ``(..., 3, 3)``
acting on column vectors; angles in radians.
"""

from __future__ import annotations

import torch

from . import _checks
from ._autograd import call


def from_axis_angle(axis: torch.Tensor, angle) -> torch.Tensor:
    """The note's ``r = cos(t/2) + sin(t/2) (l i + m j + n k)`` with ``(l, m, n) = axis/|axis|``.

    Args:
        axis: ``(..., 3)`` float tensor of any nonzero length (the note's direction cosines
            after normalising).
        angle: ``(...)`` float tensor or a Python number, radians; batch shapes broadcast.

    Returns:
        ``(..., 4)`` unit quaternion, scalar first ``(w, x, y, z)``. A zero angle gives the
        identity whatever the axis (a zero axis included); a zero axis with a nonzero angle
        gives NaN in that row.

    Raises:
        ValueError: a last dimension other than 3, or batch shapes that do not broadcast.
        TypeError: non-float dtypes, or mismatched dtypes or devices.
    """
    axis = _checks.tensor("axis", axis, (3,))
    angle = _checks.scalar_tensor("angle", angle, axis)
    _checks.same_dtype_device([("axis", axis), ("angle", angle)])
    _checks.broadcast([("axis", axis.shape[:-1]), ("angle", angle.shape)])
    return call("from_axis_angle", axis, angle)


def to_axis_angle(q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The axis and angle of the rotation of ``q/|q|``.

    ``angle = 2 atan2(|u|, |w|)`` lies in ``[0, pi]``; the unit axis has its sign chosen so that
    ``from_axis_angle(axis, angle)`` returns ``q/|q|`` or ``-q/|q|`` (the same rotation). The
    identity gives the axis ``(1, 0, 0)`` with angle 0.

    Args:
        q: ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``.

    Returns:
        ``(axis, angle)``: ``(..., 3)`` and ``(...)`` tensors; NaN in rows where ``q`` is zero.
    """
    return call("to_axis_angle", _checks.tensor("q", q, (4,)))


def to_matrix(q: torch.Tensor, *, assume_unit: bool = False) -> torch.Tensor:
    """The note's rotation matrix of ``q``, acting on column vectors.

    With ``q = (w, x, y, z)`` and ``n = w^2 + x^2 + y^2 + z^2``, the note's first form over ``n``::

        R = [[w2+x2-y2-z2, 2(xy-wz),    2(xz+wy)   ],
             [2(xy+wz),    w2-x2+y2-z2, 2(yz-wx)   ],
             [2(xz-wy),    2(yz+wx),    w2-x2-y2+z2]] / n

    (the rotation of ``q/|q|``); ``assume_unit=True`` gives the note's second form, with
    ``1 - 2y^2 - 2z^2`` on the diagonal, which is a rotation only when ``|q| = 1``.

    Args:
        q: ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``.
        assume_unit: use the unit-only form.

    Returns:
        ``(..., 3, 3)`` tensor; NaN in rows where ``q`` is zero (unless ``assume_unit``).
    """
    q = _checks.tensor("q", q, (4,))
    return call("to_matrix_unit" if _checks.flag("assume_unit", assume_unit) else "to_matrix", q)


def from_matrix(matrix: torch.Tensor) -> torch.Tensor:
    """The unit quaternion of a rotation matrix, with ``w >= 0``, accurate at every angle
    (Shepperd's method: the largest of ``4w^2, 4x^2, 4y^2, 4z^2`` picks the formula).

    Args:
        matrix: ``(..., 3, 3)`` float tensor, a rotation matrix acting on column vectors
            (other matrices give the quaternion of a nearby rotation, not an error).

    Returns:
        ``(..., 4)`` tensor, scalar first ``(w, x, y, z)``.
    """
    return call("from_matrix", _checks.tensor("matrix", matrix, (3, 3)))


def from_euler_zxz(phi, theta, psi) -> torch.Tensor:
    """The note's Euler formula: ``phi`` about Z, then ``theta`` about X, then ``psi`` about Z,
    all about the fixed axes (SciPy's extrinsic ``"zxz"`` with the angles in that order)::

        r = cos(t/2) cos(p/2 + s/2) + sin(t/2) cos(p/2 - s/2) i
            + sin(t/2) sin(s/2 - p/2) j + cos(t/2) sin(p/2 + s/2) k

    Args:
        phi: ``(...)`` float tensor or number, radians, the first rotation about Z.
        theta: ``(...)`` float tensor or number, radians, about X.
        psi: ``(...)`` float tensor or number, radians, the last rotation about Z. At least one
            of the three is a tensor; batch shapes broadcast.

    Returns:
        ``(..., 4)`` unit quaternion, scalar first ``(w, x, y, z)``.
    """
    like = next((a for a in (phi, theta, psi) if isinstance(a, torch.Tensor)), None)
    if like is None:
        raise TypeError("Expected at least one of `phi`, `theta`, `psi` to be a torch.Tensor, got only numbers.")
    like = _checks.tensor("phi" if like is phi else "theta" if like is theta else "psi", like, ())
    angles = [(n, _checks.scalar_tensor(n, a, like)) for n, a in (("phi", phi), ("theta", theta), ("psi", psi))]
    _checks.same_dtype_device(angles)
    _checks.broadcast([(n, a.shape) for n, a in angles])
    return call("from_euler_zxz", *(a for _, a in angles))


def to_euler_zxz(q: torch.Tensor) -> torch.Tensor:
    """ZXZ Euler angles ``(phi, theta, psi)`` that :func:`from_euler_zxz` maps back to the rotation
    of ``q/|q|``: ``theta`` in ``[0, pi]``, ``phi`` and ``psi`` in ``(-pi, pi]``. At gimbal lock
    (``theta`` 0 or ``pi``) only ``phi + psi`` (or ``psi - phi``) is determined; the other half is
    set to 0, and the round trip is still exact.

    Args:
        q: ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``.

    Returns:
        ``(..., 3)`` tensor of ``(phi, theta, psi)``; NaN in rows where ``q`` is zero.
    """
    return call("to_euler_zxz", _checks.tensor("q", q, (4,)))


def wxyz_to_xyzw(q: torch.Tensor) -> torch.Tensor:
    """Reorder scalar-first ``(w, x, y, z)`` to scalar-last ``(x, y, z, w)`` (Warp, SciPy, roma).

    Args:
        q: ``(..., 4)`` float tensor, scalar first.

    Returns:
        ``(..., 4)`` new tensor, scalar last.
    """
    return _checks.tensor("q", q, (4,))[..., [1, 2, 3, 0]]


def xyzw_to_wxyz(q: torch.Tensor) -> torch.Tensor:
    """Reorder scalar-last ``(x, y, z, w)`` to scalar-first ``(w, x, y, z)``.

    Args:
        q: ``(..., 4)`` float tensor, scalar last.

    Returns:
        ``(..., 4)`` new tensor, scalar first.
    """
    return _checks.tensor("q", q, (4,))[..., [3, 0, 1, 2]]
