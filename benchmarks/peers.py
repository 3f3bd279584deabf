"""The work done the way a user would do it without quatbatch.

Two of these are **re-implementations**, written here in plain torch after the libraries' public
code so the benchmark does not need them installed (pytorch3d needs a matching compiled build;
Isaac Lab needs Isaac Sim):

* ``pytorch3d_quaternion_apply``: pytorch3d's ``quaternion_apply`` (``pytorch3d.transforms``):
  the sandwich as two raw Hamilton products of stacked components, scalar first, with
  ``quaternion_invert`` (the conjugate times ``[1, -1, -1, -1]``; unit quaternions assumed).
* ``isaaclab_quat_apply``: Isaac Lab's ``quat_apply`` (``isaaclab.utils.math``):
  ``t = 2 u x v; v + w t + u x t``, scalar first (Isaac Lab's order until its xyzw switch).
  Isaac Lab wraps it in ``torch.jit.script``, which does not fuse on the CPU; it is plain here.

The others call the real libraries: roma's ``quat_action`` (xyzw, ``is_normalized=True``, its
cheapest path), SciPy's ``Rotation.apply`` (numpy, float64 inside), ``torch.einsum`` with the
per-point matrices, ``points @ R.T`` for one shared matrix, and a plain Warp kernel calling the
built-in ``wp.quat_rotate`` once per point (``warp_kernels.py``).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
import warp as wp

from . import warp_kernels

# ------------------------------------------------------------------------------------------
# Re-implementations (plain torch)
# ------------------------------------------------------------------------------------------


def _pytorch3d_raw_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    aw, ax, ay, az = torch.unbind(a, -1)
    bw, bx, by, bz = torch.unbind(b, -1)
    ow = aw * bw - ax * bx - ay * by - az * bz
    ox = aw * bx + ax * bw + ay * bz - az * by
    oy = aw * by - ax * bz + ay * bw + az * bx
    oz = aw * bz + ax * by - ay * bx + az * bw
    return torch.stack((ow, ox, oy, oz), -1)


def pytorch3d_quaternion_apply(quaternion: torch.Tensor, point: torch.Tensor) -> torch.Tensor:
    """Re-implementation of pytorch3d's ``quaternion_apply``: ``q (0, v) q*``, scalar first."""
    real = point.new_zeros(point.shape[:-1] + (1,))
    point_q = torch.cat((real, point), -1)
    inverse = quaternion * quaternion.new_tensor([1, -1, -1, -1])
    return _pytorch3d_raw_multiply(_pytorch3d_raw_multiply(quaternion, point_q), inverse)[..., 1:]


def isaaclab_quat_apply(quat: torch.Tensor, vec: torch.Tensor) -> torch.Tensor:
    """Re-implementation of Isaac Lab's ``quat_apply``: ``t = 2 u x v; v + w t + u x t``."""
    shape = vec.shape
    quat = quat.reshape(-1, 4)
    vec = vec.reshape(-1, 3)
    xyz = quat[:, 1:]
    t = xyz.cross(vec, dim=-1) * 2
    return (vec + quat[:, 0:1] * t + xyz.cross(t, dim=-1)).view(shape)


# ------------------------------------------------------------------------------------------
# Library calls
# ------------------------------------------------------------------------------------------


def roma_quat_action(q_xyzw: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """roma's sandwich, xyzw, unit quaternions assumed (its cheapest path)."""
    import roma

    return roma.quat_action(q_xyzw, points, is_normalized=True)


def einsum_matrix(matrices: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """``R_i v_i`` with the matrices built beforehand, as torch users write it."""
    return torch.einsum("nij,nj->ni", matrices, points)


def matmul_shared(points: torch.Tensor, matrix: torch.Tensor) -> torch.Tensor:
    """One matrix for all points: ``points @ R.T`` (a single BLAS call)."""
    return points @ matrix.T


def warp_builtin(q_xyzw: torch.Tensor, points: torch.Tensor) -> Callable[[], torch.Tensor]:
    """A callable running Warp's ``wp.quat_rotate`` once per point on ``(q_xyzw, points)``.

    The inputs are wrapped as Warp arrays once, here; each call allocates its output with torch
    (as quatbatch does) and launches one kernel, on torch's current stream on CUDA. A CPU launch
    is a single serial loop (Warp's CPU backend runs one thread).
    """
    scalar = wp.float64 if points.dtype == torch.float64 else wp.float32
    wp.init()
    device = wp.device_from_torch(points.device)
    stream = wp.stream_from_torch(torch.cuda.current_stream(points.device)) if points.is_cuda else None
    qa = wp.from_torch(q_xyzw, dtype=warp_kernels.QUAT[scalar], requires_grad=False)
    va = wp.from_torch(points, dtype=warp_kernels.VEC3[scalar], requires_grad=False)
    vec3 = warp_kernels.VEC3[scalar]
    n = points.shape[0]

    def call():
        out = torch.empty_like(points)
        oa = wp.from_torch(out, dtype=vec3, requires_grad=False)
        wp.launch(
            warp_kernels.warp_quat_rotate,
            dim=n,
            inputs=[qa, va, oa],
            device=device,
            stream=stream,
            record_tape=False,
        )
        return out

    return call
