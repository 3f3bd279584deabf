"""Conversions: axis-angle, rotation vectors, rotation matrices, the 6D representation, ZXZ Euler
angles (every other sequence: ``_euler``), and component orders.

Convention: quaternions ``(..., 4)`` scalar first ``(w, x, y, z)``; matrices ``(..., 3, 3)``
acting on column vectors; angles in radians.
"""

from __future__ import annotations

from quatbatch.kernels import conversion, quaternion, rotation
from quatbatch.kernels.types import MAT33, QUAT, SCALAR, VEC3, VEC6

from ._op import Op, declare
from ._public import flag, public

TO_MATRIX = declare(Op("to_matrix", (("q", QUAT),), (MAT33,), rotation.quat_to_matrix, rotation.quat_to_matrix_vjp))


TO_MATRIX_UNIT = declare(
    Op(
        "to_matrix_unit",
        (("q", QUAT),),
        (MAT33,),
        rotation.quat_to_matrix_unit,
        rotation.quat_to_matrix_unit_vjp,
        function="to_matrix",
    )
)


FROM_MATRIX = declare(
    Op("from_matrix", (("matrix", MAT33),), (QUAT,), conversion.from_matrix, conversion.from_matrix_vjp)
)


# Shepperd's method alone, for matrices known to be rotations: differentiated by Warp's adjoint, the
# derivative of what it computes (off SO(3) that is not the polar factor's derivative)
FROM_MATRIX_VALID = declare(
    Op("from_matrix_valid", (("matrix", MAT33),), (QUAT,), conversion.quaternion_of_rotation, function="from_matrix")
)


FROM_AXIS_ANGLE = declare(
    Op("from_axis_angle", (("axis", VEC3), ("angle", SCALAR)), (QUAT,), conversion.from_axis_angle)
)


TO_AXIS_ANGLE = declare(Op("to_axis_angle", (("q", QUAT),), (VEC3, SCALAR), conversion.to_axis_angle))


FROM_EULER_ZXZ = declare(
    Op(
        "from_euler_zxz",
        (("phi", SCALAR), ("theta", SCALAR), ("psi", SCALAR)),
        (QUAT,),
        conversion.from_euler_zxz,
    )
)


TO_EULER_ZXZ = declare(Op("to_euler_zxz", (("q", QUAT),), (VEC3,), conversion.to_euler_zxz))


FROM_ROTVEC = declare(Op("from_rotvec", (("rotvec", VEC3),), (QUAT,), conversion.from_rotvec))


TO_ROTVEC = declare(Op("to_rotvec", (("q", QUAT),), (VEC3,), conversion.to_rotvec))


MATRIX_FROM_6D = declare(
    Op("matrix_from_6d", (("x", VEC6),), (MAT33,), conversion.matrix_from_6d, conversion.matrix_from_6d_vjp)
)


MATRIX_TO_6D = declare(
    Op("matrix_to_6d", (("matrix", MAT33),), (VEC6,), conversion.matrix_to_6d, conversion.matrix_to_6d_vjp)
)


WXYZ_TO_XYZW = declare(
    Op("wxyz_to_xyzw", (("q", QUAT),), (QUAT,), quaternion.wxyz_to_xyzw, quaternion.wxyz_to_xyzw_vjp, half=True)
)


XYZW_TO_WXYZ = declare(
    Op("xyzw_to_wxyz", (("q", QUAT),), (QUAT,), quaternion.xyzw_to_wxyz, quaternion.xyzw_to_wxyz_vjp, half=True)
)


@public
def from_axis_angle(front, axis, angle, *, out=None):
    """The note's ``r = cos(t/2) + sin(t/2) (l i + m j + n k)`` with ``(l, m, n) = axis/||axis||``.

    Args:
        axis: ``(..., 3)`` float {array} of any nonzero length (the note's direction cosines
            after normalising).
        angle: ``(...)`` float {array} or a Python number, radians; batch shapes broadcast.
        out: a contiguous ``(..., 4)`` {array} to write into.

    Returns:
        ``(..., 4)`` unit quaternion, scalar first ``(w, x, y, z)``. A zero angle gives the
        identity whatever the axis (a zero axis included); a zero axis with a nonzero angle
        gives NaN in that row.

    Raises:
        ValueError: a last dimension other than 3, or batch shapes that do not broadcast.
        TypeError: non-float dtypes, or mismatched dtypes or devices.
    """
    axis = front.array("axis", axis)
    return front.run(FROM_AXIS_ANGLE, (axis, front.number("angle", angle, axis)), out)


@public
def to_axis_angle(front, q, *, out=None):
    """The axis and angle of the rotation of ``q/||q||``.

    ``angle = 2 atan2(||u||, |w|)`` lies in ``[0, pi]``; the unit axis has its sign chosen so
    that ``from_axis_angle(axis, angle)`` returns ``q/||q||`` or ``-q/||q||`` (the same
    rotation). The identity gives the axis ``(1, 0, 0)`` with angle 0.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        out: a pair of contiguous {array}s, ``(..., 3)`` and ``(...)``, to write into.

    Returns:
        ``(axis, angle)``: ``(..., 3)`` and ``(...)`` {array}s; NaN in rows where ``q`` is zero.
    """
    return front.run(TO_AXIS_ANGLE, (q,), out)


@public
def from_rotvec(front, rotvec, *, out=None):
    """The rotation of a rotation vector (axis times angle, radians), as SciPy's
    ``Rotation.from_rotvec``: the exponential map ``(cos(t/2), sin(t/2) v/t)`` with ``t = ||v||``.

    Exact near zero (below ``t = 0.01`` both factors are their Taylor series in ``t^2``, so the
    value and the gradient at ``v = 0`` are exact: the identity, with ``dq/dv = I/2``) and at every
    larger angle; any length is accepted (beyond ``t = pi`` the scalar part is negative, as
    SciPy's).

    Args:
        rotvec: ``(..., 3)`` float {array}, the rotation axis times the angle in radians.
        out: a contiguous ``(..., 4)`` {array} to write into.

    Returns:
        ``(..., 4)`` unit quaternion {array}, scalar first ``(w, x, y, z)``.

    Raises:
        ValueError: a last dimension other than 3.
        TypeError: a non-float dtype.
    """
    return front.run(FROM_ROTVEC, (rotvec,), out)


@public
def to_rotvec(front, q, *, out=None):
    """The rotation vector (axis times angle) of the rotation of ``q/||q||``, as SciPy's
    ``Rotation.as_rotvec``: the logarithm map, angle in ``[0, pi]``.

    ``q`` is first made canonical (``w > 0``, or ``w = 0`` and the first nonzero of ``x, y, z``
    positive, SciPy's rule, which also fixes the sign at exactly ``pi``); then
    ``v = 2 atan2(||u||, w) u/||u||`` for ``q = (w, u)``, with the factor's series in
    ``||u||^2/w^2`` near the identity. Exact at every angle: near zero, at ``1e-8``, and near ``pi``
    (atan2, not acos). ``from_rotvec(to_rotvec(q))`` is ``+-q/||q||``.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``; any nonzero length.
        out: a contiguous ``(..., 3)`` {array} to write into.

    Returns:
        ``(..., 3)`` {array}; NaN in rows where ``q`` is zero.

    Raises:
        ValueError: a last dimension other than 4.
        TypeError: a non-float dtype.
    """
    return front.run(TO_ROTVEC, (q,), out)


@public
def matrix_from_6d(front, x, *, out=None):
    """The rotation matrix of a 6D rotation representation (Zhou et al., "On the Continuity of
    Rotation Representations in Neural Networks", CVPR 2019), in pytorch3d's row layout
    (``rotation_6d_to_matrix``): Gram-Schmidt on ``a1 = x[..., :3]`` and ``a2 = x[..., 3:]``::

        b1 = a1/||a1||,  b2 = normalise(a2 - (b1.a2) b1),  b3 = b1 x b2,  R = rows (b1, b2, b3)

    The map is continuous and onto the rotations, which makes it a good output for a network.

    Args:
        x: ``(..., 6)`` float {array}: two 3-vectors, any lengths, not parallel.
        out: a contiguous ``(..., 3, 3)`` {array} to write into.

    Returns:
        ``(..., 3, 3)`` rotation matrix {array} (acting on column vectors); NaN in rows where
        ``a1`` is zero or ``a2 - (b1.a2) b1`` is (``a2`` zero, or a multiple of ``a1`` exactly;
        pytorch3d clamps those to a finite matrix that is not a rotation). As ``a2`` nears the
        direction of ``a1`` the matrix becomes ill-conditioned, in pytorch3d's formula too.

    Raises:
        ValueError: a last dimension other than 6.
        TypeError: a non-float dtype.
    """
    return front.run(MATRIX_FROM_6D, (x,), out)


@public
def matrix_to_6d(front, matrix, *, out=None):
    """The 6D representation of a rotation matrix: its first two rows, flattened (pytorch3d's
    ``matrix_to_rotation_6d``), so ``matrix_from_6d(matrix_to_6d(R)) == R`` for a rotation ``R``.

    Args:
        matrix: ``(..., 3, 3)`` float {array}.
        out: a contiguous ``(..., 6)`` {array} to write into.

    Returns:
        ``(..., 6)`` {array} ``(R00, R01, R02, R10, R11, R12)``.

    Raises:
        ValueError: trailing dimensions other than (3, 3).
        TypeError: a non-float dtype.
    """
    return front.run(MATRIX_TO_6D, (matrix,), out)


@public
def to_matrix(front, q, *, assume_unit=False, out=None):
    """The note's rotation matrix of ``q``, acting on column vectors.

    With ``q = (w, x, y, z)`` and ``n = w^2 + x^2 + y^2 + z^2``, the note's first form over ``n``::

        R = [[w2+x2-y2-z2, 2(xy-wz),    2(xz+wy)   ],
             [2(xy+wz),    w2-x2+y2-z2, 2(yz-wx)   ],
             [2(xz-wy),    2(yz+wx),    w2-x2-y2+z2]] / n

    (the rotation of ``q/||q||``); ``assume_unit=True`` gives the note's second form, with
    ``1 - 2y^2 - 2z^2`` on the diagonal, which is a rotation only when ``||q|| = 1``.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        assume_unit: use the unit-only form.
        out: a contiguous ``(..., 3, 3)`` {array} to write into.

    Returns:
        ``(..., 3, 3)`` {array}; NaN in rows where ``q`` is zero (unless ``assume_unit``).

    Example:
        >>> to_matrix({new}([0., 0, 0, 1]))  # a half turn about z
        {array}([[-1.,  0.,  0.],
               [ 0., -1.,  0.],
               [ 0.,  0.,  1.]])
    """
    return front.run(TO_MATRIX_UNIT if flag("assume_unit", assume_unit) else TO_MATRIX, (q,), out)


@public
def from_matrix(front, matrix, *, assume_valid=False, out=None):
    """The unit quaternion (``w >= 0``) of the rotation nearest ``matrix``: its polar factor,
    as SciPy's ``Rotation.from_matrix`` takes it, so a scaled or slightly skewed rotation matrix
    gives its rotation exactly (``from_matrix(2 * R)`` is ``R``'s quaternion).

    The polar factor comes from Higham's Newton iteration (six steps, no branch: to rounding for
    any matrix not near rank one, where the nearest rotation is ill-conditioned), its quaternion
    from Shepperd's method (robust at every angle). The iteration is most of the cost:
    ``assume_valid=True`` (SciPy's keyword) skips it for matrices that are rotations already.

    Args:
        matrix: ``(..., 3, 3)`` float {array} acting on column vectors.
        assume_valid: promise that every matrix is a rotation (orthonormal, determinant 1, to
            rounding), as SciPy's ``assume_valid``: Shepperd's method alone, without the
            polar iteration: 3.6 times as fast on the CPU (4.6 against 16.8 ns a matrix at 4e6
            float32 into ``out=`` in the committed report).
            Nothing is checked: any other finite matrix gives a finite, meaningless quaternion.
        out: a contiguous ``(..., 4)`` {array} to write into.

    Returns:
        ``(..., 4)`` {array}, scalar first ``(w, x, y, z)``; NaN in the rows whose determinant is
        not positive (a reflection or a singular matrix has no nearest proper rotation here;
        ``assume_valid=True`` skips that test too).

    Example:
        >>> from_matrix(2 * to_matrix({new}([0., 0, 0, 1])))  # the scale does not matter
        {array}([0., 0., 0., 1.])
        >>> from_matrix(to_matrix({new}([0., 0, 0, 1])), assume_valid=True)
        {array}([0., 0., 0., 1.])
    """
    return front.run(FROM_MATRIX_VALID if flag("assume_valid", assume_valid) else FROM_MATRIX, (matrix,), out)


@public
def from_euler_zxz(front, phi, theta, psi, *, out=None):
    """The note's Euler formula: ``phi`` about Z, then ``theta`` about X, then ``psi`` about Z,
    all about the fixed axes (SciPy's extrinsic ``"zxz"`` with the angles in that order; the same
    rotation as ``from_euler(stack([phi, theta, psi], -1), "zxz")``)::

        r = cos(t/2) cos(p/2 + s/2) + sin(t/2) cos(p/2 - s/2) i
            + sin(t/2) sin(s/2 - p/2) j + cos(t/2) sin(p/2 + s/2) k

    Args:
        phi: ``(...)`` float {array} or number, radians, the first rotation about Z.
        theta: ``(...)`` float {array} or number, radians, about X.
        psi: ``(...)`` float {array} or number, radians, the last rotation about Z. At least one
            of the three is an {array}; batch shapes broadcast.
        out: a contiguous ``(..., 4)`` {array} to write into.

    Returns:
        ``(..., 4)`` unit quaternion, scalar first ``(w, x, y, z)``.
    """
    if front.is_array(phi) and front.is_array(theta) and front.is_array(psi):  # the common call
        return front.run(FROM_EULER_ZXZ, (phi, theta, psi), out)
    angles = {"phi": phi, "theta": theta, "psi": psi}
    name = next((n for n, a in angles.items() if front.is_array(a)), None)
    if name is None:
        raise TypeError(f"Expected at least one of `phi`, `theta`, `psi` to be {front.an_array}, got only numbers.")
    like = front.array(name, angles[name])
    return front.run(FROM_EULER_ZXZ, tuple(front.number(n, a, like) for n, a in angles.items()), out)


@public
def to_euler_zxz(front, q, *, out=None):
    """ZXZ Euler angles ``(phi, theta, psi)`` that :func:`from_euler_zxz` maps back to the rotation
    of ``q/||q||``: ``theta`` in ``[0, pi]``, ``phi`` and ``psi`` in ``(-pi, pi]``. At gimbal lock
    (``theta`` 0 or ``pi``) only ``phi + psi`` (or ``psi - phi``) is determined; the other half is
    set to 0, and the round trip is still exact.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        out: a contiguous ``(..., 3)`` {array} to write into.

    Returns:
        ``(..., 3)`` {array} of ``(phi, theta, psi)``; NaN in rows where ``q`` is zero.
    """
    return front.run(TO_EULER_ZXZ, (q,), out)


@public
def wxyz_to_xyzw(front, q, *, out=None):
    """Reorder scalar-first ``(w, x, y, z)`` to scalar-last ``(x, y, z, w)`` (Warp, SciPy's
    default, roma).

    Args:
        q: ``(..., 4)`` {array}, scalar first.
        out: a contiguous {array} to write into.

    Returns:
        ``(..., 4)`` new {array}, scalar last.
    """
    return front.run(WXYZ_TO_XYZW, (q,), out)


@public
def xyzw_to_wxyz(front, q, *, out=None):
    """Reorder scalar-last ``(x, y, z, w)`` to scalar-first ``(w, x, y, z)``.

    Args:
        q: ``(..., 4)`` {array}, scalar last.
        out: a contiguous {array} to write into.

    Returns:
        ``(..., 4)`` new {array}, scalar first.
    """
    return front.run(XYZW_TO_WXYZ, (q,), out)
