"""quatbatch: batched quaternion rotation on Warp kernels, differentiable, for CPU and CUDA.

Convention: a quaternion is a ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``
(Hamilton's product, ``i^2 = j^2 = k^2 = ijk = -1``); points are ``(..., 3)``; rotation is active
on column vectors, ``rotate(q, v) == to_matrix(q) @ v``; ``multiply(p, q)`` rotates by ``q`` then
by ``p``. Any nonzero ``q`` stands for the rotation of ``q/||q||``.

The torch API below loads on first use, so that ``import quatbatch.numpy`` (the same functions
on numpy arrays) never imports torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_METHOD",
    "align",
    "apply_homogeneous",
    "apply_matrix",
    "compose_poses",
    "conjugate",
    "dual_quaternion_multiply",
    "dual_quaternion_transform",
    "from_axis_angle",
    "from_dual_quaternion",
    "from_euler",
    "from_euler_zxz",
    "from_matrix",
    "from_rotvec",
    "from_warp_transform",
    "get_num_threads",
    "interpolate_poses",
    "inverse",
    "invert_pose",
    "matrix_from_6d",
    "matrix_to_6d",
    "mean",
    "multiply",
    "nlerp",
    "norm",
    "norm_squared",
    "normalize",
    "pose_from_matrix",
    "pose_to_matrix",
    "random",
    "rotate",
    "rotate_axis_angle",
    "rotate_frame",
    "set_num_threads",
    "slerp",
    "to_axis_angle",
    "to_dual_quaternion",
    "to_euler",
    "to_euler_zxz",
    "to_matrix",
    "to_rotvec",
    "to_warp_transform",
    "transform",
    "transform_inverse",
    "wxyz_to_xyzw",
    "xyzw_to_wxyz",
]

if TYPE_CHECKING:  # what the names are, for type checkers (at run time they load lazily)
    from ._api import *  # noqa: F403


def __getattr__(name: str) -> Any:
    # the torch API, imported (with torch) on the first access of any of its names
    if name in __all__:
        api = importlib.import_module("quatbatch._api")
        for n in __all__:
            globals()[n] = getattr(api, n)
        return globals()[name]
    raise AttributeError(f"module 'quatbatch' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
