"""The public torch API: the public functions of every concept module bound to the torch front.

Convention (here and in every Args line): quaternions are ``(..., 4)`` float tensors, scalar
first ``(w, x, y, z)``; points ``(..., 3)``; rotation is active on column vectors.
"""

from __future__ import annotations

from . import _algebra, _averaging, _conversion, _euler, _interpolation, _public, _rotation, _torch
from ._random import random
from ._rotation import DEFAULT_METHOD
from ._runtime import get_num_threads, set_num_threads

_concepts = (
    _algebra,
    _rotation,
    _conversion,
    _euler,
    _interpolation,
    _averaging,
)  # each registers its templates on import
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

__all__ = [
    "DEFAULT_METHOD",
    "align",
    "apply_matrix",
    "conjugate",
    "from_axis_angle",
    "from_euler",
    "from_euler_zxz",
    "from_matrix",
    "from_rotvec",
    "get_num_threads",
    "interpolate_poses",
    "inverse",
    "matrix_from_6d",
    "matrix_to_6d",
    "mean",
    "multiply",
    "nlerp",
    "norm",
    "norm_squared",
    "normalize",
    "random",
    "rotate",
    "rotate_axis_angle",
    "rotate_frame",
    "set_num_threads",
    "slerp",
    "to_axis_angle",
    "to_euler",
    "to_euler_zxz",
    "to_matrix",
    "to_rotvec",
    "wxyz_to_xyzw",
    "xyzw_to_wxyz",
]
