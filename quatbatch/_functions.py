"""The public functions, written once for both fronts (torch tensors, numpy arrays).

Each function here takes a *front* as its first argument: the object that validates arrays of
its library, turns Python numbers into arrays, and runs a declared op (``_ops``) on them. A front
module binds them (``bind``) into plain functions with the same signature minus ``front``, and a
docstring whose examples speak its library (``{new}`` and ``{array}`` in the templates below).

Convention (here and in every Args line): a quaternion is ``(..., 4)``, scalar first,
``(w, x, y, z) = w + i x + j y + k z`` (Hamilton's ``i^2 = j^2 = k^2 = ijk = -1``); points are
``(..., 3)``; rotation is active on column vectors, ``rotate(q, v) == to_matrix(q) @ v``; any
nonzero ``q`` stands for the rotation of ``q/||q||``.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import Any

from . import _ops

#: the method the CPU benchmark measures fastest (benchmarks/results/cpu-report.md)
DEFAULT_METHOD = "rodrigues"

TEMPLATES: list[Callable] = []


def public(f: Callable) -> Callable:
    """Mark ``f`` (whose first parameter is the front) as a public function."""
    TEMPLATES.append(f)
    return f


def bind(front: Any, module: str, words: dict[str, str]) -> dict[str, Callable]:
    """The public functions for ``front``: plain functions named and documented like the
    templates, living in ``module``; ``words`` fills the docstrings' placeholders."""
    out = {}
    for template in TEMPLATES:

        def make(template=template):
            @functools.wraps(template)
            def function(*args, **kwargs):
                return template(front, *args, **kwargs)

            return function

        f = make()
        sig = inspect.signature(template)
        f.__signature__ = sig.replace(parameters=list(sig.parameters.values())[1:])  # type: ignore[attr-defined]
        doc = template.__doc__ or ""
        for key, word in words.items():
            doc = doc.replace("{" + key + "}", word)
        f.__doc__ = doc
        f.__module__ = module
        del f.__wrapped__  # help() shows the signature above, not the template's
        out[template.__name__] = f
    return out


def _method(method) -> str:
    if not isinstance(method, str) or method not in _ops.METHODS:
        raise ValueError(f"Expected `method` to be one of {', '.join(map(repr, _ops.METHODS))}, got {method!r}.")
    return method


def _flag(name: str, value) -> bool:
    if not isinstance(value, bool):
        raise TypeError(f"Expected `{name}` to be a bool, got {type(value).__name__}.")
    return value


def _rotation_op(method, assume_unit, frame: bool) -> _ops.Op:
    op = _ops.ROTATE.get((method, assume_unit, frame)) if type(method) is str and type(assume_unit) is bool else None
    if op is None:  # the checks name the problem
        op = _ops.ROTATE[_method(method), _flag("assume_unit", assume_unit), frame]
    return op


# =============================================================================================
# Quaternion algebra
# =============================================================================================


@public
def multiply(front, p, q, *, out=None):
    """Hamilton product ``p q``: rotating by the result rotates by ``q`` first, then by ``p``.

    Formula (the note): ``pq = (p0 q0 - pv.qv) + (p0 qv + q0 pv + pv x qv)``.

    Args:
        p: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``; batch shapes broadcast.
        out: a contiguous {array} of the result's shape and dtype to write into (``out=p`` or
            ``out=q`` composes in place).

    Returns:
        ``(..., 4)`` {array} of the broadcast batch shape.

    Raises:
        ValueError: a last dimension other than 4, or batch shapes that do not broadcast.
        TypeError: a non-float dtype, or ``p`` and ``q`` of different dtypes or devices.

    Example:
        >>> i, j = {new}([0., 1, 0, 0]), {new}([0., 0, 1, 0])
        >>> multiply(i, j)  # i j = k
        {array}([0., 0., 0., 1.])
    """
    return front.run(_ops.MULTIPLY, (p, q), out)


@public
def conjugate(front, q, *, out=None):
    """The conjugate ``q* = w - (x, y, z)``: the inverse rotation.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        out: a contiguous {array} to write into (``out=q`` in place).

    Returns:
        ``(..., 4)`` {array}.
    """
    return front.run(_ops.CONJUGATE, (q,), out)


@public
def norm_squared(front, q, *, out=None):
    """The note's squared norm ``||q||^2 = w^2 + x^2 + y^2 + z^2`` (the note writes it ``|q|``).

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        out: a contiguous ``(...)`` {array} to write into.

    Returns:
        ``(...)`` {array} (the last dimension reduced).
    """
    return front.run(_ops.NORM_SQUARED, (q,), out)


@public
def norm(front, q, *, out=None):
    """The Euclidean length ``||q|| = sqrt(w^2 + x^2 + y^2 + z^2)``, exact from 1e-300 to 1e300
    (no squares under- or overflow), with gradient 0 at ``q = 0``.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        out: a contiguous ``(...)`` {array} to write into.

    Returns:
        ``(...)`` {array}.
    """
    return front.run(_ops.NORM, (q,), out)


@public
def inverse(front, q, *, out=None):
    """The inverse ``q^-1 = q* / ||q||^2`` (conjugate over squared norm), so ``q q^-1 = 1``.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        out: a contiguous {array} to write into (``out=q`` in place).

    Returns:
        ``(..., 4)`` {array}; NaN in the rows where ``q`` is zero.
    """
    return front.run(_ops.INVERSE, (q,), out)


@public
def normalize(front, q, *, out=None):
    """The unit quaternion ``q / ||q||`` (the same rotation).

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        out: a contiguous {array} to write into (``out=q`` in place).

    Returns:
        ``(..., 4)`` {array}; NaN in the rows where ``q`` is zero (never a silent identity).
    """
    return front.run(_ops.NORMALIZE, (q,), out)


# =============================================================================================
# Rotating points
# =============================================================================================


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
    return front.run(_ops.APPLY_MATRIX, (matrix, points), out)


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
    return front.run(_ops.ROTATE_AXIS_ANGLE, (axis, front.number("angle", angle, axis), points), out)


# =============================================================================================
# Conversions
# =============================================================================================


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
    return front.run(_ops.FROM_AXIS_ANGLE, (axis, front.number("angle", angle, axis)), out)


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
    return front.run(_ops.TO_AXIS_ANGLE, (q,), out)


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
    """
    return front.run(_ops.TO_MATRIX_UNIT if _flag("assume_unit", assume_unit) else _ops.TO_MATRIX, (q,), out)


@public
def from_matrix(front, matrix, *, out=None):
    """The unit quaternion (``w >= 0``) of the rotation nearest ``matrix``: its polar factor,
    as SciPy's ``Rotation.from_matrix`` takes it, so a scaled or slightly skewed rotation matrix
    gives its rotation exactly (``from_matrix(2 * R)`` is ``R``'s quaternion).

    The quaternion is the top eigenvector of Horn's 4x4 matrix of ``matrix``: Shepperd's method
    (robust at every angle, exact for a rotation matrix) gives a first estimate and power steps
    refine it, to rounding for any matrix not near rank one (where the nearest rotation is
    ill-conditioned).

    Args:
        matrix: ``(..., 3, 3)`` float {array} acting on column vectors.
        out: a contiguous ``(..., 4)`` {array} to write into.

    Returns:
        ``(..., 4)`` {array}, scalar first ``(w, x, y, z)``; NaN in the rows whose determinant is
        not positive (a reflection or a singular matrix has no nearest proper rotation here).
    """
    return front.run(_ops.FROM_MATRIX, (matrix,), out)


@public
def from_euler_zxz(front, phi, theta, psi, *, out=None):
    """The note's Euler formula: ``phi`` about Z, then ``theta`` about X, then ``psi`` about Z,
    all about the fixed axes (SciPy's extrinsic ``"zxz"`` with the angles in that order)::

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
    angles = {"phi": phi, "theta": theta, "psi": psi}
    name = next((n for n, a in angles.items() if front.is_array(a)), None)
    if name is None:
        raise TypeError(f"Expected at least one of `phi`, `theta`, `psi` to be {front.an_array}, got only numbers.")
    like = front.array(name, angles[name])
    return front.run(_ops.FROM_EULER_ZXZ, tuple(front.number(n, a, like) for n, a in angles.items()), out)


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
    return front.run(_ops.TO_EULER_ZXZ, (q,), out)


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
    return front.run(_ops.WXYZ_TO_XYZW, (q,), out)


@public
def xyzw_to_wxyz(front, q, *, out=None):
    """Reorder scalar-last ``(x, y, z, w)`` to scalar-first ``(w, x, y, z)``.

    Args:
        q: ``(..., 4)`` {array}, scalar last.
        out: a contiguous {array} to write into.

    Returns:
        ``(..., 4)`` new {array}, scalar first.
    """
    return front.run(_ops.XYZW_TO_WXYZ, (q,), out)
