"""The memory floor: how long a plain copy of the same bytes takes, over the same working set.

Rotation is memory-bound at scale (DESIGN.md, "Measuring speed"), so each case is compared with
the time a plain torch copy (torch's default threads) needs to move the bytes the case must move.
A case declares its traffic per point as passes of (scalars read, scalars written): the forward
rotation with one quaternion per point reads the quaternion (4) and the point (3) and writes the
rotated point (3), 40 bytes in float32. The copy that stands for a pass reads and writes half of
the pass's bytes each, ``(read + write) / 2`` scalars per point, so it moves the same bytes and
touches the same working set (source plus destination = read plus written). A case with several
passes (forward then backward) gets one copy per pass, timed together.

Efficiency is floor time / case time: 1.0 means the case runs at copy speed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class Traffic:
    """The scalars per point a case must move.

    Attributes:
        passes: one ``(read, written)`` pair of scalar counts per point for each pass over memory.
        working_set: distinct scalars per point the case touches (inputs, outputs, gradients).
    """

    passes: tuple[tuple[float, float], ...]
    working_set: float

    def bytes_per_point(self, itemsize: int) -> int:
        """Bytes moved per point over all passes (read plus written)."""
        return round(sum(r + w for r, w in self.passes) * itemsize)

    def working_set_bytes(self, n: int, itemsize: int) -> int:
        """Bytes of memory the case touches for ``n`` points."""
        return round(self.working_set * n * itemsize)

    def copy_elements(self, n: int) -> tuple[int, ...]:
        """Elements each pass's copy moves one way (half the pass's scalars, rounded once over the
        whole batch so an odd count per point stays exact to one element)."""
        return tuple(max(1, round(n * (r + w) / 2)) for r, w in self.passes)


#: one quaternion per point, forward: q (4) + point (3) read, rotated point (3) written
FORWARD = Traffic(((7, 3),), 10)
#: rotate_axis_angle: axis (3) + angle (1) + point (3) read, rotated point (3) written
AXIS_ANGLE = Traffic(((7, 3),), 10)
#: one quaternion per point in half-precision storage, counted in the float32 scalars of a
#: float32 block (half cases run there only): half the bytes of FORWARD
HALF_FORWARD = Traffic(((3.5, 1.5),), 5)
#: one quaternion shared by all points: the points (3) read, the rotated points (3) written
SHARED = Traffic(((3, 3),), 6)
#: the matrix form with R built beforehand: R (9) + point (3) read, rotated point (3) written
MATRIX = Traffic(((12, 3),), 15)
#: forward, then backward: the backward reads q (4), v (3) and the output's gradient (3) and
#: writes the gradients of q (4) and v (3)
FORWARD_BACKWARD = Traffic(((7, 3), (10, 7)), 20)
#: composing rotations: two quaternions read, one written
COMPOSE_QUATERNION = Traffic(((8, 4),), 12)
#: composing rotations: two 3x3 matrices read, one written
COMPOSE_MATRIX = Traffic(((18, 9),), 27)


def floor_buffers(traffic: Traffic, n: int, dtype: torch.dtype, device) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Source and destination of each pass's copy, allocated (and first touched) here, outside any
    timed region, so the copy measures bandwidth and not page faults."""
    pairs = []
    for m in traffic.copy_elements(n):
        src = torch.rand(m, dtype=dtype, device=device)
        dst = torch.zeros(m, dtype=dtype, device=device)
        pairs.append((src, dst))
    return pairs


def floor_callable(pairs: list[tuple[torch.Tensor, torch.Tensor]]) -> Callable[[], torch.Tensor]:
    """The floor's timed body: one ``dst.copy_(src)`` per pass (torch's default threads)."""
    if len(pairs) == 1:
        ((src, dst),) = pairs
        return lambda: dst.copy_(src)

    def copy_all():
        for src, dst in pairs:
            dst.copy_(src)
        return dst

    return copy_all


def efficiency(floor_s: float | None, time_s: float | None) -> float | None:
    """floor / time, or None when either is missing or not positive."""
    if not floor_s or not time_s or floor_s <= 0 or time_s <= 0:
        return None
    return floor_s / time_s
