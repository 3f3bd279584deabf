"""quatbatch on numpy arrays: the same functions, conventions, broadcasting, ``out=``, errors and
NaN rows as the torch API, on the CPU, without importing torch.

It drives the same Warp kernels, zero-copy on the arrays' memory, so its results equal the torch
API's on the CPU bit for bit. It is not differentiable (numpy has no autograd): use the torch API
for gradients. float16 storage works where the torch API takes it (the point transforms); numpy
has no bfloat16.

    >>> import numpy as np
    >>> import quatbatch.numpy as qbn
    >>> qbn.rotate(np.array([0.0, 0, 0, 1]), np.array([1.0, 2, 3]))  # a half turn about z
    array([-1., -2.,  3.])

Convention: quaternions ``(..., 4)`` scalar first ``(w, x, y, z)``; points ``(..., 3)``; rotation
is active on column vectors.
"""

from __future__ import annotations

import numpy as np

import quatbatch

from . import _algebra, _numpy, _public
from . import _concepts as _concepts  # imported for its effect: every op and template registered
from ._public import batch_shape
from ._rotation import DEFAULT_METHOD as DEFAULT_METHOD
from ._runtime import get_num_threads as get_num_threads
from ._runtime import set_num_threads as set_num_threads

_bound = _public.bind(_numpy.FRONT, "quatbatch.numpy", {"array": "array", "new": "np.array"})

multiply = _bound["multiply"]
conjugate = _bound["conjugate"]
norm_squared = _bound["norm_squared"]
norm = _bound["norm"]
inverse = _bound["inverse"]
normalize = _bound["normalize"]
rotate = _bound["rotate"]
rotate_frame = _bound["rotate_frame"]
apply_matrix = _bound["apply_matrix"]
rotate_axis_angle = _bound["rotate_axis_angle"]
from_axis_angle = _bound["from_axis_angle"]
to_axis_angle = _bound["to_axis_angle"]
to_matrix = _bound["to_matrix"]
from_matrix = _bound["from_matrix"]
from_euler_zxz = _bound["from_euler_zxz"]
to_euler_zxz = _bound["to_euler_zxz"]
wxyz_to_xyzw = _bound["wxyz_to_xyzw"]
xyzw_to_wxyz = _bound["xyzw_to_wxyz"]
transform = _bound["transform"]
transform_inverse = _bound["transform_inverse"]
compose_poses = _bound["compose_poses"]
invert_pose = _bound["invert_pose"]
pose_to_matrix = _bound["pose_to_matrix"]
pose_from_matrix = _bound["pose_from_matrix"]
apply_homogeneous = _bound["apply_homogeneous"]
to_dual_quaternion = _bound["to_dual_quaternion"]
from_dual_quaternion = _bound["from_dual_quaternion"]
dual_quaternion_multiply = _bound["dual_quaternion_multiply"]
dual_quaternion_transform = _bound["dual_quaternion_transform"]
from_warp_transform = _bound["from_warp_transform"]
to_warp_transform = _bound["to_warp_transform"]
slerp = _bound["slerp"]
nlerp = _bound["nlerp"]
interpolate_poses = _bound["interpolate_poses"]
from_rotvec = _bound["from_rotvec"]
to_rotvec = _bound["to_rotvec"]
matrix_from_6d = _bound["matrix_from_6d"]
matrix_to_6d = _bound["matrix_to_6d"]
from_euler = _bound["from_euler"]
to_euler = _bound["to_euler"]
mean = _bound["mean"]
align = _bound["align"]


def random(shape=(), *, dtype=np.float64, rng: np.random.Generator | None = None) -> np.ndarray:
    """Uniformly distributed random unit quaternions (Shoemake's method), as :func:`quatbatch.random`.

    Args:
        shape: batch shape (an int or a tuple of ints); the result is ``shape + (4,)``.
        dtype: ``np.float32`` or ``np.float64``.
        rng: a ``numpy.random.Generator`` for reproducible draws (default: a fresh one).

    Returns:
        ``(*shape, 4)`` array, scalar first ``(w, x, y, z)``.

    Raises:
        TypeError: a shape that is not ints (``True`` included), or another dtype.
        ValueError: a negative size.

    Example:
        >>> q = random((2, 3), rng=np.random.default_rng(0))
        >>> q.shape, bool(np.allclose(norm(q), 1))
        ((2, 3, 4), True)
    """
    shape = batch_shape(shape)
    if np.dtype(dtype) not in (np.float32, np.float64):
        raise TypeError(f"Expected `dtype` to be float32 or float64, got {np.dtype(dtype)}.")
    u = (rng or np.random.default_rng()).random(shape + (3,), dtype=np.dtype(dtype).type)
    return _numpy.run(_algebra.UNIFORM_ROTATION, (u,))


#: the package's list (quatbatch/__init__.py), the same as the torch API's
__all__ = list(quatbatch.__all__)
