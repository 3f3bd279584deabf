"""Elementary functions written out as polynomials, for the hot kernels.

A Warp CPU kernel calls the C library for ``wp.sin``, ``wp.cos``, ``wp.atan`` and ``wp.atan2``:
each call costs more than the rest of a slerp (measured in a slerp kernel at N = 4e6 float32: atan
36 of 64 ms; three atan2 made ``to_euler`` 50 times slower than a copy) and, being a call, keeps
LLVM from vectorising the loop around it. These versions are branch-free
polynomials (Cephes' coefficients, S. L. Moshier, *Cephes Math Library*: ``atan.c``, ``sin.c``),
accurate to 1-2 ulp in float32 and float64 alike (the float64 coefficients, rounded once to the
scalar type).

They select between computed values with ``wp.where``; for input in their stated domains both
sides are finite, so Warp's generated adjoint through them is finite too.
"""

from typing import Any

import warp as wp


@wp.func
def arctan_ratio(y: Any, x: Any):
    """atan(y/x) for 0 <= y <= x, x > 0: Cephes' rational approximation r + r^3 P(r^2)/Q(r^2) of
    atan(r), r = y/x, on [0, 0.66], and atan(r) = pi/4 + atan((y - x)/(y + x)) above (one division
    either way)."""
    high = y > type(x)(0.66) * x
    r = wp.where(high, (y - x) / (y + x), y / x)
    z = r * r
    p = (
        (((type(x)(-8.750608600031904122785e-1) * z + type(x)(-1.615753718733365076637e1)) * z
          + type(x)(-7.500855792314704667340e1)) * z + type(x)(-1.228866684490136173410e2)) * z
        + type(x)(-6.485021904942025371773e1)
    )  # fmt: skip
    q = (
        ((((z + type(x)(2.485846490142306297962e1)) * z + type(x)(1.650270098316988542046e2)) * z
          + type(x)(4.328810604912902668951e2)) * z + type(x)(4.853903996359136964868e2)) * z
        + type(x)(1.945506571482613964425e2)
    )  # fmt: skip
    t = r + r * z * p / q
    # pi/4 in two parts: the second is the rounding error of the first (Cephes' MOREBITS/2)
    return wp.where(high, type(x)(0.78539816339744830962) + (t + type(x)(3.061616997868382943065e-17)), t)


@wp.func
def arctan2(y: Any, x: Any):
    """atan2(y, x) in [-pi, pi] for (y, x) != (0, 0) (the caller excludes the origin: there the
    quotient is 0/0): arctan_ratio(min(|x|, |y|), max(|x|, |y|)), then the octant. Unlike the C
    library's, atan2(-0, x < 0) is +pi (y's sign bit is not read): the same angle."""
    ax = wp.abs(x)
    ay = wp.abs(y)
    t = arctan_ratio(wp.min(ax, ay), wp.max(ax, ay))
    t = wp.where(ay > ax, type(x)(1.57079632679489661923) - t, t)
    t = wp.where(x < type(x)(0.0), type(x)(3.14159265358979323846) - t, t)
    return wp.where(y < type(x)(0.0), -t, t)


@wp.func
def sin_cos(x: Any):
    """(sin x, cos x) for any finite x: reduced to r in [-pi/4, pi/4] by the nearest multiple k of
    pi/2, with pi/2 in three parts (Cody and Waite; the first two short enough that k times them
    is exact in float32 up to |k| = 4096, in float64 far beyond), then Cephes' polynomials for
    sin r and cos r, rotated by the quadrant k mod 4. NaN for infinite or NaN x."""
    one = type(x)(1.0)
    k = wp.floor(x * type(x)(0.63661977236758134308) + type(x)(0.5))  # round(x / (pi/2))
    r = ((x - k * type(x)(1.5703125)) - k * type(x)(4.837512969970703125e-4)) - k * type(x)(7.549789954891882e-8)
    z = r * r
    sin_r = r + r * z * (
        ((((type(x)(1.58962301576546568060e-10) * z + type(x)(-2.50507477628578072866e-8)) * z
           + type(x)(2.75573136213857245213e-6)) * z + type(x)(-1.98412698295895385996e-4)) * z
         + type(x)(8.33333333332211858878e-3)) * z + type(x)(-1.66666666666666307295e-1)
    )  # fmt: skip
    cos_r = one - type(x)(0.5) * z + z * z * (
        ((((type(x)(-1.13585365213876817300e-11) * z + type(x)(2.08757008419747316778e-9)) * z
           + type(x)(-2.75573141792967388112e-7)) * z + type(x)(2.48015872888517045348e-5)) * z
         + type(x)(-1.38888888888730564116e-3)) * z + type(x)(4.16666666666665929218e-2)
    )  # fmt: skip
    quadrant = k - type(x)(4.0) * wp.floor(k * type(x)(0.25))  # 0, 1, 2 or 3
    odd = quadrant == one or quadrant == type(x)(3.0)
    s = wp.where(odd, cos_r, sin_r)
    c = wp.where(odd, sin_r, cos_r)
    s = wp.where(quadrant >= type(x)(2.0), -s, s)
    c = wp.where(quadrant == one or quadrant == type(x)(2.0), -c, c)
    return s, c
