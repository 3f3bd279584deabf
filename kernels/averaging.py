"""The per-element terms of the two averages over a set: Markley's quaternion mean and Horn's
alignment of vector pairs.

Both answers are the top eigenvector of a 4x4 matrix that is a sum over the set: for the mean,
sum w u u^T with u = q/||q|| (F. L. Markley, Y. Cheng, J. L. Crassidis, Y. Oshman, "Averaging
Quaternions", J. Guidance, Control, and Dynamics 30(4), 2007); for the alignment, Horn's N(M) of
the weighted cross-covariance M = sum w b a^T (B. K. P. Horn, "Closed-form solution of absolute
orientation using unit quaternions", JOSA A 4(4), 1987; ``conversion.horn_matrix``). The kernels
here write each element's term; the caller sums them over the set (the engine's ops are
elementwise) and solves the small eigenproblem.
"""

from typing import Any

import warp as wp

from .quaternion import normalize_vjp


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
