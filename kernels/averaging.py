"""The per-element terms of the two averages over a set: Markley's quaternion mean and Horn's
alignment of vector pairs.

Both answers are the top eigenvector of a 4x4 matrix that is a sum over the set: for the mean,
sum w u u^T with u = q/||q|| (F. L. Markley, Y. Cheng, J. L. Crassidis, Y. Oshman, "Averaging
Quaternions", J. Guidance, Control, and Dynamics 30(4), 2007); for the alignment, Horn's N(M) of
the weighted cross-covariance M = sum w b a^T (B. K. P. Horn, "Closed-form solution of absolute
orientation using unit quaternions", JOSA A 4(4), 1987; ``conversion.horn_matrix``). The kernels
here write each element's term; the caller sums them over the set (the engine's ops are
elementwise) and ``top_eigenvector`` solves the small eigenproblem, in a kernel too, so that both
fronts compute it alike, bit for bit.
"""

from typing import Any

import warp as wp

from .quaternion import normalize, normalize_vjp, select4


@wp.func
def weighted_outer(q: Any, w: Any):
    """w u u^T with u = q/||q||, computed as w q q^T / (q.q): one element's term of Markley's
    matrix, the same for q and -q. NaN for q = 0."""
    return (w / wp.dot(q, q)) * wp.outer(q, q)


@wp.func
def weighted_outer_vjp(q: Any, w: Any, g: Any):
    """With P = u u^T: dL/dw = u.(G u); dL/du = w (G + G^T) u, projected through u = q/||q||."""
    u = q / wp.sqrt(wp.dot(q, q))
    gu = g @ u
    return normalize_vjp(q, w * (gu + wp.transpose(g) @ u)), wp.dot(u, gu)


@wp.func
def cross_covariance(a: Any, b: Any, w: Any):
    """w b a^T: one pair's term of the cross-covariance M, for which sum w b.(R a) = trace(R^T M)."""
    return w * wp.outer(b, a)


@wp.func
def cross_covariance_vjp(a: Any, b: Any, w: Any, g: Any):
    """M_ij = w b_i a_j: dL/da = w G^T b, dL/db = w G a, dL/dw = b.(G a)."""
    ga = g @ a
    return w * (wp.transpose(g) @ b), w * ga, wp.dot(b, ga)


@wp.func
def symmetric_square(b: Any):
    """B^2 / trace(B^2) for a symmetric 4x4 B: its 10 distinct entries (40 products, not 64); the
    trace rescaling keeps repeated squares finite."""
    b00 = b[0, 0] * b[0, 0] + b[0, 1] * b[0, 1] + b[0, 2] * b[0, 2] + b[0, 3] * b[0, 3]
    b11 = b[0, 1] * b[0, 1] + b[1, 1] * b[1, 1] + b[1, 2] * b[1, 2] + b[1, 3] * b[1, 3]
    b22 = b[0, 2] * b[0, 2] + b[1, 2] * b[1, 2] + b[2, 2] * b[2, 2] + b[2, 3] * b[2, 3]
    b33 = b[0, 3] * b[0, 3] + b[1, 3] * b[1, 3] + b[2, 3] * b[2, 3] + b[3, 3] * b[3, 3]
    b01 = b[0, 0] * b[0, 1] + b[0, 1] * b[1, 1] + b[0, 2] * b[1, 2] + b[0, 3] * b[1, 3]
    b02 = b[0, 0] * b[0, 2] + b[0, 1] * b[1, 2] + b[0, 2] * b[2, 2] + b[0, 3] * b[2, 3]
    b03 = b[0, 0] * b[0, 3] + b[0, 1] * b[1, 3] + b[0, 2] * b[2, 3] + b[0, 3] * b[3, 3]
    b12 = b[0, 1] * b[0, 2] + b[1, 1] * b[1, 2] + b[1, 2] * b[2, 2] + b[1, 3] * b[2, 3]
    b13 = b[0, 1] * b[0, 3] + b[1, 1] * b[1, 3] + b[1, 2] * b[2, 3] + b[1, 3] * b[3, 3]
    b23 = b[0, 2] * b[0, 3] + b[1, 2] * b[1, 3] + b[2, 2] * b[2, 3] + b[2, 3] * b[3, 3]
    r = type(b00)(1.0) / (b00 + b11 + b22 + b33)
    return r * wp.matrix(
        b00, b01, b02, b03,
        b01, b11, b12, b13,
        b02, b12, b22, b23,
        b03, b13, b23, b33,
        shape=(4, 4),
    )  # fmt: skip


@wp.func
def top_eigenvector(a: Any):
    """The unit eigenvector of the largest eigenvalue of a symmetric 4x4 ``a``, the first nonzero
    component positive (for a quaternion, w > 0 where w != 0: SciPy's canonical form).

    Power iteration by repeated squaring: B = a + s I (s from Gershgorin's discs) has the
    eigenvectors of ``a`` and no negative eigenvalue; twelve squarings (B^4096, rescaled by the
    trace each time) of B times its column with the largest diagonal (a start never orthogonal to
    the answer) leave the top eigenvector, the others shrunk by ((l_2 + s) / (l_1 + s))^4096: to
    rounding unless the top eigenvalue is (nearly) double, where the answer is not unique.
    Branch-free, so a CPU loop vectorises and a GPU warp never diverges; one solve per set, so its
    ~500 operations cost little beside the terms. A zero or non-finite ``a`` gives NaN."""
    # the smallest shift Gershgorin's discs guarantee makes B = a + shift I positive
    # semi-definite (0 for a mean's sum of outer products when it is diagonally dominant): a larger
    # one would bring the other eigenvalues' ratio to the top one closer to 1
    zero = type(a[0, 0])(0.0)
    d0 = a[0, 0] - wp.abs(a[0, 1]) - wp.abs(a[0, 2]) - wp.abs(a[0, 3])
    d1 = a[1, 1] - wp.abs(a[0, 1]) - wp.abs(a[1, 2]) - wp.abs(a[1, 3])
    d2 = a[2, 2] - wp.abs(a[0, 2]) - wp.abs(a[1, 2]) - wp.abs(a[2, 3])
    d3 = a[3, 3] - wp.abs(a[0, 3]) - wp.abs(a[1, 3]) - wp.abs(a[2, 3])
    shift = wp.max(zero, -wp.min(wp.min(d0, d1), wp.min(d2, d3)))
    b = a + shift * wp.identity(n=4, dtype=type(shift))
    v = wp.vector(b[0, 0], b[1, 0], b[2, 0], b[3, 0])
    best = b[0, 0]
    v = select4(b[1, 1] > best, wp.vector(b[0, 1], b[1, 1], b[2, 1], b[3, 1]), v)
    best = wp.max(best, b[1, 1])
    v = select4(b[2, 2] > best, wp.vector(b[0, 2], b[1, 2], b[2, 2], b[3, 2]), v)
    best = wp.max(best, b[2, 2])
    v = select4(b[3, 3] > best, wp.vector(b[0, 3], b[1, 3], b[2, 3], b[3, 3]), v)
    for _k in range(12):
        b = symmetric_square(b)
    v = normalize(b @ v)
    one = type(shift)(1.0)
    first = wp.where(v[0] != zero, v[0], wp.where(v[1] != zero, v[1], wp.where(v[2] != zero, v[2], v[3])))
    return v * wp.where(first < zero, -one, one) + wp.vector(zero, zero, zero, zero)  # no -0


@wp.func
def top_eigenvector_vjp(a: Any, g: Any):
    """dL/da for v = the top unit eigenvector of a symmetric ``a``: dv = (l I - a)^+ da v with
    l = v.a v, so with w = (l I - a + v v^T)^-1 (g - (g.v) v) (the v v^T term makes the matrix
    invertible and maps v's complement to itself), dL = w.da v = da : (w v^T + v w^T) / 2. Where
    the top eigenvalue is not simple the answer is not unique and neither is this gradient."""
    v = top_eigenvector(a)
    lam = wp.dot(v, a @ v)
    b = lam * wp.identity(n=4, dtype=type(lam)) - a + wp.outer(v, v)
    w = wp.inverse(b) @ (g - wp.dot(g, v) * v)
    return type(lam)(0.5) * (wp.outer(w, v) + wp.outer(v, w))
