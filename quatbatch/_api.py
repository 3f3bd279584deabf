"""The public torch API: the public functions of every concept module bound to the torch front.

Convention (here and in every Args line): quaternions are ``(..., 4)`` float tensors, scalar
first ``(w, x, y, z)``; points ``(..., 3)``; rotation is active on column vectors.
"""

from __future__ import annotations

from . import _algebra, _conversion, _public, _rotation, _torch
from ._random import random
from ._rotation import DEFAULT_METHOD
from ._runtime import get_num_threads, set_num_threads

_concepts = (_algebra, _rotation, _conversion)  # each registers its templates on import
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

# every custom op exists before anything traces a call (torch.compile must not meet a
# registration mid-trace)
_torch.register_all()

__all__ = [
    "DEFAULT_METHOD",
    "apply_matrix",
    "conjugate",
    "from_axis_angle",
    "from_euler_zxz",
    "from_matrix",
    "get_num_threads",
    "inverse",
    "multiply",
    "norm",
    "norm_squared",
    "normalize",
    "random",
    "rotate",
    "rotate_axis_angle",
    "rotate_frame",
    "set_num_threads",
    "to_axis_angle",
    "to_euler_zxz",
    "to_matrix",
    "wxyz_to_xyzw",
    "xyzw_to_wxyz",
]
