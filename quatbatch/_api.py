"""The public torch API: the public functions of every concept module bound to the torch front.

Convention (here and in every Args line): quaternions are ``(..., 4)`` float tensors, scalar
first ``(w, x, y, z)``; points ``(..., 3)``; rotation is active on column vectors.
"""

from __future__ import annotations

import quatbatch

from . import _concepts as _concepts  # imported for its effect: every op and template registered
from . import _public, _torch
from ._random import random as random
from ._rotation import DEFAULT_METHOD as DEFAULT_METHOD
from ._runtime import get_num_threads as get_num_threads
from ._runtime import set_num_threads as set_num_threads

_bound = _public.bind(_torch.FRONT, "quatbatch", {"array": "tensor", "new": "torch.tensor"})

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

# every custom op exists before anything traces a call (torch.compile must not meet a
# registration mid-trace)
_torch.register_all()

#: the package's list (quatbatch/__init__.py), the same for the numpy front
__all__ = list(quatbatch.__all__)
