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
    matrix_vector,
    matrix_vector_vjp,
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
def is_homogeneous(m: Any):
    """Whether the last row is exactly ``(0, 0, 0, 1)`` (false for NaN entries), SciPy's test."""
    zero = type(m[3, 3])(0.0)
    return m[3, 0] == zero and m[3, 1] == zero and m[3, 2] == zero and m[3, 3] == type(zero)(1.0)


@wp.func
def pose_to_matrix(q: Any, t: Any):
    """``[[R(q/||q||), t], [0, 0, 0, 1]]``, with the note's normalising matrix."""
    return block_matrix(quat_to_matrix(q), t, type(t[0])(1.0))


@wp.func
def pose_to_matrix_vjp(q: Any, t: Any, g: Any):
    """The matrix's VJP on the rotation block; the translation column's cotangent for ``t``."""
    return quat_to_matrix_vjp(q, rotation_block(g)), translation_column(g)


@wp.func
def pose_from_matrix(m: Any):
    """``(q, t)``: ``q`` the unit quaternion (``w >= 0``) of the rotation nearest the 3x3 block
    (``conversion.from_matrix``, its polar factor), ``t`` the last column. NaN for the whole pose
    where the last row is not ``(0, 0, 0, 1)`` or the block has no nearest proper rotation
    (``det <= 0``, non-finite)."""
    q = from_matrix(rotation_block(m))
    t = translation_column(m)
    if not is_homogeneous(m) or not (q[0] == q[0]):
        return nan_quaternion(t[0]), nan_vector3(t[0])
    return q, t


@wp.func
def pose_from_matrix_vjp(m: Any, gq: Any, gt: Any):
    """``from_matrix``'s VJP on the block, ``gt`` on the translation column, 0 on the last row."""
    return block_matrix(from_matrix_vjp(rotation_block(m), gq), gt, type(gt[0])(0.0))


@wp.func
def apply_homogeneous(m: Any, v: Any):
    """``M [v; 1]`` for a rigid-form ``M``: the block times ``v`` plus the last column, the block
    taken as it stands (like ``matrix_vector``). NaN where the last row is not ``(0, 0, 0, 1)``:
    that matrix is not an affine map, and ignoring its last row would be silently wrong."""
    if not is_homogeneous(m):
        return nan_vector3(v[0])
    return matrix_vector(rotation_block(m), v) + translation_column(m)


@wp.func
def apply_homogeneous_vjp(m: Any, v: Any, g: Any):
    """``dL/dM = [[g v^T, g], [0, 0, 0, 0]]``, ``dL/dv = B^T g`` (``matrix_vector_vjp``)."""
    gb, gv = matrix_vector_vjp(rotation_block(m), v, g)
    return block_matrix(gb, g, type(g[0])(0.0)), gv


# ---------------------------------------------------------------------------------------------
# Dual quaternions (r, d), 8 scalars: real part first, each part scalar first
# ---------------------------------------------------------------------------------------------


@wp.func
def dual_quaternion(r: Any, d: Any):
    """The 8-vector ``(r, d)``."""
    return wp.vector(r[0], r[1], r[2], r[3], d[0], d[1], d[2], d[3])


@wp.func
def real_part(dq: Any):
    return wp.vector(dq[0], dq[1], dq[2], dq[3])


@wp.func
def dual_part(dq: Any):
    return wp.vector(dq[4], dq[5], dq[6], dq[7])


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
    r = real_part(dq)
    return normalize(r), dual_translation(r, dual_part(dq))


@wp.func
def dual_quaternion_multiply(a: Any, b: Any):
    """The dual product ``(ar + e ad)(br + e bd) = ar br + e (ar bd + ad br)`` (``e^2 = 0``):
    applying it applies ``b`` first, then ``a``, as ``compose_poses``."""
    ar = real_part(a)
    br = real_part(b)
    return dual_quaternion(
        hamilton_product(ar, br), hamilton_product(ar, dual_part(b)) + hamilton_product(dual_part(a), br)
    )


@wp.func
def dual_quaternion_transform(dq: Any, v: Any):
    """``R(r/||r||) v + 2 vec(d r^-1)``: the pose of ``from_dual_quaternion`` applied directly,
    the same map as the dual sandwich ``dq (1 + e v) conj(dq)`` for a unit ``dq`` (in about half
    its arithmetic), and defined for any nonzero real part. NaN where ``r = 0``."""
    r = real_part(dq)
    return rotate_point(r, v) + dual_translation(r, dual_part(dq))


@wp.func
def dual_quaternion_transform_vjp(dq: Any, v: Any, g: Any):
    """The rotation's VJP in ``r`` and ``v``, plus the translation's in ``r`` and ``d``."""
    r = real_part(dq)
    d = dual_part(dq)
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
