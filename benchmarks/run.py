"""The orchestration: plan the measurements, take them, and assemble the result document.

The work is a list of *blocks*, one per (suite, dtype, N), each holding *entries*: every
applicable case, and the floor of each traffic pattern among them (floors are entries like the
cases, so a case and its floor see the same conditions). The samples are taken in
``Config.rounds`` passes over **all** blocks: a burst of load on a shared machine (a test suite
starting beside the run) then lands in one pass of many cases instead of all samples of one, and
the medians shrug it off. In each pass a block allocates its inputs afresh (one set on the CPU,
enough sets to exceed the L2 cache on CUDA), outside any timed region; in the first pass each
entry is calibrated (warm-up, calls per sample, how many samples fit its budget), and in every
pass each entry gets one warm-up call before its samples, so it meets its own working set rather
than the previous entry's.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field

import torch

import quatbatch as qb

from . import accuracy, cases, codegen, flops, machine, targets, timing
from . import floor as floor_mod
from .config import Config, sizes_for
from .inputs import input_sets, sets_needed

SCHEMA_VERSION = 1

#: calls slower than this skip the per-pass warm-up (their cache state cannot matter)
_WARM_UP_UNDER_S = 0.1


@dataclass
class _Entry:
    """One thing timed at one size: a case, or the floor of one traffic pattern."""

    name: str
    make: object  # (input sets) -> list of callables, one per input set
    case: cases.Case | None = None
    traffic: floor_mod.Traffic | None = None
    inner: int = 1
    per_call: float = 0.0
    count: int = 0
    samples: list[float] = field(default_factory=list)
    failed: bool = False


@dataclass
class _Block:
    suite: str
    dtype_name: str
    n: int
    cases: list
    sets: int = 1
    entries: list[_Entry] = field(default_factory=list)
    other_cpu_s: float = 0.0  # CPU seconds other processes used while this block was measured
    wall_s: float = 0.0
    load_known: bool = True

    @property
    def other_load(self) -> float | None:
        return self.other_cpu_s / self.wall_s if self.load_known and self.wall_s > 0 else None

    @property
    def dtype(self) -> torch.dtype:
        return getattr(torch, self.dtype_name)

    @property
    def itemsize(self) -> int:
        return torch.finfo(self.dtype).bits // 8


def _floor_name(t: floor_mod.Traffic) -> str:
    return "floor/" + "+".join(f"{r}r{w}w" for r, w in t.passes)


def _split(count: int, rounds: int) -> list[int]:
    rounds = max(1, min(rounds, count))
    base, extra = divmod(count, rounds)
    return [base + (1 if i < extra else 0) for i in range(rounds)]


def _caches(info: dict, device: torch.device) -> list[dict]:
    if device.type == "cuda":
        l2 = (info.get("cuda") or {}).get("l2_bytes") or 50 * (1 << 20)
        return [{"level": 2, "size_bytes": l2, "shared_by_cpus": None, "total_bytes": l2}]
    return info["caches"]


def plan(config: Config, selected: list[cases.Case]) -> list[tuple[str, str, int, list[cases.Case]]]:
    """(suite, dtype, N, cases) blocks in the order they run. The small-batch suite runs in the
    first dtype only (at 64 points the dtype changes nothing but the noise)."""
    blocks = []
    for dtype in config.dtypes:
        for n in config.sizes:
            cs = [
                c
                for c in selected
                if c.sweep and n in sizes_for(config, c.tier, "sweep") and (c.dtypes is None or dtype in c.dtypes)
            ]
            if cs:
                blocks.append(("sweep", dtype, n, cs))
    for n in config.latency_sizes:
        cs = [c for c in selected if c.latency and (c.dtypes is None or config.dtypes[0] in c.dtypes)]
        if cs:
            blocks.append(("latency", config.dtypes[0], n, cs))
    return blocks


def _entries(block: _Block, device: torch.device) -> list[_Entry]:
    n, dtype = block.n, block.dtype
    entries = []
    if block.suite == "sweep":
        seen = []
        for c in block.cases:
            if c.traffic is not None and c.traffic not in seen:
                seen.append(c.traffic)
        for t in seen:
            entries.append(
                _Entry(
                    _floor_name(t),
                    lambda sets, t=t: [
                        floor_mod.floor_callable(floor_mod.floor_buffers(t, n, dtype, device)) for _ in sets
                    ],
                    traffic=t,
                )
            )
    for c in block.cases:
        entries.append(_Entry(c.name, lambda sets, c=c: [c.build(s) for s in sets], case=c, traffic=c.traffic))
    return entries


def _pass(config, clock, device, block: _Block, r: int, bar, skipped) -> None:
    """One pass over a block: fresh inputs, then (first pass) calibration, then this pass's samples."""
    sets = input_sets(block.n, block.dtype, device, block.sets)
    if r == 0:
        block.entries = _entries(block, device)
    for e in block.entries:
        if e.failed:
            bar.update(1)
            continue
        bar.set_postfix_str(e.name, refresh=False)
        fns = None
        try:
            fns = e.make(sets)
            if r == 0:
                e.inner, e.per_call = timing.calibrate(fns, clock, config.min_sample_s)
                e.count = timing.sample_plan(e.per_call, e.inner, config.repeats, config.budget_s)
            per_round = _split(e.count, config.rounds)
            if r < len(per_round):
                if r > 0 and e.per_call < _WARM_UP_UNDER_S:
                    timing.warm_up(fns, clock)
                e.samples += timing.take_samples(fns, clock, e.inner, per_round[r], offset=r)
        except Exception as exc:  # an optional peer missing or broken: recorded, never hidden
            e.failed = True
            skipped.append(
                {"case": e.name, "suite": block.suite, "n": block.n, "dtype": block.dtype_name, "reason": repr(exc)}
            )
        finally:
            qb.set_num_threads(None)
        del fns
        bar.update(1)
    del sets


def _rows(block: _Block, caches):
    live = [e for e in block.entries if not e.failed and e.samples]
    suite, dtype_name, n, itemsize, k = block.suite, block.dtype_name, block.n, block.itemsize, block.sets
    floors = {}
    floor_rows = []
    for e in live:
        if e.case is None:
            stats = timing.summarize(e.samples, e.inner)
            moved = e.traffic.bytes_per_point(itemsize) * n
            ws = e.traffic.working_set_bytes(n, itemsize) * k
            floors[e.traffic] = stats.median
            floor_rows.append(
                {
                    "n": n,
                    "dtype": dtype_name,
                    "name": e.name,
                    "passes": [list(p) for p in e.traffic.passes],
                    "bytes_per_point": e.traffic.bytes_per_point(itemsize),
                    "working_set_bytes": ws,
                    "cache_level": machine.cache_level_of(ws, caches),
                    "sets": k,
                    "time_s": stats.to_dict(),
                    "bandwidth_gbs": moved / stats.median / 1e9,
                    "other_load": block.other_load,
                }
            )
    rows = []
    for e in live:
        if e.case is None:
            continue
        stats = timing.summarize(e.samples, e.inner)
        t = e.traffic
        floor_s = floors.get(t) if t is not None else None
        ws = t.working_set_bytes(n, itemsize) * k if t is not None else None
        rows.append(
            {
                "suite": suite,
                "case": e.case.name,
                "group": e.case.group,
                "label": e.case.label,
                "n": n,
                "dtype": dtype_name,
                "time_s": stats.to_dict(),
                "ns_per_point": stats.median / n * 1e9,
                "bytes_per_point": t.bytes_per_point(itemsize) if t is not None else None,
                "working_set_bytes": ws,
                "cache_level": machine.cache_level_of(ws, caches) if ws is not None else None,
                "sets": k,
                "floor_s": floor_s,
                "efficiency": floor_mod.efficiency(floor_s, stats.median),
                "other_load": block.other_load,
            }
        )
    return rows, floor_rows


class _NoBar:
    def update(self, *_):
        pass

    def set_postfix_str(self, *_, **__):
        pass

    def set_description_str(self, *_, **__):
        pass

    def close(self):
        pass


def _bar(total: int, progress: bool):
    if not progress:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, file=sys.stderr, unit="block", dynamic_ncols=True, mininterval=0.5)


def run(config: Config, progress: bool = True) -> dict:
    """Measure everything ``config`` asks for; return the result document (``report.SCHEMA``)."""
    device = torch.device(config.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: torch sees no CUDA device here")
    started = time.perf_counter()
    start_snapshot = machine.cpu_snapshot()
    info = machine.describe(device)
    caches = _caches(info, device)
    clock = timing.make_clock(device)
    selected = cases.select(device.type, config.only)
    blocks = plan(config, selected)
    n_entries = sum(
        len(cs) + (len({c.traffic for c in cs if c.traffic}) if s == "sweep" else 0) for s, _, _, cs in blocks
    )
    bar = _bar(n_entries * config.rounds + 2, progress)

    l2 = caches[0]["total_bytes"] if device.type == "cuda" else None
    work = []
    for suite, dtype_name, n, cs in blocks:
        b = _Block(suite, dtype_name, n, cs)
        smallest = min((c.traffic.working_set for c in cs if c.traffic), default=10) * n * b.itemsize
        b.sets = sets_needed(device, smallest, l2)
        work.append(b)

    results, floor_rows, skipped = [], [], []
    try:
        for r in range(config.rounds):
            for b in work:
                bar.set_description_str(f"pass {r + 1}/{config.rounds} {b.suite} {b.dtype_name} N={b.n:.0e}")
                before = machine.cpu_snapshot()
                _pass(config, clock, device, b, r, bar, skipped)
                after = machine.cpu_snapshot()
                load = machine.other_load(before, after)
                b.load_known &= load is not None
                b.other_cpu_s += (load or 0.0) * (after[2] - before[2])
                b.wall_s += after[2] - before[2]
        for b in work:
            rows, frs = _rows(b, caches)
            results += rows
            floor_rows += frs
        bar.set_description_str("accuracy")
        dtypes = [getattr(torch, d) for d in config.dtypes]
        acc_rows = accuracy.accuracy_table(selected, config.accuracy_n, dtypes, device)
        bar.update(1)
        bar.set_description_str("drift")
        drift = accuracy.drift(config.drift_steps, config.drift_chains, dtypes, device)
        bar.update(1)
    finally:
        qb.set_num_threads(None)
        bar.close()

    evaluation = targets.evaluate(results, config.sizes, config.latency_sizes, config.reference_n, device.type)
    info["load_average_end"] = _load()
    info["other_cpu_load"] = machine.other_load(start_snapshot, machine.cpu_snapshot())
    return {
        "schema": "quatbatch-benchmark",
        "schema_version": SCHEMA_VERSION,
        "device": config.device,
        "config": config.to_dict() | {"is_default": config.is_default},
        "machine": info,
        "clock": clock.name,
        "duration_s": time.perf_counter() - started,
        "floors": floor_rows,
        "results": results,
        "skipped": skipped,
        "cases": [
            {"name": c.name, "label": c.label, "group": c.group, "tier": c.tier, "note": c.note} for c in selected
        ],
        "flops": {"rows": flops.table(), "hand_counts": {k: list(v) for k, v in flops.HAND_COUNTS.items()}},
        "accuracy": {
            "n": config.accuracy_n,
            "reference": "numpy.longdouble",
            "reference_eps": accuracy.extended_eps(),
            "rows": acc_rows,
        },
        "drift": drift,
        "codegen": _codegen_counts(selected) if device.type == "cpu" else [],
        "targets": evaluation,
    }


def _codegen_counts(selected) -> list[dict]:
    """SIMD instruction counts of the kernels behind the codegen cases (their modules are loaded
    by now, having run)."""
    import warp as wp

    from quatbatch._rotation import library_kernel

    from . import warp_kernels as wk

    kernels = {
        # the float32 build: the codegen cases count instructions of the first dtype's kernels
        "codegen/library": library_kernel(wp.float32),
        "codegen/start-offset": wk.rodrigues_start_offset,
        "codegen/blocked-8": wk.rodrigues_blocked,
        "codegen/vec-typed": wk.rodrigues_vec_typed,
    }
    rows = []
    for c in selected:
        if c.name in kernels:
            counts = codegen.count(codegen.object_file(kernels[c.name])) or {"packed": None, "scalar": None}
            rows.append({"case": c.name, "kernel": kernels[c.name].key} | counts)
    return rows


def _load():
    try:
        return list(os.getloadavg())
    except OSError:
        return None
