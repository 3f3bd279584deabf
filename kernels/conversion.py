"""Conversions between quaternions and axis-angle, rotation vectors, rotation matrices, the 6D
representation and ZXZ Euler angles (every other Euler sequence: ``euler.py``).

Quaternion -> matrix lives in ``rotation.py`` beside the matrix rotation form that uses it.
Degenerate input (a zero quaternion, a zero axis with a nonzero angle) gives NaN in its own
result; branches keep both sides finite so the backward pass never turns a guarded value into a
NaN gradient.
"""

from typing import Any

import warp as wp

from .elementary import arctan2, arctan2_first_quadrant, sin_cos
from .quaternion import (
    length,
    nan_unless,
    norm,
    normalize,
    normalize_vjp,
    quaternion,
    select3,
    select4,
    unit_or_x,
    vector_part,
)


@wp.func
def nan_vector3(x: Any):
    """(NaN, NaN, NaN) in the scalar type of x: the result of a degenerate row."""
    nan = type(x)(wp.nan)
    return wp.vector(nan, nan, nan)


@wp.func
def from_axis_angle(axis: Any, angle: Any):
    """The note's r = cos(t/2) + sin(t/2) (l i + m j + n k), with (l, m, n) = axis/||axis||.

    A zero angle gives the identity whatever the axis, a zero axis included (rotation vectors of
    length zero are common input); a zero axis with a nonzero angle is degenerate (NaN). Written
    with selects and polynomial sines (``elementary``): a CPU loop of it vectorises."""
    n, nonzero = unit_or_x(axis)
    s, c = sin_cos(type(angle)(0.5) * angle)
    return quaternion(c, s * n) * nan_unless(nonzero or angle == type(angle)(0.0), angle)


@wp.func
def to_axis_angle(q: Any):
    """(axis, angle) of the rotation of q/||q||: angle = 2 atan2(||u||, |w|) in [0, pi], a unit
    axis (sign chosen so that w >= 0), and the axis (1, 0, 0) for the identity; NaN for q = 0.
    Selects, not branches, with arguments kept finite (the polynomial atan2 excludes (0, 0))."""
    w = q[0]
    zero = type(w)(0.0)
    one = type(w)(1.0)
    u = vector_part(q)
    s = length(u)  # scaled: ||u|| of 1e-160 would underflow as sqrt(u.u), and the axis with it
    nonzero = norm(q) > zero
    angle = type(w)(2.0) * arctan2_first_quadrant(s, wp.where(nonzero, wp.abs(w), one))
    sign = wp.where(w < zero, -one, one)
    axis = select3(s > zero, u * (sign / wp.where(s > zero, s, one)), wp.vector(one, zero, zero))
    nan = nan_unless(nonzero, w)
    return axis * nan, angle * nan


@wp.func
def horn_matrix(m: Any):
    """Horn's symmetric 4x4 N(M), linear in M, with q.N(M)q = trace(R(q)^T M) for a unit q: its
    top eigenvector is the quaternion of the rotation nearest M (in the Frobenius norm, the polar
    factor of M when det M > 0). For M = R(p) exactly, N = 4 p p^T - I."""
    return wp.matrix(
        m[0, 0] + m[1, 1] + m[2, 2], m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1],
        m[2, 1] - m[1, 2], m[0, 0] - m[1, 1] - m[2, 2], m[0, 1] + m[1, 0], m[0, 2] + m[2, 0],
        m[0, 2] - m[2, 0], m[0, 1] + m[1, 0], m[1, 1] - m[0, 0] - m[2, 2], m[1, 2] + m[2, 1],
        m[1, 0] - m[0, 1], m[0, 2] + m[2, 0], m[1, 2] + m[2, 1], m[2, 2] - m[0, 0] - m[1, 1],
        shape=(4, 4),
    )  # fmt: skip


@wp.func
def cofactors(x: Any):
    """The cofactor matrix C of a 3x3 x: x C^T = det(x) I, so x^-T = C / det(x)."""
    return wp.matrix(
        x[1, 1] * x[2, 2] - x[1, 2] * x[2, 1], x[1, 2] * x[2, 0] - x[1, 0] * x[2, 2], x[1, 0] * x[2, 1] - x[1, 1] * x[2, 0],
        x[0, 2] * x[2, 1] - x[0, 1] * x[2, 2], x[0, 0] * x[2, 2] - x[0, 2] * x[2, 0], x[0, 1] * x[2, 0] - x[0, 0] * x[2, 1],
        x[0, 1] * x[1, 2] - x[0, 2] * x[1, 1], x[0, 2] * x[1, 0] - x[0, 0] * x[1, 2], x[0, 0] * x[1, 1] - x[0, 1] * x[1, 0],
        shape=(3, 3),
    )  # fmt: skip


@wp.func
def inverse_transpose(x: Any):
    """x^-T = C / det(x), C the cofactor matrix."""
    c = cofactors(x)
    return c * (type(x[0, 0])(1.0) / (x[0, 0] * c[0, 0] + x[0, 1] * c[0, 1] + x[0, 2] * c[0, 2]))


@wp.func
def scaled_newton_step(x: Any):
    """One step of Higham's Newton iteration for the polar factor, X <- (z X + X^-T / z) / 2
    with the Frobenius scaling z^2 = t = ||X^-1|| / ||X||, written (t X + X^-T) / (2 sqrt t)."""
    inv_t = inverse_transpose(x)
    t = wp.sqrt(wp.ddot(inv_t, inv_t) / wp.ddot(x, x))
    return (t * x + inv_t) * (type(t)(0.5) / wp.sqrt(t))


@wp.func
def newton_step(x: Any):
    """The same step unscaled, X <- (X + X^-T) / 2: once the scale is 1, it needs no roots."""
    return type(x[0, 0])(0.5) * (x + inverse_transpose(x))


@wp.func
def polar_rotation(m: Any):
    """The orthogonal polar factor U V^T of a 3x3 m with det m > 0 (the rotation nearest m in the
    Frobenius norm), by Higham's Newton iteration with the Frobenius scaling for three steps (it
    shrinks the condition quickly) and without for three more (the scale is 1 by then). It
    converges quadratically whatever the condition of m: the six steps reach rounding on
    float64 Gaussian matrices (measured over 2e5), and a rotation matrix is a fixed point. No
    branch, so a CPU loop of it vectorises; the scaling costs the square roots and a division,
    which is why the last steps go without it."""
    x = scaled_newton_step(scaled_newton_step(scaled_newton_step(m)))
    return newton_step(newton_step(newton_step(x)))


@wp.func
def quaternion_of_rotation(r: Any):
    """The unit quaternion (w >= 0) of a rotation matrix r, by Shepperd's method: the column of
    N(r) + I = 4 q q^T (N is ``horn_matrix``) with the largest diagonal t_k = 4 q_k^2 >= 1, which
    is 4 q_k q, normalised (robust at every angle). The column is picked with scalar selects
    rather than branches, so a CPU loop vectorises (Warp's vector ``wp.where`` is a branch:
    ``select4``). The column's entries are at most 4 for a rotation: the plain root cannot
    overflow. No check: r must be a rotation."""
    a = horn_matrix(r)
    one = type(r[0, 0])(1.0)
    q = wp.vector(a[0, 0] + one, a[1, 0], a[2, 0], a[3, 0])
    best = q[0]
    q = select4(a[1, 1] + one > best, wp.vector(a[0, 1], a[1, 1] + one, a[2, 1], a[3, 1]), q)
    best = wp.max(best, a[1, 1] + one)
    q = select4(a[2, 2] + one > best, wp.vector(a[0, 2], a[1, 2], a[2, 2] + one, a[3, 2]), q)
    best = wp.max(best, a[2, 2] + one)
    q = select4(a[3, 3] + one > best, wp.vector(a[0, 3], a[1, 3], a[2, 3], a[3, 3] + one), q)
    sign = wp.where(q[0] < type(one)(0.0), -one, one)
    return q * (sign / wp.sqrt(wp.dot(q, q)))


@wp.func
def from_matrix(m: Any):
    """The unit quaternion (w >= 0) of the rotation nearest M: the polar factor of M (SciPy's
    from_matrix), so a scaled or skewed rotation matrix gives its rotation exactly
    (from_matrix(2 R) is R). NaN where det M <= 0 (a reflection, or singular) or M is not finite.

    ``polar_rotation`` gives the rotation R, ``quaternion_of_rotation`` its quaternion. That
    quaternion is also the top eigenvector of N(M), which is what ``from_matrix_vjp``
    differentiates."""
    q = quaternion_of_rotation(polar_rotation(m))
    det = wp.determinant(m)
    return q * nan_unless(det > type(det)(0.0), det)  # NaN compares false


@wp.func
def from_matrix_vjp(m: Any, g: Any):
    """dL/dM for q = the top unit eigenvector of N(M) (the forward's scaling and shift leave it
    unchanged). Eigenvector perturbation: dq = (l I - N)^+ N(dM) q with l = q.N q, so with
    w = (l I - N + q q^T)^-1 (g - (g.q) q) (the q q^T term makes the matrix invertible and maps
    q's complement to itself), dL = w.N(dM)q = N(dM) : S for S = (w q^T + q w^T)/2, and the
    transpose of the linear map M -> N(M) takes S to dL/dM."""
    q = from_matrix(m)
    n = horn_matrix(m)
    lam = wp.dot(q, n @ q)
    b = lam * wp.identity(n=4, dtype=type(lam)) - n + wp.outer(q, q)
    w = wp.inverse(b) @ (g - wp.dot(g, q) * q)
    return horn_matrix_transpose(type(lam)(0.5) * (wp.outer(w, q) + wp.outer(q, w)))


@wp.func
def horn_matrix_transpose(s: Any):
    """The transpose of the linear map M -> N(M) (``horn_matrix``) applied to a symmetric 4x4 S:
    the 3x3 matrix G with G : dM = S : N(dM) for every dM (the gradient of L = S : N(M))."""
    two = type(s[0, 0])(2.0)
    return wp.matrix(
        s[0, 0] + s[1, 1] - s[2, 2] - s[3, 3], two * (s[1, 2] - s[0, 3]), two * (s[0, 2] + s[1, 3]),
        two * (s[0, 3] + s[1, 2]), s[0, 0] - s[1, 1] + s[2, 2] - s[3, 3], two * (s[2, 3] - s[0, 1]),
        two * (s[1, 3] - s[0, 2]), two * (s[0, 1] + s[2, 3]), s[0, 0] - s[1, 1] - s[2, 2] + s[3, 3],
        shape=(3, 3),
    )  # fmt: skip


@wp.func
def horn_matrix_vjp(m: Any, g: Any):
    """N(M) is linear and symmetric in its entries' structure: dL/dM = N^T((G + G^T)/2)."""
    return horn_matrix_transpose(type(g[0, 0])(0.5) * (g + wp.transpose(g)))


@wp.func
def from_euler_zxz(phi: Any, theta: Any, psi: Any):
    """The note's Euler formula: phi about Z, then theta about X, then psi about Z (fixed axes):
    r = cos(t/2) cos(p/2 + s/2) + sin(t/2) cos(p/2 - s/2) i
        + sin(t/2) sin(s/2 - p/2) j + cos(t/2) sin(p/2 + s/2) k."""
    half = type(theta)(0.5)
    st, ct = sin_cos(half * theta)
    sp, cp = sin_cos(half * (phi + psi))
    sm, cm = sin_cos(half * (phi - psi))
    return wp.vector(ct * cp, st * cm, -st * sm, ct * sp)


@wp.func
def wrap_angle(a: Any):
    """a (in (-2 pi, 2 pi]) wrapped into (-pi, pi]. Selects, not branches: an early return in a
    Warp function slows the whole CPU kernel around it (to_euler ran 3.5 times slower)."""
    pi = type(a)(wp.pi)
    two_pi = type(a)(2.0) * pi
    return wp.where(a > pi, a - two_pi, wp.where(a <= -pi, a + two_pi, a))


@wp.func
def to_euler_zxz(q: Any):
    """(phi, theta, psi) with theta in [0, pi] that ``from_euler_zxz`` maps to the rotation of q.

    Inverting the note's formula: a = (phi + psi)/2 = atan2(z, w), b = (psi - phi)/2 = atan2(y, x),
    theta = 2 atan2(|(x, y)|, |(w, z)|). At gimbal lock one of a, b is undetermined and is set
    to 0 (a constant, so its gradient is 0, not the NaN of atan2(0, 0)); only phi + psi (or
    psi - phi) then matters, and it is exact. NaN for q = 0."""
    w = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    zero = type(w)(0.0)
    one = type(w)(1.0)
    wz = wp.vector(w, z)
    xy = wp.vector(x, y)
    has_wz = length(wz) > zero
    has_xy = length(xy) > zero
    # an undetermined half-angle's atan2 gets (0, 1), so it is 0, and every argument stays finite
    a = arctan2(wp.where(has_wz, z, zero), wp.where(has_wz, w, one))
    b = arctan2(wp.where(has_xy, y, zero), wp.where(has_xy, x, one))
    theta = type(w)(2.0) * arctan2_first_quadrant(length(xy), wp.where(has_wz, length(wz), one))
    nan = nan_unless(has_wz or has_xy, w)
    return wp.vector(wrap_angle(a - b), theta, wrap_angle(a + b)) * nan


# ---------------------------------------------------------------------------------------------
# Rotation vectors (axis times angle): the exponential and logarithm maps, SciPy's conventions
# ---------------------------------------------------------------------------------------------


@wp.func
def from_rotvec(v: Any):
    """The unit quaternion (cos(t/2), sin(t/2) v/t) of the rotation vector v, t = |v| (SciPy's
    from_rotvec: any length, w may be negative beyond t = pi). Below t = 0.01 both factors are
    their Taylor series in t^2 = v.v (cos(t/2) = 1 - t^2/8 + t^4/384 - t^6/46080,
    sin(t/2)/t = 1/2 - t^2/48 + t^4/3840 - t^6/645120: exact to rounding there), so no square
    root is taken and the gradient at v = 0 is exact."""
    t2 = wp.dot(v, v)
    one = type(t2)(1.0)
    half = type(t2)(0.5)
    if t2 < type(t2)(1e-4):
        w = one - t2 / type(t2)(8.0) * (one - t2 / type(t2)(48.0) * (one - t2 / type(t2)(120.0)))
        k = half * (one - t2 / type(t2)(24.0) * (one - t2 / type(t2)(80.0) * (one - t2 / type(t2)(168.0))))
    else:
        t = length(v)
        s, c = sin_cos(half * t)
        w = c
        k = s / t
    return quaternion(w, k * v)


@wp.func
def canonical_sign(q: Any):
    """-1 or 1, making s q canonical as SciPy's as_quat(canonical=True) is: w > 0, or w = 0 and
    the first nonzero of x, y, z positive."""
    zero = type(q[0])(0.0)
    flip = q[0] < zero
    if q[0] == zero:
        flip = q[1] < zero or (q[1] == zero and (q[2] < zero or (q[2] == zero and q[3] < zero)))
    return wp.where(flip, type(q[0])(-1.0), type(q[0])(1.0))


@wp.func
def to_rotvec(q: Any):
    """The rotation vector (t u/|u|) of the rotation of q/|q|, angle t = 2 atan2(|u|, w) in
    [0, pi] after making q canonical (``canonical_sign``; SciPy's as_rotvec), so an angle of
    exactly pi gives SciPy's sign too. Where |u| < 0.01 w the factor t/|u| is its series
    (2/w)(1 - x^2/3 + x^4/5 - x^6/7 + x^8/9) in x^2 = u.u/w^2 (no square root: the gradient at
    the identity is exact); atan2 keeps the angle exact up to pi. NaN for q = 0. No early
    returns: they slow Warp's CPU kernels down several times."""
    c = canonical_sign(q)
    w = c * q[0]
    u = c * vector_part(q)
    s2 = wp.dot(u, u)
    one = type(w)(1.0)
    if s2 < type(w)(1e-4) * (w * w):
        x2 = s2 / (w * w)
        k = (type(w)(2.0) / w) * (
            one - x2 * (one / type(w)(3.0) - x2 * (one / type(w)(5.0) - x2 * (one / type(w)(7.0) - x2 / type(w)(9.0))))
        )
    else:
        s = wp.sqrt(s2)
        # w >= 0 (canonical); NaN for q = 0 (atan2 of the origin is 0/0)
        k = type(w)(2.0) * arctan2_first_quadrant(s, w) / s
    return k * u


# ---------------------------------------------------------------------------------------------
# The 6D representation (Zhou, Barnes, Lu, Yang, Li, "On the Continuity of Rotation
# Representations in Neural Networks", CVPR 2019), in pytorch3d's row layout
# ---------------------------------------------------------------------------------------------


@wp.func
def matrix_from_6d(x: Any):
    """Gram-Schmidt on the two 3-vectors a1 = x[0:3], a2 = x[3:6]: b1 = a1/|a1|,
    b2 = normalise(a2 - (b1.a2) b1), b3 = b1 x b2, returned as the rows of the matrix
    (pytorch3d's rotation_6d_to_matrix). NaN where a1 = 0 or a2 - (b1.a2) b1 = 0 (a2 = 0, or a
    multiple of a1 with no rounding left); ill-conditioned as a2 nears the direction of a1."""
    a1 = wp.vector(x[0], x[1], x[2])
    a2 = wp.vector(x[3], x[4], x[5])
    b1 = normalize(a1)
    b2 = normalize(a2 - wp.dot(b1, a2) * b1)
    # a NaN in b2 (a2 - (b1.a2) b1 = 0, or a1 = 0) makes the whole matrix NaN, not two rows: by a
    # factor 1 + 0 b2[0], NaN exactly then (an early return, a select of matrices or wp.isnan
    # each slowed this CPU kernel down three to four times)
    whole = type(x[0])(1.0) + type(x[0])(0.0) * b2[0]
    return wp.matrix_from_rows(whole * b1, b2, wp.cross(b1, b2))


@wp.func
def matrix_from_6d_vjp(x: Any, g: Any):
    """With G's rows g1, g2, g3 and c = a2 - (b1.a2) b1: b3 = b1 x b2 gives
    dL/db1 = g1 + b2 x g3 and dL/db2 = g2 + g3 x b1; then dL/dc = normalize_vjp(c, dL/db2),
    dL/da2 = dL/dc - (dL/dc.b1) b1, dL/db1 -= (b1.a2) dL/dc + (dL/dc.b1) a2, and
    dL/da1 = normalize_vjp(a1, dL/db1)."""
    a1 = wp.vector(x[0], x[1], x[2])
    a2 = wp.vector(x[3], x[4], x[5])
    b1 = normalize(a1)
    c = a2 - wp.dot(b1, a2) * b1
    b2 = normalize(c)
    g1 = wp.vector(g[0, 0], g[0, 1], g[0, 2])
    g2 = wp.vector(g[1, 0], g[1, 1], g[1, 2])
    g3 = wp.vector(g[2, 0], g[2, 1], g[2, 2])
    gc = normalize_vjp(c, g2 + wp.cross(g3, b1))
    gb1 = g1 + wp.cross(b2, g3) - wp.dot(b1, a2) * gc - wp.dot(gc, b1) * a2
    ga1 = normalize_vjp(a1, gb1)
    ga2 = gc - wp.dot(gc, b1) * b1
    return wp.vector(ga1[0], ga1[1], ga1[2], ga2[0], ga2[1], ga2[2])


@wp.func
def matrix_to_6d(m: Any):
    """The first two rows of m, (m00, m01, m02, m10, m11, m12) (pytorch3d's
    matrix_to_rotation_6d): the inverse of ``matrix_from_6d`` on rotation matrices."""
    return wp.vector(m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2])


@wp.func
def matrix_to_6d_vjp(m: Any, g: Any):
    """A selection: its transpose puts g back into the first two rows."""
    zero = type(g[0])(0.0)
    return wp.matrix(g[0], g[1], g[2], g[3], g[4], g[5], zero, zero, zero, shape=(3, 3))
