"""Rigid transforms (poses): points moved by ``(q, t)``, composition and inverse, and the pose as a
homogeneous 4x4 matrix, a dual quaternion, or Warp's ``wp.transform``.

Convention (DESIGN.md, "Rigid transforms (poses)"): a pose is a quaternion ``q`` ``(..., 4)``,
scalar first ``(w, x, y, z)``, and a translation ``t`` ``(..., 3)``; it maps a point ``x`` to
``R(q) x + t`` (first rotate, then translate; active, column vectors). Any nonzero ``q`` stands for
the rotation of ``q/||q||``; ``t`` is taken as it stands.

Value checks: a 4x4 matrix's last row and a dual quaternion's real part are values, not shapes.
``pose_from_matrix``, ``apply_homogeneous``, ``from_dual_quaternion`` and
``dual_quaternion_transform`` check them before computing anything, in eager calls:
``front.reject_rows`` runs a per-row flag op (``HOMOGENEOUS_ROW_FLAGS``, ``ZERO_REAL_PART_FLAGS``:
one more read of the operand at kernel speed) and raises a ValueError naming the first bad row; on
CUDA it reads one number back, a synchronisation. Under ``torch.compile`` and ``torch.func``
transforms the values cannot be read without a graph break, so the check is skipped there and the
kernels write NaN into those rows instead. The other pose functions never look at values (no extra
read, no synchronisation): a zero quaternion gives NaN rows, as everywhere.
"""

from __future__ import annotations

from quatbatch.kernels import pose, rotation
from quatbatch.kernels.types import MAT44, QUAT, SCALAR, VEC3, VEC7, VEC8

from ._op import Op, declare
from ._public import flag, public
from ._rotation import DEFAULT_METHOD, _method

_POSE = (("q", QUAT), ("t", VEC3))


def _transform_ops() -> dict[tuple[str, bool, bool], Op]:
    ops = {}
    for (method, unit), (apply, grad) in rotation.FORMS.items():
        for inverse in (False, True):
            forward, vjp = pose.point_transform(apply, grad, inverse)
            function = "transform_inverse" if inverse else "transform"
            name = f"{function}_{method}{'_unit' if unit else ''}"
            ops[method, unit, inverse] = declare(
                Op(name, _POSE + (("points", VEC3),), (VEC3,), forward, vjp, True, function)
            )
    return ops


#: (method, assume_unit, inverse) -> op
TRANSFORM = _transform_ops()

COMPOSE_POSES = declare(
    Op(
        "compose_poses",
        (("q1", QUAT), ("t1", VEC3), ("q2", QUAT), ("t2", VEC3)),
        (QUAT, VEC3),
        pose.compose_poses,
        pose.compose_poses_vjp,
    )
)

INVERT_POSE = declare(Op("invert_pose", _POSE, (QUAT, VEC3), pose.invert_pose, pose.invert_pose_vjp))

POSE_TO_MATRIX = declare(Op("pose_to_matrix", _POSE, (MAT44,), pose.pose_to_matrix, pose.pose_to_matrix_vjp))

POSE_FROM_MATRIX = declare(
    Op("pose_from_matrix", (("matrix", MAT44),), (QUAT, VEC3), pose.pose_from_matrix, pose.pose_from_matrix_vjp)
)

APPLY_HOMOGENEOUS = declare(
    Op(
        "apply_homogeneous",
        (("matrix", MAT44), ("points", VEC3)),
        (VEC3,),
        pose.apply_homogeneous,
        pose.apply_homogeneous_vjp,
    )
)

# the dual-quaternion conversions and product: Warp's adjoint (short, not on a per-point path)
TO_DUAL_QUATERNION = declare(Op("to_dual_quaternion", _POSE, (VEC8,), pose.to_dual_quaternion))

FROM_DUAL_QUATERNION = declare(Op("from_dual_quaternion", (("dq", VEC8),), (QUAT, VEC3), pose.from_dual_quaternion))

DUAL_QUATERNION_MULTIPLY = declare(
    Op("dual_quaternion_multiply", (("a", VEC8), ("b", VEC8)), (VEC8,), pose.dual_quaternion_multiply)
)

DUAL_QUATERNION_TRANSFORM = declare(
    Op(
        "dual_quaternion_transform",
        (("dq", VEC8), ("points", VEC3)),
        (VEC3,),
        pose.dual_quaternion_transform,
        pose.dual_quaternion_transform_vjp,
    )
)

FROM_WARP_TRANSFORM = declare(
    Op(
        "from_warp_transform",
        (("xform", VEC7),),
        (QUAT, VEC3),
        pose.from_warp_transform,
        pose.from_warp_transform_vjp,
    )
)

TO_WARP_TRANSFORM = declare(Op("to_warp_transform", _POSE, (VEC7,), pose.to_warp_transform, pose.to_warp_transform_vjp))


# the per-row flags of the value checks (1 = a bad row), run by front.reject_rows
HOMOGENEOUS_ROW_FLAGS = declare(
    Op("homogeneous_row_flags", (("matrix", MAT44),), (SCALAR,), pose.bad_homogeneous_row, function="pose_from_matrix")
)

ZERO_REAL_PART_FLAGS = declare(
    Op("zero_real_part_flags", (("dq", VEC8),), (SCALAR,), pose.zero_real_part, function="from_dual_quaternion")
)

_LAST_ROW = "the last row (0, 0, 0, 1) in every 4x4 matrix"
_REAL_PART = "a nonzero real part (its first 4 components) in every dual quaternion"


def _check_matrix(front, matrix) -> None:
    front.reject_rows("matrix", matrix, HOMOGENEOUS_ROW_FLAGS, _LAST_ROW, (3,))


def _check_dual_quaternion(front, dq) -> None:
    front.reject_rows("dq", dq, ZERO_REAL_PART_FLAGS, _REAL_PART)


def _transform_op(method, assume_unit, inverse: bool) -> Op:
    op = TRANSFORM.get((method, assume_unit, inverse)) if type(method) is str and type(assume_unit) is bool else None
    if op is None:  # the checks name the problem
        op = TRANSFORM[_method(method), flag("assume_unit", assume_unit), inverse]
    return op


@public
def transform(front, q, t, points, *, method=DEFAULT_METHOD, assume_unit=False, out=None):
    """Move points by poses: ``x' = R(q) x + t`` (first rotate, then translate; active, column
    vectors), i.e. ``(pose_to_matrix(q, t) @ [x, 1])[:3]``.

    The rotation is :func:`rotate`'s, in any of its three forms (``method``), identical on any
    nonzero ``q``. This is SciPy's ``RigidTransform.apply``, roma's ``Rigid.apply``, Isaac Lab's
    ``transform_points`` and Warp's ``wp.transform_point``, on column vectors (pytorch3d's
    ``Transform3d`` multiplies row vectors, ``x @ M``, with ``M`` the transpose of this matrix).

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``; any nonzero length.
        t: ``(..., 3)`` float {array}, the translation, taken as it stands.
        points: ``(..., 3)`` float {array}; the three batch shapes broadcast (one pose for N points
            is read once, not copied N times).
        method: ``"sandwich"``, ``"rodrigues"`` or ``"matrix"`` (see :func:`rotate`).
        assume_unit: the unit-only rotation shortcuts; wrong unless ``||q|| = 1``.
        out: a contiguous {array} of the result's shape and dtype to write into (``out=points``
            transforms in place). Not differentiable.

    Returns:
        ``broadcast(q, t, points batch shapes) + (3,)`` {array} (``out`` if given), in the inputs'
        dtype (float16 and bfloat16 storage is computed in float32); NaN in rows where ``q`` is
        zero.

    Raises:
        ValueError: wrong last dimensions, batch shapes that do not broadcast, an unknown method,
            an unusable ``out``.
        TypeError: non-float dtypes, or arguments of different dtypes or devices.

    Example:
        >>> q = {new}([0., 0, 0, 1])  # a half turn about z
        >>> transform(q, {new}([10., 0, 0]), {new}([1., 2, 3]))
        {array}([ 9., -2.,  3.])
    """
    return front.run(_transform_op(method, assume_unit, False), (q, t, points), out)


@public
def transform_inverse(front, q, t, points, *, method=DEFAULT_METHOD, assume_unit=False, out=None):
    """Undo :func:`transform`: ``x = R(q)^-1 (x' - t)`` (first un-translate, then un-rotate), so
    ``transform_inverse(q, t, transform(q, t, x)) == x``: points given in the world frame,
    expressed in the frame of the pose ``(q, t)`` (SciPy's ``apply(..., inverse=True)``).

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``; any nonzero length.
        t: ``(..., 3)`` float {array}, the translation.
        points: ``(..., 3)`` float {array}; batch shapes broadcast.
        method: ``"sandwich"``, ``"rodrigues"`` or ``"matrix"`` (see :func:`rotate`).
        assume_unit: the unit-only rotation shortcuts; wrong unless ``||q|| = 1``.
        out: as for :func:`transform`.

    Returns:
        ``(..., 3)`` {array} of the broadcast batch shape; NaN in rows where ``q`` is zero.

    Raises:
        ValueError, TypeError: as :func:`transform`.
    """
    return front.run(_transform_op(method, assume_unit, True), (q, t, points), out)


@public
def compose_poses(front, q1, t1, q2, t2, *, out=None):
    """The pose that applies pose 2 first, then pose 1: ``(q1 q2, R(q1) t2 + t1)``, so
    ``transform(*compose_poses(q1, t1, q2, t2), x) == transform(q1, t1, transform(q2, t2, x))``.
    The order of :func:`multiply` and of SciPy's ``RigidTransform`` product ``tf1 * tf2``.

    Args:
        q1: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``, pose 1's rotation.
        t1: ``(..., 3)`` float {array}, pose 1's translation.
        q2: ``(..., 4)`` float {array}, pose 2's rotation.
        t2: ``(..., 3)`` float {array}, pose 2's translation; the four batch shapes broadcast.
        out: a pair of contiguous {array}s, ``(..., 4)`` and ``(..., 3)``, to write into.

    Returns:
        ``(q, t)``: ``(..., 4)`` and ``(..., 3)`` {array}s. ``q = q1 q2`` is the plain Hamilton
        product (its norm is ``||q1|| ||q2||``; normalise now and then over long chains).
    """
    return front.run(COMPOSE_POSES, (q1, t1, q2, t2), out)


@public
def invert_pose(front, q, t, *, out=None):
    """The inverse pose ``(q^-1, -R(q^-1) t)``, with ``q^-1 = q*/||q||^2``: composing it with
    ``(q, t)`` either way gives the identity, and ``transform(*invert_pose(q, t), x) ==
    transform_inverse(q, t, x)`` (SciPy's ``RigidTransform.inv``).

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``; any nonzero length.
        t: ``(..., 3)`` float {array}; batch shapes broadcast.
        out: a pair of contiguous {array}s, ``(..., 4)`` and ``(..., 3)``, to write into.

    Returns:
        ``(q_inv, t_inv)``: ``(..., 4)`` and ``(..., 3)`` {array}s; NaN in rows where ``q`` is zero.
    """
    return front.run(INVERT_POSE, (q, t), out)


@public
def pose_to_matrix(front, q, t, *, out=None):
    """The homogeneous matrix ``[[R, t], [0, 0, 0, 1]]`` of the pose, acting on column vectors
    (``M @ [x, 1] == [transform(q, t, x), 1]``), with ``R = to_matrix(q)``, the rotation of
    ``q/||q||`` (SciPy's ``as_matrix``; pytorch3d's ``Transform3d.get_matrix()`` is its transpose).

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        t: ``(..., 3)`` float {array}; batch shapes broadcast.
        out: a contiguous ``(..., 4, 4)`` {array} to write into.

    Returns:
        ``(..., 4, 4)`` {array}; its rotation block is NaN in rows where ``q`` is zero.
    """
    return front.run(POSE_TO_MATRIX, (q, t), out)


@public
def pose_from_matrix(front, matrix, *, out=None):
    """The pose ``(q, t)`` of a homogeneous matrix ``[[B, t], [0, 0, 0, 1]]``: ``q`` is
    :func:`from_matrix` of the block ``B``, the unit quaternion (``w >= 0``) of the rotation
    nearest ``B`` (its polar factor, as SciPy's ``RigidTransform.from_matrix`` orthonormalises
    it), and ``t`` the last column.

    Args:
        matrix: ``(..., 4, 4)`` float {array} acting on column vectors, whose last rows are exactly
            ``(0, 0, 0, 1)``.
        out: a pair of contiguous {array}s, ``(..., 4)`` and ``(..., 3)``, to write into.

    Returns:
        ``(q, t)``: ``(..., 4)`` and ``(..., 3)`` {array}s; both NaN in rows whose block has a
        determinant that is not positive (no nearest proper rotation).

    Raises:
        ValueError: a shape other than ``(..., 4, 4)``, or a last row other than ``(0, 0, 0, 1)``
            (naming the first such row; not checked under ``torch.compile`` or ``torch.func``
            transforms, where those rows come out NaN instead).
        TypeError: a non-float dtype.
    """
    _check_matrix(front, matrix)
    return front.run(POSE_FROM_MATRIX, (matrix,), out)


@public
def apply_homogeneous(front, matrix, points, *, out=None):
    """The homogeneous form with the matrix already built: ``x' = B x + c`` for
    ``matrix = [[B, c], [0, 0, 0, 1]]`` (the block taken as it stands, like
    :func:`apply_matrix`), without materialising broadcast operands.

    Args:
        matrix: ``(..., 4, 4)`` float {array} acting on column vectors, whose last rows are exactly
            ``(0, 0, 0, 1)``.
        points: ``(..., 3)`` float {array}; batch shapes broadcast.
        out: as for :func:`transform`.

    Returns:
        ``broadcast(matrix.shape[:-2], points.shape[:-1]) + (3,)`` {array}.

    Raises:
        ValueError: wrong shapes, or a last row other than ``(0, 0, 0, 1)`` (as
            :func:`pose_from_matrix`; this check reads the matrices once more, and on CUDA
            synchronises: :func:`transform` is the path without either).
        TypeError: as :func:`transform`.
    """
    _check_matrix(front, matrix)
    return front.run(APPLY_HOMOGENEOUS, (matrix, points), out)


@public
def to_dual_quaternion(front, q, t, *, out=None):
    """The unit dual quaternion of the pose, ``(r, 1/2 (0, t) r)`` with ``r = q/||q||``: 8 numbers,
    the real part first, each part scalar first (SciPy's ``as_dual_quat(scalar_first=True)``,
    up to the sign of the whole, which is the same pose).

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``; any nonzero length.
        t: ``(..., 3)`` float {array}; batch shapes broadcast.
        out: a contiguous ``(..., 8)`` {array} to write into.

    Returns:
        ``(..., 8)`` {array}; NaN in rows where ``q`` is zero.
    """
    return front.run(TO_DUAL_QUATERNION, (q, t), out)


@public
def from_dual_quaternion(front, dq, *, out=None):
    """The pose ``(q, t)`` of a dual quaternion ``(r, d)``: ``q = r/||r||`` and
    ``t = 2 vec(d r^-1)``. Any dual quaternion with a nonzero real part is read as SciPy's
    ``RigidTransform.from_dual_quat`` reads it after normalising (scaling the whole by ``1/||r||``
    and removing the part of ``d`` along ``r``, which changes neither ``q`` nor ``t``).

    Args:
        dq: ``(..., 8)`` float {array}, real part first, each part scalar first.
        out: a pair of contiguous {array}s, ``(..., 4)`` and ``(..., 3)``, to write into.

    Returns:
        ``(q, t)``: ``(..., 4)`` unit quaternion and ``(..., 3)`` {array}s.

    Raises:
        ValueError: a last dimension other than 8, or a zero real part (naming the first such
            row; not checked under ``torch.compile`` or ``torch.func`` transforms, where those
            rows come out NaN instead).
        TypeError: a non-float dtype.
    """
    _check_dual_quaternion(front, dq)
    return front.run(FROM_DUAL_QUATERNION, (dq,), out)


@public
def dual_quaternion_multiply(front, a, b, *, out=None):
    """The dual-quaternion product ``a b = (ar br, ar bd + ad br)``: applying it applies ``b``
    first, then ``a`` (``to_dual_quaternion`` of :func:`compose_poses`, for unit inputs).

    Args:
        a: ``(..., 8)`` float {array}, real part first, each part scalar first.
        b: ``(..., 8)`` float {array}; batch shapes broadcast.
        out: a contiguous {array} to write into (``out=a`` composes in place).

    Returns:
        ``(..., 8)`` {array}, not renormalised.
    """
    return front.run(DUAL_QUATERNION_MULTIPLY, (a, b), out)


@public
def dual_quaternion_transform(front, dq, points, *, out=None):
    """Move points by dual quaternions: the pose of :func:`from_dual_quaternion` applied,
    ``R(r/||r||) x + 2 vec(d r^-1)`` (for a unit ``dq``, the dual sandwich
    ``dq (1 + e x) conj(dq)``, in fewer operations).

    Args:
        dq: ``(..., 8)`` float {array}, real part first, each part scalar first.
        points: ``(..., 3)`` float {array}; batch shapes broadcast.
        out: as for :func:`transform`.

    Returns:
        ``(..., 3)`` {array} of the broadcast batch shape.

    Raises:
        ValueError: wrong shapes, or a zero real part (as :func:`from_dual_quaternion`; the check
            reads ``dq`` once more, and on CUDA synchronises: :func:`transform` is the path
            without either).
        TypeError: as :func:`transform`.
    """
    _check_dual_quaternion(front, dq)
    return front.run(DUAL_QUATERNION_TRANSFORM, (dq, points), out)


@public
def from_warp_transform(front, xform, *, out=None):
    """The pose ``(q, t)`` of Warp's ``wp.transform`` layout ``(px, py, pz, qx, qy, qz, qw)``: the
    quaternion reordered to scalar first, values as they are.

    Args:
        xform: ``(..., 7)`` float {array}, e.g. ``wp.to_torch`` of a ``wp.array(dtype=wp.transform)``.
        out: a pair of contiguous {array}s, ``(..., 4)`` and ``(..., 3)``, to write into.

    Returns:
        ``(q, t)``: ``(..., 4)`` scalar-first quaternion and ``(..., 3)`` translation {array}s.
    """
    return front.run(FROM_WARP_TRANSFORM, (xform,), out)


@public
def to_warp_transform(front, q, t, *, out=None):
    """The pose in Warp's ``wp.transform`` layout ``(px, py, pz, qx, qy, qz, qw)``, with ``q``
    normalised: Warp's ``transform_point`` rotates with ``quat_rotate``, right only for unit
    quaternions, so the result means the same pose there as here.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``; any nonzero length.
        t: ``(..., 3)`` float {array}; batch shapes broadcast.
        out: a contiguous ``(..., 7)`` {array} to write into.

    Returns:
        ``(..., 7)`` {array}; NaN in the quaternion of rows where ``q`` is zero.
    """
    return front.run(TO_WARP_TRANSFORM, (q, t), out)
