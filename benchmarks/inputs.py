"""The prepared inputs of one size: allocated once, then timed many times.

Everything a case needs besides the quaternions and points (Warp's xyzw order, the matrices of
the matrix form, axis-angle pairs, numpy copies for SciPy, leaves that require gradients) is
derived here on first use and kept, so building a case's callable does all conversions outside
the timed region. Values are reproducible: set ``k`` of a size draws from seed ``k``.
"""

from __future__ import annotations

from functools import cached_property

import torch

import quatbatch as qb


class Inputs:
    """One input set: ``n`` points and ``n`` unit quaternions (scalar first), plus derived forms.

    Args:
        n: number of points.
        dtype: ``torch.float32`` or ``torch.float64``.
        device: where the tensors live.
        seed: the set's seed (different sets hold different values).
    """

    def __init__(self, n: int, dtype: torch.dtype, device: torch.device, seed: int = 0):
        self.n, self.dtype, self.device, self.seed = n, dtype, torch.device(device), seed
        g = torch.Generator().manual_seed(seed)
        # drawn on the CPU from a CPU generator (the same values on every device), then moved
        self.q = qb.random(n, dtype=dtype, generator=g).to(self.device)
        self.points = torch.randn(n, 3, dtype=dtype, generator=g).to(self.device)
        self.grad_out = torch.randn(n, 3, dtype=dtype, generator=g).to(self.device)
        self.q_shared = qb.random((), dtype=dtype, generator=g).to(self.device)  # shape (4,)
        self._g = g

    # --- the library's other operands ------------------------------------------------------

    @cached_property
    def matrices(self) -> torch.Tensor:
        """``(n, 3, 3)`` rotation matrices of ``q`` (the matrix form with R built beforehand)."""
        return qb.to_matrix(self.q)

    @cached_property
    def matrix_shared(self) -> torch.Tensor:
        """``(3, 3)`` matrix of the shared quaternion."""
        return qb.to_matrix(self.q_shared)

    @cached_property
    def axis_angle(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(n, 3)`` unit axes and ``(n,)`` angles of ``q``."""
        return qb.to_axis_angle(self.q)

    @cached_property
    def q_leaf(self) -> torch.Tensor:
        """A copy of ``q`` that requires gradients (for forward + backward)."""
        return self.q.clone().requires_grad_(True)

    @cached_property
    def points_leaf(self) -> torch.Tensor:
        """A copy of ``points`` that requires gradients."""
        return self.points.clone().requires_grad_(True)

    @cached_property
    def q_other(self) -> torch.Tensor:
        """A second set of unit quaternions (the left factor of compositions)."""
        return qb.random(self.n, dtype=self.dtype, generator=self._g).to(self.device)

    @cached_property
    def matrices_other(self) -> torch.Tensor:
        """The matrices of ``q_other``."""
        return qb.to_matrix(self.q_other)

    # --- peers' conventions ----------------------------------------------------------------

    @cached_property
    def q_xyzw(self) -> torch.Tensor:
        """``q`` in (x, y, z, w) order, contiguous (roma, Warp and SciPy's default order)."""
        return qb.wxyz_to_xyzw(self.q).contiguous()

    @cached_property
    def numpy_points(self):
        """``points`` as a numpy array (CPU only), for SciPy."""
        return self.points.cpu().numpy()

    @cached_property
    def scipy_rotation(self):
        """SciPy's ``Rotation`` of ``q`` (built once; SciPy stores float64)."""
        from scipy.spatial.transform import Rotation

        return Rotation.from_quat(self.q.cpu().numpy(), scalar_first=True)


def input_sets(n: int, dtype: torch.dtype, device: torch.device, count: int) -> list[Inputs]:
    """``count`` independent input sets of ``n`` points (seeds 0 .. count - 1)."""
    return [Inputs(n, dtype, device, seed=k) for k in range(count)]


def sets_needed(device: torch.device, working_set_bytes: int, cache_bytes: int | None, max_sets: int = 256) -> int:
    """How many input sets a CUDA timing loop cycles through so no call finds its inputs in L2:
    enough that the sets together span twice the cache. On the CPU one set, timed in place, with
    its cache residency stated in the report (the inputs are allocated once per size)."""
    if device.type != "cuda" or not cache_bytes or working_set_bytes <= 0:
        return 1
    return int(min(max_sets, max(1, -(-2 * cache_bytes // working_set_bytes))))
