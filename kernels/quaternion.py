"""The note's quaternion algebra, each formula written once as a ``@wp.func``.

A quaternion here is a length-4 Warp vector in the note's order, scalar first:
``q = (w, x, y, z) = q0 + i q1 + j q2 + k q3``, with ``i^2 = j^2 = k^2 = ijk = -1``.
Warp's own ``wp.quat`` stores ``(x, y, z, w)`` and its ``quat_rotate`` assumes a unit
quaternion, so neither is used here.

Every function is generic over the scalar type (float32 / float64): ``typing.Any`` in the
signature, constants built as ``type(w)(c)`` so no literal silently promotes or truncates.
"""

from typing import Any

import warp as wp


@wp.func
def vector_part(q: Any):
    """The note's q_v = i q1 + j q2 + k q3, as a 3-vector."""
    return wp.vector(q[1], q[2], q[3])


@wp.func
def quaternion(w: Any, u: Any):
    """Assemble the quaternion w + u from a scalar and a 3-vector."""
    return wp.vector(w, u[0], u[1], u[2])


@wp.func
def pure(v: Any):
    """The pure quaternion 0 + v that the note rotates in its sandwich product."""
    return wp.vector(type(v[0])(0.0), v[0], v[1], v[2])


@wp.func
def hamilton_product(p: Any, q: Any):
    """The note's product pq = (p0 q0 - pv.qv) + (p0 qv + q0 pv + pv ^ qv)."""
    pv = vector_part(p)
    qv = vector_part(q)
    return quaternion(p[0] * q[0] - wp.dot(pv, qv), p[0] * qv + q[0] * pv + wp.cross(pv, qv))


@wp.func
def conjugate(q: Any):
    """The note's q* = q0 - q_v."""
    return quaternion(q[0], -vector_part(q))


@wp.func
def norm_squared(q: Any):
    """The note's |q| = q0^2 + q_v . q_v (the squared norm)."""
    return wp.dot(q, q)


@wp.func
def norm(q: Any):
    """sqrt(|q|): the Euclidean length, 0 for the zero quaternion (with a zero gradient there,
    not the infinite slope of sqrt at 0)."""
    n2 = norm_squared(q)
    zero = type(n2)(0.0)
    if n2 > zero:
        return wp.sqrt(n2)
    return zero


@wp.func
def inverse(q: Any):
    """The note's q^-1 = q* / |q| (conjugate over squared norm); NaN for the zero quaternion."""
    return conjugate(q) / norm_squared(q)


@wp.func
def normalize(q: Any):
    """q / sqrt(|q|); the zero quaternion gives NaN (0/0), never a silent identity."""
    return q / norm(q)
