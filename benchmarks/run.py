"""The orchestration: plan the measurements, take them, and assemble the result document.

For each (suite, dtype, N) the inputs are allocated once (one set on the CPU, enough sets to
exceed the L2 cache on CUDA) and every applicable case and floor is an *entry*. Each entry is
calibrated first (warm-up, calls per sample, how many samples fit its budget); then the samples
are taken in ``Config.rounds`` round-robin passes over the entries, each pass preceded by one
warm-up call per entry so it meets its own working set, not the previous entry's. Floors are
entries like the cases, so a case and its floor see the same conditions of a shared machine.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field

import torch

import quatbatch as qb

from . import accuracy, cases, flops, machine, targets, timing
from . import floor as floor_mod
from .config import Config, sizes_for
from .inputs import input_sets, sets_needed

SCHEMA_VERSION = 1

#: calls slower than this skip the per-round warm-up (their cache state cannot matter)
_WARM_UP_UNDER_S = 0.1


@dataclass
class _Entry:
    """One thing timed at one size: a case, or the floor of one traffic pattern."""

    name: str
    make: object  # () -> list of callables, one per input set
    case: cases.Case | None = None
    traffic: floor_mod.Traffic | None = None
    inner: int = 1
    per_call: float = 0.0
    count: int = 0
    samples: list[float] = field(default_factory=list)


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
            cs = [c for c in selected if n in sizes_for(config, c.tier, "sweep")]
            if cs:
                blocks.append(("sweep", dtype, n, cs))
    for n in config.latency_sizes:
        cs = [c for c in selected if c.latency]
        if cs:
            blocks.append(("latency", config.dtypes[0], n, cs))
    return blocks


def _measure_block(config, clock, device, caches, suite, dtype_name, n, block_cases, bar, skipped):
    dtype = getattr(torch, dtype_name)
    itemsize = torch.finfo(dtype).bits // 8
    smallest_ws = min((c.traffic.working_set for c in block_cases if c.traffic), default=10) * n * itemsize
    l2 = caches[0]["total_bytes"] if device.type == "cuda" else None
    k = sets_needed(device, smallest_ws, l2)
    sets = input_sets(n, dtype, device, k)

    entries: list[_Entry] = []
    if suite == "sweep":
        seen = []
        for c in block_cases:
            if c.traffic is not None and c.traffic not in seen:
                seen.append(c.traffic)
        for t in seen:
            entries.append(
                _Entry(
                    _floor_name(t),
                    lambda t=t: [floor_mod.floor_callable(floor_mod.floor_buffers(t, n, dtype, device)) for _ in sets],
                    traffic=t,
                )
            )
    for c in block_cases:
        entries.append(_Entry(c.name, lambda c=c: [c.build(s) for s in sets], case=c, traffic=c.traffic))

    live = []
    for e in entries:
        bar.set_postfix_str(e.name, refresh=False)
        try:
            fns = e.make()
            e.inner, e.per_call = timing.calibrate(fns, clock, config.min_sample_s)
        except Exception as exc:  # an optional peer missing or broken: recorded, never hidden
            skipped.append({"case": e.name, "suite": suite, "n": n, "dtype": dtype_name, "reason": repr(exc)})
            bar.update(config.rounds)
            continue
        finally:
            qb.set_num_threads(None)
        e.count = timing.sample_plan(e.per_call, e.inner, config.repeats, config.budget_s)
        live.append(e)
        del fns

    for r in range(config.rounds):
        for e in live:
            per_round = _split(e.count, config.rounds)
            if r >= len(per_round):
                bar.update(1)
                continue
            bar.set_postfix_str(e.name, refresh=False)
            fns = e.make()
            if e.per_call < _WARM_UP_UNDER_S:
                timing.warm_up(fns, clock)
            e.samples += timing.take_samples(fns, clock, e.inner, per_round[r], offset=r)
            del fns
            bar.update(1)

    return _rows(live, suite, dtype_name, n, itemsize, k, caches)


def _rows(live, suite, dtype_name, n, itemsize, k, caches):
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
    info = machine.describe(device)
    caches = _caches(info, device)
    clock = timing.make_clock(device)
    selected = cases.select(device.type, config.only)
    blocks = plan(config, selected)
    n_entries = sum(
        len(cs) + (len({c.traffic for c in cs if c.traffic}) if s == "sweep" else 0) for s, _, _, cs in blocks
    )
    bar = _bar(n_entries * config.rounds + 2, progress)

    results, floor_rows, skipped = [], [], []
    try:
        for suite, dtype_name, n, cs in blocks:
            bar.set_description_str(f"{suite} {dtype_name} N={n:.0e}")
            rows, frs = _measure_block(config, clock, device, caches, suite, dtype_name, n, cs, bar, skipped)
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

    evaluation = targets.evaluate(results, config.sizes, config.latency_sizes, config.reference_n)
    info["load_average_end"] = _load()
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
        "targets": evaluation,
    }


def _load():
    try:
        return list(os.getloadavg())
    except OSError:
        return None
