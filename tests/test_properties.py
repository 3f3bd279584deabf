"""Property tests over memory layouts: every public tensor function, every layout a caller can pass.

Why this file: a silent wrong result went through 642 example-based tests because every one of them
built its inputs contiguous. Here hypothesis draws, for each operand of each function, a batch shape
(broadcasting between operands), a dtype, a value regime and a memory layout, and checks:

1. the result equals the same call on contiguous clones of the inputs;
2. it matches an independent float64 reference (numpy / SciPy's ``Rotation``), elementwise;
3. its shape is ``torch.broadcast_shapes(batch shapes) + trailing``, in the inputs' dtype;
4. the inputs (and the storage around the views) are not modified, bit for bit;
5. ``out=`` returns ``out`` holding the same values, and ``out=points`` rotates in place;
6. float64 gradients through the views equal those through contiguous clones, with the
   inputs' (broadcast-reduced) shapes.

Layouts (``LAYOUTS``): contiguous; a column of a wider tensor (an extra dimension indexed away, at
any position, the trailing one included); a stepped slice (``x[1::2]`` along one dimension); a
stride-0 expand of batch dimensions or of the element itself; a permuted view of a tensor stored in another order (so the
components may be the non-contiguous dimension, as ``t.transpose(-1, -2)`` of a stored
``(..., 3, N)``); odd strides (``as_strided`` with gaps and a storage offset: a single quaternion
whose components sit 2 or 3 elements apart). Storage outside a view is NaN, so a kernel that
reads past the view's elements shows it.

Random draws find combinations, a given one only with some probability; so a deterministic sweep
(the ``test_sweep_*`` tests) also gives each operand of each function each non-contiguous layout
by itself, beside contiguous operands, in several batch patterns (paired, one shared element,
all single, and batches large enough for the CPU launch to be cut across threads), with every
option: a bug of that class fails on every run.

Adding a function: one ``Op(...)`` entry in ``TABLE`` (its operands with their trailing shapes and
value domains, its outputs' trailing shapes, keyword variants, whether it takes ``out=``, and a
float64 reference). ``test_table_covers_the_public_surface`` fails until a new public function
has its entry.

Reproducing a failure: hypothesis prints the drawn ``Case`` (dtype, batch shapes, layouts,
regimes, keywords and the seed of the values) and a ``@reproduce_failure`` blob (``print_blob``
in the "ci" profile, tests/conftest.py). The suite has no known failures: what it found when it
was written (single strided operators rotated wrongly, among others) is fixed, and each such
finding has its own regression test in ``tests/test_reliability.py``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import pytest
import torch
from helpers import METHODS, TOL, assert_close, np_hamilton, quaternions, scipy_rotation
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import RigidTransform, Rotation

import quatbatch as qb

# -------------------------------------------------------------------------------------------
# Value domains: valid float64 values per operand kind, in named regimes. The degenerate domain
# (zero quaternions, zero axes, gimbal lock) stays out: its contract (NaN rows) is tested elsewhere.
# -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Domain:
    """How to draw valid values of one operand kind: ``draw(rng, shape, regime)`` -> float64 array
    of ``shape`` (batch + trailing). ``unit`` names the regimes of unit quaternions, the only ones
    where ``assume_unit=True`` is a valid option. ``constant_element``: an element whose components
    are all equal (keeping its norm) is valid too, so the element itself may be a stride-0 expand
    (not so for rotation matrices)."""

    name: str
    regimes: tuple[str, ...]
    draw: Callable[[np.random.Generator, tuple[int, ...], str], np.ndarray]
    unit: frozenset[str] = frozenset()
    quaternion: bool = False
    constant_element: bool = True


def _rows(shape, trailing):
    return math.prod(shape[: len(shape) - trailing])


def _draw_quat(rng, shape, regime):
    # helpers.py's regimes (uniform on S^3, identity, angle ~1e-7, angle ~pi - 1e-7, |q| in
    # [1e-3, 1e3]), each row with a random sign: q and -q are the same rotation
    q = quaternions(rng, _rows(shape, 1), regime)
    q = q * rng.choice([-1.0, 1.0], size=(len(q), 1))
    return q.reshape(shape)


def _draw_quat_euler(rng, shape, regime):
    # away from gimbal lock (theta in [0.2, pi - 0.2]): there the ZXZ angles are unique and
    # conditioned (d phi ~ d q / sin theta)
    n = _rows(shape, 1)
    angles = np.stack(
        [rng.uniform(-np.pi, np.pi, n), rng.uniform(0.2, np.pi - 0.2, n), rng.uniform(-np.pi, np.pi, n)], -1
    )
    q = Rotation.from_euler("zxz", angles).as_quat(scalar_first=True) if n else np.zeros((0, 4))
    q = q * rng.choice([-1.0, 1.0], size=(n, 1))
    if regime == "non_unit":
        q = q * np.exp(rng.uniform(np.log(1e-2), np.log(1e2), size=(n, 1)))
    return q.reshape(shape)


def _draw_points(rng, shape, regime):
    return rng.normal(scale=3.0, size=shape)


def _draw_axis(rng, shape, regime):
    a = rng.normal(size=shape)
    a = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-3)  # no zero axis
    if regime == "any_length":
        a = a * rng.uniform(0.5, 2.0, size=shape[:-1] + (1,))
    return a


def _draw_angle(rng, shape, regime):
    if regime == "small":  # near the zero angle, where the axis no longer matters
        return rng.uniform(-1e-6, 1e-6, size=shape)
    return rng.uniform(-2 * np.pi, 2 * np.pi, size=shape)


def _draw_matrix(rng, shape, regime):
    if regime == "general":  # apply_matrix is linear in any 3x3 matrix
        return rng.normal(size=shape)
    n = _rows(shape, 2)
    m = Rotation.from_quat(rng.normal(size=(n, 4))).as_matrix() if n else np.zeros((0, 3, 3))  # uniform
    return m.reshape(shape)


def _draw_rigid(rng, shape, regime):
    """Homogeneous 4x4 matrices [[B, c], [0, 0, 0, 1]]: B a uniform rotation, or (``affine``,
    for apply_homogeneous, linear in the top rows) any 3x3 block."""
    n = _rows(shape, 2)
    m = np.zeros((n, 4, 4))
    m[:, 3, 3] = 1.0
    m[:, :3, 3] = rng.normal(scale=3.0, size=(n, 3))
    if regime == "affine":
        m[:, :3, :3] = rng.normal(size=(n, 3, 3))
    elif n:
        m[:, :3, :3] = Rotation.from_quat(rng.normal(size=(n, 4))).as_matrix()
    return m.reshape(shape)


def _draw_dual_quat(rng, shape, regime):
    """Unit dual quaternions of uniform poses, each with a random sign; ``scaled``: times a factor
    in [0.2, 5], with a part along the real part added to the dual one (both normalised away)."""
    n = _rows(shape, 1)
    if not n:
        return np.zeros(shape)
    tf = RigidTransform.from_components(rng.normal(scale=3.0, size=(n, 3)), Rotation.from_quat(rng.normal(size=(n, 4))))
    dq = tf.as_dual_quat(scalar_first=True) * rng.choice([-1.0, 1.0], size=(n, 1))
    if regime == "scaled":
        dq = dq * rng.uniform(0.2, 5.0, size=(n, 1))
        dq[:, 4:] += rng.normal(size=(n, 1)) * dq[:, :4]
    return dq.reshape(shape)


def _draw_warp_transform(rng, shape, regime):
    """Warp's (px, py, pz, qx, qy, qz, qw): a translation and a quaternion from helpers.py's regimes."""
    n = _rows(shape, 1)
    q = quaternions(rng, n, regime)
    return np.concatenate([rng.normal(scale=3.0, size=(n, 3)), q[:, [1, 2, 3, 0]]], -1).reshape(shape)


QUAT = Domain(
    "quat",
    ("uniform", "non_unit", "identity", "near_identity", "near_pi"),
    _draw_quat,
    unit=frozenset({"uniform", "identity", "near_identity", "near_pi"}),
    quaternion=True,
)
QUAT_EULER = Domain("quat_euler", ("unit", "non_unit"), _draw_quat_euler, unit=frozenset({"unit"}), quaternion=True)
POINTS = Domain("points", ("normal",), _draw_points)
AXIS = Domain("axis", ("unit", "any_length"), _draw_axis)
ANGLE = Domain("angle", ("any", "small"), _draw_angle)
ROTATION_MATRIX = Domain("rotation_matrix", ("rotation",), _draw_matrix, constant_element=False)
MATRIX = Domain("matrix", ("rotation", "general"), _draw_matrix)
RIGID_MATRIX = Domain("rigid_matrix", ("rigid",), _draw_rigid, constant_element=False)
AFFINE_MATRIX = Domain("affine_matrix", ("rigid", "affine"), _draw_rigid, constant_element=False)
DUAL_QUAT = Domain("dual_quat", ("unit", "scaled"), _draw_dual_quat)
WARP_TRANSFORM = Domain("warp_transform", ("uniform", "non_unit", "identity"), _draw_warp_transform)


#: the Euler sequences the table's Euler entries draw from (a Tait-Bryan, a proper Euler and an
#: intrinsic one: every sequence against SciPy is tests/test_euler.py's business)
EULER_SEQUENCES = ("xyz", "ZXZ", "yzy")


def _draw_quat_any_euler(rng, shape, regime):
    # rotations away from gimbal lock (the middle angle 0.2 from it) in every one of
    # EULER_SEQUENCES, where the angles are unique and conditioned
    n = _rows(shape, 1)
    kept = np.zeros((0, 4))
    while len(kept) < n:
        q = Rotation.random(4 * n + 8, random_state=rng).as_quat(scalar_first=True)
        ok = np.ones(len(q), dtype=bool)
        for seq in EULER_SEQUENCES:
            middle = Rotation.from_quat(q, scalar_first=True).as_euler(seq)[:, 1]
            lo, hi = (0.0, np.pi) if seq[0].lower() == seq[2].lower() else (-np.pi / 2, np.pi / 2)
            ok &= (middle > lo + 0.2) & (middle < hi - 0.2)
        kept = np.concatenate([kept, q[ok]])
    q = kept[:n] * rng.choice([-1.0, 1.0], size=(n, 1))
    if regime == "non_unit":
        q = q * np.exp(rng.uniform(np.log(1e-2), np.log(1e2), size=(n, 1)))
    return q.reshape(shape)


def _draw_rotvec(rng, shape, regime):
    axis = rng.normal(size=shape)
    axis = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-3)
    if regime == "small":  # the series below 0.01, down to 1e-9
        length = np.exp(rng.uniform(np.log(1e-9), np.log(1e-2), size=shape[:-1] + (1,)))
    elif regime == "near_pi":
        length = np.pi + rng.uniform(-1e-6, 1e-6, size=shape[:-1] + (1,))
    else:
        length = rng.uniform(0.0, 2 * np.pi, size=shape[:-1] + (1,))
    return axis * length


def _draw_6d(rng, shape, regime):
    # two 3-vectors at least 45 degrees apart (Gram-Schmidt is ill-conditioned as they align)
    n = _rows(shape, 1)
    frame = Rotation.random(n, random_state=rng).as_matrix() if n else np.zeros((0, 3, 3))
    a1 = frame[:, 0] * rng.uniform(0.5, 2, size=(n, 1))
    a2 = (frame[:, 1] + rng.uniform(-1, 1, size=(n, 1)) * frame[:, 0]) * rng.uniform(0.5, 2, size=(n, 1))
    return np.concatenate([a1, a2], -1).reshape(shape)


def _draw_fraction(rng, shape, regime):
    return rng.uniform(0, 1, size=shape) if regime == "inside" else rng.uniform(-1, 2, size=shape)


def _draw_quat_set(rng, shape, regime):
    # sets (the second-last dimension) of rotations within ~0.5 rad of a centre per set, any sign
    # and length: Markley's matrix keeps a clear top eigenvalue (a well-conditioned mean)
    n = _rows(shape, 1)
    if n == 0:
        return np.zeros(shape)
    sets = n // shape[-2]
    centre = np.repeat(quaternions(rng, sets), shape[-2], axis=0)
    if regime == "identity":
        centre = np.tile([1.0, 0, 0, 0], (n, 1))
    noise = Rotation.from_rotvec(rng.normal(scale=0.5, size=(n, 3)))
    q = (Rotation.from_quat(centre, scalar_first=True) * noise).as_quat(scalar_first=True)
    q = q * rng.choice([-1.0, 1.0], size=(n, 1))
    if regime == "non_unit":
        q = q * np.exp(rng.uniform(np.log(1e-2), np.log(1e2), size=(n, 1)))
    return q.reshape(shape)


def _draw_weights(rng, shape, regime):
    return rng.uniform(0.1, 2.0, size=shape)


def _draw_frame(rng, shape, regime):
    # a set of three vectors: the rows of a rotation matrix, each scaled by [0.5, 2]; source and
    # target sets of this kind give a cross-covariance with positive determinant and singular
    # values apart from 0, so Horn's top eigenvalue is simple (a unique, conditioned alignment)
    n = _rows(shape, 2)
    m = Rotation.random(n, random_state=rng).as_matrix() if n else np.zeros((0, 3, 3))
    return (m * rng.uniform(0.5, 2.0, size=(n, 3, 1))).reshape(shape)


QUAT_ANY_EULER = Domain(
    "quat_any_euler", ("unit", "non_unit"), _draw_quat_any_euler, unit=frozenset({"unit"}), quaternion=True
)
EULER_ANGLES = Domain("euler_angles", ("any", "small"), lambda rng, shape, regime: _draw_angle(rng, shape, regime))
ROTVEC = Domain("rotvec", ("any", "small", "near_pi"), _draw_rotvec)
SIX_D = Domain("six_d", ("general",), _draw_6d, constant_element=False)
FRACTION = Domain("fraction", ("inside", "extrapolate"), _draw_fraction)
QUAT_SET = Domain("quat_set", ("cluster", "identity", "non_unit"), _draw_quat_set, quaternion=True)
WEIGHTS = Domain("weights", ("positive",), _draw_weights)
FRAME = Domain("frame", ("scaled_rows",), _draw_frame, constant_element=False)


# -------------------------------------------------------------------------------------------
# Float64 references: numpy formulas and SciPy's Rotation (scalar_first=True), independent of
# quatbatch. Each gets its operands already broadcast to one batch shape, and the keywords the
# call got (the three methods compute one function, so most ignore them).
# -------------------------------------------------------------------------------------------


def _scipy(q):
    return scipy_rotation(q.reshape(-1, 4))


def _ref_rotate(q, v, *, frame=False):
    batch = q.shape[:-1]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (3,)),)
    r = _scipy(q)
    return ((r.inv() if frame else r).apply(v.reshape(-1, 3)).reshape(batch + (3,)),)


def _ref_rotate_axis_angle(axis, angle, v):
    batch = v.shape[:-1]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (3,)),)
    n = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    r = Rotation.from_rotvec((n * angle[..., None]).reshape(-1, 3))
    return (r.apply(v.reshape(-1, 3)).reshape(batch + (3,)),)


def _ref_from_axis_angle(axis, angle):
    # the note's r = cos(t/2) + sin(t/2) n: its sign is part of the contract, so compared as is
    n = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    return (np.concatenate([np.cos(angle / 2)[..., None], np.sin(angle / 2)[..., None] * n], -1),)


def _ref_to_axis_angle(q):
    batch = q.shape[:-1]
    if math.prod(batch) == 0:
        return np.zeros(batch + (3,)), np.zeros(batch)
    rotvec = _scipy(q).as_rotvec().reshape(batch + (3,))
    angle = np.linalg.norm(rotvec, axis=-1)
    axis = rotvec / np.where(angle > 0, angle, 1.0)[..., None]
    return axis, angle


def _ref_to_matrix(q):
    batch = q.shape[:-1]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (3, 3)),)
    return (_scipy(q).as_matrix().reshape(batch + (3, 3)),)


def _ref_from_matrix(m):
    batch = m.shape[:-2]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (4,)),)
    return (Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat(scalar_first=True).reshape(batch + (4,)),)


def _ref_from_euler_zxz(phi, theta, psi):
    batch = phi.shape
    if math.prod(batch) == 0:
        return (np.zeros(batch + (4,)),)
    angles = np.stack([phi, theta, psi], -1).reshape(-1, 3)
    return (Rotation.from_euler("zxz", angles).as_quat(scalar_first=True).reshape(batch + (4,)),)


def _ref_to_euler_zxz(q):
    batch = q.shape[:-1]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (3,)),)
    return (_scipy(q).as_euler("zxz").reshape(batch + (3,)),)


def _rigid(q, t):
    return RigidTransform.from_components(t.reshape(-1, 3), _scipy(q))


def _ref_transform(q, t, v, *, inverse=False):
    batch = v.shape[:-1]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (3,)),)
    return (_rigid(q, t).apply(v.reshape(-1, 3), inverse=inverse).reshape(batch + (3,)),)


def _ref_compose_poses(q1, t1, q2, t2):
    batch = q1.shape[:-1]
    if math.prod(batch) == 0:
        return np.zeros(batch + (4,)), np.zeros(batch + (3,))
    return np_hamilton(q1, q2), _scipy(q1).apply(t2.reshape(-1, 3)).reshape(batch + (3,)) + t1


def _ref_invert_pose(q, t):
    batch = q.shape[:-1]
    if math.prod(batch) == 0:
        return np.zeros(batch + (4,)), np.zeros(batch + (3,))
    return q * CONJ / (q * q).sum(-1, keepdims=True), -_scipy(q).inv().apply(t.reshape(-1, 3)).reshape(batch + (3,))


def _ref_pose_to_matrix(q, t):
    batch = q.shape[:-1]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (4, 4)),)
    return (_rigid(q, t).as_matrix().reshape(batch + (4, 4)),)


def _ref_pose_from_matrix(m):
    batch = m.shape[:-2]
    if math.prod(batch) == 0:
        return np.zeros(batch + (4,)), np.zeros(batch + (3,))
    t, rot = RigidTransform.from_matrix(m.reshape(-1, 4, 4)).as_components()
    return rot.as_quat(scalar_first=True).reshape(batch + (4,)), t.reshape(batch + (3,))


def _ref_apply_homogeneous(m, v):
    return (np.einsum("...ij,...j->...i", m[..., :3, :3], v) + m[..., :3, 3],)


def _ref_to_dual_quaternion(q, t):
    # written out: (r, 1/2 (0, t) r) with r = q/|q| (its sign kept, unlike SciPy's as_dual_quat)
    r = q / np.sqrt((q * q).sum(-1, keepdims=True))
    return (np.concatenate([r, 0.5 * np_hamilton(np.concatenate([np.zeros(t.shape[:-1] + (1,)), t], -1), r)], -1),)


def _ref_from_dual_quaternion(dq):
    batch = dq.shape[:-1]
    if math.prod(batch) == 0:
        return np.zeros(batch + (4,)), np.zeros(batch + (3,))
    r = dq[..., :4]
    t, _ = RigidTransform.from_dual_quat(dq.reshape(-1, 8), scalar_first=True).as_components()
    return r / np.sqrt((r * r).sum(-1, keepdims=True)), t.reshape(batch + (3,))


def _ref_dual_quaternion_multiply(a, b):
    real = np_hamilton(a[..., :4], b[..., :4])
    return (np.concatenate([real, np_hamilton(a[..., :4], b[..., 4:]) + np_hamilton(a[..., 4:], b[..., :4])], -1),)


def _ref_dual_quaternion_transform(dq, v):
    batch = v.shape[:-1]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (3,)),)
    tf = RigidTransform.from_dual_quat(dq.reshape(-1, 8), scalar_first=True)
    return (tf.apply(v.reshape(-1, 3)).reshape(batch + (3,)),)


def _ref_to_warp_transform(q, t):
    u = q / np.sqrt((q * q).sum(-1, keepdims=True))
    return (np.concatenate([t, u[..., [1, 2, 3, 0]]], -1),)


def _unit(q):
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _ref_slerp(q0, q1, s):
    # r0 exp(s log(r0^-1 r1)): the geodesic along the shorter arc (rotvec angles lie in [0, pi])
    batch = s.shape
    if math.prod(batch) == 0:
        return (np.zeros(batch + (4,)),)
    r0, r1 = _scipy(q0), _scipy(q1)
    rel = (r0.inv() * r1).as_rotvec()
    return ((r0 * Rotation.from_rotvec(s.reshape(-1, 1) * rel)).as_quat(scalar_first=True).reshape(batch + (4,)),)


def _ref_nlerp(q0, q1, s):
    u0, u1 = _unit(q0), _unit(q1)
    u1 = u1 * np.where(np.sum(u0 * u1, -1, keepdims=True) < 0, -1.0, 1.0)
    return (_unit((1 - s)[..., None] * u0 + s[..., None] * u1),)


def _ref_interpolate_poses(q0, t0, q1, t1, s):
    return _ref_slerp(q0, q1, s)[0], (1 - s)[..., None] * t0 + s[..., None] * t1


def _ref_from_euler(angles, seq="xyz", degrees=False):
    batch = angles.shape[:-1]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (4,)),)
    r = Rotation.from_euler(seq, angles.reshape(-1, 3), degrees=degrees)
    return (r.as_quat(scalar_first=True).reshape(batch + (4,)),)


def _ref_to_euler(q, seq="xyz"):
    batch = q.shape[:-1]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (3,)),)
    return (_scipy(q).as_euler(seq).reshape(batch + (3,)),)


def _ref_from_rotvec(v):
    batch = v.shape[:-1]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (4,)),)
    return (Rotation.from_rotvec(v.reshape(-1, 3)).as_quat(scalar_first=True).reshape(batch + (4,)),)


def _ref_to_rotvec(q):
    batch = q.shape[:-1]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (3,)),)
    return (_scipy(q).as_rotvec().reshape(batch + (3,)),)


def _ref_matrix_from_6d(x):
    # pytorch3d's rotation_6d_to_matrix (Gram-Schmidt, the rows b1, b2, b3)
    a1, a2 = x[..., :3], x[..., 3:]
    b1 = _unit(a1)
    b2 = _unit(a2 - np.sum(b1 * a2, -1, keepdims=True) * b1)
    return (np.stack([b1, b2, np.cross(b1, b2)], -2),)


def _ref_mean(q, w):
    batch = q.shape[:-2]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (4,)),)
    flat, ws = q.reshape(-1, q.shape[-2], 4), w.reshape(-1, w.shape[-1])
    out = [_scipy(s).mean(ws[i]).as_quat(scalar_first=True) for i, s in enumerate(flat)]
    return (np.array(out).reshape(batch + (4,)),)


def _ref_align(a, b, w):
    batch = a.shape[:-2]
    if math.prod(batch) == 0:
        return (np.zeros(batch + (4,)),)
    fa, fb, ws = a.reshape(-1, 3, 3), b.reshape(-1, 3, 3), w.reshape(-1, 3)
    out = [Rotation.align_vectors(fb[i], fa[i], ws[i])[0].as_quat(scalar_first=True) for i in range(len(fa))]
    return (np.array(out).reshape(batch + (4,)),)


# Keys: where the representation is not unique, compare something that is.


def _sign_free(q):
    """q q^T: the same for q and -q (one rotation, two unit quaternions)."""
    return (q[..., :, None] * q[..., None, :],)


def _axis_angle_key(axis, angle):
    """(angle, R(axis, angle)): unique although the axis is not (any axis at angle 0, +-axis near
    pi). R is Rodrigues' matrix, a rotation only if the axis is unit, so that is checked too."""
    k = np.zeros(axis.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -axis[..., 2], axis[..., 1], -axis[..., 0]
    k = k - np.swapaxes(k, -1, -2)
    a = angle[..., None, None]
    return angle, np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * (k @ k)


def _pose_key(q, t):
    """(q q^T, t): the same for q and -q."""
    return _sign_free(q)[0], t


def _angles_key(angles):
    """cos and sin of each angle: free of the 2 pi wrap at +-pi."""
    return (np.concatenate([np.cos(angles), np.sin(angles)], -1),)


def _pose_key(q, t):
    """(q q^T, t): a pose's rotation free of its sign."""
    return _sign_free(q)[0], t


# -------------------------------------------------------------------------------------------
# The table: one entry per public tensor function
# -------------------------------------------------------------------------------------------

#: an option value meaning "leave the keyword out" (the function's default)
OMIT = "<default>"


@dataclass(frozen=True)
class Operand:
    name: str
    trailing: tuple[int, ...]
    domain: Domain


@dataclass(frozen=True, repr=False)
class Op:
    """One public function, declared for the property tests.

    ``fn(*operands, **options)`` is the call (operands positional, in order). ``outputs`` gives
    each output's trailing shape (a function returning a tuple has several). ``reference(*arrays,
    **options)`` computes the float64 result from the operands broadcast to one batch shape.
    ``options`` are keyword variants (``OMIT``: not passed); ``unit_only`` the option values valid
    only when every quaternion operand is unit. ``key`` maps outputs (library's and reference's
    alike, as float64 arrays) to a unique representation where the output's is not. ``out``:
    accepts ``out=`` (a tuple for several outputs); ``in_place``: the operand ``out=`` may be (by
    default the first operand of the single output's trailing shape, if any).
    ``factor``: tolerance multiplier against the reference, per dtype, for ill-conditioned maps.
    """

    name: str
    operands: tuple[Operand, ...]
    outputs: tuple[tuple[int, ...], ...]
    reference: Callable[..., tuple[np.ndarray, ...]]
    options: Mapping[str, tuple] = field(default_factory=dict)
    unit_only: Mapping[str, tuple] = field(default_factory=dict)
    key: Callable[..., tuple[np.ndarray, ...]] | None = None
    out: bool = True
    in_place: str | None = None
    differentiable: bool = True
    factor: Mapping[torch.dtype, float] = field(default_factory=dict)

    @property
    def fn(self) -> Callable:
        return getattr(qb, self.name)

    @property
    def in_place_operand(self) -> str | None:
        if self.in_place is not None or len(self.outputs) != 1:
            return self.in_place
        return next((o.name for o in self.operands if o.trailing == self.outputs[0]), None)

    def __repr__(self):
        return f"Op({self.name})"

    def _repr_pretty_(self, p, cycle):  # hypothesis' printer, which would list every field
        p.text(repr(self))


Q = Operand("q", (4,), QUAT)
V = Operand("points", (3,), POINTS)
ROTATION_OPTIONS = {"method": (OMIT, *METHODS), "assume_unit": (False, True)}
S_FRACTION = Operand("s", (), FRACTION)
UNIT_ONLY = {"assume_unit": (True,)}
CONJ = np.array([1.0, -1.0, -1.0, -1.0])
TR = Operand("t", (3,), POINTS)
DQ = Operand("dq", (8,), DUAL_QUAT)
#: a pose's results add a rotated vector and a translation, which can cancel in a row: judged
#: against that row's magnitude, rounding of the terms (|x| + |t|) counts a few times more
POSE_FACTOR = {torch.float32: 4.0, torch.float64: 4.0}

TABLE: tuple[Op, ...] = (
    Op("multiply", (Operand("p", (4,), QUAT), Q), ((4,),), lambda p, q: (np_hamilton(p, q),)),
    Op("conjugate", (Q,), ((4,),), lambda q: (q * CONJ,)),
    Op("norm_squared", (Q,), ((),), lambda q: ((q * q).sum(-1),)),
    Op("norm", (Q,), ((),), lambda q: (np.sqrt((q * q).sum(-1)),)),
    Op("inverse", (Q,), ((4,),), lambda q: (q * CONJ / (q * q).sum(-1, keepdims=True),)),
    Op("normalize", (Q,), ((4,),), lambda q: (q / np.sqrt((q * q).sum(-1, keepdims=True)),)),
    Op(
        "rotate",
        (Q, V),
        ((3,),),
        lambda q, v, **_: _ref_rotate(q, v),
        options=ROTATION_OPTIONS,
        unit_only=UNIT_ONLY,
        in_place="points",
    ),
    Op(
        "rotate_frame",
        (Q, V),
        ((3,),),
        lambda q, v, **_: _ref_rotate(q, v, frame=True),
        options=ROTATION_OPTIONS,
        unit_only=UNIT_ONLY,
        in_place="points",
    ),
    Op(
        "rotate_axis_angle",
        (Operand("axis", (3,), AXIS), Operand("angle", (), ANGLE), V),
        ((3,),),
        _ref_rotate_axis_angle,
    ),
    Op(
        "apply_matrix",
        (Operand("matrix", (3, 3), MATRIX), V),
        ((3,),),
        lambda m, v: (np.einsum("...ij,...j->...i", m, v),),
        in_place="points",
    ),
    Op("from_axis_angle", (Operand("axis", (3,), AXIS), Operand("angle", (), ANGLE)), ((4,),), _ref_from_axis_angle),
    Op("to_axis_angle", (Q,), ((3,), ()), _ref_to_axis_angle, key=_axis_angle_key),
    Op(
        "to_matrix",
        (Q,),
        ((3, 3),),
        lambda q, **_: _ref_to_matrix(q),
        options={"assume_unit": (False, True)},
        unit_only=UNIT_ONLY,
    ),
    Op(
        "from_matrix",
        (Operand("matrix", (3, 3), ROTATION_MATRIX),),
        ((4,),),
        lambda m, **_: _ref_from_matrix(m),
        key=_sign_free,
        options={"assume_valid": (False, True)},  # the matrices are rotations: both paths apply
    ),
    Op(
        "from_euler_zxz",
        (Operand("phi", (), ANGLE), Operand("theta", (), ANGLE), Operand("psi", (), ANGLE)),
        ((4,),),
        _ref_from_euler_zxz,
        key=_sign_free,
    ),
    Op("to_euler_zxz", (Operand("q", (4,), QUAT_EULER),), ((3,),), _ref_to_euler_zxz, key=_angles_key),
    Op("wxyz_to_xyzw", (Q,), ((4,),), lambda q: (q[..., [1, 2, 3, 0]],)),
    Op("xyzw_to_wxyz", (Q,), ((4,),), lambda q: (q[..., [3, 0, 1, 2]],)),
    Op(
        "transform",
        (Q, TR, V),
        ((3,),),
        lambda q, t, v, **_: _ref_transform(q, t, v),
        options=ROTATION_OPTIONS,
        unit_only=UNIT_ONLY,
        in_place="points",
        factor=POSE_FACTOR,
    ),
    Op(
        "transform_inverse",
        (Q, TR, V),
        ((3,),),
        lambda q, t, v, **_: _ref_transform(q, t, v, inverse=True),
        options=ROTATION_OPTIONS,
        unit_only=UNIT_ONLY,
        in_place="points",
        factor=POSE_FACTOR,
    ),
    Op(
        "compose_poses",
        (
            Operand("q1", (4,), QUAT),
            Operand("t1", (3,), POINTS),
            Operand("q2", (4,), QUAT),
            Operand("t2", (3,), POINTS),
        ),
        ((4,), (3,)),
        _ref_compose_poses,
        factor=POSE_FACTOR,
    ),
    Op("invert_pose", (Q, TR), ((4,), (3,)), _ref_invert_pose, factor=POSE_FACTOR),
    Op("pose_to_matrix", (Q, TR), ((4, 4),), _ref_pose_to_matrix),
    Op(
        "pose_from_matrix",
        (Operand("matrix", (4, 4), RIGID_MATRIX),),
        ((4,), (3,)),
        _ref_pose_from_matrix,
        key=_pose_key,
    ),
    Op(
        "apply_homogeneous",
        (Operand("matrix", (4, 4), AFFINE_MATRIX), V),
        ((3,),),
        _ref_apply_homogeneous,
        in_place="points",
        factor=POSE_FACTOR,
    ),
    Op("to_dual_quaternion", (Q, TR), ((8,),), _ref_to_dual_quaternion),
    Op("from_dual_quaternion", (DQ,), ((4,), (3,)), _ref_from_dual_quaternion, factor=POSE_FACTOR),
    Op(
        "dual_quaternion_multiply",
        (Operand("a", (8,), DUAL_QUAT), Operand("b", (8,), DUAL_QUAT)),
        ((8,),),
        _ref_dual_quaternion_multiply,
        in_place="a",
        factor=POSE_FACTOR,
    ),
    Op(
        "dual_quaternion_transform",
        (DQ, V),
        ((3,),),
        _ref_dual_quaternion_transform,
        in_place="points",
        factor=POSE_FACTOR,
    ),
    Op(
        "from_warp_transform",
        (Operand("xform", (7,), WARP_TRANSFORM),),
        ((4,), (3,)),
        lambda x: (x[..., [6, 3, 4, 5]], x[..., :3]),
    ),
    Op("to_warp_transform", (Q, TR), ((7,),), _ref_to_warp_transform),
    Op(
        "slerp",
        (Operand("q0", (4,), QUAT), Operand("q1", (4,), QUAT), S_FRACTION),
        ((4,),),
        _ref_slerp,
        key=_sign_free,
        in_place="q0",
    ),
    Op(
        "nlerp",
        (Operand("q0", (4,), QUAT), Operand("q1", (4,), QUAT), S_FRACTION),
        ((4,),),
        _ref_nlerp,
        key=_sign_free,
        in_place="q0",
    ),
    Op(
        "interpolate_poses",
        (
            Operand("q0", (4,), QUAT),
            Operand("t0", (3,), POINTS),
            Operand("q1", (4,), QUAT),
            Operand("t1", (3,), POINTS),
            S_FRACTION,
        ),
        ((4,), (3,)),
        _ref_interpolate_poses,
        key=_pose_key,
    ),
    Op(
        "from_euler",
        (Operand("angles", (3,), EULER_ANGLES),),
        ((4,),),
        _ref_from_euler,
        options={"seq": EULER_SEQUENCES, "degrees": (False, True)},
        key=_sign_free,
    ),
    Op(
        # degrees are left to tests/test_euler.py: the key (cos, sin) needs radians
        "to_euler",
        (Operand("q", (4,), QUAT_ANY_EULER),),
        ((3,),),
        _ref_to_euler,
        options={"seq": EULER_SEQUENCES},
        key=_angles_key,
    ),
    Op("from_rotvec", (Operand("rotvec", (3,), ROTVEC),), ((4,),), _ref_from_rotvec),
    Op("to_rotvec", (Q,), ((3,),), _ref_to_rotvec),
    Op("matrix_from_6d", (Operand("x", (6,), SIX_D),), ((3, 3),), _ref_matrix_from_6d),
    Op(
        "matrix_to_6d",
        (Operand("matrix", (3, 3), MATRIX),),
        ((6,),),
        lambda m: (m[..., :2, :].reshape(m.shape[:-2] + (6,)),),
    ),
    Op(
        # sets of 3 along the second-last dimension: the set is part of the operand's element
        "mean",
        (Operand("q", (3, 4), QUAT_SET), Operand("weights", (3,), WEIGHTS)),
        ((4,),),
        _ref_mean,
        key=_sign_free,
        factor={torch.float32: 10.0, torch.float64: 10.0},
    ),
    Op(
        "align",
        (Operand("source", (3, 3), FRAME), Operand("target", (3, 3), FRAME), Operand("weights", (3,), WEIGHTS)),
        ((4,),),
        _ref_align,
        key=_sign_free,
        factor={torch.float32: 10.0, torch.float64: 10.0},
    ),
)

#: public names that take no tensors (constants, the sampler, thread settings)
NOT_TENSOR_FUNCTIONS = {"DEFAULT_METHOD", "random", "get_num_threads", "set_num_threads"}

# -------------------------------------------------------------------------------------------
# Layouts: the same logical values, stored in different ways
# -------------------------------------------------------------------------------------------

LAYOUTS = ("contiguous", "column", "stepped", "expand", "permuted", "odd")


@dataclass(frozen=True)
class Layout:
    kind: str
    params: tuple = ()

    def __repr__(self):
        return f"{self.kind}{self.params}" if self.params else self.kind

    def build(self, values: np.ndarray, dtype: torch.dtype, batch_ndim: int):
        """(base, view_fn): ``base`` owns the storage (NaN outside the view) and ``view_fn(base)``
        is the operand, by differentiable indexing, so gradients can flow through it."""
        shape, nd = values.shape, values.ndim
        if self.kind == "expand":  # stride 0 along the chosen batch dimensions, or the element's
            dims, element = self.params
            reduced = values
            for d in dims:
                if shape[d] > 0:
                    reduced = reduced[(slice(None),) * d + (slice(0, 1),)]
            if element and nd > batch_ndim:  # one number per element, with the row's norm and sign
                rows = reduced.reshape(reduced.shape[:batch_ndim] + (math.prod(shape[batch_ndim:]),))
                scalar = np.linalg.norm(rows, axis=-1) / math.sqrt(rows.shape[-1]) * np.where(rows[..., 0] < 0, -1, 1)
                reduced = scalar.reshape(scalar.shape + (1,) * (nd - batch_ndim))
            return torch.tensor(reduced, dtype=dtype), lambda b: b.expand(shape)
        if self.kind == "permuted":  # stored in another dimension order
            perm = self.params[0]
            inverse = tuple(int(i) for i in np.argsort(perm))
            base = torch.tensor(np.ascontiguousarray(values.transpose(perm)), dtype=dtype)
            return base, lambda b: b.permute(inverse)
        if self.kind == "contiguous":
            return torch.tensor(values, dtype=dtype), lambda b: b
        if self.kind == "column":  # one index of an extra dimension (Q[:, 0] of a (N, K, 4) Q)
            pos, width, index = self.params
            base_shape = shape[:pos] + (width,) + shape[pos:]

            def view_fn(b):
                return b.select(pos, index)

        elif self.kind == "stepped":  # x[start::2] along one dimension
            dim, start = self.params
            base_shape = shape[:dim] + (2 * shape[dim] + start,) + shape[dim + 1 :]

            def view_fn(b):
                return b[(slice(None),) * dim + (slice(start, None, 2),)]

        elif self.kind == "odd":  # as_strided: dimensions in any order, gaps, a storage offset
            order, gaps, offset = self.params
            strides = [0] * nd
            running = 1
            for d in reversed(order):  # order[0] is the outermost
                strides[d] = running * gaps[d]
                running = strides[d] * max(shape[d], 1)
            span = 1 + sum((s - 1) * st for s, st in zip(shape, strides)) if 0 not in shape else 1
            base_shape = (offset + span,)

            def view_fn(b):
                return b.as_strided(shape, tuple(strides), offset)

        else:
            raise ValueError(self.kind)
        base = torch.full(base_shape, float("nan"), dtype=dtype)
        with torch.no_grad():
            view_fn(base).copy_(torch.from_numpy(values))
        return base, view_fn


@st.composite
def layouts(draw, shape: tuple[int, ...], batch_ndim: int, constant_element: bool = True) -> Layout:
    """A layout for an operand of ``shape``. Half the time the dimension it acts on is one of the
    element's own (trailing) dimensions, the ones a kernel reads as one vector or matrix."""
    kind = draw(st.sampled_from(LAYOUTS))
    nd = len(shape)

    def dimension(upto):  # a dimension in [0, upto), or the insertion point upto itself
        lo = batch_ndim if upto > batch_ndim and draw(st.booleans()) else 0
        return draw(st.integers(lo, upto))

    if kind == "column":
        width = draw(st.integers(2, 3))
        return Layout(kind, (dimension(nd), width, draw(st.integers(0, width - 1))))
    if kind == "stepped" and nd:
        return Layout(kind, (min(dimension(nd), nd - 1), draw(st.integers(0, 1))))
    if kind == "expand":  # batch dimensions, and (where valid) the element itself
        element = constant_element and nd > batch_ndim and draw(st.booleans())
        if batch_ndim:
            some = st.lists(
                st.integers(0, batch_ndim - 1), min_size=0 if element else 1, max_size=batch_ndim, unique=True
            )
            return Layout(kind, (tuple(sorted(draw(some))), element))
        if element:
            return Layout(kind, ((), True))
    if kind == "permuted" and nd > 1:
        return Layout(kind, (tuple(draw(st.permutations(range(nd)))),))
    if kind == "odd":
        order = tuple(draw(st.permutations(range(nd))))
        gaps = tuple(draw(st.integers(1, 3)) for _ in range(nd))
        return Layout(kind, (order, gaps, draw(st.integers(0, 3))))
    return Layout("contiguous")


# -------------------------------------------------------------------------------------------
# Cases: one drawn call
# -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Built:
    base: torch.Tensor  # owns the storage
    view: torch.Tensor  # the operand passed in: view_fn(base)
    values: np.ndarray  # its logical float64 values (after rounding to the dtype)
    view_fn: Callable[[torch.Tensor], torch.Tensor]


@dataclass(frozen=True, repr=False)
class Case:
    dtype: torch.dtype
    batches: tuple[tuple[int, ...], ...]
    layouts: tuple[Layout, ...]
    regimes: tuple[str, ...]
    options: tuple[tuple[str, object], ...]
    seed: int

    def __repr__(self):
        ops = ", ".join(f"{b}:{lay!r}:{r}" for b, lay, r in zip(self.batches, self.layouts, self.regimes))
        return f"Case({str(self.dtype)[6:]}, [{ops}], {dict(self.options)}, seed={self.seed})"

    def _repr_pretty_(self, p, cycle):
        p.text(repr(self))

    @property
    def kwargs(self) -> dict:
        return {k: v for k, v in self.options if v is not OMIT}

    @property
    def batch(self) -> tuple[int, ...]:
        return tuple(torch.broadcast_shapes(*self.batches))

    def build(self, op: Op) -> list[Built]:
        rng = np.random.default_rng(self.seed)
        built = []
        for operand, batch, layout, regime in zip(op.operands, self.batches, self.layouts, self.regimes):
            values = operand.domain.draw(rng, batch + operand.trailing, regime)
            base, view_fn = layout.build(values, self.dtype, len(batch))
            view = view_fn(base)
            built.append(Built(base, view, view.detach().to(torch.float64).numpy(), view_fn))
        return built


@st.composite
def batch_shapes(draw, n: int, max_dims: int = 3, max_size: int = 5):
    """n batch shapes that broadcast together: a common shape, each operand taking all of it, one
    element of it (``()`` or ones: the shared-operand case), or its trailing part with some
    dimensions set to 1. Sizes 1..max_size, and sometimes one dimension of size 0."""
    ndim = draw(st.integers(0, max_dims))
    full = [draw(st.integers(1, max_size)) for _ in range(ndim)]
    if ndim and draw(st.integers(0, 7)) == 7:
        full[draw(st.integers(0, ndim - 1))] = 0
    shapes = []
    for _ in range(n):
        mode = draw(st.sampled_from(["full", "single", "partial"]))
        if mode == "full":
            shape = list(full)
        elif mode == "single":
            shape = [1] * draw(st.integers(0, ndim))
        else:
            shape = [1 if draw(st.booleans()) else d for d in full[draw(st.integers(0, ndim)) :]]
        shapes.append(tuple(shape))
    return tuple(shapes)


@st.composite
def cases(draw, op: Op, dtypes=(torch.float32, torch.float64), max_dims=3, max_size=5) -> Case:
    dtype = draw(st.sampled_from(dtypes))
    batches = draw(batch_shapes(len(op.operands), max_dims, max_size))
    regimes = tuple(draw(st.sampled_from(o.domain.regimes)) for o in op.operands)
    unit = all(r in o.domain.unit for o, r in zip(op.operands, regimes) if o.domain.quaternion)
    options = []
    for name, values in op.options.items():
        allowed = [v for v in values if unit or v not in op.unit_only.get(name, ())]
        options.append((name, draw(st.sampled_from(allowed))))
    lays = tuple(draw(layouts(b + o.trailing, len(b), o.domain.constant_element)) for o, b in zip(op.operands, batches))
    return Case(dtype, batches, lays, regimes, tuple(options), draw(st.integers(0, 2**32 - 1)))


# -------------------------------------------------------------------------------------------
# Helpers
# -------------------------------------------------------------------------------------------


def _call(op: Op, tensors, kwargs) -> tuple[torch.Tensor, ...]:
    result = op.fn(*tensors, **kwargs)
    return result if isinstance(result, tuple) else (result,)


def _close(actual, expected, dtype, batch_ndim, factor=1.0, what="", equal_nan=False):
    """helpers.py's assert_close with the dtype's TOL, each row (the trailing dimensions) judged
    relative to its own magnitude: a small row is not let off by the batch's largest.
    ``equal_nan``: NaN where the other has NaN counts as equal (for comparing two library calls
    with each other, when values are another property's business)."""
    actual = actual.detach().to("cpu", torch.float64).numpy() if isinstance(actual, torch.Tensor) else actual
    expected = np.asarray(expected, dtype=np.float64)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape}, expected {expected.shape}"
    if equal_nan:
        assert np.array_equal(np.isnan(actual), np.isnan(expected)), f"{what}: NaN in other places"
        actual, expected = np.nan_to_num(actual, nan=0.0), np.nan_to_num(expected, nan=0.0)
    if expected.size == 0:
        return
    trailing = tuple(range(batch_ndim, expected.ndim))
    mag = np.abs(expected).max(axis=trailing, keepdims=True) if trailing else np.abs(expected)
    mag = np.where(mag > 0, mag, 1.0)
    scaled, reference = np.asarray(actual / mag), expected / mag
    tol = TOL[dtype] * factor
    if np.all(np.abs(scaled - reference) <= tol + tol * np.abs(reference)):
        return  # assert_close's own test (rtol = atol = tol at scale 1), a few times faster
    try:
        assert_close(torch.from_numpy(scaled), reference, dtype=dtype, scale=1.0, factor=factor)
    except AssertionError as error:
        raise AssertionError(f"{what}\nactual:\n{actual}\nexpected:\n{expected}\n{error}") from None


def _bits(t: torch.Tensor) -> torch.Tensor:
    t = t.detach()
    return t.view(torch.int32 if t.element_size() == 4 else torch.int64).clone()


def _clone(t: torch.Tensor) -> torch.Tensor:
    return t.detach().clone(memory_format=torch.contiguous_format)


def _ids(op: Op) -> str:
    return op.name


OUT_OPS = [op for op in TABLE if op.out]
GRAD_OPS = [op for op in TABLE if op.differentiable]


def test_table_covers_the_public_surface():
    assert {op.name for op in TABLE} == set(qb.__all__) - NOT_TENSOR_FUNCTIONS
    for op in TABLE:  # the reference runs on the trailing shapes it declares
        rng = np.random.default_rng(0)
        outs = op.reference(*(o.domain.draw(rng, (2,) + o.trailing, o.domain.regimes[0]) for o in op.operands))
        assert [o.shape for o in outs] == [(2,) + t for t in op.outputs], op.name


# -------------------------------------------------------------------------------------------
# The properties, each a check of one drawn call (the hypothesis tests and the sweep share them)
# -------------------------------------------------------------------------------------------


def check_views_match_contiguous_clones(op: Op, case: Case):
    """(1) Not bitwise: a layout legitimately picks another launch (paired, shared or strided
    flat kernels, a copied operand, a matrix built once for a shared quaternion), compiled
    separately, so the last bits may differ. The dtype's TOL per row is far below the error of
    any element read from the wrong place."""
    ins = case.build(op)
    got = _call(op, [b.view for b in ins], case.kwargs)
    want = _call(op, [_clone(b.view) for b in ins], case.kwargs)
    for i, (g, w) in enumerate(zip(got, want)):
        _close(g, w, case.dtype, len(case.batch), what=f"{op.name} output {i}: views vs contiguous clones")


def check_matches_reference(op: Op, case: Case):
    """(2) Against numpy/SciPy in float64, computed from the inputs' own (rounded) values."""
    ins = case.build(op)
    got = _call(op, [b.view for b in ins], case.kwargs)
    batch = case.batch
    arrays = [np.array(np.broadcast_to(b.values, batch + o.trailing)) for b, o in zip(ins, op.operands)]
    want = op.reference(*arrays, **case.kwargs)
    got = tuple(g.detach().to(torch.float64).numpy() for g in got)
    if op.key is not None:
        got, want = op.key(*got), op.key(*want)
    for i, (g, w) in enumerate(zip(got, want)):
        _close(g, w, case.dtype, len(batch), op.factor.get(case.dtype, 1.0), what=f"{op.name} output {i} vs reference")


def check_output_shape(op: Op, case: Case):
    """(3) broadcast_shapes of the operands' batch shapes + each output's trailing shape, in the
    inputs' dtype."""
    ins = case.build(op)
    got = _call(op, [b.view for b in ins], case.kwargs)
    assert len(got) == len(op.outputs)
    for g, trailing in zip(got, op.outputs):
        assert tuple(g.shape) == case.batch + trailing, f"{op.name}: got {tuple(g.shape)}"
        assert g.dtype == case.dtype


def check_inputs_unmodified(op: Op, case: Case):
    """(4) Bit for bit, over each input's whole storage (the NaN around a view included)."""
    ins = case.build(op)
    before = [_bits(b.base) for b in ins]
    _call(op, [b.view for b in ins], case.kwargs)
    for b, bits, o in zip(ins, before, op.operands):
        assert torch.equal(_bits(b.base), bits), f"{op.name} modified `{o.name}`"


def check_out(op: Op, case: Case):
    """(5) out= is the functional result written into the caller's buffer; out=points rotates in
    place where the points have the result's shape (and are contiguous, as out= requires).
    Compared with the call without out= (NaN alike included): whether that call is right is
    properties 1 and 2's business, so a wrong value is reported there, not twice."""
    ins = case.build(op)
    views = [b.view for b in ins]
    wants = _call(op, views, case.kwargs)
    before = [_bits(b.base) for b in ins]
    outs = tuple(torch.full(tuple(w.shape), float("nan"), dtype=w.dtype) for w in wants)
    if len(outs) == 1:
        assert op.fn(*views, **case.kwargs, out=outs[0]) is outs[0]
    else:  # a tuple in, the same tuple's tensors back
        got = op.fn(*views, **case.kwargs, out=outs)
        assert isinstance(got, tuple) and len(got) == len(outs) and all(g is o for g, o in zip(got, outs))
    for out, want in zip(outs, wants):
        what = f"{op.name}: out= vs the functional result"
        _close(out, want, case.dtype, len(case.batch), what=what, equal_nan=True)
    for b, bits, o in zip(ins, before, op.operands):
        assert torch.equal(_bits(b.base), bits), f"{op.name}(out=) modified `{o.name}`"
    name = op.in_place_operand
    if name is None:  # several outputs, or no operand of the result's shape (mean, to_matrix)
        return
    want = wants[0]
    k = [o.name for o in op.operands].index(name)
    if tuple(views[k].shape) == tuple(want.shape):
        target = _clone(views[k])
        args = [target if i == k else v for i, v in enumerate(views)]
        assert op.fn(*args, **case.kwargs, out=target) is target
        _close(target, want, case.dtype, len(case.batch), what=f"{op.name}: out={name} in place", equal_nan=True)


def check_gradients(op: Op, case: Case):
    """(6) The vector-Jacobian product with a random cotangent, taken with respect to the views
    themselves, equals the one through contiguous clones, and has each operand's own shape
    (gradients of broadcast operands summed); the backward pass modifies no input either."""
    ins = case.build(op)
    bases = [b.base.requires_grad_() for b in ins]
    views = [b.view_fn(base) for b, base in zip(ins, bases)]  # re-derived: now in the graph
    before = [_bits(b) for b in bases]
    outs = _call(op, views, case.kwargs)
    rng = np.random.default_rng(case.seed + 1)
    cot = [torch.tensor(rng.normal(size=tuple(o.shape)), dtype=case.dtype) for o in outs]
    got = torch.autograd.grad(outs, views, cot)
    clones = [_clone(v).requires_grad_() for v in views]
    want = torch.autograd.grad(_call(op, clones, case.kwargs), clones, cot)
    for o, v, g, w, batch in zip(op.operands, views, got, want, case.batches):
        assert g.shape == v.shape, f"{op.name}: gradient of `{o.name}` has shape {tuple(g.shape)}"
        _close(g, w, case.dtype, len(batch), what=f"{op.name}: gradient of `{o.name}`, views vs clones")
    for base, bits, o in zip(bases, before, op.operands):
        assert torch.equal(_bits(base), bits), f"{op.name} backward modified `{o.name}`"


# -------------------------------------------------------------------------------------------
# Hypothesis: random combinations of shapes, layouts, regimes, dtypes and options
# -------------------------------------------------------------------------------------------

#: gradients: float64 (the per-row TOL of 1e-12 needs it) and small batches
GRAD_CASES = {"dtypes": (torch.float64,), "max_dims": 2, "max_size": 3}


@pytest.mark.parametrize("op", TABLE, ids=_ids)
@given(data=st.data())
def test_views_give_the_result_of_contiguous_clones(op, data):
    check_views_match_contiguous_clones(op, data.draw(cases(op), label="case"))


@pytest.mark.parametrize("op", TABLE, ids=_ids)
@given(data=st.data())
def test_matches_the_float64_reference(op, data):
    check_matches_reference(op, data.draw(cases(op), label="case"))


@pytest.mark.parametrize("op", TABLE, ids=_ids)
@given(data=st.data())
def test_output_shape_is_the_broadcast_batch(op, data):
    check_output_shape(op, data.draw(cases(op), label="case"))


@pytest.mark.parametrize("op", TABLE, ids=_ids)
@given(data=st.data())
def test_inputs_are_not_modified(op, data):
    check_inputs_unmodified(op, data.draw(cases(op), label="case"))


@pytest.mark.parametrize("op", OUT_OPS, ids=_ids)
@given(data=st.data())
def test_out_returns_out_with_the_same_values(op, data):
    check_out(op, data.draw(cases(op), label="case"))


@pytest.mark.parametrize("op", GRAD_OPS, ids=_ids)
@given(data=st.data())
def test_gradients_through_views_match_contiguous_clones(op, data):
    check_gradients(op, data.draw(cases(op, **GRAD_CASES), label="case"))


# -------------------------------------------------------------------------------------------
# The sweep: every layout of every operand, by itself, on every run
# -------------------------------------------------------------------------------------------
# Random draws find combinations; they find a given one only with some probability (the bug
# this file was written for, one strided quaternion beside contiguous points, is ~5% of draws).
# So each operand also takes each non-contiguous layout alone, beside contiguous operands, in
# four small batch patterns with every option, and in two batches large enough for the CPU launch
# to be cut across threads: a bug of that class fails here on every run.

#: the batch pattern's shapes: (the operand's, the others')
PATTERNS = {"paired": ((2, 3), (2, 3)), "shared": ((), (2, 3)), "ones": ((1, 1), (2, 3)), "alone": ((), ())}

#: a batch large enough for a CPU launch to be cut across threads (quatbatch._runtime's
#: MIN_ELEMENTS_PER_THREAD is 2^15, two of them at least), and not a multiple of the slices
THREADED = 2**16 + 3
THREADED_PATTERNS = {"threaded": ((THREADED,), (THREADED,)), "threaded_shared": ((), (THREADED,))}
#: the ops the threaded patterns run on (they cost ~0.1 s a case): the point transforms, whose
#: flat kernels are cut into slices or thread offsets by layout, and two ops standing for the
#: elementwise launcher that every other op shares
THREADED_OPS = ("rotate", "rotate_frame", "apply_matrix", "multiply", "rotate_axis_angle", "transform")


def canonical_layouts(kind: str, nd: int, batch_ndim: int, domain: Domain, threaded=False) -> list[Layout]:
    """The layouts of one kind the sweep tries, acting on the element's components where they can
    (none where the kind does not apply to the shape). ``threaded``: the four that give a launch
    its distinct layouts (copied, strided, broadcast, transposed), the batch stepped."""
    if threaded:
        if kind == "stepped":
            return [Layout(kind, (0, 1))] if nd else []
        if kind == "expand":
            return [Layout(kind, (tuple(range(batch_ndim)), False))] if batch_ndim else []
        if kind == "odd":
            return []
    if kind == "column":  # the components 2 apart: one column of a (..., k, 2) tensor
        return [Layout(kind, (nd, 2, 1))]
    if kind == "stepped" and nd:  # x[..., ::2] (a storage offset is the odd layout's)
        return [Layout(kind, (nd - 1, 0))]
    if kind == "expand":  # every batch dimension; one number broadcast over the element
        batch = [Layout(kind, (tuple(range(batch_ndim)), False))] if batch_ndim else []
        element = [Layout(kind, ((), True))] if domain.constant_element and nd > batch_ndim else []
        return batch + element
    if kind == "permuted" and nd > 1:  # stored with every dimension reversed
        return [Layout(kind, (tuple(reversed(range(nd))),))]
    if kind == "odd":
        return [Layout(kind, (tuple(reversed(range(nd))), (2,) * nd, 1))]
    return []


def _sweep(patterns, ops=TABLE, grads=False):
    for op in ops:
        if grads and not op.differentiable:
            continue
        for k, operand in enumerate(op.operands):
            for pattern, (mine, others) in patterns.items():
                if len(op.operands) == 1 and pattern in ("shared", "ones", "threaded_shared"):
                    continue  # nothing to share with: "alone" and "paired" cover it
                for kind in LAYOUTS[1:]:
                    nd = len(mine) + len(operand.trailing)
                    threaded = "threaded" in pattern
                    for layout in canonical_layouts(kind, nd, len(mine), operand.domain, threaded):
                        batches = tuple(mine if i == k else others for i in range(len(op.operands)))
                        name = f"{op.name}-{operand.name}-{layout!r}-{pattern}".replace(" ", "")
                        yield pytest.param(op, k, batches, layout, id=name)


def _option_sets(op: Op, which: str = "all"):
    """The option combinations: "all"; "first": the first option's values (the one that picks a
    kernel form, ``method``) with the others at their first value; "default": only that one."""
    names = list(op.options)
    vary = {"all": len(names), "first": 1, "default": 0}[which]
    values = [op.options[n] if i < vary else op.options[n][:1] for i, n in enumerate(names)]
    return [tuple(zip(names, combo)) for combo in itertools.product(*values)]


def _sweep_cases(op, k, batches, layout, dtype, which="all"):
    layouts_ = tuple(layout if i == k else Layout("contiguous") for i in range(len(op.operands)))
    regimes = tuple(o.domain.regimes[0] for o in op.operands)  # unit quaternions: every option applies
    for options in _option_sets(op, which):
        yield Case(dtype, batches, layouts_, regimes, options, seed=k)


def _run_all(check, op, cases_):
    """Every case, then one failure listing each failing case with the first line of its error."""
    failures = []
    for case in cases_:
        try:
            check(op, case)
        except AssertionError as e:
            lines = str(e).splitlines()
            summary = [ln.strip() for ln in lines if ln.strip().startswith("Greatest absolute")]
            failures.append(f"{case!r}: {lines[0]} {' '.join(summary[:1])}")
    assert not failures, "\n".join(failures)


@pytest.fixture
def threads():
    """Several CPU threads per launch (whatever torch's count is here), so that the threaded
    patterns really cut their launches; torch's count again afterwards."""
    qb.set_num_threads(4)
    yield
    qb.set_num_threads(None)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["f32", "f64"])
@pytest.mark.parametrize(("op", "k", "batches", "layout"), list(_sweep(PATTERNS)))
def test_sweep_views_give_the_result_of_contiguous_clones(op, k, batches, layout, dtype):
    _run_all(check_views_match_contiguous_clones, op, _sweep_cases(op, k, batches, layout, dtype))


@pytest.mark.parametrize(("op", "k", "batches", "layout"), list(_sweep(PATTERNS, grads=True)))
def test_sweep_gradients_through_views_match_contiguous_clones(op, k, batches, layout):
    _run_all(check_gradients, op, _sweep_cases(op, k, batches, layout, torch.float64))


_THREADED_OPS = [op for op in TABLE if op.name in THREADED_OPS]


@pytest.mark.parametrize(("op", "k", "batches", "layout"), list(_sweep(THREADED_PATTERNS, _THREADED_OPS)))
def test_sweep_threaded_views_give_the_result_of_contiguous_clones(op, k, batches, layout, threads):
    """float32 only, each method once (not with assume_unit): the slices of a launch depend on
    neither."""
    _run_all(check_views_match_contiguous_clones, op, _sweep_cases(op, k, batches, layout, torch.float32, "first"))


#: the point transforms and the interpolations (the ops declared with an in-place operand)
THREADED_GRAD_OPS = [op for op in TABLE if op.in_place is not None]


@pytest.mark.parametrize(
    ("op", "k", "batches", "layout"), list(_sweep(THREADED_PATTERNS, THREADED_GRAD_OPS, grads=True))
)
def test_sweep_threaded_gradients_through_views_match_contiguous_clones(op, k, batches, layout, threads):
    """The point transforms' backward kernels, cut into slices like their forward ones (the
    default method: the slicing is the same code for every form)."""
    _run_all(check_gradients, op, _sweep_cases(op, k, batches, layout, torch.float64, "default"))
