"""Conversions between quaternions and axis-angle, rotation matrices and ZXZ Euler angles.

Quaternion -> matrix lives in ``rotation.py`` beside the matrix rotation form that uses it.
Degenerate input (a zero quaternion, a zero axis with a nonzero angle) gives NaN in its own
result; branches keep both sides finite so the backward pass never turns a guarded value into a
NaN gradient.
"""

from typing import Any

import warp as wp

from .quaternion import norm, norm_squared, normalize, quaternion, vector_part


@wp.func
def nan_vector3(x: Any):
    """(NaN, NaN, NaN) in the scalar type of x: the result of a degenerate row."""
    nan = type(x)(wp.nan)
    return wp.vector(nan, nan, nan)


@wp.func
def from_axis_angle(axis: Any, angle: Any):
    """The note's r = cos(t/2) + sin(t/2) (l i + m j + n k), with (l, m, n) = axis/|axis|.

    A zero angle gives the identity whatever the axis, a zero axis included (rotation vectors of
    length zero are common input); a zero axis with a nonzero angle is degenerate (NaN)."""
    zero = type(angle)(0.0)
    half = type(angle)(0.5) * angle
    if norm_squared(axis) == zero:
        if angle == zero:
            return wp.vector(type(angle)(1.0), zero, zero, zero)
        return quaternion(type(angle)(wp.nan), nan_vector3(angle))
    return quaternion(wp.cos(half), wp.sin(half) * normalize(axis))


@wp.func
def to_axis_angle(q: Any):
    """(axis, angle) of the rotation of q/|q|: angle = 2 atan2(|u|, |w|) in [0, pi], a unit axis
    (sign chosen so that w >= 0), and the axis (1, 0, 0) for the identity; NaN for q = 0."""
    w = q[0]
    zero = type(w)(0.0)
    if norm_squared(q) == zero:
        return nan_vector3(w), type(w)(wp.nan)
    u = vector_part(q)
    s = norm(u)
    angle = type(w)(2.0) * wp.atan2(s, wp.abs(w))
    if s > zero:
        sign = wp.where(w < zero, type(w)(-1.0), type(w)(1.0))
        return (sign / s) * u, angle
    return wp.vector(type(w)(1.0), zero, zero), angle


@wp.func
def from_matrix(m: Any):
    """The unit quaternion (w >= 0) of a rotation matrix, robust at every angle (Shepperd's
    method, as SciPy does it): of 4w^2, 4x^2, 4y^2, 4z^2, all computable from m, take the
    largest, and read the other components from the off-diagonal sums or differences divided
    by it. The input is taken to be a rotation matrix; others give a nearby rotation."""
    one = type(m[0, 0])(1.0)
    two = type(m[0, 0])(2.0)
    t = m[0, 0] + m[1, 1] + m[2, 2]
    if t >= m[0, 0] and t >= m[1, 1] and t >= m[2, 2]:
        q = wp.vector(one + t, m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1])
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        q = wp.vector(m[2, 1] - m[1, 2], one + two * m[0, 0] - t, m[1, 0] + m[0, 1], m[2, 0] + m[0, 2])
    elif m[1, 1] >= m[2, 2]:
        q = wp.vector(m[0, 2] - m[2, 0], m[1, 0] + m[0, 1], one + two * m[1, 1] - t, m[2, 1] + m[1, 2])
    else:
        q = wp.vector(m[1, 0] - m[0, 1], m[2, 0] + m[0, 2], m[2, 1] + m[1, 2], one + two * m[2, 2] - t)
    q = normalize(q)
    if q[0] < type(t)(0.0):
        q = -q
    return q


@wp.func
def from_euler_zxz(phi: Any, theta: Any, psi: Any):
    """The note's Euler formula: phi about Z, then theta about X, then psi about Z (fixed axes):
    r = cos(t/2) cos(p/2 + s/2) + sin(t/2) cos(p/2 - s/2) i
        + sin(t/2) sin(s/2 - p/2) j + cos(t/2) sin(p/2 + s/2) k."""
    half = type(theta)(0.5)
    ct = wp.cos(half * theta)
    st = wp.sin(half * theta)
    plus = half * (phi + psi)
    minus = half * (phi - psi)
    return wp.vector(ct * wp.cos(plus), st * wp.cos(minus), -st * wp.sin(minus), ct * wp.sin(plus))


@wp.func
def wrap_angle(a: Any):
    """a (in (-2 pi, 2 pi]) wrapped into (-pi, pi]."""
    pi = type(a)(wp.pi)
    if a > pi:
        return a - type(a)(2.0) * pi
    if a <= -pi:
        return a + type(a)(2.0) * pi
    return a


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
    r_xy = x * x + y * y
    r_wz = w * w + z * z
    if r_xy + r_wz == zero:
        return nan_vector3(w)
    a = zero
    if r_wz > zero:
        a = wp.atan2(z, w)
    b = zero
    if r_xy > zero:
        b = wp.atan2(y, x)
    theta = type(w)(2.0) * wp.atan2(norm(wp.vector(x, y)), norm(wp.vector(w, z)))
    return wp.vector(wrap_angle(a - b), theta, wrap_angle(a + b))
