"""Euler angles in all 24 sequences (12 axis orders, extrinsic and intrinsic), SciPy's conventions.

Convention: ``seq`` is three axis letters from ``xyz``, no two consecutive ones equal; lower case
means extrinsic rotations (about the fixed axes, the first letter's applied first), upper case
intrinsic ones (about the moving axes); the angles ``(..., 3)`` come in the order of the letters,
in radians unless ``degrees=True``. Quaternions ``(..., 4)`` scalar first ``(w, x, y, z)``.

Each sequence is its own pair of ops (``kernels.euler.euler_funcs``: the sequence's constants are
compiled in, no branch on it per element). All 48 are declared here, at import, so that every
custom op exists before ``torch.compile`` traces a call; each kernel is compiled on its first use.
"""

from __future__ import annotations

import itertools
import math

from quatbatch.kernels import euler
from quatbatch.kernels.types import QUAT, SCALAR, VEC3

from ._op import Op, declare
from ._public import flag, public

#: every valid sequence: 12 axis orders (6 Tait-Bryan, 6 proper Euler), lower and upper case
SEQUENCES = tuple(
    "".join(letters) if case == "lower" else "".join(letters).upper()
    for case in ("lower", "upper")
    for letters in itertools.product("xyz", repeat=3)
    if letters[0] != letters[1] and letters[1] != letters[2]
)


def _name(seq: str) -> str:
    return f"{'intrinsic' if seq.isupper() else 'extrinsic'}_{seq.lower()}"


def _declare(seq: str) -> tuple[Op, Op]:
    forward, inverse = euler.euler_funcs(seq)
    return (
        declare(
            Op(
                f"from_euler_{_name(seq)}",
                (("angles", VEC3), ("scale", SCALAR)),
                (QUAT,),
                forward,
                function="from_euler",
            )
        ),
        declare(Op(f"to_euler_{_name(seq)}", (("q", QUAT), ("scale", SCALAR)), (VEC3,), inverse, function="to_euler")),
    )


#: seq -> (from_euler op, to_euler op)
OPS = {seq: _declare(seq) for seq in SEQUENCES}

_LETTERS = "three axis letters, all from 'xyz' (extrinsic) or all from 'XYZ' (intrinsic)"


def sequence(seq) -> str:
    """``seq`` checked by SciPy's rules: a str of three letters from ``xyz``, all lower or all upper
    case, no two consecutive ones equal."""
    if not isinstance(seq, str):
        raise TypeError(f"Expected `seq` to be a str, got {type(seq).__name__}.")
    if seq in OPS:
        return seq
    if len(seq) != 3 or not (set(seq) <= set("xyz") or set(seq) <= set("XYZ")):
        raise ValueError(f"Expected `seq` to be {_LETTERS}, got {seq!r}.")
    raise ValueError(f"Expected `seq` to have no two consecutive axes equal, got {seq!r}.")


def _scale(front, degrees, like, to_degrees: bool):
    if not flag("degrees", degrees):
        return front.number("scale", 1.0, like)
    return front.number("scale", 180.0 / math.pi if to_degrees else math.pi / 180.0, like)


@public
def from_euler(front, angles, seq, *, degrees=False, out=None):
    """The rotation of three Euler angles in sequence ``seq``, as SciPy's ``Rotation.from_euler``
    defines it.

    ``seq`` is three letters from ``xyz``: lower case for extrinsic rotations (about the fixed
    axes), upper case for intrinsic ones (about the axes as they move). With ``E_n(t)`` the
    rotation by ``t`` about axis ``n``, angles ``(a, b, c)``::

        intrinsic "IJK": E_I(a) E_J(b) E_K(c)      extrinsic "ijk": E_k(c) E_j(b) E_i(a)

    (the extrinsic sequence applies ``a`` about ``i`` first; ``"XYZ"`` equals ``"zyx"`` with the
    angles reversed). ``from_euler(angles, "zxz")`` equals the note's :func:`from_euler_zxz`.

    Args:
        angles: ``(..., 3)`` float {array}, the angles in the order of the letters, radians
            (degrees with ``degrees=True``).
        seq: the sequence: 12 axis orders (Tait-Bryan ``"xyz"``, ``"zyx"``, ... and proper Euler
            ``"zxz"``, ``"xyx"``, ...), each extrinsic (lower case) or intrinsic (upper case).
        degrees: the angles are in degrees.
        out: a contiguous ``(..., 4)`` {array} to write into.

    Returns:
        ``(..., 4)`` unit quaternion {array}, scalar first ``(w, x, y, z)``.

    Raises:
        ValueError: an invalid ``seq`` (quoted), or a last dimension other than 3.
        TypeError: a ``seq`` that is not a str, a non-bool ``degrees``, a non-float dtype.

    Example:
        >>> q = from_euler({new}([90.0, 0.0, 90.0]), "xyz", degrees=True)  # about x, then the fixed z
        >>> (2 * q).round()  # (1, 1, 1, 1)/2: a third of a turn about (1, 1, 1)
        {array}([1., 1., 1., 1.])
    """
    op = OPS[sequence(seq)][0]
    angles = front.array("angles", angles)
    return front.run(op, (angles, _scale(front, degrees, angles, False)), out)


@public
def to_euler(front, q, seq, *, degrees=False, out=None):
    """Euler angles in sequence ``seq`` of the rotation of ``q/||q||``, as SciPy's
    ``Rotation.as_euler`` computes them (Bernardes and Viollet's direct method), so that
    :func:`from_euler` maps them back to the rotation.

    Ranges: the first and third angles in ``(-pi, pi]``; the second in ``[0, pi]`` for proper
    Euler sequences (first and last letters equal) and ``[-pi/2, pi/2]`` for Tait-Bryan ones. At
    gimbal lock (the second angle at an end of its range, to rounding: within 8 ulps) only a
    combination of the other two is determined: the third is set to 0 and the first carries the
    rotation, as SciPy does, and the angles reproduce the rotation exactly. No warning is issued
    (SciPy warns once per call). SciPy's lock is wider, 1e-7 rad, and there its angles move the
    rotation by up to that much; quatbatch's angles reproduce it to rounding at every angle, so
    within 1e-7 of a lock (but not at it) they differ from SciPy's.

    Args:
        q: ``(..., 4)`` float {array}, scalar first ``(w, x, y, z)``; any nonzero length.
        seq: the sequence, as for :func:`from_euler`.
        degrees: return degrees.
        out: a contiguous ``(..., 3)`` {array} to write into.

    Returns:
        ``(..., 3)`` {array} of angles in the order of the letters; NaN in rows where ``q`` is zero.

    Raises:
        ValueError, TypeError: as :func:`from_euler`.
    """
    op = OPS[sequence(seq)][1]
    q = front.array("q", q)
    return front.run(op, (q, _scale(front, degrees, q, True)), out)
