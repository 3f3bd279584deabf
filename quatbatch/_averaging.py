"""Averages over a set, along the second-last dimension: Markley's quaternion mean and Horn's
alignment of vector pairs.

Convention: quaternions ``(..., N, 4)`` scalar first ``(w, x, y, z)`` (any nonzero length standing
for ``q/||q||``), vectors ``(..., N, 3)``, weights ``(..., N)``; the result, one unit quaternion
per set, is ``(..., 4)`` with ``w >= 0``.

How a reduction runs on an engine of elementwise ops: one op writes each element's term of the
4x4 (or 3x3) matrix the answer is the top eigenvector of, the front sums the terms over the set
(``front.sum_axis``) and an op solves the eigenproblem of each ``(4, 4)`` sum (``TOP_EIGENVECTOR``:
power iteration by squaring in a kernel, with the eigenvector's own gradient, so both fronts agree
bit for bit). Why not a dedicated reduction kernel: this way the terms get the
engine's broadcasting (weights against quaternions, one set against many), views, threads,
``torch.compile``, vmap and gradients for free, the sum is the library's own (pairwise, so float32
sets of millions stay accurate), and the cost is one extra pass over a (..., N, 16) or
(..., N, 9) array, memory-bound like the terms themselves; the eigen-solves, one per set, cost
more than both when the sets are small.
"""

from __future__ import annotations

from quatbatch.kernels import averaging, conversion
from quatbatch.kernels.types import MAT33, MAT44, QUAT, SCALAR, VEC3

from ._op import Op, declare
from ._public import public

MEAN_TERMS = declare(
    Op(
        "mean_terms",
        (("q", QUAT), ("weights", SCALAR)),
        (MAT44,),
        averaging.weighted_outer,
        averaging.weighted_outer_vjp,
        function="mean",
    )
)


ALIGN_TERMS = declare(
    Op(
        "align_terms",
        (("source", VEC3), ("target", VEC3), ("weights", SCALAR)),
        (MAT33,),
        averaging.cross_covariance,
        averaging.cross_covariance_vjp,
        function="align",
    )
)


TOP_EIGENVECTOR = declare(
    Op(
        "top_eigenvector",
        (("matrix", MAT44),),
        (QUAT,),
        averaging.top_eigenvector,
        averaging.top_eigenvector_vjp,
        function="mean",
    )
)


HORN_MATRIX = declare(
    Op(
        "horn_matrix",
        (("matrix", MAT33),),
        (MAT44,),
        conversion.horn_matrix,
        conversion.horn_matrix_vjp,
        function="align",
    )
)


def _set_of(front, name: str, value, size: int):
    """``value`` as an array of shape (..., N, size): a set along its second-last dimension."""
    a = front.array(name, value)
    if len(a.shape) < 2:
        raise ValueError(
            f"Expected `{name}` to have shape (..., N, {size}): a set along its second-last dimension, got {tuple(a.shape)}."
        )
    return a


def _weights(front, weights, like):
    """1 (every element alike), or the weights checked: an array with no negative entry (its shape
    broadcasts against the set's batch in the term op, whose error names both)."""
    if weights is None:
        return front.number("weights", 1.0, like)
    return front.nonnegative("weights", front.array("weights", weights))


@public
def mean(front, q, weights=None, *, out=None):
    """Markley's average of each set of rotations, over the second-last dimension: the unit
    eigenvector of the largest eigenvalue of ``sum_i w_i u_i u_i^T`` with ``u_i = q_i/||q_i||``,
    as SciPy's ``Rotation.mean`` (the rotation minimising the weighted sum of squared chordal
    distances ``||R - R_i||_F^2``).

    Each ``q_i`` enters through ``u_i u_i^T``, so the mean is the same whatever the signs of the
    ``q_i`` (unlike the normalised sum). Where the largest eigenvalue is simple the answer is
    unique and differentiable (the eigenvector's derivative ``(lambda I - M)^+ dM v``); where it
    is not (two rotations half a turn apart, equally weighted), any unit vector of its eigenspace
    is a mean and one is returned, with no meaningful gradient.

    Args:
        q: ``(..., N, 4)`` float {array}, scalar first ``(w, x, y, z)``: sets of N rotations along
            the second-last dimension, any nonzero lengths.
        weights: None (all 1), or a non-negative ``(..., N)`` float {array} of ``q``'s dtype; its
            shape broadcasts against ``q.shape[:-1]`` (one weight per rotation, one set of weights
            for a batch of sets, or several weightings of one set).
        out: a contiguous {array} of the result's shape and dtype to write into.

    Returns:
        ``broadcast(q.shape[:-2], weights.shape[:-1]) + (4,)`` unit quaternion {array}, made
        canonical (``w > 0``, or ``w = 0`` and the first nonzero component positive); NaN for a
        set with a zero quaternion, with a non-finite entry, or of zero total weight (an empty set
        too).

    Raises:
        ValueError: ``q`` without a set dimension or of a last dimension other than 4, weights
            that do not broadcast against ``q.shape[:-1]`` or have a negative entry (under
            ``torch.compile`` and ``torch.func`` transforms the values cannot be read, so a
            negative weight gives NaN in its set instead, as SciPy does under jit).
        TypeError: non-float dtypes, or ``q`` and ``weights`` of different dtypes or devices.

    Example:
        >>> q = from_axis_angle({new}([0.0, 0, 1]), {new}([-0.5, 0.0, 0.5]))  # about z
        >>> mean(q)  # the rotations either side cancel; -q is the same rotation as q
        {array}([1., 0., 0., 0.])
        >>> mean(-q)
        {array}([1., 0., 0., 0.])
    """
    q = _set_of(front, "q", q, 4)
    w = _weights(front, weights, q)
    terms = front.run(MEAN_TERMS, (q, w))
    return front.run(TOP_EIGENVECTOR, (front.sum_axis(terms, -3),), out)


@public
def align(front, source, target, weights=None, *, out=None):
    """The rotation that best aligns each set of source vectors with its target vectors: the unit
    ``q`` minimising ``sum_i w_i ||rotate(q, a_i) - b_i||^2`` over the second-last dimension
    (SciPy's ``Rotation.align_vectors(target, source)``, the Wahba problem; no translation).

    Horn's closed form: with the weighted cross-covariance ``M = sum_i w_i b_i a_i^T``, the answer
    is the top eigenvector of Horn's symmetric 4x4 ``N(M)`` (``q.N(M)q = trace(R(q)^T M)``). It is
    unique, and differentiable, where the top eigenvalue is simple: two or more non-parallel pairs,
    noise-free data included. With one pair, or all pairs parallel, the rotation about that
    direction is undetermined and one of the minimisers is returned (SciPy picks the one of least
    angle for a single pair).

    Args:
        source: ``(..., N, 3)`` float {array}: the vectors ``a_i`` to rotate, sets of N along the
            second-last dimension.
        target: ``(..., N, 3)`` float {array}: the vectors ``b_i`` to reach; batch shapes broadcast.
        weights: None (all 1), or a non-negative ``(..., N)`` float {array}; the three batch
            shapes broadcast.
        out: a contiguous {array} of the result's shape and dtype to write into.

    Returns:
        ``(...)`` + ``(4,)`` unit quaternion {array} (the broadcast batch without its last, set
        dimension), canonical (``w > 0``, or ``w = 0`` and the first
        nonzero component positive); NaN for a set with a non-finite entry or where every
        weighted pair is zero.

    Raises:
        ValueError: inputs without a set dimension or of a last dimension other than 3, shapes that
            do not broadcast, negative weights (NaN instead under ``torch.compile`` and
            ``torch.func`` transforms).
        TypeError: non-float dtypes, or mismatched dtypes or devices.

    Example:
        >>> a = {new}([[1.0, 0, 0], [0, 1, 0]])
        >>> align(a, -a)  # x -> -x and y -> -y: a half turn about z
        {array}([0., 0., 0., 1.])
    """
    source = _set_of(front, "source", source, 3)
    target = _set_of(front, "target", target, 3)
    w = _weights(front, weights, source)
    m = front.sum_axis(front.run(ALIGN_TERMS, (source, target, w)), -3)
    return front.run(TOP_EIGENVECTOR, (front.run(HORN_MATRIX, (m,)),), out)
