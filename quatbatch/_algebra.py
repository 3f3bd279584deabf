"""Quaternion algebra: the note's product, conjugate, norms and inverse, batched.

Convention (here and in every Args line): a quaternion is ``(..., 4)``, scalar first,
``(w, x, y, z) = w + i x + j y + k z``, Hamilton's ``i^2 = j^2 = k^2 = ijk = -1``; ``||q||`` is its
length and ``||q||^2 = q.q`` (the note writes the squared norm ``|q|``).
"""

from __future__ import annotations

from quatbatch.kernels import quaternion
from quatbatch.kernels.types import QUAT, SCALAR, VEC3

from ._op import Op, declare
from ._public import public

MULTIPLY = declare(
    Op("multiply", (("p", QUAT), ("q", QUAT)), (QUAT,), quaternion.hamilton_product, quaternion.hamilton_product_vjp)
)


# wide=False: a sign flip only moves bytes; with 512-bit vectors it measured 10% slower
CONJUGATE = declare(
    Op("conjugate", (("q", QUAT),), (QUAT,), quaternion.conjugate, quaternion.conjugate_vjp, wide=False)
)


NORM_SQUARED = declare(
    Op("norm_squared", (("q", QUAT),), (SCALAR,), quaternion.norm_squared, quaternion.norm_squared_vjp)
)


NORM = declare(Op("norm", (("q", QUAT),), (SCALAR,), quaternion.norm, quaternion.norm_vjp))


INVERSE = declare(Op("inverse", (("q", QUAT),), (QUAT,), quaternion.inverse, quaternion.inverse_vjp))


NORMALIZE = declare(Op("normalize", (("q", QUAT),), (QUAT,), quaternion.normalize, quaternion.normalize_vjp))


#: Shoemake's uniform rotations from uniform numbers: each front's ``random`` draws the numbers
#: with its own library's generator, then runs this op
UNIFORM_ROTATION = declare(Op("uniform_rotation", (("u", VEC3),), (QUAT,), quaternion.from_uniform))


@public
def multiply(front, p, q, *, out=None):
    """Hamilton product ``p q``: rotating by the result rotates by ``q`` first, then by ``p``.

    Formula (the note): ``pq = (p0 q0 - pv.qv) + (p0 qv + q0 pv + pv x qv)``.

    Args:
        p: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``; batch shapes broadcast.
        out: a contiguous {array} of the result's shape and dtype to write into (``out=p`` or
            ``out=q`` composes in place).

    Returns:
        ``(..., 4)`` {array} of the broadcast batch shape.

    Raises:
        ValueError: a last dimension other than 4, or batch shapes that do not broadcast.
        TypeError: a non-float dtype, or ``p`` and ``q`` of different dtypes or devices.

    Example:
        >>> i, j = {new}([0., 1, 0, 0]), {new}([0., 0, 1, 0])
        >>> multiply(i, j)  # i j = k
        {array}([0., 0., 0., 1.])
    """
    return front.run(MULTIPLY, (p, q), out)


@public
def conjugate(front, q, *, out=None):
    """The conjugate ``q* = w - (x, y, z)``: the inverse rotation.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        out: a contiguous {array} to write into (``out=q`` in place).

    Returns:
        ``(..., 4)`` {array}.
    """
    return front.run(CONJUGATE, (q,), out)


@public
def norm_squared(front, q, *, out=None):
    """The note's squared norm ``||q||^2 = w^2 + x^2 + y^2 + z^2`` (the note writes it ``|q|``).

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        out: a contiguous ``(...)`` {array} to write into.

    Returns:
        ``(...)`` {array} (the last dimension reduced).
    """
    return front.run(NORM_SQUARED, (q,), out)


@public
def norm(front, q, *, out=None):
    """The Euclidean length ``||q|| = sqrt(w^2 + x^2 + y^2 + z^2)``, exact from 1e-300 to 1e300
    (no squares under- or overflow), with gradient 0 at ``q = 0``.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        out: a contiguous ``(...)`` {array} to write into.

    Returns:
        ``(...)`` {array}.
    """
    return front.run(NORM, (q,), out)


@public
def inverse(front, q, *, out=None):
    """The inverse ``q^-1 = q* / ||q||^2`` (conjugate over squared norm), so ``q q^-1 = 1``.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        out: a contiguous {array} to write into (``out=q`` in place).

    Returns:
        ``(..., 4)`` {array}; NaN in the rows where ``q`` is zero.
    """
    return front.run(INVERSE, (q,), out)


@public
def normalize(front, q, *, out=None):
    """The unit quaternion ``q / ||q||`` (the same rotation).

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``.
        out: a contiguous {array} to write into (``out=q`` in place).

    Returns:
        ``(..., 4)`` {array}; NaN in the rows where ``q`` is zero (never a silent identity).
    """
    return front.run(NORMALIZE, (q,), out)
