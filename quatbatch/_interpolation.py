"""Interpolation: slerp and nlerp between rotations, and between poses.

Convention: quaternions ``(..., 4)`` scalar first ``(w, x, y, z)``, any nonzero length standing
for the rotation of ``q/||q||``; translations ``(..., 3)``; the interpolation parameter ``s`` a
``(...)`` array or a number, broadcasting against the rest (one ``s`` per frame, or many ``s``
for one pair). Both interpolants take the shorter arc (``q1 -> -q1`` when ``q0.q1 < 0``).
"""

from __future__ import annotations

from quatbatch.kernels import interpolation
from quatbatch.kernels.types import QUAT, SCALAR, VEC3

from ._op import Op, declare
from ._public import public

SLERP = declare(
    Op(
        "slerp",
        (("q0", QUAT), ("q1", QUAT), ("s", SCALAR)),
        (QUAT,),
        interpolation.slerp,
        interpolation.slerp_vjp,
    )
)


NLERP = declare(
    Op(
        "nlerp",
        (("q0", QUAT), ("q1", QUAT), ("s", SCALAR)),
        (QUAT,),
        interpolation.nlerp,
        interpolation.nlerp_vjp,
    )
)


INTERPOLATE_POSES = declare(
    Op(
        "interpolate_poses",
        (("q0", QUAT), ("t0", VEC3), ("q1", QUAT), ("t1", VEC3), ("s", SCALAR)),
        (QUAT, VEC3),
        interpolation.interpolate_poses,
        interpolation.interpolate_poses_vjp,
    )
)


def _parameter(front, s, like):
    return front.number("s", s, front.array("q0", like))


@public
def slerp(front, q0, q1, s, *, out=None):
    """Spherical linear interpolation: the rotation a fraction ``s`` of the way from ``q0`` to
    ``q1`` along the shorter great arc, at constant angular speed.

    With ``u0 = q0/||q0||``, ``u1 = +-q1/||q1||`` (the sign making ``u0.u1 >= 0``) and ``theta``
    the angle between them::

        slerp(q0, q1, s) = (sin((1 - s) theta) u0 + sin(s theta) u1) / sin(theta)

    so ``s = 0`` gives ``u0`` and ``s = 1`` gives ``u1`` (``q1/||q1||`` or its negative: the same
    rotation); ``s`` outside ``[0, 1]`` extrapolates along the same arc. The weights are computed
    as ratios of ``sin(x)/x``, so nearly equal inputs (``theta -> 0``, also ``q0 = -q1``) tend to
    the normalised lerp smoothly: no NaN in the value or the gradient. SciPy's
    ``Slerp([0, 1], Rotation.concatenate([r0, r1]))(s)`` gives the same rotation for ``s`` in
    ``[0, 1]``.

    Args:
        q0: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``; any nonzero length.
        q1: ``(..., 4)`` float {array}, scalar first; batch shapes broadcast.
        s: ``(...)`` float {array} or a number: the fraction of the way, broadcasting against the
            quaternions' batch (one per frame, or many for one pair).
        out: a contiguous ``(..., 4)`` {array} to write into.

    Returns:
        ``(..., 4)`` unit quaternion {array} of the broadcast batch; NaN in rows where ``q0`` or
        ``q1`` is zero.

    Raises:
        ValueError: wrong last dimensions, or batch shapes that do not broadcast.
        TypeError: non-float dtypes, or mismatched dtypes or devices.

    Example:
        >>> q0 = {new}([1.0, 0, 0, 0])
        >>> q1 = {new}([0.0, 0, 0, 1])  # a half turn about z
        >>> (slerp(q0, q1, 0.5) * 2**0.5).round()  # halfway: a quarter turn, (1, 0, 0, 1)/sqrt(2)
        {array}([1., 0., 0., 1.])
    """
    return front.run(SLERP, (q0, q1, _parameter(front, s, q0)), out)


@public
def nlerp(front, q0, q1, s, *, out=None):
    """Normalised linear interpolation along the shorter arc: ``((1 - s) u0 + s u1) / ||...||``
    with ``u0 = q0/||q0||`` and ``u1 = +-q1/||q1||`` (``u0.u1 >= 0``).

    It follows the same path as :func:`slerp` with the same end points, but not at constant
    angular speed (its angle differs from ``s theta`` by ``O(theta^3)``, zero at ``s = 0, 1/2, 1``);
    it needs no trigonometry.

    Args:
        q0: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``; any nonzero length.
        q1: ``(..., 4)`` float {array}, scalar first; batch shapes broadcast.
        s: ``(...)`` float {array} or a number, broadcasting against the quaternions' batch.
        out: a contiguous ``(..., 4)`` {array} to write into.

    Returns:
        ``(..., 4)`` unit quaternion {array}; NaN in rows where ``q0`` or ``q1`` is zero.

    Raises:
        ValueError, TypeError: as :func:`slerp`.
    """
    return front.run(NLERP, (q0, q1, _parameter(front, s, q0)), out)


@public
def interpolate_poses(front, q0, t0, q1, t1, s, *, out=None):
    """The pose a fraction ``s`` of the way from ``(q0, t0)`` to ``(q1, t1)``: :func:`slerp` for
    the rotation, ``(1 - s) t0 + s t1`` for the translation, each interpolated independently
    (not the screw motion between the poses).

    Args:
        q0: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``: the first pose's rotation.
        t0: ``(..., 3)`` float {array}: its translation.
        q1: ``(..., 4)`` float {array}: the second pose's rotation.
        t1: ``(..., 3)`` float {array}: its translation.
        s: ``(...)`` float {array} or a number; all five batch shapes broadcast.
        out: a pair of contiguous {array}s, ``(..., 4)`` and ``(..., 3)``, to write into.

    Returns:
        ``(q, t)``: ``(..., 4)`` unit quaternion and ``(..., 3)`` translation {array}s; exactly
        ``t0`` at ``s = 0`` and ``t1`` at ``s = 1``.

    Raises:
        ValueError, TypeError: as :func:`slerp`.
    """
    return front.run(INTERPOLATE_POSES, (q0, t0, q1, t1, _parameter(front, s, q0)), out)
