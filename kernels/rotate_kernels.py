"""Thin kernels that rotate points, one point per thread, forward and hand-written backward.

The operator of a point is a quaternion (the three forms of ``rotation.py``) or a 3x3 matrix
(the matrix form with R built beforehand). Operands are flat scalar arrays read at computed
offsets, with the layout fixed at compile time:

* ``paired``: operator p and point p side by side, both contiguous (the common batched case);
* ``shared``: one operator for every point (read once per thread from the same address);
* ``strided``: any broadcast or strided pattern of up to four batch dimensions, offsets from
  per-operand element strides (0 along broadcast dimensions, so nothing is materialised).

Why flat arrays and one point per thread: Warp 1.20 compiles a contiguous 1-D CPU launch into a
plain loop over the thread index with constant strides, which LLVM's loop vectoriser turns into
SIMD code across threads (measured in benchmarks/); vector-typed arrays and several points per
thread both measured slower on the CPU, and one point per thread is also what a GPU wants.
The index must be the bare thread index: adding a runtime offset (``start + wp.tid()``) stopped
the vectoriser (0 packed instructions, 2x slower), so CPU threads get slices of the arrays
instead; only the strided layout, which unravels its index with divisions anyway, takes
``start``.

Backward kernels write (never accumulate) per-point gradients, so no buffer needs zero-filling
and no two threads touch one address; the torch layer sums them over broadcast dimensions.
"""

from dataclasses import dataclass
from typing import Any

import warp as wp

from .factory import kernel_factory
from .quaternion import conjugate
from .rotation import (
    matrix_unit_grad,
    matrix_vector,
    matrix_vector_grad,
    normalising_rotation_grad,
    rotate_matrix,
    rotate_matrix_unit,
    rotate_rodrigues,
    rotate_rodrigues_unit,
    rotate_sandwich,
    rotate_sandwich_unit,
    sandwich_unit_grad,
)
from .types import FLAT_LOAD, FLAT_STORE, KIND_SIZE, MAT33, QUAT, load_vec3, store_vec3


@wp.func
def transpose(m: Any):
    """The inverse of a rotation matrix."""
    return wp.transpose(m)


@dataclass(frozen=True)
class Form:
    """A way to rotate a point: its operator kind, the rotation, and the operator's gradient."""

    operator: str  # QUAT or MAT33
    apply: Any  # @wp.func (operator, v) -> v'
    operator_grad: Any  # @wp.func (operator, v, g, gv) -> dL/d(operator)


#: method name (with "_unit" for assume_unit=True) -> form
FORMS = {
    "sandwich": Form(QUAT, rotate_sandwich, normalising_rotation_grad),
    "rodrigues": Form(QUAT, rotate_rodrigues, normalising_rotation_grad),
    "matrix": Form(QUAT, rotate_matrix, normalising_rotation_grad),
    "sandwich_unit": Form(QUAT, rotate_sandwich_unit, sandwich_unit_grad),
    "rodrigues_unit": Form(QUAT, rotate_rodrigues_unit, sandwich_unit_grad),
    "matrix_unit": Form(QUAT, rotate_matrix_unit, matrix_unit_grad),
    "apply_matrix": Form(MAT33, matrix_vector, matrix_vector_grad),
}

#: the inverse of each operator kind: both are linear involutions, so they also map the
#: gradient with respect to the inverted operator back to the operator's own gradient
INVERT = {QUAT: conjugate, MAT33: transpose}

LAYOUTS = ("paired", "shared", "strided")


def _offsets_func(layout: str, operator_size: int):
    """A @wp.func (p, shape, op_strides, point_strides) -> (operator offset, point offset)."""
    if layout == "paired":

        @wp.func
        def paired(p: int, shape: wp.vec4i, op_strides: wp.vec4i, point_strides: wp.vec4i):
            return p * wp.static(operator_size), p * 3

        return paired
    if layout == "shared":

        @wp.func
        def shared(p: int, shape: wp.vec4i, op_strides: wp.vec4i, point_strides: wp.vec4i):
            return 0, p * 3

        return shared
    if layout == "strided":

        @wp.func
        def strided(p: int, shape: wp.vec4i, op_strides: wp.vec4i, point_strides: wp.vec4i):
            # unravel p over the (row-major) batch shape, then dot with each operand's strides
            i3 = p % shape[3]
            r = p / shape[3]
            i2 = r % shape[2]
            r = r / shape[2]
            i1 = r % shape[1]
            i0 = r / shape[1]
            index = wp.vec4i(i0, i1, i2, i3)
            return wp.dot(index, op_strides), wp.dot(index, point_strides)

        return strided
    raise ValueError(f"unknown layout {layout!r}")


def _operator_func(operator: str, layout: str, inverse: bool):
    """A @wp.func (op, p, start, shape, op_strides, point_strides) -> (point index p, the operator
    of point p, inverted if ``inverse``, and the point's offset): the part the forward and
    backward kernels share. Only the strided layout offsets p by ``start`` (see the module doc)."""
    load_op = FLAT_LOAD[operator]
    invert = INVERT[operator]
    offsets = _offsets_func(layout, KIND_SIZE[operator])

    @wp.func
    def operator_of_point(
        op: wp.array(dtype=Any),
        tid: int,
        start: int,
        shape: wp.vec4i,
        op_strides: wp.vec4i,
        point_strides: wp.vec4i,
    ):
        p = tid
        if wp.static(layout == "strided"):
            p = tid + start
        o, v = offsets(p, shape, op_strides, point_strides)
        a = load_op(op, o)
        if wp.static(inverse):
            a = invert(a)
        return p, a, v

    return operator_of_point


def _flat_overload(kernel, n_arrays: int, scalar) -> None:
    # one overload per kernel object: a float32 call builds float32 code only
    wp.overload(kernel, [wp.array(dtype=scalar)] * n_arrays + [int, wp.vec4i, wp.vec4i, wp.vec4i])


@kernel_factory
def rotation_kernel(form: str, layout: str, inverse: bool, scalar) -> wp.Kernel:
    """out[p] = apply(operator, point) for every point p, the operator inverted if ``inverse``
    (the frame rotation q^-1 v q is the active rotation by q*); ``scalar`` is the arrays' Warp
    type (float16 and bfloat16 are computed in float32, see ``types.widen``)."""
    spec = FORMS[form]
    apply = spec.apply
    operator_of_point = _operator_func(spec.operator, layout, inverse)

    @wp.kernel(enable_backward=False, module="unique")
    def rotate_points(
        op: wp.array(dtype=Any),
        points: wp.array(dtype=Any),
        out: wp.array(dtype=Any),
        start: int,
        shape: wp.vec4i,
        op_strides: wp.vec4i,
        point_strides: wp.vec4i,
    ):
        p, a, v = operator_of_point(op, wp.tid(), start, shape, op_strides, point_strides)
        store_vec3(out, 3 * p, apply(a, load_vec3(points, v)))

    _flat_overload(rotate_points, 3, scalar)
    return rotate_points


@kernel_factory
def rotation_backward_kernel(
    form: str, layout: str, inverse: bool, need_operator: bool, need_points: bool, scalar
) -> wp.Kernel:
    """Per-point gradients of ``rotation_kernel``: dL/dv = R^T g (the same form with the operator
    inverted) and dL/d(operator) from the form's gradient function, each written only if needed."""
    spec = FORMS[form]
    apply = spec.apply
    operator_grad = spec.operator_grad
    store_op = FLAT_STORE[spec.operator]
    invert = INVERT[spec.operator]
    size = KIND_SIZE[spec.operator]
    operator_of_point = _operator_func(spec.operator, layout, inverse)

    @wp.kernel(enable_backward=False, module="unique")
    def rotate_points_backward(
        op: wp.array(dtype=Any),
        points: wp.array(dtype=Any),
        grad_out: wp.array(dtype=Any),
        grad_op: wp.array(dtype=Any),
        grad_points: wp.array(dtype=Any),
        start: int,
        shape: wp.vec4i,
        op_strides: wp.vec4i,
        point_strides: wp.vec4i,
    ):
        p, a, v = operator_of_point(op, wp.tid(), start, shape, op_strides, point_strides)
        g = load_vec3(grad_out, 3 * p)
        gv = apply(invert(a), g)
        if wp.static(need_points):
            store_vec3(grad_points, 3 * p, gv)
        if wp.static(need_operator):
            ga = operator_grad(a, load_vec3(points, v), g, gv)
            if wp.static(inverse):
                ga = invert(ga)
            store_op(grad_op, wp.static(size) * p, ga)

    _flat_overload(rotate_points_backward, 5, scalar)
    return rotate_points_backward
