"""Elementary functions written out as polynomials, for the hot kernels.

A Warp CPU kernel calls the C library for ``wp.sin``, ``wp.cos``, ``wp.atan`` and ``wp.atan2``:
each call costs more than the rest of a slerp (measured in a slerp kernel at N = 4e6 float32: atan
36 of 64 ms; three atan2 made ``to_euler`` 50 times slower than a copy) and, being a call, keeps
LLVM from vectorising the loop around it. These versions are branch-free
polynomials (Cephes' coefficients, S. L. Moshier, *Cephes Math Library*), accurate to 1-2 ulp,
overloaded per scalar type: float64 takes ``atan.c``'s rational function and ``sin.c``'s
degree-6 polynomials, float32 ``atanf.c``'s and ``sinf.c``'s shorter ones (no second division
in atan, half the terms in sin and cos: the float32 conversions and slerp are arithmetic-bound
on the CPU). Half precision computes in float32.

They select between computed values with ``wp.where``; for input in their stated domains both
sides are finite, so Warp's generated adjoint through them is finite too.
"""

from typing import Any

import warp as wp


@wp.func
def arctan_ratio(y: wp.float64, x: wp.float64):
    """atan(y/x) for 0 <= y <= x, x > 0: Cephes' rational approximation r + r^3 P(r^2)/Q(r^2) of
    atan(r), r = y/x, on [0, 0.66], and atan(r) = pi/4 + atan((y - x)/(y + x)) above (``atan.c``)."""
    high = y > wp.float64(0.66) * x
    r = wp.where(high, y - x, y) / wp.where(high, y + x, x)  # one division: LLVM keeps both of two quotients
    z = r * r
    p = (
        (((wp.float64(-8.750608600031904122785e-1) * z + wp.float64(-1.615753718733365076637e1)) * z
          + wp.float64(-7.500855792314704667340e1)) * z + wp.float64(-1.228866684490136173410e2)) * z
        + wp.float64(-6.485021904942025371773e1)
    )  # fmt: skip
    q = (
        ((((z + wp.float64(2.485846490142306297962e1)) * z + wp.float64(1.650270098316988542046e2)) * z
          + wp.float64(4.328810604912902668951e2)) * z + wp.float64(4.853903996359136964868e2)) * z
        + wp.float64(1.945506571482613964425e2)
    )  # fmt: skip
    t = r + r * z * p / q
    # pi/4 in two parts: the second is the rounding error of the first (Cephes' MOREBITS/2)
    return wp.where(high, wp.float64(0.78539816339744830962) + (t + wp.float64(3.061616997868382943065e-17)), t)


@wp.func
def arctan_ratio(y: wp.float32, x: wp.float32):  # noqa: F811 (the float32 overload)
    """The same in float32: Cephes' ``atanf.c``, one polynomial in r^2 on [0, tan(pi/8)] and
    pi/4 + atan((y - x)/(y + x)) above; one division."""
    high = y > wp.float32(0.414213562373095) * x
    r = wp.where(high, y - x, y) / wp.where(high, y + x, x)  # one division: LLVM keeps both of two quotients
    z = r * r
    # Estrin's split of the polynomial, two short chains instead of one of four: the
    # vectorised conversion loops wait on latency (to_euler ran 5% faster)
    zz = z * z
    p = (wp.float32(1.99777106478e-1) * z + wp.float32(-3.33329491539e-1)) + zz * (
        wp.float32(8.05374449538e-2) * z + wp.float32(-1.38776856032e-1)
    )
    t = p * (z * r) + r
    return wp.where(high, wp.float32(0.78539816339744830962) + t, t)


@wp.func
def arctan2_first_quadrant(y: Any, x: Any):
    """atan2(y, x) in [0, pi/2] for y, x >= 0, not both 0: arctan_ratio(min(x, y), max(x, y)),
    reflected about pi/4 where y > x. The angles of lengths (a rotation's half angle from ||u||
    and |w|, the Euler middle angle) need no more; ``arctan2`` adds the signs' octants."""
    t = arctan_ratio(wp.min(x, y), wp.max(x, y))
    return wp.where(y > x, type(x)(1.57079632679489661923) - t, t)


@wp.func
def arctan2(y: Any, x: Any):
    """atan2(y, x) in [-pi, pi] for (y, x) != (0, 0) (the caller excludes the origin: there the
    quotient is 0/0): ``arctan2_first_quadrant(|y|, |x|)``, then the signs' quadrant. Unlike the
    C library's, atan2(-0, x < 0) is +pi (y's sign bit is not read): the same angle."""
    t = arctan2_first_quadrant(wp.abs(y), wp.abs(x))
    t = wp.where(x < type(x)(0.0), type(x)(3.14159265358979323846) - t, t)
    return wp.where(y < type(x)(0.0), -t, t)


@wp.func
def quarter_turns(x: Any):
    """(r, k) with x = r + k pi/2, r in [-pi/4, pi/4]: k the nearest multiple, pi/2 in three parts
    (Cody and Waite; the first two short enough that k times them is exact in float32 up to
    |k| = 4096, in float64 far beyond)."""
    k = wp.floor(x * type(x)(0.63661977236758134308) + type(x)(0.5))  # round(x / (pi/2))
    r = ((x - k * type(x)(1.5703125)) - k * type(x)(4.837512969970703125e-4)) - k * type(x)(7.549789954891882e-8)
    return r, k


@wp.func
def by_quadrant(sin_r: Any, cos_r: Any, k: Any):
    """(sin x, cos x) from sin r and cos r for x = r + k pi/2: rotated by the quadrant k mod 4."""
    one = type(k)(1.0)
    quadrant = k - type(k)(4.0) * wp.floor(k * type(k)(0.25))  # 0, 1, 2 or 3
    odd = quadrant == one or quadrant == type(k)(3.0)
    s = wp.where(odd, cos_r, sin_r)
    c = wp.where(odd, sin_r, cos_r)
    s = wp.where(quadrant >= type(k)(2.0), -s, s)
    c = wp.where(quadrant == one or quadrant == type(k)(2.0), -c, c)
    return s, c


@wp.func
def sin_cos(x: wp.float64):
    """(sin x, cos x) for any finite x: reduced to r in [-pi/4, pi/4] (``quarter_turns``), then
    Cephes' ``sin.c`` polynomials for sin r and cos r, rotated by the quadrant. NaN for infinite
    or NaN x."""
    r, k = quarter_turns(x)
    z = r * r
    sin_r = r + r * z * (
        ((((wp.float64(1.58962301576546568060e-10) * z + wp.float64(-2.50507477628578072866e-8)) * z
           + wp.float64(2.75573136213857245213e-6)) * z + wp.float64(-1.98412698295895385996e-4)) * z
         + wp.float64(8.33333333332211858878e-3)) * z + wp.float64(-1.66666666666666307295e-1)
    )  # fmt: skip
    cos_r = wp.float64(1.0) - wp.float64(0.5) * z + z * z * (
        ((((wp.float64(-1.13585365213876817300e-11) * z + wp.float64(2.08757008419747316778e-9)) * z
           + wp.float64(-2.75573141792967388112e-7)) * z + wp.float64(2.48015872888517045348e-5)) * z
         + wp.float64(-1.38888888888730564116e-3)) * z + wp.float64(4.16666666666665929218e-2)
    )  # fmt: skip
    return by_quadrant(sin_r, cos_r, k)


@wp.func
def sin_cos(x: wp.float32):  # noqa: F811 (the float32 overload)
    """The same in float32, with Cephes' ``sinf.c`` polynomials (three terms each)."""
    r, k = quarter_turns(x)
    z = r * r
    sin_r = r + r * z * (
        (wp.float32(-1.9515295891e-4) * z + wp.float32(8.3321608736e-3)) * z + wp.float32(-1.6666654611e-1)
    )  # fmt: skip
    cos_r = wp.float32(1.0) - wp.float32(0.5) * z + z * z * (
        (wp.float32(2.443315711809948e-5) * z + wp.float32(-1.388731625493765e-3)) * z
        + wp.float32(4.166664568298827e-2)
    )  # fmt: skip
    return by_quadrant(sin_r, cos_r, k)
