"""Euler angles in every axis sequence, both ways, following SciPy's ``from_euler``/``as_euler``.

A sequence is three axis letters from ``xyz``, no two consecutive ones equal: lower case for
extrinsic rotations (about the fixed axes), upper case for intrinsic ones (about the moving axes),
angles in the order of the letters. With E_n(t) = (cos(t/2), sin(t/2) e_n) the rotation by t about
axis n, intrinsic ``"IJK"`` with angles (a, b, c) is E_I(a) E_J(b) E_K(c), and extrinsic
``"ijk"`` is E_k(c) E_j(b) E_i(a): the intrinsic sequence read backwards. Twelve axis orders times
the two readings give the 24 sequences; the note's ``from_euler_zxz`` is extrinsic ``"zxz"``.

The sequence is a compile-time choice: ``euler_funcs(seq)`` builds, once per sequence, a pair of
``@wp.func`` closures whose axis indices, signs and branches are ``wp.static`` constants around the
two general formulas written here once each: the product of three elementary quaternions (of two
shapes, Tait-Bryan ``ijk`` and proper Euler ``iji``) and the angle extraction of Bernardes and
Viollet, "Quaternion to Euler angles conversion: A direct, general and computationally
efficient method", PLoS ONE 17(11), 2022 (SciPy's ``as_euler``). At gimbal lock (the middle angle
0 or pi, to rounding) the third angle is 0 and the first takes the whole rotation, as in SciPy;
no warning is issued. SciPy's lock extends to 1e-7 rad from it, where setting the third angle to 0
moves the rotation by up to that much; here the lock is 8 ulps wide, so the angles reproduce the
rotation to rounding everywhere (between 8 ulps and 1e-7 from the lock they differ from SciPy's).
Angles: the outer two in (-pi, pi] (SciPy: [-pi, pi], the same angles but for -pi), the middle
one in [0, pi] (proper Euler) or [-pi/2, pi/2] (Tait-Bryan).

Sequence strings are validated by the caller (``quatbatch._euler``); here they are trusted.
"""

from __future__ import annotations

import functools
from typing import Any

import warp as wp

from .conversion import wrap_angle
from .elementary import arctan2, arctan2_first_quadrant, sin_cos
from .quaternion import nan_unless, norm_squared

#: the index of each axis letter
AXES = {"x": 0, "y": 1, "z": 2}

#: how close (radians) the middle angle must be to 0 or pi for the sequence to be at gimbal lock:
#: 8 ulps of 1 in float32 (2^-20) and float64 (2^-49), within which dropping the third angle moves
#: the rotation by no more than rounding does (SciPy's 1e-7 moves it by up to 1e-7)
GIMBAL_LOCK_FLOAT32 = 9.5367431640625e-07
GIMBAL_LOCK_FLOAT64 = 1.7763568394002505e-15


def parity(i: int, j: int, k: int) -> int:
    """+1 if (i, j, k) is a cyclic order of (0, 1, 2), -1 if an anticyclic one."""
    return (i - j) * (j - k) * (k - i) // 2


@wp.func
def tait_bryan_quaternion(a: Any, b: Any, c: Any, e: Any):
    """E_i(a) E_j(b) E_k(c) for three distinct axes, in the sequence's own coordinates
    (w, v_i, v_j, v_k), with e = +-1 the parity of (i, j, k) (e_i x e_j = e e_k):

        w   = ca cb cc - e sa sb sc      v_i = sa cb cc + e ca sb sc
        v_j = ca sb cc - e sa cb sc      v_k = ca cb sc + e sa sb cc

    with ca = cos(a/2), sa = sin(a/2) and so on."""
    h = type(a)(0.5)
    sa, ca = sin_cos(h * a)
    sb, cb = sin_cos(h * b)
    sc, cc = sin_cos(h * c)
    return wp.vector(
        ca * cb * cc - e * sa * sb * sc,
        sa * cb * cc + e * ca * sb * sc,
        ca * sb * cc - e * sa * cb * sc,
        ca * cb * sc + e * sa * sb * cc,
    )


@wp.func
def proper_euler_quaternion(a: Any, b: Any, c: Any, e: Any):
    """E_i(a) E_j(b) E_i(c), in the coordinates (w, v_i, v_j, v_k) with k the third axis and e the
    parity of (i, j, k): with p = (a + c)/2 and m = (a - c)/2,

        w = cos(b/2) cos p,  v_i = cos(b/2) sin p,  v_j = sin(b/2) cos m,  v_k = e sin(b/2) sin m

    (for ZXZ this is the note's Euler formula)."""
    h = type(a)(0.5)
    sb, cb = sin_cos(h * b)
    sp, cp = sin_cos(h * (a + c))
    sm, cm = sin_cos(h * (a - c))
    return wp.vector(cb * cp, cb * sp, sb * cm, e * sb * sm)


@functools.cache
def euler_funcs(seq: str) -> tuple[Any, Any]:
    """(from_euler, to_euler) of one sequence: ``@wp.func (angles vec3, scale) -> quaternion`` and
    ``@wp.func (q, scale) -> angles vec3``, built once per sequence. ``scale`` converts the
    angles to radians (from_euler) or from them (to_euler): 1, or pi/180 and 180/pi for degrees."""
    intrinsic = seq.isupper()
    axes = [AXES[letter] for letter in seq.lower()]
    # as an intrinsic product E_i E_j E_k, with the angles taken in this order
    i, j, k = axes if intrinsic else axes[::-1]
    order = (0, 1, 2) if intrinsic else (2, 1, 0)
    proper = i == k
    third = 3 - i - j if proper else k
    sign = float(parity(i, j, third))
    # where each of x, y, z finds its value among (w, v_i, v_j, v_k)
    slot = [0, 0, 0]
    slot[i], slot[j], slot[third] = 1, 2, 3
    form = proper_euler_quaternion if proper else tait_bryan_quaternion

    @wp.func
    def from_euler(angles: Any, scale: Any):
        r = wp.static(form)(
            scale * angles[wp.static(order[0])],
            scale * angles[wp.static(order[1])],
            scale * angles[wp.static(order[2])],
            type(scale)(wp.static(sign)),
        )
        return wp.vector(r[0], r[wp.static(slot[0])], r[wp.static(slot[1])], r[wp.static(slot[2])])

    # Bernardes and Viollet work on the extrinsic reading: an intrinsic sequence is the extrinsic
    # one of its letters reversed, with its angles reversed.
    ei, ej, ek = axes if not intrinsic else axes[::-1]
    ek = 3 - ei - ej if proper else ek
    extrinsic = not intrinsic
    e_sign = float(parity(ei, ej, ek))
    # the sign of the sum half_sum + half_diff in its angle (1 for proper Euler sequences)
    outer = 1.0 if proper else e_sign
    # at gimbal lock the first angle takes the whole rotation: 2 half_sum (middle angle 0) or
    # +-2 half_diff (middle angle pi), times ``outer`` in intrinsic sequences
    lock_first = 1.0 if extrinsic else outer
    lock_pi = -1.0 if extrinsic else 1.0
    offset = 0.0 if proper else 0.5 * 3.141592653589793

    @wp.func
    def to_euler(q: Any, scale: Any):
        w = q[0]
        zero = type(w)(0.0)
        e = type(w)(wp.static(e_sign))
        qi = q[wp.static(1 + ei)]
        qj = q[wp.static(1 + ej)]
        qk = e * q[wp.static(1 + ek)]
        # the components permuted (and, for Tait-Bryan sequences, mixed) into a proper Euler form
        if wp.static(proper):
            a = w
            b = qi
            c = qj
            d = qk
        else:
            a = w - qj
            b = qi + qk
            c = qj + w
            d = qk - qi
        middle, half_sum, half_diff, lock = euler_parts(a, b, c, d)
        plus = type(w)(wp.static(outer)) * (half_sum + half_diff)
        minus = half_sum - half_diff
        if wp.static(extrinsic):
            first = minus
            last = plus
        else:
            first = plus
            last = minus
        if lock != 0:
            whole = type(w)(2.0) * half_sum
            if lock == 2:
                whole = type(w)(wp.static(2.0 * lock_pi)) * half_diff
            first = type(w)(wp.static(lock_first)) * whole
            last = zero
        # NaN for q = 0, by a scale factor rather than an early return or a vector select (each
        # slowed this CPU kernel down five times)
        scale = scale * nan_unless(norm_squared(q) != zero, w)
        return scale * wp.vector(wrap_angle(first), middle - type(w)(wp.static(offset)), wrap_angle(last))

    return from_euler, to_euler


@wp.func
def euler_parts(a: Any, b: Any, c: Any, d: Any):
    """Bernardes and Viollet's step 2 (SciPy's ``_get_angles``), from the permuted components:
    the middle angle 2 atan2(|(c, d)|, |(a, b)|), the half sum and half difference of the outer
    two, atan2(b, a) and atan2(d, c), and the lock: 0, or 1 (2) where the middle angle is 0 (pi)
    to within ``GIMBAL_LOCK_*``, where only the half sum (difference) matters. Each atan2 is taken
    only off the origin (a constant 0 there), so no gradient is NaN."""
    zero = type(a)(0.0)
    one = type(a)(1.0)
    # the dtype's threshold: float32 is the type in which 1 + 1e-10 rounds to 1
    float32 = one + type(a)(1e-10) == one
    eps = wp.where(float32, type(a)(wp.static(GIMBAL_LOCK_FLOAT32)), type(a)(wp.static(GIMBAL_LOCK_FLOAT64)))
    # the radii by square roots taken only off the origin (there the gradient would be NaN)
    r_ab = zero
    if a * a + b * b > zero:
        r_ab = wp.sqrt(a * a + b * b)
    r_cd = zero
    if c * c + d * d > zero:
        r_cd = wp.sqrt(c * c + d * d)
    middle = type(a)(2.0) * arctan2_first_quadrant(r_cd, r_ab)
    half_sum = zero
    if r_ab > zero:
        half_sum = arctan2(b, a)
    half_diff = zero
    if r_cd > zero:
        half_diff = arctan2(d, c)
    lock = 0
    if middle <= eps:
        lock = 1
    if wp.abs(middle - type(a)(wp.pi)) <= eps:
        lock = 2
    return middle, half_sum, half_diff, lock
