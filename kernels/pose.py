"""Rigid transforms (poses): a quaternion ``q`` and a translation ``t`` mapping ``x`` to
``R(q) x + t``, with their homogeneous 4x4 matrices, dual quaternions and Warp's transform layout.

Every rotation here is one of ``rotation.py``'s forms (normalising: any nonzero ``q`` stands for
``q/||q||``), and every product ``quaternion.py``'s Hamilton product; this file only adds what a
pose needs on top: the translation, the 4x4 assembly, the dual part. So the gradients are theirs
too: the point transform's VJP is the rotation's VJP plus ``dL/dt = g`` (or ``-R g`` for the
inverse transform), and the others follow by the chain rule through the same ``*_vjp`` funcs.

Conventions (DESIGN.md, "Rigid transforms (poses)"):

* homogeneous: ``[[R, t], [0, 0, 0, 1]]`` acting on column vectors, row-major;
* dual quaternion: ``(r, d)`` as 8 scalars, real part first, each part scalar first, with
  ``r = q/||q||`` and ``d = 1/2 (0, t) r`` (SciPy's ``as_dual_quat(scalar_first=True)``). A dual
  quaternion whose real part ``r`` is nonzero stands for the pose SciPy's ``from_dual_quat``
  normalises it to: the rotation of ``r/||r||`` and ``t = 2 vec(d r^-1)`` (the part of ``d`` along
  ``r``, which normalisation removes, only reaches the scalar of ``d r^-1``);
* Warp's ``wp.transform``: ``(px, py, pz, qx, qy, qz, qw)``.

Code generation: the op-level funcs unpack their 8-vector and 4x4 operands inline
(``wp.vector(dq[0], ..., dq[3])``) instead of handing them to accessor funcs: passing those 32-
and 64-byte values on to a second func stopped LLVM's loop vectoriser on the CPU (measured at
N = 4e6: ``dual_quaternion_transform`` 4x slower, 14 packed instructions against 94).

Degenerate rows give NaN: a zero quaternion (through the rotation forms' ``1/||q||^2``), a zero
real part, and a 4x4 matrix whose last row is not exactly ``(0, 0, 0, 1)`` (checked here too, so
a call that skips the front's value check still marks the row).
"""

from typing import Any

import warp as wp

from .conversion import from_matrix, from_matrix_vjp, nan_vector3
from .quaternion import (
    hamilton_product,
    hamilton_product_vjp,
    inverse,
    inverse_vjp,
    nan_quaternion,
    normalize,
    normalize_vjp,
    pure,
    vector_part,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
)
from .rotation import (
    normalising_rotation_grad,
    point_rotation,
    quat_to_matrix,
    quat_to_matrix_vjp,
    rotate_rodrigues,
)

# The rotation inside compose_poses, invert_pose and the dual-quaternion transform: the vector
# (Rodrigues) form, the library's default (fewest operations); all normalising forms agree.
rotate_point, rotate_point_vjp = point_rotation(rotate_rodrigues, normalising_rotation_grad, False)
rotate_point_frame, rotate_point_frame_vjp = point_rotation(rotate_rodrigues, normalising_rotation_grad, True)


# ---------------------------------------------------------------------------------------------
# Points: x -> R(q) x + t, and its inverse x -> R(q)^-1 (x - t)
# ---------------------------------------------------------------------------------------------


def point_transform(apply, operator_grad, inverse_transform: bool):
    """The ``(forward, vjp)`` pair of the pose's point map in one rotation form (``apply``, with
    its quaternion gradient ``operator_grad``: a ``rotation.FORMS`` entry).

    Forward ``R(q) x + t``: the rotation's VJP for ``q`` and ``x``, and ``dL/dt = g``. Inverse
    ``R(q)^-1 (x - t)``: the frame rotation of ``d = x - t`` (``rotation.point_rotation`` with
    ``frame``), whose point gradient ``gd = R g`` is ``dL/dx``, and ``dL/dt = -gd``."""
    rotate_, rotate_vjp = point_rotation(apply, operator_grad, inverse_transform)
    if inverse_transform:

        @wp.func
        def forward(q: Any, t: Any, v: Any):
            return rotate_(q, v - t)

        @wp.func
        def vjp(q: Any, t: Any, v: Any, g: Any):
            gq, gd = rotate_vjp(q, v - t, g)
            return gq, -gd, gd

        return forward, vjp

    @wp.func
    def forward(q: Any, t: Any, v: Any):
        return rotate_(q, v) + t

    @wp.func
    def vjp(q: Any, t: Any, v: Any, g: Any):
        gq, gv = rotate_vjp(q, v, g)
        return gq, g, gv

    return forward, vjp


# ---------------------------------------------------------------------------------------------
# The pose group: composition and inverse
# ---------------------------------------------------------------------------------------------


@wp.func
def compose_poses(q1: Any, t1: Any, q2: Any, t2: Any):
    """Pose 2 first, then pose 1: ``(q1 q2, R(q1) t2 + t1)``, since
    ``R1 (R2 x + t2) + t1 = (R1 R2) x + (R1 t2 + t1)`` and ``R(q1 q2) = R(q1) R(q2)``."""
    return hamilton_product(q1, q2), rotate_point(q1, t2) + t1


@wp.func
def compose_poses_vjp(q1: Any, t1: Any, q2: Any, t2: Any, gq: Any, gt: Any):
    """The product's VJP for ``q1``, ``q2``; the rotation's VJP of ``R(q1) t2`` (its quaternion
    gradient added to ``q1``'s, its point gradient ``R(q1)^T gt`` is ``t2``'s); ``dL/dt1 = gt``."""
    g1, g2 = hamilton_product_vjp(q1, q2, gq)
    r1, gt2 = rotate_point_vjp(q1, t2, gt)
    return g1 + r1, gt, g2, gt2


@wp.func
def invert_pose(q: Any, t: Any):
    """``(q^-1, -R(q^-1) t)`` with the true inverse ``q^-1 = q*/||q||^2``: then
    ``R(q^-1) (R(q) x + t) - R(q^-1) t = x``. ``R(q^-1) t`` is the frame rotation of ``t``."""
    return inverse(q), -rotate_point_frame(q, t)


@wp.func
def invert_pose_vjp(q: Any, t: Any, gq: Any, gt: Any):
    """The inverse's VJP, plus the frame rotation's VJP with the cotangent ``-gt``."""
    r, g_t = rotate_point_frame_vjp(q, t, -gt)
    return inverse_vjp(q, gq) + r, g_t


# ---------------------------------------------------------------------------------------------
# Homogeneous 4x4 matrices [[R, t], [0, 0, 0, 1]]
# ---------------------------------------------------------------------------------------------


@wp.func
def block_matrix(r: Any, t: Any, corner: Any):
    """``[[r, t], [0, 0, 0, corner]]``: the homogeneous matrix for ``corner = 1``, and the shape
    of its gradients (``corner = 0``)."""
    zero = type(corner)(0.0)
    return wp.matrix(
        r[0, 0], r[0, 1], r[0, 2], t[0],
        r[1, 0], r[1, 1], r[1, 2], t[1],
        r[2, 0], r[2, 1], r[2, 2], t[2],
        zero, zero, zero, corner,
        shape=(4, 4),
    )  # fmt: skip


@wp.func
def rotation_block(m: Any):
    """The upper-left 3x3 block of a 4x4 matrix."""
    return wp.matrix(
        m[0, 0], m[0, 1], m[0, 2],
        m[1, 0], m[1, 1], m[1, 2],
        m[2, 0], m[2, 1], m[2, 2],
        shape=(3, 3),
    )  # fmt: skip


@wp.func
def translation_column(m: Any):
    """The first three entries of a 4x4 matrix's last column."""
    return wp.vector(m[0, 3], m[1, 3], m[2, 3])


@wp.func
def is_homogeneous(a: Any, b: Any, c: Any, d: Any):
    """Whether a last row ``(a, b, c, d)`` is exactly ``(0, 0, 0, 1)`` (false for NaN entries),
    SciPy's test. (The four scalars, not the matrix: see the module's note on code generation.)"""
    zero = type(a)(0.0)
    return a == zero and b == zero and c == zero and d == type(a)(1.0)


@wp.func
def bad_homogeneous_row(m: Any):
    """1 where the last row is not exactly ``(0, 0, 0, 1)``, else 0: the per-row flag of the
    front's value check (one read of the matrices at kernel speed)."""
    one = type(m[3, 3])(1.0)
    return wp.where(is_homogeneous(m[3, 0], m[3, 1], m[3, 2], m[3, 3]), type(one)(0.0), one)


@wp.func
def pose_to_matrix(q: Any, t: Any):
    """``[[R(q/||q||), t], [0, 0, 0, 1]]``, with the note's normalising matrix."""
    return block_matrix(quat_to_matrix(q), t, type(t[0])(1.0))


@wp.func
def pose_to_matrix_vjp(q: Any, t: Any, g: Any):
    """The matrix's VJP on the rotation block; the translation column's cotangent for ``t``."""
    block = wp.matrix(g[0, 0], g[0, 1], g[0, 2], g[1, 0], g[1, 1], g[1, 2], g[2, 0], g[2, 1], g[2, 2], shape=(3, 3))
    return quat_to_matrix_vjp(q, block), wp.vector(g[0, 3], g[1, 3], g[2, 3])


@wp.func
def pose_from_matrix(m: Any):
    """``(q, t)``: ``q`` the unit quaternion (``w >= 0``) of the rotation nearest the 3x3 block
    (``conversion.from_matrix``, its polar factor), ``t`` the last column. NaN for the whole pose
    where the last row is not ``(0, 0, 0, 1)`` or the block has no nearest proper rotation
    (``det <= 0``, non-finite)."""
    q = from_matrix(rotation_block(m))
    t = translation_column(m)
    if not is_homogeneous(m[3, 0], m[3, 1], m[3, 2], m[3, 3]) or not (q[0] == q[0]):
        return nan_quaternion(t[0]), nan_vector3(t[0])
    return q, t


@wp.func
def pose_from_matrix_vjp(m: Any, gq: Any, gt: Any):
    """``from_matrix``'s VJP on the block, ``gt`` on the translation column, 0 on the last row."""
    return block_matrix(from_matrix_vjp(rotation_block(m), gq), gt, type(gt[0])(0.0))


@wp.func
def apply_homogeneous(m: Any, v: Any):
    """The homogeneous form itself, ``M [v; 1]``, its first three entries: ``B v + c`` for
    ``M = [[B, c], [0, 0, 0, 1]]``, the block taken as it stands. NaN where the last row is not
    ``(0, 0, 0, 1)``: that matrix is not an affine map, and dropping its fourth entry (or dividing
    by it) would be silently another function."""
    if not is_homogeneous(m[3, 0], m[3, 1], m[3, 2], m[3, 3]):
        return nan_vector3(v[0])
    h = m @ wp.vector(v[0], v[1], v[2], type(v[0])(1.0))
    return wp.vector(h[0], h[1], h[2])


@wp.func
def apply_homogeneous_vjp(m: Any, v: Any, g: Any):
    """With ``g4 = (g, 0)``: ``dL/dM = g4 [v; 1]^T`` (``[[g v^T, g], [0, 0, 0, 0]]``) and ``dL/dv``
    the first three entries of ``M^T g4`` (``B^T g``)."""
    g4 = wp.vector(g[0], g[1], g[2], type(g[0])(0.0))
    h = wp.transpose(m) @ g4
    return wp.outer(g4, wp.vector(v[0], v[1], v[2], type(v[0])(1.0))), wp.vector(h[0], h[1], h[2])


# ---------------------------------------------------------------------------------------------
# Dual quaternions (r, d), 8 scalars: real part first, each part scalar first
# ---------------------------------------------------------------------------------------------


@wp.func
def dual_quaternion(r: Any, d: Any):
    """The 8-vector ``(r, d)``."""
    return wp.vector(r[0], r[1], r[2], r[3], d[0], d[1], d[2], d[3])


@wp.func
def zero_real_part(dq: Any):
    """1 where the real part ``dq[0:4]`` is exactly zero (no rotation, no pose), else 0: the
    per-row flag of the front's value check. A NaN real part is not flagged (a NaN row)."""
    zero = type(dq[0])(0.0)
    is_zero = dq[0] == zero and dq[1] == zero and dq[2] == zero and dq[3] == zero
    return wp.where(is_zero, type(zero)(1.0), zero)


@wp.func
def to_dual_quaternion(q: Any, t: Any):
    """The unit dual quaternion of the pose: ``r = q/||q||``, ``d = 1/2 (0, t) r``."""
    r = normalize(q)
    return dual_quaternion(r, type(r[0])(0.5) * hamilton_product(pure(t), r))


@wp.func
def dual_translation(r: Any, d: Any):
    """The translation of a dual quaternion with real part ``r``: ``t = 2 vec(d r^-1)``, the same
    for ``(r, d)`` and ``(s r, s d)`` (any nonzero ``s``), NaN for ``r = 0``."""
    return type(r[0])(2.0) * vector_part(hamilton_product(d, inverse(r)))


@wp.func
def dual_translation_vjp(r: Any, d: Any, g: Any):
    """``t = 2 vec(d s)`` with ``s = r^-1``: the product's VJP with the cotangent ``(0, 2 g)``
    (``vec`` drops the scalar), then the inverse's VJP for ``r``. Returns ``(dL/dr, dL/dd)``."""
    gd, gs = hamilton_product_vjp(d, inverse(r), pure(type(g[0])(2.0) * g))
    return inverse_vjp(r, gs), gd


@wp.func
def from_dual_quaternion(dq: Any):
    """``(r/||r||, 2 vec(d r^-1))``: SciPy's ``from_dual_quat`` normalisation, then its pose."""
    r = wp.vector(dq[0], dq[1], dq[2], dq[3])
    return normalize(r), dual_translation(r, wp.vector(dq[4], dq[5], dq[6], dq[7]))


@wp.func
def dual_quaternion_multiply(a: Any, b: Any):
    """The dual product ``(ar + e ad)(br + e bd) = ar br + e (ar bd + ad br)`` (``e^2 = 0``):
    applying it applies ``b`` first, then ``a``, as ``compose_poses``."""
    ar = wp.vector(a[0], a[1], a[2], a[3])
    ad = wp.vector(a[4], a[5], a[6], a[7])
    br = wp.vector(b[0], b[1], b[2], b[3])
    bd = wp.vector(b[4], b[5], b[6], b[7])
    return dual_quaternion(hamilton_product(ar, br), hamilton_product(ar, bd) + hamilton_product(ad, br))


@wp.func
def dual_quaternion_transform(dq: Any, v: Any):
    """``R(r/||r||) v + 2 vec(d r^-1)``: the pose of ``from_dual_quaternion`` applied directly,
    the same map as the dual sandwich ``dq (1 + e v) conj(dq)`` for a unit ``dq`` (in about half
    its arithmetic), and defined for any nonzero real part. NaN where ``r = 0``."""
    r = wp.vector(dq[0], dq[1], dq[2], dq[3])
    return rotate_point(r, v) + dual_translation(r, wp.vector(dq[4], dq[5], dq[6], dq[7]))


@wp.func
def dual_quaternion_transform_vjp(dq: Any, v: Any, g: Any):
    """The rotation's VJP in ``r`` and ``v``, plus the translation's in ``r`` and ``d``."""
    r = wp.vector(dq[0], dq[1], dq[2], dq[3])
    d = wp.vector(dq[4], dq[5], dq[6], dq[7])
    g_rot, gv = rotate_point_vjp(r, v, g)
    g_r, g_d = dual_translation_vjp(r, d, g)
    return dual_quaternion(g_rot + g_r, g_d), gv


# ---------------------------------------------------------------------------------------------
# Warp's wp.transform layout: (px, py, pz, qx, qy, qz, qw)
# ---------------------------------------------------------------------------------------------


@wp.func
def from_warp_transform(x: Any):
    """``(q, t)`` from Warp's ``(p, q_xyzw)``: the quaternion reordered to scalar first, as is."""
    return xyzw_to_wxyz(wp.vector(x[3], x[4], x[5], x[6])), wp.vector(x[0], x[1], x[2])


@wp.func
def from_warp_transform_vjp(x: Any, gq: Any, gt: Any):
    """A permutation: the cotangents put back in Warp's order."""
    g = wxyz_to_xyzw(gq)
    return wp.vector(gt[0], gt[1], gt[2], g[0], g[1], g[2], g[3])


@wp.func
def to_warp_transform(q: Any, t: Any):
    """Warp's ``(t, q_xyzw)`` with ``q`` normalised: Warp's ``transform_point`` uses
    ``quat_rotate``, which is a rotation only for a unit quaternion."""
    u = wxyz_to_xyzw(normalize(q))
    return wp.vector(t[0], t[1], t[2], u[0], u[1], u[2], u[3])


@wp.func
def to_warp_transform_vjp(q: Any, t: Any, g: Any):
    return normalize_vjp(q, xyzw_to_wxyz(wp.vector(g[3], g[4], g[5], g[6]))), wp.vector(g[0], g[1], g[2])
