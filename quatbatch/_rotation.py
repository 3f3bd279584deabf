"""Rotating points: the note's three forms behind one ``method=`` keyword, and its axis-angle form.

Convention: quaternions ``(..., 4)`` scalar first ``(w, x, y, z)``; points ``(..., 3)``; rotation
is active on column vectors, ``rotate(q, v) == to_matrix(q) @ v``. Any nonzero ``q`` is the
rotation of ``q/||q||`` in every method; ``assume_unit=True`` opts into the note's unit-only
shortcuts, which are wrong for non-unit input.
"""

from __future__ import annotations

from quatbatch.kernels import rotation
from quatbatch.kernels.types import MAT33, QUAT, SCALAR, VEC3

from ._op import Op, declare
from ._public import flag, public

#: the note's three forms, the ``method=`` of the rotation functions
METHODS = ("sandwich", "rodrigues", "matrix")

#: the method the CPU benchmark measures fastest (benchmarks/results/cpu-report.md)
DEFAULT_METHOD = "rodrigues"


def _rotation_ops() -> dict[tuple[str, bool, bool], Op]:
    ops = {}
    for (method, unit), (apply, grad) in rotation.FORMS.items():
        for frame in (False, True):
            forward, vjp = rotation.point_rotation(apply, grad, frame)
            name = f"rotate{'_frame' if frame else ''}_{method}{'_unit' if unit else ''}"
            function = "rotate_frame" if frame else "rotate"
            ops[method, unit, frame] = declare(
                Op(name, (("q", QUAT), ("points", VEC3)), (VEC3,), forward, vjp, True, function)
            )
    return ops


#: (method, assume_unit, frame) -> op
ROTATE = _rotation_ops()


APPLY_MATRIX = declare(
    Op(
        "apply_matrix",
        (("matrix", MAT33), ("points", VEC3)),
        (VEC3,),
        rotation.matrix_vector,
        rotation.matrix_vector_vjp,
        half=True,
    )
)


ROTATE_AXIS_ANGLE = declare(
    Op("rotate_axis_angle", (("axis", VEC3), ("angle", SCALAR), ("points", VEC3)), (VEC3,), rotation.rotate_axis_angle)
)


def library_kernel(scalar):
    """The compiled kernel ``rotate`` launches for per-point quaternions and points (the default
    method, both contiguous), for the benchmark's code-generation comparison."""
    from quatbatch.kernels.engine import CONTIGUOUS, elementwise_kernel

    return elementwise_kernel(ROTATE[DEFAULT_METHOD, False, False].spec((CONTIGUOUS, CONTIGUOUS), scalar))


def _method(method) -> str:
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f"Expected `method` to be one of {', '.join(map(repr, METHODS))}, got {method!r}.")
    return method


def _rotation_op(method, assume_unit, frame: bool) -> Op:
    op = ROTATE.get((method, assume_unit, frame)) if type(method) is str and type(assume_unit) is bool else None
    if op is None:  # the checks name the problem
        op = ROTATE[_method(method), flag("assume_unit", assume_unit), frame]
    return op


@public
def rotate(front, q, points, *, method=DEFAULT_METHOD, assume_unit=False, out=None):
    """Rotate points by quaternions: the note's ``v' = q v q^-1`` (active, column vectors).

    Three forms compute it (``method``), identical on any nonzero ``q``:

    * ``"sandwich"``: two Hamilton products, ``q (0, v) q^-1`` with ``q^-1 = q*/||q||^2``;
    * ``"rodrigues"``: the note's vector expansion, no trigonometry, with ``q = (w, u)``:
      ``((w^2 - u.u) v + 2w (u x v) + 2 (u.v) u) / ||q||^2``;
    * ``"matrix"``: the note's rotation matrix of ``q/||q||``, then ``R v``.

    Equivalently ``rotate(q, v) == (to_matrix(q) @ v[..., None])[..., 0]``.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``; any nonzero length.
        points: ``(..., 3)`` float {array}; its batch shape broadcasts with ``q``'s (one
            quaternion for N points is read once, not copied N times).
        method: ``"sandwich"``, ``"rodrigues"`` or ``"matrix"``.
        assume_unit: use the unit-only shortcuts (``q^-1 = q*``, the ``1 - 2y^2 - 2z^2`` matrix):
            a little less arithmetic, wrong unless ``||q|| = 1``.
        out: a contiguous {array} of the result's shape and dtype to write into (``out=points``
            rotates in place). Saves the allocation, which for millions of points on the CPU
            costs as much as the rotation (page faults). Not differentiable.

    Returns:
        ``broadcast(q.shape[:-1], points.shape[:-1]) + (3,)`` {array} (``out`` if given), in the
        inputs' dtype (float16 and bfloat16 storage is computed in float32); NaN in the rows
        where ``q`` is zero.

    Raises:
        ValueError: wrong last dimensions, batch shapes that do not broadcast, an unknown method,
            an ``out`` of the wrong shape, non-contiguous, or overlapping an input.
        TypeError: non-float dtypes, or ``q``, ``points`` (and ``out``) of different dtypes or
            devices.

    Example:
        >>> q = {new}([0., 0, 0, 1])  # a half turn about z
        >>> rotate(q, {new}([1., 2, 3]))
        {array}([-1., -2.,  3.])
    """
    return front.run(_rotation_op(method, assume_unit, False), (q, points), out)


@public
def rotate_frame(front, q, points, *, method=DEFAULT_METHOD, assume_unit=False, out=None):
    """The note's coordinate-frame rotation ``v' = q^-1 v q``: the same vector, expressed in the
    frame rotated by ``q``. It undoes :func:`rotate`: ``rotate_frame(q, rotate(q, v)) == v``.

    Computed as the active rotation by ``q*``, since ``q^-1 v q = q* v (q*)^-1``.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``; any nonzero length.
        points: ``(..., 3)`` float {array}; batch shapes broadcast.
        method: ``"sandwich"``, ``"rodrigues"`` or ``"matrix"`` (see :func:`rotate`).
        assume_unit: use the unit-only shortcuts; wrong unless ``||q|| = 1``.
        out: as for :func:`rotate`.

    Returns:
        ``broadcast(q.shape[:-1], points.shape[:-1]) + (3,)`` {array}.

    Raises:
        ValueError, TypeError: as :func:`rotate`.
    """
    return front.run(_rotation_op(method, assume_unit, True), (q, points), out)


@public
def apply_matrix(front, matrix, points, *, out=None):
    """``matrix @ v`` for batches of 3x3 matrices and points: the matrix form with the matrix
    already built (by :func:`to_matrix`, say), without materialising broadcast operands.

    Args:
        matrix: ``(..., 3, 3)`` float {array} (row-major, column-vector convention).
        points: ``(..., 3)`` float {array}; batch shapes broadcast.
        out: as for :func:`rotate`.

    Returns:
        ``broadcast(matrix.shape[:-2], points.shape[:-1]) + (3,)`` {array}.

    Raises:
        ValueError, TypeError: as :func:`rotate`.
    """
    return front.run(APPLY_MATRIX, (matrix, points), out)


@public
def rotate_axis_angle(front, axis, angle, points, *, out=None):
    """The note's closing form, straight from an axis and an angle, no quaternion:
    ``v' = cos(t) v + sin(t) (n x v) + (1 - cos t)(n . v) n`` with ``n = axis/||axis||``.

    Args:
        axis: ``(..., 3)`` float {array}, any nonzero length (normalised here).
        angle: ``(...)`` float {array} or a Python number, radians, right-handed about ``axis``.
        points: ``(..., 3)`` float {array}; the three batch shapes broadcast.
        out: a contiguous {array} to write into.

    Returns:
        ``(..., 3)`` {array}; a zero angle returns the points whatever the axis; a zero axis with
        a nonzero angle gives NaN in that row.

    Raises:
        ValueError, TypeError: as :func:`rotate`.
    """
    axis = front.array("axis", axis)
    return front.run(ROTATE_AXIS_ANGLE, (axis, front.number("angle", angle, axis), points), out)
