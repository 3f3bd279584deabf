"""The note's quaternion algebra, each formula written once as a ``@wp.func``, with its gradient.

A quaternion here is a length-4 Warp vector in the note's order, scalar first:
``q = (w, x, y, z) = q0 + i q1 + j q2 + k q3``, with ``i^2 = j^2 = k^2 = ijk = -1``.
Warp's own ``wp.quat`` stores ``(x, y, z, w)`` and its ``quat_rotate`` assumes a unit
quaternion, so neither is used here. ``||q||`` is the Euclidean length and ``||q||^2 = q.q`` its
square (the note writes the squared norm as ``|q|``).

Every function is generic over the scalar type (float32 / float64): ``typing.Any`` in the
signature, constants built as ``type(w)(c)`` so no literal silently promotes or truncates. A
vector divided by a scalar is multiplied by its reciprocal instead: a division costs several
instructions on a GPU, and the kernels there are bound by instructions almost as much as by
bytes (one rounding more, well inside every tolerance).

Gradients: each ``*_vjp`` takes the function's arguments and the gradient ``g`` of its result and
returns the gradients of its arguments (a vector-Jacobian product), written out by hand: the
backward kernels run them per element, writing (never accumulating) their results.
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
def identity_like(x: Any):
    """The identity quaternion (1, 0, 0, 0) in the scalar type of x."""
    zero = type(x)(0.0)
    return wp.vector(type(x)(1.0), zero, zero, zero)


@wp.func
def nan_unless(ok: bool, x: Any):
    """1 where ``ok``, else NaN, in the scalar type of x: a row's result times it is NaN in that
    row only (a factor rather than a select or an early return, so a CPU loop stays SIMD)."""
    return wp.where(ok, type(x)(1.0), type(x)(wp.nan))


@wp.func
def nan_quaternion(x: Any):
    """(NaN, NaN, NaN, NaN) in the scalar type of x: the result of a degenerate row."""
    nan = type(x)(wp.nan)
    return wp.vector(nan, nan, nan, nan)


@wp.func
def hamilton_product(p: Any, q: Any):
    """The note's product pq = (p0 q0 - pv.qv) + (p0 qv + q0 pv + pv ^ qv)."""
    pv = vector_part(p)
    qv = vector_part(q)
    return quaternion(p[0] * q[0] - wp.dot(pv, qv), p[0] * qv + q[0] * pv + wp.cross(pv, qv))


@wp.func
def hamilton_product_vjp(p: Any, q: Any, g: Any):
    """pq is linear in each factor, and the transpose of right (left) multiplication by q (p) is
    right (left) multiplication by its conjugate: dL/dp = g q*, dL/dq = p* g."""
    return hamilton_product(g, conjugate(q)), hamilton_product(conjugate(p), g)


@wp.func
def conjugate(q: Any):
    """The note's q* = q0 - q_v."""
    return quaternion(q[0], -vector_part(q))


@wp.func
def conjugate_vjp(q: Any, g: Any):
    """Conjugation is linear and symmetric: dL/dq = g*."""
    return conjugate(g)


@wp.func
def norm_squared(q: Any):
    """The note's squared norm ||q||^2 = q0^2 + q_v . q_v (the note writes it |q|)."""
    return wp.dot(q, q)


@wp.func
def norm_squared_vjp(q: Any, g: Any):
    """d(q.q) = 2 q.dq: dL/dq = 2 g q."""
    return (type(g)(2.0) * g) * q


@wp.func
def length(v: Any):
    """||v|| for any Warp vector, without under- or overflow: the largest component is factored
    out before squaring, so a quaternion of length 1e-160 (or 1e200) still has its length.
    0 for the zero vector (then s = 0 too)."""
    m = wp.max(wp.abs(v))
    one = type(m)(1.0)
    positive = m > type(m)(0.0)
    # selects, not a branch, so a CPU loop stays SIMD; both finite at v = 0, where the root's
    # infinite slope would make a NaN gradient (0 times infinity) of any op that uses it
    s = v * (one / wp.where(positive, m, one))
    return m * wp.sqrt(wp.where(positive, wp.dot(s, s), one))


@wp.func
def norm(q: Any):
    """||q|| = sqrt(q.q): the Euclidean length, 0 for the zero quaternion."""
    return length(q)


@wp.func
def norm_vjp(q: Any, g: Any):
    """d||q|| = q.dq / ||q||: dL/dq = g q / ||q||, taken as 0 at q = 0 (not the undefined slope of
    a cone's tip)."""
    n = norm(q)
    if n > type(n)(0.0):
        return (g / n) * q
    return q * type(n)(0.0)


@wp.func
def inverse(q: Any):
    """The note's q^-1 = q* / ||q||^2 (conjugate over squared norm); NaN for the zero quaternion."""
    return conjugate(q) * (type(q[0])(1.0) / norm_squared(q))  # one division, not four


@wp.func
def inverse_vjp(q: Any, g: Any):
    """With c = q* and n = q.q: d(c/n) = dc/n - c (2 q.dq)/n^2, so dL/dq = g*/n - 2 (g.c/n^2) q."""
    r = type(q[0])(1.0) / norm_squared(q)
    return conjugate(g) * r - ((type(r)(2.0) * wp.dot(g, conjugate(q))) * (r * r)) * q


@wp.func
def normalize(q: Any):
    """The unit quaternion q / ||q||; the zero quaternion gives NaN (0/0), never a silent
    identity."""
    return q * (type(q[0])(1.0) / norm(q))


@wp.func
def normalize_vjp(q: Any, g: Any):
    """With u = q/||q||: du = (dq - u (u.dq)) / ||q||, so dL/dq = (g - (g.u) u) / ||q||, orthogonal
    to q (the result does not depend on ||q||)."""
    r = type(q[0])(1.0) / norm(q)
    u = q * r
    return (g - wp.dot(g, u) * u) * r


@wp.func
def wxyz_to_xyzw(q: Any):
    """Scalar first (w, x, y, z) to scalar last (x, y, z, w): Warp, SciPy's default, roma."""
    return wp.vector(q[1], q[2], q[3], q[0])


@wp.func
def xyzw_to_wxyz(q: Any):
    """Scalar last (x, y, z, w) to scalar first (w, x, y, z)."""
    return wp.vector(q[3], q[0], q[1], q[2])


@wp.func
def wxyz_to_xyzw_vjp(q: Any, g: Any):
    """A permutation: its transpose is the inverse permutation."""
    return xyzw_to_wxyz(g)


@wp.func
def xyzw_to_wxyz_vjp(q: Any, g: Any):
    return wxyz_to_xyzw(g)


@wp.func
def from_uniform(u: Any):
    """Shoemake's uniform rotation from three uniform numbers u in [0, 1)^3:
    (sqrt(u0) cos(2 pi u2), sqrt(1-u0) sin(2 pi u1), sqrt(1-u0) cos(2 pi u1), sqrt(u0) sin(2 pi u2)),
    uniformly distributed on the unit 3-sphere."""
    one = type(u[0])(1.0)
    two_pi = type(u[0])(2.0 * wp.pi)
    a = wp.sqrt(one - u[0])
    b = wp.sqrt(u[0])
    return wp.vector(
        b * wp.cos(two_pi * u[2]), a * wp.sin(two_pi * u[1]), a * wp.cos(two_pi * u[1]), b * wp.sin(two_pi * u[2])
    )


@wp.func
def select3(condition: bool, a: Any, b: Any):
    """``a if condition else b`` for 3-vectors, one scalar select per component (see select4)."""
    return wp.vector(wp.where(condition, a[0], b[0]), wp.where(condition, a[1], b[1]), wp.where(condition, a[2], b[2]))


@wp.func
def select4(condition: bool, a: Any, b: Any):
    """``a if condition else b`` for 4-vectors, one scalar select per component: Warp's vector
    ``wp.where`` compiles to a branch, which keeps a CPU loop from vectorising."""
    return wp.vector(
        wp.where(condition, a[0], b[0]), wp.where(condition, a[1], b[1]),
        wp.where(condition, a[2], b[2]), wp.where(condition, a[3], b[3]),
    )  # fmt: skip


@wp.func
def unit_or_x(v: Any):
    """(v / ||v||, whether v is nonzero), with the x axis for the zero vector: both selected
    values stay finite, so gradients through them do too."""
    n = length(v)
    one = type(n)(1.0)
    zero = type(n)(0.0)
    positive = n > zero
    unit = v * (one / wp.where(positive, n, one))
    return select3(positive, unit, wp.vector(one, zero, zero)), positive
