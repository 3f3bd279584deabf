"""The Warp kernels the benchmark needs itself (Warp kernels must live in a real file), float32 and float64
by explicit overloads: the kernels a Warp user writes first (on Warp's xyzw unit quaternions and
``wp.transform`` poses), the drift experiment's chains, and the library's ``rotate_rodrigues`` compiled
three other ways for the code-generation table."""

from typing import Any

import warp as wp

from quatbatch.kernels.quaternion import hamilton_product, normalize
from quatbatch.kernels.rotation import rotate_rodrigues
from quatbatch.kernels.types import load_quat, load_vec3, store_vec3

VEC3 = {wp.float32: wp.vec3f, wp.float64: wp.vec3d}
VEC4 = {wp.float32: wp.types.vector(4, wp.float32), wp.float64: wp.types.vector(4, wp.float64)}
QUAT = {wp.float32: wp.quatf, wp.float64: wp.quatd}
MAT33 = {wp.float32: wp.mat33f, wp.float64: wp.mat33d}
TRANSFORM = {wp.float32: wp.transformf, wp.float64: wp.transformd}
#: the Warp type of each input of ``cases.Inputs`` a plain Warp kernel reads
WARP_TYPES = {"q@xyzw": QUAT, "points": VEC3, "warp_poses": TRANSFORM}
BLOCK = 8  # points per thread of the blocked variant
Array, Array2d = wp.array(dtype=Any), wp.array2d(dtype=Any)


@wp.kernel(enable_backward=False)
def warp_quat_rotate(q: Array, v: Array, out: Array):
    i = wp.tid()
    out[i] = wp.quat_rotate(q[i], v[i])


@wp.kernel(enable_backward=False)
def warp_transform_point(xf: Array, v: Array, out: Array):
    i = wp.tid()
    out[i] = wp.transform_point(xf[i], v[i])


@wp.func
def orthonormalize(m: Any):
    """Gram-Schmidt on the rows (the renormalisation graphics engines use): normalise row 0, remove its
    component from row 1 and normalise, row 2 = row 0 x row 1."""
    r0 = wp.normalize(wp.vector(m[0, 0], m[0, 1], m[0, 2]))
    r1 = wp.vector(m[1, 0], m[1, 1], m[1, 2])
    r1 = wp.normalize(r1 - wp.dot(r0, r1) * r0)
    r2 = wp.cross(r0, r1)
    return wp.matrix(r0[0], r0[1], r0[2], r1[0], r1[1], r1[2], r2[0], r2[1], r2[2], shape=(3, 3))


@wp.kernel(enable_backward=False)
def drift_chains(q_step: Array, r_step: Array, q_out: Array2d, r_out: Array2d, steps_between: Array, renormalize: int):
    """One chain per thread, by quaternion and by matrix: out[chain, k] = step^(checkpoint k), by repeated
    left products (q <- dq q, R <- dR R)."""
    c = wp.tid()
    dq, dr = q_step[c], r_step[c]
    one, zero = type(dq[0])(1.0), type(dq[0])(0.0)
    q = wp.vector(one, zero, zero, zero)  # the identities, in the step's scalar type
    r = wp.matrix(one, zero, zero, zero, one, zero, zero, zero, one, shape=(3, 3))
    for k in range(steps_between.shape[0]):
        for _s in range(steps_between[k]):
            q = hamilton_product(dq, q)
            r = dr @ r
            if renormalize != 0:
                q = normalize(q)
                r = orthonormalize(r)
        q_out[c, k] = q
        r_out[c, k] = r


# the code-generation variants, each in its own module so that it has its own object file to inspect
@wp.kernel(enable_backward=False, module="unique")
def rodrigues_vec_typed(q: Array, v: Array, out: Array):
    """One point per thread on vec4 / vec3 arrays: the first kernel a Warp user writes."""
    i = wp.tid()
    out[i] = rotate_rodrigues(q[i], v[i])


@wp.kernel(enable_backward=False, module="unique")
def rodrigues_start_offset(q: Array, v: Array, out: Array, start: int):
    """The library's flat kernel with its index offset at run time (``start + wp.tid()``), as CPU
    threads would use it without slicing: this is what stops LLVM's loop vectoriser."""
    p = start + wp.tid()
    store_vec3(out, 3 * p, rotate_rodrigues(load_quat(q, 4 * p), load_vec3(v, 3 * p)))


@wp.kernel(enable_backward=False, module="unique")
def rodrigues_blocked(q: Array, v: Array, out: Array):
    """BLOCK consecutive points per thread over flat arrays, unrolled with wp.static (for SLP)."""
    t = wp.tid()
    for j in range(wp.static(BLOCK)):
        p = t * wp.static(BLOCK) + j
        store_vec3(out, 3 * p, rotate_rodrigues(load_quat(q, 4 * p), load_vec3(v, 3 * p)))


for _s in (wp.float32, wp.float64):
    _flat, _v3, _v4 = wp.array(dtype=_s), wp.array(dtype=VEC3[_s]), wp.array(dtype=VEC4[_s])
    wp.overload(warp_quat_rotate, [wp.array(dtype=QUAT[_s]), _v3, _v3])
    wp.overload(warp_transform_point, [wp.array(dtype=TRANSFORM[_s]), _v3, _v3])
    _chains = [wp.array2d(dtype=VEC4[_s]), wp.array2d(dtype=MAT33[_s])]
    wp.overload(drift_chains, [_v4, wp.array(dtype=MAT33[_s]), *_chains, wp.array(dtype=int), int])
    wp.overload(rodrigues_vec_typed, [_v4, _v3, _v3])
    wp.overload(rodrigues_start_offset, [_flat, _flat, _flat, int])
    wp.overload(rodrigues_blocked, [_flat, _flat, _flat])
