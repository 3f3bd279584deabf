"""Clocks and the sampling loop, shared by the CPU and CUDA paths.

A sample runs a case ``inner`` times back to back (enough to last ``min_sample_s``) and divides by
``inner``; with several input sets (CUDA, where one set would sit in L2) consecutive calls cycle through
them. CPU calls are synchronous, so ``time.perf_counter`` around the loop is exact. CUDA calls only
enqueue work, so the loop is bracketed by ``torch.cuda.Event`` records on the current stream (where
quatbatch's Warp launches and torch's ops go) and the end event is waited for: no host timer ever
brackets CUDA work."""

from __future__ import annotations

import gc
import math
import time

import numpy as np
import torch


class CpuClock:
    name = "time.perf_counter"

    def synchronize(self) -> None:
        """Nothing to wait for: CPU calls return when their work is done."""

    def elapsed(self, loop) -> float:
        t0 = time.perf_counter()
        loop()
        return time.perf_counter() - t0


class CudaClock:
    name = "torch.cuda.Event"

    def __init__(self, device: torch.device):
        self.device = device

    def synchronize(self) -> None:
        torch.cuda.synchronize(self.device)

    def elapsed(self, loop) -> float:
        start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
        start.record(torch.cuda.current_stream(self.device))
        loop()
        end.record(torch.cuda.current_stream(self.device))
        end.synchronize()
        return start.elapsed_time(end) / 1e3  # milliseconds


def make_clock(device: torch.device):
    return CudaClock(device) if device.type == "cuda" else CpuClock()


def summarize(per_call, inner: int) -> dict:
    """Per-call seconds of one case at one size: median, min, quartiles, samples, calls per sample."""
    a = np.asarray(per_call, dtype=np.float64)
    p25, med, p75 = (float(x) for x in np.percentile(a, [25, 50, 75]))
    return {"median": med, "min": float(a.min()), "p25": p25, "p75": p75, "samples": a.size, "inner": int(inner)}


def _loop(fns, inner: int, offset: int):
    fn, k = fns[0], len(fns)

    def loop():  # results dropped at once, as a caller's would be; one set: no indexing in the loop
        if k == 1:
            for _ in range(inner):
                fn()
        else:
            for j in range(inner):
                fns[(offset + j) % k]()

    return loop


def warm_up(fns, clock) -> None:
    """Call every input set's callable once (compiles and loads kernels, faults pages in)."""
    for fn in fns:
        fn()
    clock.synchronize()


def calibrate(fns, clock, min_sample_s: float, max_inner: int = 1 << 20) -> tuple[int, float]:
    """(inner, estimated seconds per call): enough calls per sample to last ``min_sample_s``, from
    doubling runs after a warm-up (so a first call's compilation or page faults never set it)."""
    warm_up(fns, clock)
    inner, offset = 1, 0
    while (t := clock.elapsed(_loop(fns, inner, offset))) < min_sample_s and inner < max_inner:
        offset += inner  # aim past the target in one step when the call is far too short, else double
        inner = min(max_inner, max(2 * inner, math.ceil(1.2 * inner * min_sample_s / max(t, 1e-9))))
    per_call = t / inner
    return int(min(max_inner, max(1, math.ceil(min_sample_s / per_call) if per_call > 0 else max_inner))), per_call


def take_samples(fns, clock, inner: int, count: int, offset: int = 0) -> list[float]:
    """``count`` per-call times, each the mean of ``inner`` calls, the garbage collector paused."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        return [clock.elapsed(_loop(fns, inner, offset + s * inner)) / inner for s in range(count)]
    finally:
        if was_enabled:
            gc.enable()


def sample_plan(per_call_s: float, inner: int, repeats: int, budget_s: float, min_samples: int = 3) -> int:
    """Samples that fit the per-case budget: ``repeats``, fewer for slow cases, never below ``min_samples``."""
    if (sample_s := per_call_s * inner) <= 0:
        return repeats
    return int(max(min_samples, min(repeats, int(budget_s / sample_s + 1e-9))))  # not //: 0.5 // 0.1 is 4.0
