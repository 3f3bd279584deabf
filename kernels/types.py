"""The value kinds that flow through the kernels, and flat-array loads and stores of them.

A kind names what one batch element of an operand is: a scalar, a 3-vector (a point), a
quaternion (4-vector, scalar first) or a 3x3 matrix (row-major). The flat loads build each value
with one constructor (never component by component: Warp's adjoints of component writes have been
wrong, warp #1697) from consecutive scalars of a flat array.
"""

import functools
from typing import Any

import warp as wp

SCALAR = "scalar"
VEC3 = "vec3"
QUAT = "quat"
MAT33 = "mat33"

#: number of scalars in one element of each kind
KIND_SIZE = {SCALAR: 1, VEC3: 3, QUAT: 4, MAT33: 9}

#: trailing torch shape of one element of each kind
KIND_SHAPE = {SCALAR: (), VEC3: (3,), QUAT: (4,), MAT33: (3, 3)}

#: the scalar types every kernel is overloaded for, before its module's first load
SCALAR_TYPES = (wp.float32, wp.float64)

#: storage types the point-rotation kernels also read and write: half precision is loaded into
#: float32 values, computed in float32 and rounded once on the store (bandwidth-bound work moves
#: half the bytes; no accuracy is lost to half-precision arithmetic)
HALF_TYPES = (wp.float16, wp.bfloat16)


@functools.cache
def warp_type(kind: str, scalar: type) -> type:
    """The Warp value type of one element of ``kind`` in the given scalar type."""
    if kind == SCALAR:
        return scalar
    if kind == VEC3:
        return wp.types.vector(3, scalar)
    if kind == QUAT:
        return wp.types.vector(4, scalar)
    if kind == MAT33:
        return wp.types.matrix((3, 3), scalar)
    raise ValueError(f"unknown kind {kind!r}")


# ``widen``: the type a stored scalar is computed in (float32 for half precision, else itself).
# Overloaded by argument type, so the loads below stay generic.


@wp.func
def widen(x: wp.float16):
    return wp.float32(x)


@wp.func
def widen(x: wp.bfloat16):  # noqa: F811 (a Warp overload, not a redefinition)
    return wp.float32(x)


@wp.func
def widen(x: wp.float32):  # noqa: F811
    return x


@wp.func
def widen(x: wp.float64):  # noqa: F811
    return x


@wp.func
def load_vec3(a: wp.array(dtype=Any), o: int):
    return wp.vector(widen(a[o]), widen(a[o + 1]), widen(a[o + 2]))


@wp.func
def load_quat(a: wp.array(dtype=Any), o: int):
    return wp.vector(widen(a[o]), widen(a[o + 1]), widen(a[o + 2]), widen(a[o + 3]))


@wp.func
def load_mat33(a: wp.array(dtype=Any), o: int):
    return wp.matrix(
        widen(a[o]), widen(a[o + 1]), widen(a[o + 2]),
        widen(a[o + 3]), widen(a[o + 4]), widen(a[o + 5]),
        widen(a[o + 6]), widen(a[o + 7]), widen(a[o + 8]),
        shape=(3, 3),
    )  # fmt: skip


# Stores round to the array's own type (a no-op unless it is half precision).


@wp.func
def store_vec3(a: wp.array(dtype=Any), o: int, v: Any):
    a[o] = a.dtype(v[0])
    a[o + 1] = a.dtype(v[1])
    a[o + 2] = a.dtype(v[2])


@wp.func
def store_quat(a: wp.array(dtype=Any), o: int, q: Any):
    a[o] = a.dtype(q[0])
    a[o + 1] = a.dtype(q[1])
    a[o + 2] = a.dtype(q[2])
    a[o + 3] = a.dtype(q[3])


@wp.func
def store_mat33(a: wp.array(dtype=Any), o: int, m: Any):
    for r in range(3):
        for c in range(3):
            a[o + 3 * r + c] = a.dtype(m[r, c])


FLAT_LOAD = {VEC3: load_vec3, QUAT: load_quat, MAT33: load_mat33}
FLAT_STORE = {VEC3: store_vec3, QUAT: store_quat, MAT33: store_mat33}
