"""quatbatch: batched quaternion rotation on Warp kernels, differentiable, for CPU and CUDA.

Convention: a quaternion is a ``(..., 4)`` float tensor, scalar first ``(w, x, y, z)``
(Hamilton's product, ``i^2 = j^2 = k^2 = ijk = -1``); points are ``(..., 3)``; rotation is active
on column vectors, ``rotate(q, v) == to_matrix(q) @ v``; ``multiply(p, q)`` rotates by ``q`` then
by ``p``. Any nonzero ``q`` stands for the rotation of ``q/|q|``.
"""

from ._algebra import conjugate as conjugate
from ._algebra import inverse as inverse
from ._algebra import multiply as multiply
from ._algebra import norm as norm
from ._algebra import norm_squared as norm_squared
from ._algebra import normalize as normalize
from ._conversion import from_axis_angle as from_axis_angle
from ._conversion import from_euler_zxz as from_euler_zxz
from ._conversion import from_matrix as from_matrix
from ._conversion import to_axis_angle as to_axis_angle
from ._conversion import to_euler_zxz as to_euler_zxz
from ._conversion import to_matrix as to_matrix
from ._conversion import wxyz_to_xyzw as wxyz_to_xyzw
from ._conversion import xyzw_to_wxyz as xyzw_to_wxyz
from ._random import random as random
from ._rotation import DEFAULT_METHOD as DEFAULT_METHOD
from ._rotation import apply_matrix as apply_matrix
from ._rotation import rotate as rotate
from ._rotation import rotate_axis_angle as rotate_axis_angle
from ._rotation import rotate_frame as rotate_frame
from ._runtime import get_num_threads as get_num_threads
from ._runtime import set_num_threads as set_num_threads

__version__ = "0.1.0"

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
