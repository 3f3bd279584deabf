"""Interpolation between rotations and poses: slerp, nlerp, and the lerp of translations.

Both rotation interpolants treat a nonzero q as the rotation of q/||q|| (the non-unit policy) and
take the shorter arc: with u0 = q0/||q0|| and u1 = q1/||q1||, u1 is replaced by -u1 when
u0.u1 < 0 (the same rotation), so s = 0 gives u0 and s = 1 gives +-u1.

Slerp writes its two weights as sinc ratios, which have no 0/0 when the inputs coincide:
with theta the angle between u0 and u1 (in [0, pi/2] after the sign choice) and f(x) = sin(x)/x,

    slerp = c0 u0 + c1 u1,  c1 = sin(s theta)/sin(theta) = s f(s theta)/f(theta),
                            c0 = sin((1-s) theta)/sin(theta) = cos(s theta) - cos(theta) c1.

As theta -> 0 the weights tend to (1 - s, s): nearly equal inputs get the normalised lerp plus
its theta^2 corrections, so the result stays exact (no threshold where an approximation takes
over) and neither the value nor the gradient has a NaN. theta = 2 atan(|u1 - u0| / |u1 + u0|)
is accurate at every angle (acos(u0.u1) loses half the digits near 0).

Gradients are written by hand (the ``*_vjp`` functions; derivations in their docstrings). The
trigonometry is ``elementary``'s polynomials, without branches, so the slerp loop vectorises.
"""

from typing import Any

import warp as wp

from .elementary import arctan_ratio, sin_cos
from .quaternion import normalize_vjp

# ---------------------------------------------------------------------------------------------
# sin(x)/x and its slope, without 0/0
# ---------------------------------------------------------------------------------------------


@wp.func
def sinc_parts(sin_x: Any, x: Any):
    """(n, d) with f(x) = sin(x)/x = n/d, given sin_x = sin(x): (sin x, x), or below |x| = 0.1
    (its Taylor series 1 - x^2/6 + x^4/120 - x^6/5040 + x^8/362880, 1) (the next term is below
    3e-18). Both are computed and one selected (no branch, so the loop vectorises; the quotient
    is NaN at 0); the division is left to the caller, which may fold it into another. The
    coefficients are multiplied, not divided by: without fast-math a division by a constant
    stays a division, several times a multiplication's cost."""
    x2 = x * x
    series = type(x)(1.0) + x2 * (
        type(x)(-0.16666666666666666)
        + x2
        * (type(x)(0.008333333333333333) + x2 * (type(x)(-1.984126984126984e-4) + x2 * type(x)(2.7557319223985893e-6)))
    )
    small = wp.abs(x) < type(x)(0.1)
    return wp.where(small, series, sin_x), wp.where(small, type(x)(1.0), x)


@wp.func
def sinc_of(sin_x: Any, x: Any):
    """f(x) = sin(x)/x given sin_x = sin(x), without 0/0 (``sinc_parts``)."""
    n, d = sinc_parts(sin_x, x)
    return n / d


@wp.func
def sinc_slope(sin_x: Any, cos_x: Any, x: Any):
    """f'(x)/x = (x cos x - sin x)/x^3 given sin x and cos x: the quotient, or below |x| = 0.1
    its series -1/3 + x^2/30 - x^4/840 + x^6/45360 - x^8/3991680 (the quotient loses
    eps/x^2 to cancellation there)."""
    x2 = x * x
    series = type(x)(-0.3333333333333333) + x2 * (
        type(x)(0.03333333333333333)
        + x2
        * (
            type(x)(-1.1904761904761906e-3)
            + x2 * (type(x)(2.2045855379188714e-5) + x2 * type(x)(-2.505210838544172e-7))
        )
    )
    return wp.where(wp.abs(x) < type(x)(0.1), series, (x * cos_x - sin_x) / (x * x * x))


# ---------------------------------------------------------------------------------------------
# The shorter arc between two quaternions
# ---------------------------------------------------------------------------------------------


@wp.func
def unit(q: Any):
    """q/||q||, NaN for q = 0 (0 times infinity): the non-unit policy's rotation of q."""
    return q * (type(q[0])(1.0) / wp.sqrt(wp.dot(q, q)))


@wp.func
def arc_sign(u0: Any, u1: Any):
    """-1 where u0.u1 < 0 (then -u1 is the nearer representative of u1's rotation), else 1."""
    return wp.where(wp.dot(u0, u1) < type(u0[0])(0.0), type(u0[0])(-1.0), type(u0[0])(1.0))


@wp.func
def arc_angle(u0: Any, u1: Any):
    """The angle theta between unit vectors with u0.u1 >= 0, 2 atan(|u1 - u0| / |u1 + u0|)
    (|u1 + u0| >= sqrt(2) there, so the quotient lies in [0, 1]), and its sine
    |u1 - u0| |u1 + u0| / 2 (since |u1 - u0| = 2 sin(theta/2) and |u1 + u0| = 2 cos(theta/2))."""
    a = wp.sqrt(wp.dot(u1 - u0, u1 - u0))
    b = wp.sqrt(wp.dot(u1 + u0, u1 + u0))
    return type(a)(2.0) * arctan_ratio(a, b), type(a)(0.5) * a * b


# ---------------------------------------------------------------------------------------------
# Slerp
# ---------------------------------------------------------------------------------------------


@wp.func
def slerp_weights(theta: Any, sin_theta: Any, d: Any, s: Any):
    """(c0, c1, f(theta), sin(s theta), cos(s theta)) for slerp = c0 u0 + c1 u1, with d = u0.u1
    = cos(theta): c1 = s f(s theta)/f(theta), c0 = cos(s theta) - d c1 (see the module
    docstring); the last three for the gradient."""
    st = s * theta
    sin_st, cos_st = sin_cos(st)
    a, b = sinc_parts(sin_st, st)  # f(s theta) = a / b
    n, e = sinc_parts(sin_theta, theta)  # f(theta) = n / e, n and b never 0 (theta <= pi/2)
    f = n / e  # for the gradient (the forward pass does not use it: the compiler drops it)
    c1 = s * (a * e) / (b * n)  # one division where the two quotients took three (arithmetic-bound)
    return cos_st - d * c1, c1, f, sin_st, cos_st


@wp.func
def slerp(q0: Any, q1: Any, s: Any):
    """Spherical linear interpolation from the rotation of q0 (s = 0) to that of q1 (s = 1)
    along the shorter arc: c0 u0 + c1 u1' with u1' = +-q1/||q1|| (see the module docstring).
    A unit quaternion; NaN where q0 or q1 is zero."""
    u0 = unit(q0)
    u1 = arc_sign(u0, unit(q1)) * unit(q1)
    theta, sin_theta = arc_angle(u0, u1)
    c0, c1, _f, _sin_st, _cos_st = slerp_weights(theta, sin_theta, wp.dot(u0, u1), s)
    return c0 * u0 + c1 * u1


@wp.func
def slerp_vjp(q0: Any, q1: Any, s: Any, g: Any):
    """Gradients of slerp, finite at every angle (coincident inputs included).

    With G0 = g.u0, G1 = g.u1' and the weights as functions of (s, theta):

    * dL/ds = G0 dc0/ds + G1 dc1/ds, with dc1/ds = cos(s theta)/f(theta) and
      dc0/ds = -theta sin(s theta) - d dc1/ds;
    * theta = acos(u0.u1') on the sphere, so dtheta/du0 = -u1'/sin(theta): the theta part of the
      gradient is -H u1' (and -H u0 for u1') with H = G0 h0 + G1 h1, h_k = (dc_k/dtheta)/sin(theta).
      Using f'(x) = x g(x) (``sinc_slope``): h1 = s (s^2 g(s theta) f(theta) - f(s theta) g(theta))
      / f(theta)^3 and h0 = (1 - s) c1 - d h1, both finite at theta = 0, where the tangent
      directions they multiply vanish;
    * the direct parts are c0 g (for u0) and c1 g (for u1'); each u gradient is then projected
      through the normalisation (``normalize_vjp``), and u1' = sign u1 multiplies q1's by sign."""
    u0 = unit(q0)
    sign = arc_sign(u0, unit(q1))
    u1 = sign * unit(q1)
    theta, sin_theta = arc_angle(u0, u1)
    d = wp.dot(u0, u1)
    c0, c1, f, sin_st, cos_st = slerp_weights(theta, sin_theta, d, s)
    st = s * theta
    f_st = sinc_of(sin_st, st)
    g0 = wp.dot(g, u0)
    g1 = wp.dot(g, u1)
    dc1_ds = cos_st / f
    ds = g1 * dc1_ds - g0 * (theta * sin_st + d * dc1_ds)
    h1 = s * (s * s * sinc_slope(sin_st, cos_st, st) * f - f_st * sinc_slope(sin_theta, d, theta)) / (f * f * f)
    h0 = (type(s)(1.0) - s) * c1 - d * h1
    h = g0 * h0 + g1 * h1
    dq0 = normalize_vjp(q0, c0 * g - h * u1)
    dq1 = normalize_vjp(q1, sign * (c1 * g - h * u0))
    return dq0, dq1, ds


# ---------------------------------------------------------------------------------------------
# Nlerp
# ---------------------------------------------------------------------------------------------


@wp.func
def nlerp(q0: Any, q1: Any, s: Any):
    """The normalised lerp ((1 - s) u0 + s u1') / ||...|| along the shorter arc: cheaper than
    slerp, the same path, not at constant speed. Its norm never vanishes (u0.u1' >= 0)."""
    u0 = unit(q0)
    u1 = arc_sign(u0, unit(q1)) * unit(q1)
    return unit((type(s)(1.0) - s) * u0 + s * u1)


@wp.func
def nlerp_vjp(q0: Any, q1: Any, s: Any, g: Any):
    """With v = (1 - s) u0 + s u1': dL/dv = (g - (g.r) r)/||v|| (r = v/||v||), then
    dL/du0 = (1 - s) dL/dv, dL/du1' = s dL/dv and dL/ds = dL/dv.(u1' - u0), each u gradient
    projected through its normalisation."""
    u0 = unit(q0)
    sign = arc_sign(u0, unit(q1))
    u1 = sign * unit(q1)
    v = (type(s)(1.0) - s) * u0 + s * u1
    gv = normalize_vjp(v, g)
    dq0 = normalize_vjp(q0, (type(s)(1.0) - s) * gv)
    dq1 = normalize_vjp(q1, (sign * s) * gv)
    return dq0, dq1, wp.dot(gv, u1 - u0)


# ---------------------------------------------------------------------------------------------
# Poses: slerp for the rotation, lerp for the translation
# ---------------------------------------------------------------------------------------------


@wp.func
def lerp(t0: Any, t1: Any, s: Any):
    """(1 - s) t0 + s t1: exactly t0 at s = 0 and t1 at s = 1."""
    return (type(s)(1.0) - s) * t0 + s * t1


@wp.func
def interpolate_poses(q0: Any, t0: Any, q1: Any, t1: Any, s: Any):
    """The pose between (q0, t0) (s = 0) and (q1, t1) (s = 1): slerp of the rotations, lerp of
    the translations (the rotation and the translation interpolated independently)."""
    return slerp(q0, q1, s), lerp(t0, t1, s)


@wp.func
def interpolate_poses_vjp(q0: Any, t0: Any, q1: Any, t1: Any, s: Any, gq: Any, gt: Any):
    """Slerp's gradients, plus the lerp's: (1 - s) gt, s gt, and gt.(t1 - t0) for s."""
    dq0, dq1, ds = slerp_vjp(q0, q1, s, gq)
    return dq0, (type(s)(1.0) - s) * gt, dq1, s * gt, ds + wp.dot(gt, t1 - t0)
