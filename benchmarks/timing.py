"""Clocks and the sampling loop, shared by the CPU and CUDA paths.

A *sample* runs a case ``inner`` times back to back and divides the elapsed time by ``inner``;
``inner`` is chosen so one sample lasts at least ``min_sample_s`` (small batches take
microseconds, below a host timer's useful resolution). With several input sets (CUDA, where one
set would sit in the L2 cache) consecutive calls cycle through them, so no call finds its inputs
left in cache by the previous one.

* CPU: every call is synchronous, so ``time.perf_counter`` around the loop is exact.
* CUDA: calls only enqueue work, so a host timer would measure the enqueueing. The loop is
  bracketed by ``torch.cuda.Event(enable_timing=True)`` records on the current stream (where
  quatbatch's Warp launches and torch's ops go), and the end event is synchronised before
  reading. No host timer is ever used around CUDA work.

The statistic reported is the median of the samples (robust to the machine's noise); the
quartiles and the minimum go into the JSON so a reader can judge the spread.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch

Fn = Callable[[], object]


class CpuClock:
    """Wall time of synchronous work."""

    name = "time.perf_counter"

    def synchronize(self) -> None:
        """Nothing to wait for: CPU calls return when their work is done."""

    def elapsed(self, loop: Callable[[], None]) -> float:
        """Seconds ``loop()`` takes."""
        t0 = time.perf_counter()
        loop()
        return time.perf_counter() - t0


class CudaClock:
    """Device time between two events recorded on the current stream around ``loop``."""

    name = "torch.cuda.Event"

    def __init__(self, device: torch.device):
        self.device = device

    def synchronize(self) -> None:
        torch.cuda.synchronize(self.device)

    def elapsed(self, loop: Callable[[], None]) -> float:
        start = torch.cuda.Event(enable_timing=True)
        end = torch.cuda.Event(enable_timing=True)
        stream = torch.cuda.current_stream(self.device)
        start.record(stream)
        loop()
        end.record(stream)
        end.synchronize()
        return start.elapsed_time(end) / 1e3  # elapsed_time is in milliseconds


def make_clock(device: torch.device):
    """The clock that can time work on ``device`` correctly."""
    return CudaClock(device) if device.type == "cuda" else CpuClock()


@dataclass
class Stats:
    """Per-call times of one case at one size, in seconds."""

    median: float
    min: float
    p25: float
    p75: float
    samples: int
    inner: int

    def to_dict(self) -> dict:
        return asdict(self)


def summarize(per_call: Sequence[float], inner: int) -> Stats:
    """Median, minimum and quartiles of per-call sample times."""
    a = np.asarray(per_call, dtype=np.float64)
    p25, med, p75 = np.percentile(a, [25, 50, 75])
    return Stats(float(med), float(a.min()), float(p25), float(p75), int(a.size), int(inner))


def _loop(fns: Sequence[Fn], inner: int, offset: int) -> Callable[[], None]:
    k = len(fns)
    if k == 1:
        (fn,) = fns

        def loop():
            for _ in range(inner):
                fn()

        return loop

    def loop_sets():
        for j in range(inner):
            fns[(offset + j) % k]()

    return loop_sets


def warm_up(fns: Sequence[Fn], clock) -> None:
    """Call every input set's callable once (compiles and loads kernels, faults pages in)."""
    for fn in fns:
        fn()
    clock.synchronize()


def calibrate(fns: Sequence[Fn], clock, min_sample_s: float, max_inner: int = 1 << 20) -> tuple[int, float]:
    """(inner, estimated seconds per call): enough calls per sample to last ``min_sample_s``.

    The estimate comes from doubling runs after a warm-up, so a first call's compilation or page
    faults never set it.
    """
    warm_up(fns, clock)
    inner, offset = 1, 0
    while True:
        t = clock.elapsed(_loop(fns, inner, offset))
        offset += inner
        if t >= min_sample_s or inner >= max_inner:
            break
        # aim past the target in one step when the call is far too short, else double
        inner = min(max_inner, max(2 * inner, math.ceil(1.2 * inner * min_sample_s / max(t, 1e-9))))
    per_call = t / inner
    need = math.ceil(min_sample_s / per_call) if per_call > 0 else max_inner
    return int(min(max_inner, max(1, need))), per_call


def take_samples(fns: Sequence[Fn], clock, inner: int, count: int, offset: int = 0) -> list[float]:
    """``count`` per-call times, each the mean over ``inner`` consecutive calls. The garbage
    collector is paused so a collection never lands inside one sample."""
    out = []
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for s in range(count):
            out.append(clock.elapsed(_loop(fns, inner, offset + s * inner)) / inner)
    finally:
        if was_enabled:
            gc.enable()
    return out


def sample_plan(per_call_s: float, inner: int, repeats: int, budget_s: float, min_samples: int = 3) -> int:
    """How many samples fit the per-case budget: ``repeats``, fewer for slow cases, never fewer
    than ``min_samples`` (a median of fewer says little)."""
    sample_s = per_call_s * inner
    if sample_s <= 0:
        return repeats
    fits = int(budget_s / sample_s + 1e-9)  # not //: 0.5 // 0.1 is 4.0 in floating point
    return int(max(min_samples, min(repeats, fits)))
