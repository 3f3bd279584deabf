"""The measurement: blocks of (suite, dtype, N), each holding every applicable case and (in the sweep) the
copy floor of each traffic pattern among them, timed like the cases and interleaved with them.

Samples are taken in ``Config.rounds`` passes over all blocks, so a burst of load on a shared machine
lands in one pass of many cases, not in all samples of one. Each pass allocates a block's inputs afresh
outside any timed region (one set on the CPU, enough on CUDA to exceed twice the L2, which consecutive
calls cycle through); the first pass calibrates every entry, later ones warm each up once so it meets its
own working set. The document also carries what the report needs to be rendered from it alone: constants,
cases, FLOP counts, targets.
"""

from __future__ import annotations

import gc
import math
import os
import sys
import time

import numpy as np
import torch
from tqdm import tqdm

import quatbatch as qb

from . import accuracy, cases, flops, machine, targets
from .config import Config, sizes_for

SCHEMA_VERSION = 2
_WARM_UP_UNDER_S = 0.1  # calls slower than this skip the per-pass warm-up (their cache state cannot matter)
# calls slower than this (SciPy's and roma's peers at 4e6) are timed once: their ratio to a kernel ten times
# faster needs no median. At 0.25 s the library's forward + backward at 4e6 (0.15-0.3 s) got one sample too
_ONE_SAMPLE_OVER_S = 1.0
MMAP_THRESHOLD_BYTES = 32 << 20  # glibc's largest dynamic mmap threshold


class Clock:
    """Seconds a loop of calls takes. CPU calls are synchronous, so ``time.perf_counter`` around the loop
    is exact. CUDA calls only enqueue work, so there the loop is bracketed by ``torch.cuda.Event`` records
    on the current stream (where quatbatch's Warp launches and torch's ops go) and the end event is waited
    for: no host timer ever brackets CUDA work."""

    def __init__(self, device: torch.device):
        self.device, self.cuda = device, device.type == "cuda"
        self.name = "torch.cuda.Event" if self.cuda else "time.perf_counter"

    def synchronize(self) -> None:
        if self.cuda:
            torch.cuda.synchronize(self.device)

    def elapsed(self, loop) -> float:
        if not self.cuda:
            t0 = time.perf_counter()
            loop()
            return time.perf_counter() - t0
        start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
        start.record(torch.cuda.current_stream(self.device))
        loop()
        end.record(torch.cuda.current_stream(self.device))
        end.synchronize()
        return start.elapsed_time(end) / 1e3  # milliseconds


def summarize(per_call, inner: int) -> dict:
    """Per-call seconds of one case at one size: median, min, quartiles, samples, calls per sample."""
    a = np.asarray(per_call, dtype=np.float64)
    p25, med, p75 = (float(x) for x in np.percentile(a, [25, 50, 75]))
    return {"median": med, "min": float(a.min()), "p25": p25, "p75": p75, "samples": a.size, "inner": int(inner)}


def _time(fns, clock, inner: int, offset: int) -> float:
    """Seconds of ``inner`` calls back to back, cycling through the input sets from ``offset``."""
    fn, k = fns[0], len(fns)

    def loop():  # results dropped at once, as a caller's would be; one set: no indexing in the loop
        if k == 1:
            for _ in range(inner):
                fn()
        else:
            for j in range(inner):
                fns[(offset + j) % k]()

    return clock.elapsed(loop)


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
    while (t := _time(fns, clock, inner, offset)) < min_sample_s and inner < max_inner:
        offset += inner  # aim past the target in one step when the call is far too short, else double
        inner = min(max_inner, max(2 * inner, math.ceil(1.2 * inner * min_sample_s / max(t, 1e-9))))
    per_call = t / inner
    return int(min(max_inner, max(1, math.ceil(min_sample_s / per_call) if per_call > 0 else max_inner))), per_call


def take_samples(fns, clock, inner: int, count: int, offset: int = 0) -> list[float]:
    """``count`` per-call times, each the mean of ``inner`` calls, the garbage collector paused."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        return [_time(fns, clock, inner, offset + s * inner) / inner for s in range(count)]
    finally:
        if was_enabled:
            gc.enable()


def sample_plan(per_call_s: float, inner: int, repeats: int, budget_s: float, min_samples: int = 3) -> int:
    """Samples that fit the per-case budget: ``repeats``, fewer for slow cases, never below ``min_samples``."""
    if (sample_s := per_call_s * inner) <= 0:
        return repeats
    return int(max(min_samples, min(repeats, int(budget_s / sample_s + 1e-9))))  # not //: 0.5 // 0.1 is 4.0


def constants() -> dict:
    """What the report needs from the library and this package, stored in the JSON at measure time."""
    used = {c.traffic for c in cases.CASES if c.traffic}
    return {
        "default_method": qb.DEFAULT_METHOD,
        "methods": list(cases.METHODS),
        "groups": cases.GROUPS,
        "traffic": {k: cases.traffic(k) for k in cases.TRAFFIC if k in used},
        "itemsize": {"float16": 2, "float32": 4, "float64": 8},
        "mmap_threshold_bytes": MMAP_THRESHOLD_BYTES,
    }


class _Entry:
    """A case, or (``case`` None) the copy floor of ``traffic``, with its calibration and samples."""

    def __init__(self, name, case=None, traffic=None):
        self.name, self.case, self.traffic = name, case, traffic
        self.inner, self.per_call, self.count, self.samples, self.failed = 1, 0.0, 0, [], False

    def make(self, sets, device):
        if self.case:
            return [self.case.build(s) for s in sets]
        return [cases.floor_callable(cases.traffic(self.traffic), s.n, s.dtype, device) for s in sets]

    def passes(self, config: Config) -> int:
        """The passes its samples are spread over (one if it takes a single sample or none after the first)."""
        return max(1, min(config.rounds, self.count))


def _blocks(config: Config, selected: list[cases.Case], device: torch.device, l2: int | None) -> list[dict]:
    """The blocks in run order, each with its floors and cases; the small-batch suite runs in the first dtype only."""
    keys = [("sweep", dt, n) for dt in config.dtypes for n in config.sizes]
    blocks = []
    for suite, dt, n in keys + [("latency", config.dtypes[0], n) for n in config.latency_sizes]:
        cs = [c for c in selected if dt in (c.dtypes or [dt])]
        cs = [c for c in cs if (c.latency if suite == "latency" else c.sweep and n in sizes_for(config, c.tier))]
        if not cs:
            continue
        itemsize = torch.finfo(getattr(torch, dt)).bits // 8
        smallest = min((cases.traffic(c.traffic)["working_set"] for c in cs if c.traffic), default=10) * n * itemsize
        floors = dict.fromkeys(c.traffic for c in cs if c.traffic) if suite == "sweep" else {}
        entries = [_Entry(f"floor/{k}", traffic=k) for k in floors] + [_Entry(c.name, c, c.traffic) for c in cs]
        b = {"suite": suite, "dtype": dt, "n": n, "itemsize": itemsize, "sets": cases.sets_needed(device, smallest, l2)}
        blocks.append(b | {"entries": entries, "busy": 0.0, "wall": 0.0, "known": True})
    return blocks


def run(config: Config, progress: bool = True) -> dict:
    """Measure everything ``config`` asks for; return the result document (schema in ``report.py``)."""
    device = torch.device(config.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: torch sees no CUDA device here")
    started, start_snapshot, info = time.perf_counter(), machine.cpu_snapshot(), machine.describe(device)
    l2 = ((info["cuda"] or {}).get("l2_bytes") or 50 << 20) if device.type == "cuda" else None
    caches = [{"level": 2, "size_bytes": l2, "shared_by_cpus": None, "total_bytes": l2}] if l2 else info["caches"]
    clock, selected = Clock(device), cases.select(device.type, config.only)
    blocks = _blocks(config, selected, device, l2)
    total = sum(len(b["entries"]) for b in blocks) * config.rounds + 2
    bar = tqdm(total=total, file=sys.stderr, unit="entry", disable=not progress)
    skipped, floors, results = [], [], []
    try:
        for r in range(config.rounds):
            for b in blocks:
                bar.set_description_str(f"pass {r + 1}/{config.rounds} {b['suite']} {b['dtype']} N={b['n']:.0e}")
                before = machine.cpu_snapshot()
                _pass(config, clock, device, b, r, bar, skipped)
                after = machine.cpu_snapshot()
                load = machine.other_load(before, after)
                b["known"] &= load is not None
                b["busy"] += (load or 0.0) * (after[2] - before[2])
                b["wall"] += after[2] - before[2]
        for b in blocks:
            _rows(b, caches, floors, results)
        dtypes = [getattr(torch, d) for d in config.dtypes]
        bar.set_description_str("accuracy")
        acc_rows = accuracy.accuracy_table(selected, config.accuracy_n, dtypes, device, skipped)
        bar.set_description_str("drift")
        drift = accuracy.drift(config.drift_steps, config.drift_chains, dtypes, device)
    finally:
        qb.set_num_threads(None)
        bar.close()
    info["load_average_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    info["other_cpu_load"] = machine.other_load(start_snapshot, machine.cpu_snapshot())
    doc = {"schema": "quatbatch-benchmark", "schema_version": SCHEMA_VERSION, "device": config.device}
    doc |= {"config": config.to_dict(), "constants": constants(), "machine": info, "clock": clock.name}
    doc |= {"duration_s": time.perf_counter() - started, "floors": floors, "results": results, "skipped": skipped}
    keys = ("name", "label", "group", "tier", "traffic", "note")
    doc |= {"cases": [{k: getattr(c, k) for k in keys} for c in selected], "flops": flops.table()}
    eps = accuracy.extended_eps()
    doc["accuracy"] = {"n": config.accuracy_n, "reference": "numpy.longdouble", "reference_eps": eps, "rows": acc_rows}
    doc["drift"] = drift
    doc["codegen"] = machine.codegen_counts([c.name for c in selected]) if device.type == "cpu" else []
    doc["targets"] = targets.evaluate(results, config.sizes, config.latency_sizes, config.reference_n, device.type)
    return doc | {"endtoend": None}


def _pass(config, clock, device, b, r, bar, skipped) -> None:
    """One pass over a block: fresh inputs, then (first pass) calibration, then this pass's samples.
    Entries with no samples left for this pass are not even built (building can cost a call, and a
    block with none left allocates no inputs): slow calls take all theirs in the first pass."""
    live = [e for e in b["entries"] if not e.failed and (r == 0 or r < e.passes(config))]
    bar.update(len(b["entries"]) - len(live))
    sets = [cases.Inputs(b["n"], getattr(torch, b["dtype"]), device, seed=k) for k in range(b["sets"])] if live else []
    for e in live:
        bar.update(1)
        bar.set_postfix_str(e.name, refresh=False)
        try:
            fns = e.make(sets, device)
            if r == 0:
                e.inner, e.per_call = calibrate(fns, clock, config.min_sample_s)
                e.count = sample_plan(e.per_call, e.inner, config.repeats, config.budget_s)
                if e.per_call >= _ONE_SAMPLE_OVER_S:  # calibration timed one call after the warm-up: the sample
                    e.samples, e.count = [e.per_call], 0
                    continue
            if r > 0 and e.per_call < _WARM_UP_UNDER_S:
                warm_up(fns, clock)
            passes = e.passes(config)
            share = e.count // passes + (r < e.count % passes)  # this pass's share of the samples
            e.samples += take_samples(fns, clock, e.inner, share, offset=r)
        except Exception as exc:  # an optional peer missing or broken: recorded, never hidden
            e.failed = True
            skipped.append({"case": e.name, "suite": b["suite"], "n": b["n"], "dtype": b["dtype"], "reason": repr(exc)})
        finally:
            qb.set_num_threads(None)
        fns = None


def _rows(b, caches, floors: list, results: list) -> None:
    """A block's floor and result rows; each case's efficiency against the floor of its traffic."""
    n, k, load = b["n"], b["sets"], (b["busy"] / b["wall"] if b["known"] and b["wall"] > 0 else None)
    floor_s = {}
    for e in (e for e in b["entries"] if not e.failed and e.samples):
        stats, t = summarize(e.samples, e.inner), e.traffic and cases.traffic(e.traffic)
        moved = cases.bytes_per_point(t, b["itemsize"]) if t else None
        ws = round(t["working_set"] * n * b["itemsize"]) * k if t else None
        row = {"n": n, "dtype": b["dtype"], "time_s": stats, "bytes_per_point": moved, "working_set_bytes": ws}
        row |= {"cache_level": machine.cache_level_of(ws, caches) if t else None, "sets": k, "other_load": load}
        if e.case is None:
            floor_s[e.traffic] = stats["median"]
            gbs = moved * n / stats["median"] / 1e9
            floors.append(row | {"name": e.name, "traffic": e.traffic, "bandwidth_gbs": gbs})
            continue
        f, med = floor_s.get(e.traffic), stats["median"]
        row |= {"suite": b["suite"], "case": e.name, "group": e.case.group, "ns_per_point": med / n * 1e9}
        results.append(row | {"floor_s": f, "efficiency": f / med if f and med > 0 else None})
