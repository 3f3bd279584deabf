"""Rotating points: the note's three forms behind one ``method=`` keyword, and its axis-angle form.

Convention: quaternions ``(..., 4)`` scalar first ``(w, x, y, z)``; points ``(..., 3)``; rotation
is active on column vectors, ``rotate(q, v) == to_matrix(q) @ v``. Any nonzero ``q`` is the
rotation of ``q/|q|`` in every method; ``assume_unit=True`` opts into the note's unit-only
shortcuts, which are wrong for non-unit input.
"""

from __future__ import annotations

import torch

from . import _checks
from ._autograd import call
from ._ops import _form_name, rotate_forward
from ._runtime import eager_fast_path

#: the method the CPU benchmark measures fastest (benchmarks/results/cpu-report.md)
DEFAULT_METHOD = "rodrigues"


#: (method, assume_unit) -> kernel form, for the fast acceptance below
_FORMS = {(m, unit): _form_name(m, unit) for m in _checks.METHODS for unit in (False, True)}
_FLOATS = frozenset(_checks.SUPPORTED_DTYPES)


def _rotation_inputs(q, points, method, assume_unit):
    # Accept the common well-formed call in a few attribute reads (a 64-point rotation costs about
    # as much as its validation); anything else takes the checks below, which name the problem.
    form = _FORMS.get((method, assume_unit)) if type(assume_unit) is bool else None
    if (
        form is not None
        and type(q) is torch.Tensor
        and type(points) is torch.Tensor
        and q.dtype is points.dtype
        and q.dtype in _FLOATS
        and q.shape[-1:] == (4,)
        and points.shape[-1:] == (3,)
        and (q.dim() == 1 or q.shape[:-1] == points.shape[:-1])
        and q.device == points.device
    ):
        return q, points, form
    q = _checks.tensor("q", q, (4,), half=True)
    points = _checks.tensor("points", points, (3,), half=True)
    _checks.same_dtype_device([("q", q), ("points", points)])
    _checks.broadcast([("q", q.shape[:-1]), ("points", points.shape[:-1])])
    return q, points, _form_name(_checks.method(method), _checks.flag("assume_unit", assume_unit))


def _rotate_into(op, op_batch, points, consts, out, inputs):
    """The rotation op into ``out``: written by the kernel on the plain eager path, else the
    functional result copied in (under torch.compile or a torch.func transform), where any
    aliasing is harmless."""
    batch = torch.broadcast_shapes(op_batch, points.shape[:-1])
    out = _checks.out_tensor(out, tuple(batch) + (3,), points, inputs)
    if eager_fast_path(op, points, out):
        _checks.out_disjoint(out, inputs)
        return rotate_forward(op, points, *consts, out=out)
    return out.copy_(call("rotate", op, points, consts=consts))


def rotate(
    q: torch.Tensor,
    points: torch.Tensor,
    *,
    method: str = DEFAULT_METHOD,
    assume_unit: bool = False,
    out: torch.Tensor | None = None,
) -> torch.Tensor:
    """Rotate points by quaternions: the note's ``v' = q v q^-1`` (active, column vectors).

    Three forms compute it (``method``), identical on any nonzero ``q``:

    * ``"sandwich"``: two Hamilton products, ``q (0, v) q^-1`` with ``q^-1 = q*/|q|^2``;
    * ``"rodrigues"``: the note's vector expansion, no trigonometry, with ``q = (w, u)``:
      ``((w^2 - u.u) v + 2w (u x v) + 2 (u.v) u) / |q|^2``;
    * ``"matrix"``: the note's rotation matrix of ``q/|q|``, then ``R v``.

    Equivalently ``rotate(q, v) == (to_matrix(q) @ v[..., None])[..., 0]``.

    Args:
        q: ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``; any nonzero length.
        points: ``(..., 3)`` float tensor; its batch shape broadcasts with ``q``'s (one
            quaternion for N points is read once, not copied N times).
        method: ``"sandwich"``, ``"rodrigues"`` or ``"matrix"``.
        assume_unit: use the unit-only shortcuts (``q^-1 = q*``, the ``1 - 2y^2 - 2z^2`` matrix):
            a little less arithmetic, wrong unless ``|q| = 1``.
        out: a contiguous tensor of the result's shape, dtype and device to write into (``out=points``
            rotates in place). Saves the allocation, which for millions of points on the CPU costs
            as much as the rotation (page faults). Not differentiable.

    Returns:
        ``broadcast(q.shape[:-1], points.shape[:-1]) + (3,)`` tensor (``out`` if given), on the
        inputs' device and dtype; NaN in the rows where ``q`` is zero.

    Raises:
        ValueError: wrong last dimensions, batch shapes that do not broadcast, an unknown method,
            an ``out`` of the wrong shape, non-contiguous, or overlapping an input.
        TypeError: non-float dtypes, or ``q``, ``points`` (and ``out``) of different dtypes or
            devices.
        RuntimeError: ``out`` given while an input requires grad.

    Example:
        >>> q = from_axis_angle(torch.tensor([0., 0, 1]), torch.tensor(torch.pi / 2))
        >>> rotate(q, torch.tensor([1., 0, 0]))  # 90 degrees about z sends x to y
        tensor([0., 1., 0.])
    """
    q, points, form = _rotation_inputs(q, points, method, assume_unit)
    if out is not None:
        return _rotate_into(q, q.shape[:-1], points, (form, False), out, [("q", q), ("points", points)])
    return call("rotate", q, points, consts=(form, False))


def rotate_frame(
    q: torch.Tensor,
    points: torch.Tensor,
    *,
    method: str = DEFAULT_METHOD,
    assume_unit: bool = False,
    out: torch.Tensor | None = None,
) -> torch.Tensor:
    """The note's coordinate-frame rotation ``v' = q^-1 v q``: the same vector, expressed in the
    frame rotated by ``q``. It undoes :func:`rotate`: ``rotate_frame(q, rotate(q, v)) == v``.

    Computed as the active rotation by ``q*``, since ``q^-1 v q = q* v (q*)^-1``.

    Args:
        q: ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``; any nonzero length.
        points: ``(..., 3)`` float tensor; batch shapes broadcast.
        method: ``"sandwich"``, ``"rodrigues"`` or ``"matrix"`` (see :func:`rotate`).
        assume_unit: use the unit-only shortcuts; wrong unless ``|q| = 1``.
        out: as for :func:`rotate`.

    Returns:
        ``broadcast(q.shape[:-1], points.shape[:-1]) + (3,)`` tensor.

    Raises:
        ValueError, TypeError: as :func:`rotate`.
    """
    q, points, form = _rotation_inputs(q, points, method, assume_unit)
    if out is not None:
        return _rotate_into(q, q.shape[:-1], points, (form, True), out, [("q", q), ("points", points)])
    return call("rotate", q, points, consts=(form, True))


def apply_matrix(matrix: torch.Tensor, points: torch.Tensor, *, out: torch.Tensor | None = None) -> torch.Tensor:
    """``matrix @ v`` for batches of 3x3 matrices and points: the matrix form with the matrix
    already built (by :func:`to_matrix`, say), without materialising broadcast operands.

    Args:
        matrix: ``(..., 3, 3)`` float tensor (row-major, column-vector convention).
        points: ``(..., 3)`` float tensor; batch shapes broadcast.
        out: as for :func:`rotate`.

    Returns:
        ``broadcast(matrix.shape[:-2], points.shape[:-1]) + (3,)`` tensor.

    Raises:
        ValueError, TypeError: as :func:`rotate`.
    """
    matrix = _checks.tensor("matrix", matrix, (3, 3), half=True)
    points = _checks.tensor("points", points, (3,), half=True)
    _checks.same_dtype_device([("matrix", matrix), ("points", points)])
    _checks.broadcast([("matrix", matrix.shape[:-2]), ("points", points.shape[:-1])])
    if out is not None:
        inputs = [("matrix", matrix), ("points", points)]
        return _rotate_into(matrix, matrix.shape[:-2], points, ("apply_matrix", False), out, inputs)
    return call("rotate", matrix, points, consts=("apply_matrix", False))


def rotate_axis_angle(axis: torch.Tensor, angle, points: torch.Tensor) -> torch.Tensor:
    """The note's closing form, straight from an axis and an angle, no quaternion:
    ``v' = cos(t) v + sin(t) (n x v) + (1 - cos t)(n . v) n`` with ``n = axis/|axis|``.

    Args:
        axis: ``(..., 3)`` float tensor, any nonzero length (normalised here).
        angle: ``(...)`` float tensor or a Python number, radians, right-handed about ``axis``.
        points: ``(..., 3)`` float tensor; the three batch shapes broadcast.

    Returns:
        ``(..., 3)`` tensor; a zero angle returns the points whatever the axis; a zero axis with a
        nonzero angle gives NaN in that row.

    Raises:
        ValueError, TypeError: as :func:`rotate`.
    """
    axis = _checks.tensor("axis", axis, (3,))
    angle = _checks.scalar_tensor("angle", angle, axis)
    points = _checks.tensor("points", points, (3,))
    _checks.same_dtype_device([("axis", axis), ("angle", angle), ("points", points)])
    _checks.broadcast([("axis", axis.shape[:-1]), ("angle", angle.shape), ("points", points.shape[:-1])])
    return call("rotate_axis_angle", axis, angle, points)
