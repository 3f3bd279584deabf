"""The markdown report, rendered from the result document alone (so it can be re-rendered from a
saved JSON)."""

from __future__ import annotations

from collections import defaultdict

import quatbatch as qb

from .cases import GROUP_ORDER, METHODS
from .targets import Lookup

_GROUP_ORDER = list(GROUP_ORDER)
_GROUP_TITLE = {
    "form": "quatbatch, one quaternion per point",
    "out": "quatbatch into out= (allocated once)",
    "peer": "peers, one quaternion per point",
    "shared": "quatbatch, one shared quaternion",
    "shared-peer": "peer, one shared matrix",
    "grad": "quatbatch, forward + backward",
    "grad-peer": "peer, forward + backward",
    "threads": "quatbatch, one thread",
    "codegen": "one rotation compiled four ways (one thread, output allocated beforehand)",
    "compose": "composing rotations",
    "half": "quatbatch, half-precision storage (computed in float32)",
    "graph": "small batches replayed from a CUDA graph",
    "reference": "reference",
}


def n_label(n: int | None) -> str:
    """4000000 -> '4e6', 1000 -> '1e3', 64 -> '64', 1024 -> '1024'."""
    if n is None:
        return "-"
    if n >= 1000:
        e = len(str(n)) - 1
        m = n / 10**e
        if m == int(m):
            return f"{int(m)}e{e}"
    return str(n)


def t_label(s: float | None) -> str:
    """Seconds with a readable unit."""
    if s is None:
        return "-"
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6)):
        if s >= scale:
            return f"{s / scale:.3g} {unit}"
    return f"{s / 1e-9:.3g} ns"


def num(x: float | None, digits: int = 2) -> str:
    if x is None:
        return "-"
    if x != 0 and (abs(x) >= 1e4 or abs(x) < 10 ** -(digits + 1)):
        return f"{x:.{digits}g}" if abs(x) >= 1e4 else f"{x:.1e}"
    return f"{x:.{digits}f}"


def b_label(b: float | None) -> str:
    if b is None:
        return "-"
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= scale:
            return f"{b / scale:.3g} {unit}"
    return f"{b:.0f} B"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


class _Doc:
    def __init__(self, doc: dict):
        self.doc = doc
        self.look = Lookup(doc["results"])
        self.cfg = doc["config"]
        self.dtypes = self.cfg["dtypes"]
        self.sizes = self.cfg["sizes"]
        self.n_eval = doc["targets"]["n"]
        self.labels = {c["name"]: c["label"] for c in doc["cases"]}
        self.groups = {c["name"]: c["group"] for c in doc["cases"]}
        self.floors = {(f["name"], f["n"], f["dtype"]): f for f in doc["floors"]}

    def cases_in(self, *groups, suite="sweep") -> list[str]:
        seen = []
        for r in self.doc["results"]:
            if r["suite"] == suite and r["group"] in groups and r["case"] not in seen:
                seen.append(r["case"])
        return sorted(seen, key=lambda c: (_GROUP_ORDER.index(self.groups[c]), seen.index(c)))


def _status(d: _Doc) -> list[str]:
    doc, cfg, m = d.doc, d.cfg, d.doc["machine"]
    git = m["git"]
    commit = (git["commit"] or "unknown")[:12] + (" (uncommitted changes)" if git["dirty"] else "")
    kind = "the complete default run" if cfg["is_default"] else "**a partial run** (" + _flags(cfg) + ")"
    lines = [
        f"> {kind} of `python -m benchmarks`, commit `{commit}`, {m['date_utc']}, {doc['duration_s']:.0f} s.",
        "",
    ]
    busy = m.get("other_cpu_load")
    cpus = m.get("usable_cpus") or 1
    if busy is not None and busy > 0.25 * cpus:
        lines += [
            f"**The machine was busy during this run**: other processes kept {busy:.2f} of its {cpus} CPUs busy on "
            "average. Contention slows torch's multi-threaded ops (the floor's copy, the torch-based peers) most, "
            "so read efficiencies and ratios beside the 'spread' column and the per-size 'other load' rows.",
            "",
        ]
    if not cfg["is_default"]:
        lines += [
            "Sizes or repeats differ from the default: the figures below are indicative, and the targets are "
            + (
                "evaluated at the reference size but with fewer samples."
                if doc["targets"]["at_reference"]
                else f"evaluated at N = {n_label(d.n_eval)}, not {n_label(cfg['reference_n'])}."
            ),
            "",
        ]
    return lines


def _flags(cfg) -> str:
    parts = []
    if cfg["quick"]:
        parts.append("`--quick`")
    parts.append("sizes " + ", ".join(n_label(n) for n in cfg["sizes"]))
    if cfg["only"]:
        parts.append("`--only " + ",".join(cfg["only"]) + "`")
    return "; ".join(parts)


def _targets(d: _Doc) -> list[str]:
    t = d.doc["targets"]
    where = f"N = {n_label(t['n'])}, float32" + ("" if t["at_reference"] else " (indicative: not the reference size)")
    lines = ["## Speed targets", "", f"The issue's targets, computed from this run's medians at {where}.", ""]
    rows = []
    for r in t["rows"]:
        result = {True: "**pass**", False: "**FAIL**", None: "n/a"}[r["passed"]]
        if r["threshold"] is None:
            result = "info"
        bound = f"{r['op']} {num(r['threshold'])}" if r["threshold"] is not None else "-"
        n = n_label(r["n"])
        rows.append(
            [
                r["description"],
                num(r["value"]),
                bound,
                num(r["aim"]) if r["aim"] else "-",
                result,
                f"N={n}; {r['detail']}",
            ]
        )
    lines += _table(["target", "measured", "bound", "aim", "result", "detail"], rows)
    lines += [
        "",
        "Readings of the issue's wording (`benchmarks/targets.py`): the fastest method is the fastest of the three "
        "normalising forms (`assume_unit=False`); roma is called with `is_normalized=True` (its cheapest path); "
        "'well under plain torch' means at most half the time of the faster plain-torch re-implementation.",
        "",
    ]
    return lines


def _machine(d: _Doc) -> list[str]:
    m = d.doc["machine"]
    v = m["versions"]
    caches = ", ".join(
        f"L{c['level']} {b_label(c['size_bytes'])}"
        + (f" x{c['total_bytes'] // c['size_bytes']}" if c["total_bytes"] != c["size_bytes"] else "")
        for c in m["caches"]
    )
    lines = [
        "## Machine",
        "",
        f"- CPU: {m['cpu_model']}, {m['logical_cpus']} logical CPUs ({m['usable_cpus']} usable); caches: {caches or 'unknown'}; "
        f"memory {b_label(m['memory_bytes'])}",
    ]
    if m["cuda"]:
        c = m["cuda"]
        lines.append(
            f"- Card: **{c['name']}** (compute {c['capability']}, {b_label(c['memory_bytes'])}, L2 {b_label(c['l2_bytes'])}, "
            f"{c['multiprocessors']} SMs, CUDA {c['cuda_runtime']})"
        )
    lines += [
        f"- Threads: torch {m['torch_threads']}, quatbatch {m['quatbatch_threads']}",
        f"- Versions: quatbatch {v['quatbatch']}, torch {v['torch']}, warp {v['warp']}, numpy {v['numpy']}, "
        f"scipy {v['scipy']}, roma {v['roma']}; Python {m['python']}; {m['os']}",
        f"- Commit: `{m['git']['commit']}` on `{m['git']['branch']}`"
        + (", **with uncommitted changes**" if m["git"]["dirty"] else ", clean tree"),
        f"- Date: {m['date_utc']}; load average at start {_load(m['load_average_start'])}, at end {_load(m['load_average_end'])}; "
        f"other processes kept {_load_label(m.get('other_cpu_load'))} CPUs busy on average during the run",
        f"- Allocator environment: {m['malloc_env'] or 'none set (glibc defaults)'}",
        f"- Timer: `{d.doc['clock']}`; command line: `{' '.join(['python -m benchmarks', *m['argv']])}`",
        "",
    ]
    return lines


def _load_label(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def _load(x):
    return "/".join(f"{v:.2f}" for v in x) if x else "-"


def _reading(d: _Doc) -> list[str]:
    cfg = d.doc["config"]
    dev = d.doc["device"]
    fl = [f for f in d.doc["floors"] if f["name"] == "floor/7r3w"]
    best = max(fl, key=lambda f: f["bandwidth_gbs"]) if fl else None
    big = max(fl, key=lambda f: (f["n"], f["dtype"])) if fl else None
    lines = [
        "## How to read this",
        "",
        "- **Floor**: the time a plain torch copy (`dst.copy_(src)`, torch's default threads, destination allocated "
        "beforehand) takes to move the bytes the case must move, over a working set of the same size, measured "
        "in this run at the same N and dtype, interleaved with the cases. One quaternion per point: 16 B quaternion + "
        "12 B point read, 12 B written in float32 (40 B); one shared quaternion: 12 B + 12 B; R given: 48 B + 12 B; "
        "forward + backward: the forward's 40 B plus the backward's 40 B read + 28 B written. float64 doubles them.",
        "- **Efficiency** = floor / time: 1.0 runs at copy speed. Ratios between rows are meaningful; absolute "
        "times only beside this machine.",
        f"- Each figure is the median of up to {cfg['repeats']} samples taken in {cfg['rounds']} round-robin passes "
        f"over all cases of a size (each sample repeats the call to last at least {cfg['min_sample_s'] * 1e3:g} ms); "
        "quartiles are in the JSON.",
        "- The inputs of a size are allocated once and every call rotates the same arrays; the output is a fresh "
        "tensor each call (the API is out of place), as for every peer."
        + (
            " On the card, consecutive calls cycle through several input sets so that together they exceed twice the L2."
            if dev == "cuda"
            else ""
        ),
    ]
    if best:
        text = (
            f"- Copy bandwidth (bytes moved / time) of the forward floor: at most {best['bandwidth_gbs']:.0f} GB/s "
            f"(N = {n_label(best['n'])}, {best['dtype']}, working set {b_label(best['working_set_bytes'])} in {best['cache_level']})"
        )
        if big is not best:
            text += f"; {big['bandwidth_gbs']:.0f} GB/s at the largest N, {n_label(big['n'])} {big['dtype']} ({big['cache_level']})"
        lines.append(text + ".")
    lines.append("")
    return lines


def _at_reference(d: _Doc) -> list[str]:
    n = d.n_eval
    lines = [f"## All cases at N = {n_label(n)}", ""]
    header = ["case", "group"]
    for dt in d.dtypes:
        header += [f"{dt} per point", f"{dt} efficiency", f"{dt} vs fastest form"]
    header += ["spread", "working set (float32)"]
    names = d.cases_in(*_GROUP_ORDER)
    rows = []
    fastest = {}
    for dt in d.dtypes:
        ts = [d.look.time(f"rotate/{m}", n, dt) for m in METHODS]
        ts = [t for t in ts if t]
        fastest[dt] = min(ts) if ts else None
    for c in names:
        if not any(d.look.row(c, n, dt) for dt in d.dtypes):
            continue
        row = [f"`{c}`", d.groups[c]]
        ws, spread = None, "-"
        for dt in d.dtypes:
            r = d.look.row(c, n, dt)
            if r is None:
                row += ["-", "-", "-"]
                continue
            rel = r["time_s"]["median"] / fastest[dt] if fastest[dt] else None
            row += [t_label(r["ns_per_point"] * 1e-9), num(r["efficiency"]), f"{rel:.2f}x" if rel else "-"]
            if dt == "float32" or ws is None:
                ws = f"{b_label(r['working_set_bytes'])} ({r['cache_level']})" if r["working_set_bytes"] else "-"
                t = r["time_s"]
                spread = f"{(t['p75'] - t['p25']) / t['median']:.0%} ({t['samples']})"
        row += [spread, ws or "-"]
        rows.append(row)
    floor_row, ws, spread = ["floor (copy of the forward bytes)", "floor"], "-", "-"
    for dt in d.dtypes:
        f = d.floors.get(("floor/7r3w", n, dt))
        floor_row += [t_label(f["time_s"]["median"] / n), "1.00", "-"] if f else ["-", "-", "-"]
        if f and (dt == "float32" or ws == "-"):
            ws = f"{b_label(f['working_set_bytes'])} ({f['cache_level']})"
            t = f["time_s"]
            spread = f"{(t['p75'] - t['p25']) / t['median']:.0%} ({t['samples']})"
    rows.append(floor_row + [spread, ws])
    lines += _table(header, rows)
    lines += [
        "",
        "'vs fastest form': time relative to the fastest `qb.rotate` method in the same dtype. 'spread': the "
        "interquartile range of the samples over their median (float32 if measured), and the number of samples.",
        "",
    ]
    return lines


def _sweep_tables(d: _Doc, plots_: list[str]) -> list[str]:
    lines = ["## Time per point and efficiency against N", ""]
    for p in plots_:
        if "time_per_point" in p or "efficiency" in p:
            lines += [f"![{p}]({p})", ""]
    for dt in d.dtypes:
        names = d.cases_in(*_GROUP_ORDER)
        header = ["case"] + [n_label(n) for n in d.sizes]
        rows_t, rows_e = [], []
        for c in names:
            rt, re_ = [f"`{c}`"], [f"`{c}`"]
            for n in d.sizes:
                r = d.look.row(c, n, dt)
                rt.append(num(r["ns_per_point"], 3) if r else "")
                re_.append(num(r["efficiency"]) if r and r["efficiency"] is not None else "")
            if len([x for x in rt[1:] if x]):
                rows_t.append(rt)
                rows_e.append(re_)
        fl = ["floor (copy, forward bytes)"] + [
            num(d.floors[("floor/7r3w", n, dt)]["time_s"]["median"] / n * 1e9, 3)
            if ("floor/7r3w", n, dt) in d.floors
            else ""
            for n in d.sizes
        ]
        rows_t.append(fl)
        load = ["other load (CPUs busy with other processes)"] + [
            _load_label(d.floors[("floor/7r3w", n, dt)].get("other_load")) if ("floor/7r3w", n, dt) in d.floors else ""
            for n in d.sizes
        ]
        rows_t.append(load)
        lines += [f"### {dt}: nanoseconds per point", ""] + _table(header, rows_t) + [""]
        lines += [f"### {dt}: efficiency (floor / time)", ""] + _table(header, rows_e) + [""]
    lines += [
        "Empty cells: not measured at that size (the slow peers and compositions run up to "
        f"N = {n_label(d.cfg['slow_max_n'])} and at N = {n_label(d.cfg['reference_n'])}, to keep the default run in minutes).",
        "",
    ]
    cache_rows = []
    for n in d.sizes:
        row = [n_label(n)]
        for dt in d.dtypes:
            f = d.floors.get(("floor/7r3w", n, dt))
            row.append(f"{b_label(f['working_set_bytes'])} ({f['cache_level']})" if f else "-")
        cache_rows.append(row)
    lines += [
        "### Working sets and caches",
        "",
        "Forward working set per N (quaternions + points + output), and the smallest cache level (total over its "
        "instances) it fits in. Where it fits, the floor is a cache copy, and so are the cases: the efficiency then "
        "compares against cache bandwidth, which is harder to reach than DRAM's.",
        "",
    ]
    lines += _table(["N"] + d.dtypes, cache_rows) + [""]
    return lines


def _ratios(d: _Doc) -> list[str]:
    default = qb.DEFAULT_METHOD
    lines = ["## Shared quaternion, backward, threads", ""]
    header = ["ratio"] + [n_label(n) for n in d.sizes]
    rows = []
    for dt in d.dtypes:
        for m in METHODS:
            rows.append(
                [f"{dt}: `shared/{m}` speed-up over `points @ R.T`"]
                + [
                    _ratio(d.look.time("shared-peer/points@R.T", n, dt), d.look.time(f"shared/{m}", n, dt))
                    for n in d.sizes
                ]
            )
        for m in METHODS:
            rows.append(
                [f"{dt}: `grad/{m}` / `rotate/{m}` (fwd+bwd / fwd)"]
                + [_ratio(d.look.time(f"grad/{m}", n, dt), d.look.time(f"rotate/{m}", n, dt)) for n in d.sizes]
            )
        rows.append(
            [f"{dt}: 1 thread / default threads (`{default}`)"]
            + [
                _ratio(d.look.time(f"threads/{default}@1", n, dt), d.look.time(f"rotate/{default}", n, dt))
                for n in d.sizes
            ]
        )
        rows.append(
            [f"{dt}: `grad-peer/isaaclab-style` / `grad/{default}`"]
            + [
                _ratio(d.look.time("grad-peer/isaaclab-style", n, dt), d.look.time(f"grad/{default}", n, dt))
                for n in d.sizes
            ]
        )
    rows = [r for r in rows if any(x != "" for x in r[1:])]
    lines += _table(header, rows) + [""]
    return lines


def _codegen(d: _Doc) -> list[str]:
    rows_in = d.doc.get("codegen") or []
    if not rows_in:
        return []
    n = d.doc["targets"]["n"]
    lines = [
        "## Code generation on the CPU",
        "",
        "The library's `rotate_rodrigues` compiled four ways and run on one thread into an output "
        "allocated beforehand, so only the generated loop differs. Packed / scalar: floating-point "
        "instructions on packed (SIMD, 4 to 16 lanes) or single values in the module's object code "
        "(`objdump`, both dtypes' overloads together).",
        "",
    ]
    lib = {dt: d.look.time("codegen/library", n, dt) for dt in d.dtypes}
    header = ["variant", "packed / scalar instructions"]
    for dt in d.dtypes:
        header += [f"{dt} per point", f"{dt} time / library's"]
    rows = []
    for r in rows_in:
        row = [f"`{r['case']}`", f"{r['packed']} / {r['scalar']}" if r["packed"] is not None else "n/a"]
        for dt in d.dtypes:
            t = d.look.time(r["case"], n, dt)
            row += [t_label(t / n) if t else "", _ratio(t, lib[dt])]
        rows.append(row)
    lines += _table(header, rows) + [""]
    return lines


def _ratio(a, b) -> str:
    return f"{a / b:.2f}" if a and b else ""


def _latency(d: _Doc) -> list[str]:
    sizes = d.cfg["latency_sizes"]
    names = d.cases_in(*_GROUP_ORDER, suite="latency")
    if not names:
        return []
    dt = d.dtypes[0]
    lines = [
        "## Small batches",
        "",
        f"Time per call ({dt}), the whole call: validation, dispatch, launch, allocation.",
        "",
    ]
    rows = [[f"`{c}`"] + [t_label(d.look.time(c, n, dt, "latency")) for n in sizes] for c in names]
    lines += _table(["case"] + [f"N = {n}" for n in sizes], rows) + [""]
    return lines


def _flop_rows(d: _Doc):
    return {r["name"]: r for r in d.doc["flops"]["rows"]}


def _note(d: _Doc) -> list[str]:
    fr = _flop_rows(d)
    n = d.n_eval
    small = min(d.sizes) if d.sizes else None
    mid = max((s for s in d.sizes if s <= 100_000), default=small)
    lines = [
        "## The note's argument in numbers",
        "",
        "Arithmetic per rotated vector, counted by evaluating the library's own `@wp.func` formulas on counting "
        "symbols (`benchmarks/flops.py`): shared subexpressions once, dead code dropped, no algebra changed (Warp "
        "compiles CPU code without fast-math, so the sandwich's multiplications by the 0 of `(0, v)` run; "
        "'zeros folded' removes them). 'Shared q' counts only the work that depends on the point, i.e. what is "
        "left per point when one quaternion rotates all points and its own part is done once. "
        "mul + add + div = flops; sqrt and sin/cos listed apart.",
        "",
    ]
    header = ["form", "mul", "add", "div", "sqrt/trig", "flops", "zeros folded", "shared q", "bytes/pt f32"]
    shown = [mid, n] if mid != n else [n]
    for s in shown:
        header.append(f"f32 ns/pt at N={n_label(s)}")
    rows = []
    bytes_ = {"apply_matrix": 60}
    for name in (
        "rotate/sandwich",
        "rotate/sandwich+unit",
        "rotate/rodrigues",
        "rotate/rodrigues+unit",
        "rotate/matrix",
        "rotate/matrix+unit",
        "apply_matrix",
        "rotate_axis_angle",
    ):
        r = fr.get(name)
        if not r:
            continue
        c, z, s = r["compiled"], r["zeros_folded"], r["per_point_shared"]
        row = [
            f"`{name}` ({r['label']})",
            str(c["mul"]),
            str(c["add"]),
            str(c["div"]),
            f"{c['sqrt']}/{c['trig']}",
            f"**{c['flops']}**",
            str(z["flops"]),
            str(s["flops"]) if s else "-",
            str(bytes_.get(name, 40)),
        ]
        for size in shown:
            row.append(num(d.look.row(name, size)["ns_per_point"], 3) if d.look.row(name, size) else "-")
        rows.append(row)
    lines += _table(header, rows) + [""]
    setup = [fr[k] for k in ("to_matrix", "to_matrix+unit") if k in fr]
    if setup:
        lines += [
            "Building the matrix once: "
            + "; ".join(
                f"`{r['name']}` {r['compiled']['mul']} mul + {r['compiled']['add']} add + {r['compiled']['div']} div"
                for r in setup
            )
            + ". The matrix form is that plus R v (9 mul + 6 add).",
            "",
        ]
    comp = [
        fr[k]
        for k in ("compose/quaternion", "compose/matrix", "renormalize/quaternion", "renormalize/matrix")
        if k in fr
    ]
    if comp:
        size = (
            n
            if d.look.row("compose/quaternion", n)
            else max((s for s in d.sizes if d.look.row("compose/quaternion", s)), default=None)
        )
        rows = []
        for r in comp:
            c = r["compiled"]
            meas = d.look.row(r["name"], size) if size else None
            rows.append(
                [
                    f"`{r['name']}` ({r['label']})",
                    str(c["mul"]),
                    str(c["add"]),
                    str(c["div"]),
                    str(c["sqrt"]),
                    f"**{c['flops']}**",
                    num(meas["ns_per_point"], 3) if meas else "-",
                    num(meas["efficiency"]) if meas else "-",
                ]
            )
        lines += ["Per composition of two rotations, and per renormalisation of a drifted one:", ""]
        lines += _table(
            ["operation", "mul", "add", "div", "sqrt", "flops", f"f32 ns each at N={n_label(size)}", "efficiency"], rows
        )
        lines += [
            "",
            "Measured: `qb.multiply` on N quaternion pairs (48 B per product in float32) and `torch.matmul` on N matrix "
            "pairs (108 B per product).",
            "",
        ]
    lines += _verdict(d, fr, n) + [""]
    return lines


_NOTE_FORMS = ("rotate/rodrigues", "rotate/sandwich", "rotate/matrix", "apply_matrix")


def _verdict(d: _Doc, fr: dict, n: int) -> list[str]:
    if not fr or not all(d.look.time(k, n) for k in _NOTE_FORMS):
        return ["(The verdict needs rotate/rodrigues, rotate/sandwich, rotate/matrix and apply_matrix measured.)"]
    f = {k: fr[k]["compiled"]["flops"] for k in _NOTE_FORMS}
    lines = [
        "**Against the note.** The note holds the vector form to be less efficient than homogeneous transforms "
        "(the matrix). Counted per point with one quaternion each: vector form "
        f"{f['rotate/rodrigues']} flops, sandwich {f['rotate/sandwich']}, matrix form {f['rotate/matrix']} "
        f"(R built per point), R v with R given {f['apply_matrix']}; bytes per point: 40 for the quaternion forms, "
        "60 with R given (a matrix is 36 B, a quaternion 16 B)."
    ]
    for dt in d.dtypes:
        t = {k: d.look.time(k, n, dt) for k in _NOTE_FORMS}
        if all(t.values()):
            order = sorted(t, key=t.get)
            lines.append(
                f"Measured at N = {n_label(n)}, {dt}: "
                + ", ".join(f"`{k}` {num(t[k] / n * 1e9, 3)} ns" for k in order)
                + " per point."
            )
    # every size from 1e5 up in every dtype, where per-call costs no longer dominate
    wins, spots = dict.fromkeys(_NOTE_FORMS, 0), 0
    for dt in d.dtypes:
        for size in d.sizes:
            t = {k: d.look.time(k, size, dt) for k in _NOTE_FORMS}
            if size >= 100_000 and all(t.values()):
                wins[min(t, key=t.get)] += 1
                spots += 1
    quat = wins["rotate/rodrigues"] + wins["rotate/sandwich"]
    mat = wins["rotate/matrix"] + wins["apply_matrix"]
    t_ref = {k: d.look.time(k, n) for k in _NOTE_FORMS}
    spread = max(t_ref.values()) / min(t_ref.values()) - 1
    effs = [d.look.efficiency(k, n) for k in _NOTE_FORMS]
    best_eff = max((e for e in effs if e is not None), default=None)
    if spots:
        lines.append(
            f"Fastest of the four in each of the {spots} measurements from N = 1e5 up (both dtypes): "
            + ", ".join(f"`{k}` {wins[k]}" for k in _NOTE_FORMS)
            + "."
        )
        if quat > mat:
            lines.append(
                f"The measurement **disagrees with the note**: a quaternion form is fastest in {quat} of {spots}, although "
                f"R v with R given needs {f['apply_matrix']} flops against the vector form's {f['rotate/rodrigues']}. "
                "Rotating a batch is bound by memory traffic and per-call costs, not by arithmetic, and the matrix "
                "moves half as many bytes again per point."
            )
        elif mat > quat:
            lines.append(
                f"The measurement **agrees with the note** in {mat} of {spots}: a matrix path is fastest there"
                + (
                    " (mostly R given, the cheapest arithmetic)"
                    if wins["apply_matrix"] >= wins["rotate/matrix"]
                    else ""
                )
                + "."
            )
        else:
            lines.append("The measurement is **split** between the quaternion and the matrix forms.")
    lines.append(
        f"At N = {n_label(n)} float32 the four are within {spread:.0%} of each other while the best reaches "
        f"{num(best_eff)} of the floor: their differences are small beside what every form leaves on the table, "
        "so this ranking reflects the present kernels and may change as they approach the floor."
    )
    ts = {k: d.look.time(k, n) for k in ("shared/rodrigues", "shared/matrix", "shared/sandwich")}
    if all(ts.values()):
        s_order = sorted(ts, key=ts.get)
        pp = {k: (fr[k.replace("shared", "rotate")]["per_point_shared"] or {}).get("flops") for k in ts}
        lines.append(
            "With one quaternion for all points the note's point is the matrix's: built once, R v costs "
            f"{pp['shared/matrix']} flops per point against the vector form's {pp['shared/rodrigues']} "
            "(even with its quaternion-only part hoisted; the kernel recomputes it per point), for the same 24 B "
            f"per point. Measured at N = {n_label(n)} float32: "
            + ", ".join(f"`{k}` {num(ts[k] / n * 1e9, 3)} ns" for k in s_order)
            + " per point"
            + ("; the matrix is fastest, as the arithmetic predicts." if s_order[0] == "shared/matrix" else ".")
        )
    return lines


def _accuracy(d: _Doc) -> list[str]:
    acc = d.doc["accuracy"]
    by = defaultdict(dict)
    for r in acc["rows"]:
        by[r["case"]][r["dtype"]] = r
    lines = [
        "## Accuracy",
        "",
        f"Error per point `|v' - v'_ref| / |v|` on {acc['n']:,} uniform random rotations and Gaussian points, against "
        f"a reference computed in {acc['reference']} (unit roundoff {acc['reference_eps']:.1e}) from the inputs as rounded "
        "to the dtype measured. In units of the dtype's machine epsilon (float32 1.2e-7, float64 2.2e-16).",
        "",
    ]
    header = ["case"]
    for dt in d.dtypes:
        header += [f"{dt} max (eps)", f"{dt} RMS (eps)"]
    rows = []
    for case, per in by.items():
        row = [f"`{case}`"]
        for dt in d.dtypes:
            r = per.get(dt)
            row += [num(r["max_eps"]) if r else "-", num(r["rms_eps"]) if r else "-"]
        rows.append(row)
    lines += _table(header, rows) + [""]
    dr = d.doc["drift"]
    marks = dr["checkpoints"]
    show = [i for i, m in enumerate(marks) if m in (100, 10_000) or i == len(marks) - 1]
    lines += [
        "### Drift under composition",
        "",
        f"{dr['steps']:,} rotations by {dr['angle']:g} rad about a random axis composed one at a time (left products), "
        f"{dr['chains']} chains per row, one chain per Warp thread; the error of the running product (computed in "
        "float64 from the stored product): `| |q| - 1 |` for quaternions, `||R^T R - I||_F` for matrices; "
        "median over chains (worst in brackets). Renormalised: `q / |q|` (the library's `normalize`) or Gram-Schmidt "
        "on the rows, after every step.",
        "",
    ]
    header = ["product", "renormalised", "dtype"] + [f"after {marks[i]:,}" for i in show]
    rows = []
    for r in dr["rows"]:
        rows.append(
            [r["method"], "yes" if r["renormalize"] else "no", r["dtype"]]
            + [f"{r['median'][i]:.1e} ({r['max'][i]:.1e})" for i in show]
        )
    lines += _table(header, rows) + [""]
    return lines


def _notes(d: _Doc) -> list[str]:
    lines = ["## Notes", ""]
    for c in d.doc["cases"]:
        if c["note"]:
            lines.append(f"- `{c['name']}`: {c['note'].rstrip('.')}.")
    slow = [c["name"] for c in d.doc["cases"] if c["tier"] == "slow"]
    if slow:
        lines.append(
            f"- Measured up to N = {n_label(d.cfg['slow_max_n'])} and at N = {n_label(d.cfg['reference_n'])} only "
            "(slow, or large temporaries): " + ", ".join(f"`{s}`" for s in slow) + "."
        )
    n = d.n_eval
    alloc = d.look.time("reference/new-output", n)
    best = [d.look.time(f"rotate/{m}", n) for m in METHODS]
    best = min([b for b in best if b], default=None)
    if alloc and best:
        text = (
            f"- A fresh `(N, 3)` output alone (`torch.empty_like(points).fill_(0)`) takes {t_label(alloc)} at N = {n_label(n)}, "
            f"{alloc / best:.0%} of the fastest method's {t_label(best)}."
        )
        if d.doc["device"] == "cpu" and 12 * n > 32 * (1 << 20):
            text += (
                " Outputs this large are above glibc's largest mmap threshold (32 MiB), so each one is mapped fresh "
                "and page-faulted in on its first write, and unmapped when freed. The floor's destination is "
                "allocated once and does not pay this; any out-of-place call does (torch's own ops included)."
            )
        lines.append(text)
    for s in d.doc["skipped"]:
        lines.append(f"- **Skipped** `{s['case']}` ({s['suite']}, N = {n_label(s['n'])}, {s['dtype']}): {s['reason']}")
    lines.append("")
    return lines


def headline(d: _Doc) -> list[str]:
    """A short table for the README."""
    rows = []
    for r in d.doc["targets"]["rows"]:
        status = {True: "pass", False: "FAIL", None: "info" if r["threshold"] is None else "n/a"}[r["passed"]]
        bound = f"{r['op']} {num(r['threshold'])}" if r["threshold"] is not None else ""
        rows.append([r["description"], num(r["value"]), bound, status])
    return _table(["at N = " + n_label(d.n_eval) + ", float32", "measured", "target", ""], rows)


def render(doc: dict, plot_names: list[str]) -> str:
    """The whole report."""
    d = _Doc(doc)
    title = "GPU" if doc["device"] == "cuda" else "CPU"
    card = f" ({doc['machine']['cuda']['name']})" if doc["machine"]["cuda"] else ""
    lines = [f"# quatbatch benchmark: {title}{card}", ""]
    lines += _status(d)
    lines += _targets(d)
    lines += _machine(d)
    lines += _reading(d)
    lines += _at_reference(d)
    for p in plot_names:
        if "bars" in p:
            lines += [f"![{p}]({p})", ""]
    lines += _sweep_tables(d, plot_names)
    lines += _ratios(d)
    lines += _codegen(d)
    lines += _latency(d)
    lines += _note(d)
    lines += _accuracy(d)
    lines += _notes(d)
    lines += ["## Headline (for the README)", ""] + headline(d) + [""]
    return "\n".join(lines)
