"""The value kinds that flow through the kernels, and their flat-array loads and stores.

A kind names what one batch element of an operand is: a scalar, a 3-vector (a point), a
quaternion (4-vector, scalar first), a 3x3 or 4x4 matrix (row-major), and the longer vectors of
the pose and conversion ops. Every operand reaches a kernel as a flat 1-D array of scalars; the
loads build each element with one constructor (never component by component: Warp's adjoints
of component writes have been wrong, warp #1697) from consecutive scalars at an offset.

Half-precision storage (float16, bfloat16) is widened to float32 on load (``widen``) and rounded
once on store (``a.dtype(x)``): bandwidth-bound work then moves half the bytes, and no arithmetic
runs in half precision.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import warp as wp

# ---------------------------------------------------------------------------------------------
# Storage scalars
# ---------------------------------------------------------------------------------------------

#: the computation types, and the half-precision storage types computed in float32
FLOAT_TYPES = (wp.float32, wp.float64)
HALF_TYPES = (wp.float16, wp.bfloat16)


# ``widen``: the type a stored scalar is computed in (float32 for half precision, else itself),
# overloaded by argument type so the loads below stay generic.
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


# ---------------------------------------------------------------------------------------------
# Loads and stores, one pair per element size
# ---------------------------------------------------------------------------------------------


@wp.func
def load_scalar(a: wp.array(dtype=Any), o: int):
    return widen(a[o])


@wp.func
def store_scalar(a: wp.array(dtype=Any), o: int, x: Any):
    a[o] = a.dtype(x)


@wp.func
def load_vec3(a: wp.array(dtype=Any), o: int):
    return wp.vector(widen(a[o]), widen(a[o + 1]), widen(a[o + 2]))


@wp.func
def load_quat(a: wp.array(dtype=Any), o: int):
    return wp.vector(widen(a[o]), widen(a[o + 1]), widen(a[o + 2]), widen(a[o + 3]))


@wp.func
def load_vec6(a: wp.array(dtype=Any), o: int):
    return wp.vector(widen(a[o]), widen(a[o + 1]), widen(a[o + 2]), widen(a[o + 3]), widen(a[o + 4]), widen(a[o + 5]))


@wp.func
def load_vec7(a: wp.array(dtype=Any), o: int):
    return wp.vector(
        widen(a[o]), widen(a[o + 1]), widen(a[o + 2]), widen(a[o + 3]),
        widen(a[o + 4]), widen(a[o + 5]), widen(a[o + 6]),
    )  # fmt: skip


@wp.func
def load_vec8(a: wp.array(dtype=Any), o: int):
    return wp.vector(
        widen(a[o]), widen(a[o + 1]), widen(a[o + 2]), widen(a[o + 3]),
        widen(a[o + 4]), widen(a[o + 5]), widen(a[o + 6]), widen(a[o + 7]),
    )  # fmt: skip


@wp.func
def load_mat33(a: wp.array(dtype=Any), o: int):
    return wp.matrix(
        widen(a[o]), widen(a[o + 1]), widen(a[o + 2]),
        widen(a[o + 3]), widen(a[o + 4]), widen(a[o + 5]),
        widen(a[o + 6]), widen(a[o + 7]), widen(a[o + 8]),
        shape=(3, 3),
    )  # fmt: skip


@wp.func
def load_mat44(a: wp.array(dtype=Any), o: int):
    return wp.matrix(
        widen(a[o]), widen(a[o + 1]), widen(a[o + 2]), widen(a[o + 3]),
        widen(a[o + 4]), widen(a[o + 5]), widen(a[o + 6]), widen(a[o + 7]),
        widen(a[o + 8]), widen(a[o + 9]), widen(a[o + 10]), widen(a[o + 11]),
        widen(a[o + 12]), widen(a[o + 13]), widen(a[o + 14]), widen(a[o + 15]),
        shape=(4, 4),
    )  # fmt: skip


def _vector_store(n: int):
    """A store of n-vectors: constant bounds, so Warp unrolls the loop (and its adjoint)."""

    @wp.func
    def store(a: wp.array(dtype=Any), o: int, v: Any):
        for k in range(wp.static(n)):
            a[o + k] = a.dtype(v[k])

    return store


def _matrix_store(rows: int, cols: int):
    @wp.func
    def store(a: wp.array(dtype=Any), o: int, m: Any):
        for r in range(wp.static(rows)):
            for c in range(wp.static(cols)):
                a[o + wp.static(cols) * r + c] = a.dtype(m[r, c])

    return store


store_vec3 = _vector_store(3)
store_quat = _vector_store(4)
store_vec6 = _vector_store(6)
store_vec7 = _vector_store(7)
store_vec8 = _vector_store(8)
store_mat33 = _matrix_store(3, 3)
store_mat44 = _matrix_store(4, 4)


# ---------------------------------------------------------------------------------------------
# The kinds
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Kind:
    """What one batch element of an operand is.

    Attributes:
        name: a short name, used in kernel names and error messages.
        shape: the trailing shape of one element in a tensor or array (``()`` for a scalar).
        load: ``@wp.func (flat array, offset) -> value``, widened to the compute type.
        store: ``@wp.func (flat array, offset, value)``, rounded to the array's type.
    """

    name: str
    shape: tuple[int, ...]
    load: Any
    store: Any

    @property
    def size(self) -> int:
        """Scalars per element."""
        n = 1
        for s in self.shape:
            n *= s
        return n

    def __repr__(self) -> str:
        return f"Kind({self.name})"


SCALAR = Kind("scalar", (), load_scalar, store_scalar)
VEC3 = Kind("vec3", (3,), load_vec3, store_vec3)
QUAT = Kind("quat", (4,), load_quat, store_quat)
VEC6 = Kind("vec6", (6,), load_vec6, store_vec6)
VEC7 = Kind("vec7", (7,), load_vec7, store_vec7)
VEC8 = Kind("vec8", (8,), load_vec8, store_vec8)
MAT33 = Kind("mat33", (3, 3), load_mat33, store_mat33)
MAT44 = Kind("mat44", (4, 4), load_mat44, store_mat44)

KINDS = (SCALAR, VEC3, QUAT, VEC6, VEC7, VEC8, MAT33, MAT44)
