"""The report and the plots, rendered from the result document alone: every constant they need
(the library's default method and methods, the traffic of each case, the bounds of each target)
is read from the JSON, never from today's library, so ``--render`` re-creates a report byte for
byte. The markdown is one template (``TEMPLATE``) whose fields are the tables and sentences below."""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path

TEMPLATE = """\
# quatbatch benchmark: {title}

> {kind} of `python -m benchmarks`, commit `{commit}`, {date}, {duration:.0f} s.

{busy}{partial}## Speed targets

The targets, computed from this run's medians at {where}.

{targets}

Readings of the wording (`benchmarks/targets.py`): the fastest method is the fastest of the three \
normalising forms (`assume_unit=False`); roma is called with `is_normalized=True` (its cheapest path); \
'well under plain torch' means at most half the time of the faster plain-torch re-implementation; \
"each" ratios list every pair and the worst counts.

## Machine

{machine}

## How to read this

- **Floor**: the time a plain torch copy (`dst.copy_(src)`, torch's default threads, destination allocated \
beforehand) takes to move the bytes the case must move, over a working set of the same size, measured in this \
run at the same N and dtype, interleaved with the cases. Bytes per point in float32 (q quaternion, v point, \
R matrix, out result, d a gradient; float64 doubles them): {traffic}.
- **Efficiency** = floor / time: 1.0 runs at copy speed. Ratios between rows are meaningful; absolute \
times only beside this machine.
- Each figure is the median of up to {repeats} samples taken in {rounds} round-robin passes over all cases \
of a size (each sample repeats the call to last at least {min_sample_ms:g} ms); quartiles are in the JSON.
- The inputs of a size are allocated once and every call rotates the same arrays; the output is a fresh \
tensor each call (the API is out of place), as for every peer.{sets}
{bandwidth}
## All cases at N = {n}

{all_cases}

'vs fastest form': time relative to the fastest `qb.rotate` method in the same dtype. 'spread': the \
interquartile range of the samples over their median (float32 if measured), and the number of samples.

{bars}## Time per point and efficiency against N

{curves}{sweep}Empty cells: not measured at that size (the slow peers and compositions run up to \
N = {slow_max_n} and at N = {reference_n}, to keep the default run in minutes).

### Working sets and caches

Forward working set per N (quaternions + points + output), and the smallest cache level (total over its \
instances) it fits in. Where it fits, the floor is a cache copy, and so are the cases: the efficiency then \
compares against cache bandwidth, which is harder to reach than DRAM's.

{caches}

## Shared quaternion, backward, threads

{ratios}

{codegen}## Small batches

Time per call ({dtype0}), the whole call: validation, dispatch, launch, allocation.

{latency}

## The note's argument in numbers

Arithmetic per rotated vector, counted by evaluating the library's own `@wp.func` formulas on counting \
symbols (`benchmarks/flops.py`): shared subexpressions once, dead code dropped, no algebra changed (Warp \
compiles CPU code without fast-math, so the sandwich's multiplications by the 0 of `(0, v)` run; 'zeros \
folded' removes them). 'Shared q' counts only the work that depends on the point, i.e. what is left per \
point when one quaternion rotates all points and its own part is done once. mul + add + div = flops; sqrt \
and sin/cos listed apart.

{flops}

{setup}Per composition of two rotations, and per renormalisation of a drifted one:

{compose}

Measured: `qb.multiply` on N quaternion pairs ({b_cq} B per product in float32) and `torch.matmul` on N \
matrix pairs ({b_cm} B per product).

{verdict}

## Accuracy

Error per point `|v' - v'_ref| / |v|` on {acc_n:,} uniform random rotations and Gaussian points, against a \
reference computed in {acc_ref} (unit roundoff {acc_eps:.1e}) from the inputs as rounded to the dtype \
measured. In units of the dtype's machine epsilon (float32 1.2e-7, float64 2.2e-16).

{accuracy}

### Drift under composition

{steps:,} rotations by {angle:g} rad about a random axis composed one at a time (left products), {chains} \
chains per row, one chain per Warp thread; the error of the running product (computed in float64 from the \
stored product): `| |q| - 1 |` for quaternions, `||R^T R - I||_F` for matrices; median over chains (worst \
in brackets). Renormalised: `q / |q|` (the library's `normalize`) or Gram-Schmidt on the rows, after every step.

{drift}

{endtoend}## Notes

{notes}
"""


def n_label(n) -> str:
    """4000000 -> '4e6', 32000000 -> '3.2e7', 1000 -> '1e3', 64 -> '64', 1024 -> '1024'."""
    if n is None:
        return "-"
    e = len(str(n)) - 1
    return f"{n / 10**e:g}e{e}" if n >= 1000 and n % 10 ** (e - 1) == 0 else str(n)


def t_label(s) -> str:
    if s is None:
        return "-"
    unit, scale = next(((u, k) for u, k in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6)) if s >= k), ("ns", 1e-9))
    return f"{s / scale:.3g} {unit}"


def num(x, digits: int = 2) -> str:
    if x is None:
        return "-"
    if x != 0 and abs(x) >= 1e4:
        return f"{x:.{digits}g}"
    return f"{x:.1e}" if x != 0 and abs(x) < 10 ** -(digits + 1) else f"{x:.{digits}f}"


def b_label(b) -> str:
    if b is None:
        return "-"
    unit, scale = next(((u, k) for u, k in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)) if b >= k), ("B", 1))
    return f"{b / scale:.3g} {unit}" if scale > 1 else f"{b:.0f} B"


def ratio(a, b) -> str:
    return f"{a / b:.2f}" if a and b else ""


def table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def spread(t: dict) -> str:
    return f"{(t['p75'] - t['p25']) / t['median']:.0%} ({t['samples']})"


class Doc:
    """The result document with lookups by (case, n, dtype, suite)."""

    def __init__(self, doc: dict):
        self.doc, self.cfg, self.k = doc, doc["config"], doc["constants"]
        self.dtypes, self.sizes, self.n = self.cfg["dtypes"], self.cfg["sizes"], doc["targets"]["n"]
        self.rows = {(r["suite"], r["case"], r["n"], r["dtype"]): r for r in doc["results"]}
        self.floors = {(f["traffic"], f["n"], f["dtype"]): f for f in doc["floors"]}
        self.case = {c["name"]: c for c in doc["cases"]}
        self.flops = {r["name"]: r for r in doc["flops"]}
        order = list(self.k["groups"])
        self.names = {
            s: sorted(
                dict.fromkeys(r["case"] for r in doc["results"] if r["suite"] == s),
                key=lambda c: order.index(self.case[c]["group"]),
            )
            for s in ("sweep", "latency")
        }

    def row(self, case, n, dtype="float32", suite="sweep"):
        return self.rows.get((suite, case, n, dtype))

    def time(self, case, n, dtype="float32", suite="sweep"):
        r = self.row(case, n, dtype, suite)
        return r["time_s"]["median"] if r else None

    def bytes(self, traffic: str, dtype: str = "float32") -> int:
        t = self.k["traffic"][traffic]
        return round(sum(r + w for r, w in t["passes"]) * self.k["itemsize"][dtype])

    def fastest_form(self, n, dtype):
        return min(filter(None, (self.time(f"rotate/{m}", n, dtype) for m in self.k["methods"])), default=None)


def _traffic_prose(d: Doc) -> str:
    size = d.k["itemsize"]["float32"]
    out = []
    for key, t in d.k["traffic"].items():
        passes = []
        for p in t["spec"].split(";"):
            sides = [re.findall(r"([A-Za-z]+)(\d+)", s) for s in p.split(">")]
            passes.append(" + ".join(f"{a} {int(k) * size * t['scale']:g} B" for a, k in sides[0]) + " read, "
                          + " + ".join(f"{a} {int(k) * size * t['scale']:g} B" for a, k in sides[1]) + " written")  # fmt: skip
        out.append(f"{key.replace('_', ' ')}: {'; then '.join(passes)} ({d.bytes(key)} B)")
    return "; ".join(out)


def _targets(d: Doc) -> str:
    rows = []
    for r in d.doc["targets"]["rows"]:
        result = "info" if r["threshold"] is None else {True: "**pass**", False: "**FAIL**", None: "n/a"}[r["passed"]]
        bound = f"{r['op']} {num(r['threshold'])}" if r["threshold"] is not None else "-"
        rows.append(
            [r["description"], num(r["value"]), bound, num(r["aim"]), result, f"N={n_label(r['n'])}; {r['detail']}"]
        )
    return table(["target", "measured", "bound", "aim", "result", "detail"], rows)


def _machine(d: Doc) -> str:
    m, v = d.doc["machine"], d.doc["machine"]["versions"]
    caches = ", ".join(
        f"L{c['level']} {b_label(c['size_bytes'])}"
        + (f" x{c['total_bytes'] // c['size_bytes']}" if c["total_bytes"] != c["size_bytes"] else "")
        for c in m["caches"]
    )
    load = lambda x: "/".join(f"{v:.2f}" for v in x) if x else "-"  # noqa: E731
    lines = [
        f"- CPU: {m['cpu_model']}, {m['logical_cpus']} logical CPUs ({m['usable_cpus']} usable); caches: {caches or 'unknown'}; memory {b_label(m['memory_bytes'])}"
    ]
    if c := m["cuda"]:
        lines.append(
            f"- Card: **{c['name']}** (compute {c['capability']}, {b_label(c['memory_bytes'])}, L2 {b_label(c['l2_bytes'])}, {c['multiprocessors']} SMs, CUDA {c['cuda_runtime']})"
        )
    other = "-" if m["other_cpu_load"] is None else f"{m['other_cpu_load']:.2f}"
    lines += [
        f"- Threads: torch {m['torch_threads']}, quatbatch {m['quatbatch_threads']}",
        f"- Versions: quatbatch {v['quatbatch']}, torch {v['torch']}, warp {v['warp']}, numpy {v['numpy']}, scipy {v['scipy']}, roma {v['roma']}; Python {m['python']}; {m['os']}",
        f"- Commit: `{m['git']['commit']}` on `{m['git']['branch']}`" + (", **with uncommitted changes**" if m["git"]["dirty"] else ", clean tree"),
        f"- Date: {m['date_utc']}; load average at start {load(m['load_average_start'])}, at end {load(m['load_average_end'])}; other processes kept {other} CPUs busy on average during the run",
        f"- Allocator environment: {m['malloc_env'] or 'none set (glibc defaults)'}",
        f"- Timer: `{d.doc['clock']}`; command line: `{' '.join(['python -m benchmarks', *m['argv']])}`",
    ]  # fmt: skip
    return "\n".join(lines)


def _bandwidth(d: Doc) -> str:
    fl = [f for f in d.doc["floors"] if f["traffic"] == "forward"]
    if not fl:
        return ""
    best, big = max(fl, key=lambda f: f["bandwidth_gbs"]), max(fl, key=lambda f: (f["n"], f["dtype"]))
    text = (f"- Copy bandwidth (bytes moved / time) of the forward floor: at most {best['bandwidth_gbs']:.0f} GB/s (N = "
            f"{n_label(best['n'])}, {best['dtype']}, working set {b_label(best['working_set_bytes'])} in {best['cache_level']})")  # fmt: skip
    if big is not best:
        text += f"; {big['bandwidth_gbs']:.0f} GB/s at the largest N, {n_label(big['n'])} {big['dtype']} ({big['cache_level']})"
    return text + ".\n"


def _all_cases(d: Doc) -> str:
    n, header = d.n, ["case", "group"]
    for dt in d.dtypes:
        header += [f"{dt} per point", f"{dt} efficiency", f"{dt} vs fastest form"]
    rows = []
    for c in [*d.names["sweep"], None]:
        got = {dt: (d.row(c, n, dt) if c else d.floors.get(("forward", n, dt))) for dt in d.dtypes}
        if not any(got.values()):
            continue
        row = [f"`{c}`", d.case[c]["group"]] if c else ["floor (copy of the forward bytes)", "floor"]
        for dt, r in got.items():
            if r is None:
                row += ["-", "-", "-"]
            elif c is None:
                row += [t_label(r["time_s"]["median"] / n), "1.00", "-"]
            else:
                rel = r["time_s"]["median"] / f if (f := d.fastest_form(n, dt)) else None
                row += [t_label(r["ns_per_point"] * 1e-9), num(r["efficiency"]), f"{rel:.2f}x" if rel else "-"]
        first = got.get("float32") or next(r for r in got.values() if r)
        ws = f"{b_label(first['working_set_bytes'])} ({first['cache_level']})" if first["working_set_bytes"] else "-"
        rows.append(row + [spread(first["time_s"]), ws])
    return table(header + ["spread", "working set (float32)"], rows)


def _sweep(d: Doc) -> str:
    header, out = ["case"] + [n_label(n) for n in d.sizes], []
    for dt in d.dtypes:
        rows_t, rows_e = [], []
        for c in d.names["sweep"]:
            rs = [d.row(c, n, dt) for n in d.sizes]
            if any(rs):
                rows_t.append([f"`{c}`"] + [num(r["ns_per_point"], 3) if r else "" for r in rs])
                rows_e.append(
                    [f"`{c}`"] + [num(r["efficiency"]) if r and r["efficiency"] is not None else "" for r in rs]
                )
        fl = [d.floors.get(("forward", n, dt)) for n in d.sizes]
        rows_t.append(
            ["floor (copy, forward bytes)"] + [num(f["time_s"]["median"] / f["n"] * 1e9, 3) if f else "" for f in fl]
        )
        rows_t.append(
            ["other load (CPUs busy with other processes)"]
            + [num(f["other_load"]) if f and f["other_load"] is not None else "" for f in fl]
        )
        out += [f"### {dt}: nanoseconds per point", table(header, rows_t), f"### {dt}: efficiency (floor / time)", table(header, rows_e)]  # fmt: skip
    return "\n\n".join(out) + "\n\n"


def _caches(d: Doc) -> str:
    rows = []
    for n in d.sizes:
        fs = [d.floors.get(("forward", n, dt)) for dt in d.dtypes]
        rows.append(
            [n_label(n)] + [f"{b_label(f['working_set_bytes'])} ({f['cache_level']})" if f else "-" for f in fs]
        )
    return table(["N", *d.dtypes], rows)


def _ratios(d: Doc) -> str:
    m0, rows = d.k["default_method"], []
    for dt in d.dtypes:
        pairs = [
            (f"`shared/{m}` speed-up over `points @ R.T`", "shared-peer/points@R.T", f"shared/{m}")
            for m in d.k["methods"]
        ]
        pairs += [(f"`grad/{m}` / `rotate/{m}` (fwd+bwd / fwd)", f"grad/{m}", f"rotate/{m}") for m in d.k["methods"]]
        pairs += [(f"1 thread / default threads (`{m0}`)", f"threads/{m0}@1", f"rotate/{m0}")]
        pairs += [(f"`grad-peer/isaaclab-style` / `grad/{m0}`", "grad-peer/isaaclab-style", f"grad/{m0}")]
        for label, a, b in pairs:
            cells = [ratio(d.time(a, n, dt), d.time(b, n, dt)) for n in d.sizes]
            rows += [[f"{dt}: {label}"] + cells] if any(cells) else []
    return table(["ratio"] + [n_label(n) for n in d.sizes], rows)


def _codegen(d: Doc) -> str:
    if not d.doc["codegen"]:
        return ""
    header, rows = ["variant", "packed / scalar instructions"], []
    for dt in d.dtypes:
        header += [f"{dt} per point", f"{dt} time / library's"]
    for r in d.doc["codegen"]:
        row = [f"`{r['case']}`", f"{r['packed']} / {r['scalar']}" if r["packed"] is not None else "n/a"]
        for dt in d.dtypes:
            t = d.time(r["case"], d.n, dt)
            row += [t_label(t / d.n) if t else "", ratio(t, d.time("codegen/library", d.n, dt))]
        rows.append(row)
    return (
        "## Code generation on the CPU\n\nThe library's `rotate_rodrigues` compiled four ways and run on one thread into "
        "an output allocated beforehand, so only the generated loop differs. Packed / scalar: floating-point "
        "instructions on packed (SIMD, 4 to 16 lanes) or single values in the module's object code (`objdump`, both "
        f"dtypes' overloads together).\n\n{table(header, rows)}\n\n"
    )


def _latency(d: Doc) -> str:
    sizes, dt = d.cfg["latency_sizes"], d.dtypes[0]
    rows = [[f"`{c}`"] + [t_label(d.time(c, n, dt, "latency")) for n in sizes] for c in d.names["latency"]]
    return table(["case"] + [f"N = {n}" for n in sizes], rows) if rows else "(not measured)"


NOTE_FORMS = ("rotate/rodrigues", "rotate/sandwich", "rotate/matrix", "apply_matrix")


def _flops(d: Doc) -> str:
    n, mid = d.n, max((s for s in d.sizes if s <= 100_000), default=min(d.sizes))
    shown = [mid, n] if mid != n else [n]
    header = ["form", "mul", "add", "div", "sqrt/trig", "flops", "zeros folded", "shared q", "bytes/pt f32"]
    rows = []
    for name in [r["name"] for r in d.doc["flops"] if r["name"].startswith(("rotate", "apply"))]:
        r, tr = d.flops[name], (d.case.get(name) or {}).get("traffic") or "forward"
        c, z, s = r["compiled"], r["zeros_folded"], r["per_point_shared"]
        row = [f"`{name}` ({r['label']})", str(c["mul"]), str(c["add"]), str(c["div"]), f"{c['sqrt']}/{c['trig']}"]
        row += [f"**{c['flops']}**", str(z["flops"]), str(s["flops"]) if s else "-", str(d.bytes(tr))]
        rows.append(row + [num(d.row(name, x)["ns_per_point"], 3) if d.row(name, x) else "-" for x in shown])
    return table(header + [f"f32 ns/pt at N={n_label(x)}" for x in shown], rows)


def _setup(d: Doc) -> str:
    rows = [d.flops[k] for k in ("to_matrix", "to_matrix+unit") if k in d.flops]
    parts = [
        f"`{r['name']}` {r['compiled']['mul']} mul + {r['compiled']['add']} add + {r['compiled']['div']} div"
        for r in rows
    ]
    rv = d.flops["apply_matrix"]["compiled"]
    return f"Building the matrix once: {'; '.join(parts)}. The matrix form is that plus R v ({rv['mul']} mul + {rv['add']} add).\n\n"


def _compose(d: Doc) -> str:
    measured = [s for s in d.sizes if d.row("compose/quaternion", s)]
    size = d.n if d.n in measured else max(measured, default=None)
    rows = []
    for r in (
        d.flops[k] for k in ("compose/quaternion", "compose/matrix", "renormalize/quaternion", "renormalize/matrix")
    ):
        c, m = r["compiled"], d.row(r["name"], size) if size else None
        rows.append([f"`{r['name']}` ({r['label']})", str(c["mul"]), str(c["add"]), str(c["div"]), str(c["sqrt"]),
                     f"**{c['flops']}**", num(m["ns_per_point"], 3) if m else "-", num(m["efficiency"]) if m else "-"])  # fmt: skip
    return table(
        ["operation", "mul", "add", "div", "sqrt", "flops", f"f32 ns each at N={n_label(size)}", "efficiency"], rows
    )


def _verdict(d: Doc) -> str:
    n, f = d.n, {k: d.flops[k]["compiled"]["flops"] for k in NOTE_FORMS}
    if not all(d.time(k, n) for k in NOTE_FORMS):
        return "(The verdict needs rotate/rodrigues, rotate/sandwich, rotate/matrix and apply_matrix measured.)"
    q, mat = d.k["itemsize"]["float32"] * 4, d.k["itemsize"]["float32"] * 9
    lines = [
        "**Against the note.** The note holds the vector form to be less efficient than homogeneous transforms (the "
        f"matrix). Counted per point with one quaternion each: vector form {f['rotate/rodrigues']} flops, sandwich "
        f"{f['rotate/sandwich']}, matrix form {f['rotate/matrix']} (R built per point), R v with R given "
        f"{f['apply_matrix']}; bytes per point: {d.bytes('forward')} for the quaternion forms, {d.bytes('matrix')} with "
        f"R given (a matrix is {mat} B, a quaternion {q} B)."
    ]
    for dt in d.dtypes:
        t = {k: d.time(k, n, dt) for k in NOTE_FORMS}
        if all(t.values()):
            order = ", ".join(f"`{k}` {num(t[k] / n * 1e9, 3)} ns" for k in sorted(t, key=t.get))
            lines.append(f"Measured at N = {n_label(n)}, {dt}: {order} per point.")
    wins, spots = dict.fromkeys(NOTE_FORMS, 0), 0
    for dt in d.dtypes:  # every size from 1e5 up, where per-call costs no longer dominate
        for size in (s for s in d.sizes if s >= 100_000):
            t = {k: d.time(k, size, dt) for k in NOTE_FORMS}
            if all(t.values()):
                wins[min(t, key=t.get)], spots = wins[min(t, key=t.get)] + 1, spots + 1
    quat, matw = wins["rotate/rodrigues"] + wins["rotate/sandwich"], wins["rotate/matrix"] + wins["apply_matrix"]
    if spots:
        lines.append(f"Fastest of the four in each of the {spots} measurements from N = 1e5 up (all dtypes): "
                     + ", ".join(f"`{k}` {wins[k]}" for k in NOTE_FORMS) + ".")  # fmt: skip
        if quat > matw:
            lines.append(
                f"The measurement **disagrees with the note**: a quaternion form is fastest in {quat} of {spots}, although "
                f"R v with R given needs {f['apply_matrix']} flops against the vector form's {f['rotate/rodrigues']}. "
                "Rotating a batch is bound by memory traffic and per-call costs, not by arithmetic, and the matrix "
                "moves half as many bytes again per point."
            )
        elif matw > quat:
            most = " (mostly R given, the cheapest arithmetic)" if wins["apply_matrix"] >= wins["rotate/matrix"] else ""
            lines.append(
                f"The measurement **agrees with the note** in {matw} of {spots}: a matrix path is fastest there{most}."
            )
        else:
            lines.append("The measurement is **split** between the quaternion and the matrix forms.")
    t = [d.time(k, n) for k in NOTE_FORMS]
    best = max(filter(None, (d.row(k, n)["efficiency"] for k in NOTE_FORMS)), default=None)
    lines.append(
        f"At N = {n_label(n)} float32 the four are within {max(t) / min(t) - 1:.0%} of each other while the best reaches "
        f"{num(best)} of the floor: their differences are small beside what every form leaves on the table, so this "
        "ranking reflects the present kernels and may change as they approach the floor."
    )
    ts = {k: d.time(k, n) for k in ("shared/rodrigues", "shared/matrix", "shared/sandwich")}
    if all(ts.values()):
        order = sorted(ts, key=ts.get)
        pp = {k: (d.flops[k.replace("shared", "rotate")]["per_point_shared"] or {}).get("flops") for k in ts}
        lines.append(
            "With one quaternion for all points the note's point is the matrix's: built once, R v costs "
            f"{pp['shared/matrix']} flops per point against the vector form's {pp['shared/rodrigues']} (even with its "
            f"quaternion-only part hoisted; the kernel recomputes it per point), for the same {d.bytes('shared')} B per "
            f"point. Measured at N = {n_label(n)} float32: " + ", ".join(f"`{k}` {num(ts[k] / n * 1e9, 3)} ns" for k in order)
            + " per point" + ("; the matrix is fastest, as the arithmetic predicts." if order[0] == "shared/matrix" else ".")
        )  # fmt: skip
    return "\n".join(lines)


def _accuracy(d: Doc) -> str:
    by = defaultdict(dict)
    for r in d.doc["accuracy"]["rows"]:
        by[r["case"]][r["dtype"]] = r
    header = ["case"] + [f"{dt} {w} (eps)" for dt in d.dtypes for w in ("max", "RMS")]
    rows = [
        [f"`{c}`"] + [num(per[dt][k]) if dt in per else "-" for dt in d.dtypes for k in ("max_eps", "rms_eps")]
        for c, per in by.items()
    ]
    return table(header, rows)


def _drift(d: Doc) -> str:
    marks = d.doc["drift"]["checkpoints"]
    show = [i for i, m in enumerate(marks) if m in (100, 10_000) or i == len(marks) - 1]
    rows = [[r["method"], "yes" if r["renormalize"] else "no", r["dtype"]] + [f"{r['median'][i]:.1e} ({r['max'][i]:.1e})" for i in show]
            for r in d.doc["drift"]["rows"]]  # fmt: skip
    return table(["product", "renormalised", "dtype"] + [f"after {marks[i]:,}" for i in show], rows)


def _notes(d: Doc) -> str:
    lines = [f"- `{c['name']}`: {c['note'].rstrip('.')}." for c in d.doc["cases"] if c["note"]]
    if slow := [c["name"] for c in d.doc["cases"] if c["tier"] == "slow"]:
        lines.append(f"- Measured up to N = {n_label(d.cfg['slow_max_n'])} and at N = {n_label(d.cfg['reference_n'])} only "
                     "(slow, or large temporaries): " + ", ".join(f"`{s}`" for s in slow) + ".")  # fmt: skip
    for dt in d.dtypes:
        alloc, best = d.time("reference/new-output", d.n, dt), d.fastest_form(d.n, dt)
        if alloc and best:
            out_bytes = 3 * d.k["itemsize"][dt] * d.n
            text = (f"- {dt}: a fresh `(N, 3)` output alone (`torch.empty_like(points).fill_(0)`, {b_label(out_bytes)}) "
                    f"takes {t_label(alloc)} at N = {n_label(d.n)}, {alloc / best:.0%} of the fastest method's {t_label(best)}.")  # fmt: skip
            if d.doc["device"] == "cpu" and out_bytes > d.k["mmap_threshold_bytes"]:
                text += (
                    f" Outputs this large are above glibc's largest mmap threshold ({d.k['mmap_threshold_bytes'] >> 20} MiB), "
                    "so each one is mapped fresh and page-faulted in on its first write, and unmapped when freed. The "
                    "floor's destination is allocated once and does not pay this; any out-of-place call does (torch's own ops included)."
                )
            lines.append(text)
    lines += [
        f"- **Skipped** `{s['case']}` ({s['suite']}, N = {n_label(s['n'])}, {s['dtype']}): {s['reason']}"
        for s in d.doc["skipped"]
    ]
    return "\n".join(lines)


def _endtoend(d: Doc) -> str:
    from .endtoend import markdown

    return "\n".join(markdown(d.doc["endtoend"])) + "\n" if d.doc["endtoend"] else ""


def markdown(doc: dict, plots: list[str]) -> str:
    """The whole report (``plots``: the PNG file names to link)."""
    d, cfg, m = Doc(doc), doc["config"], doc["machine"]
    git, cpus, busy = m["git"], m["usable_cpus"] or 1, m["other_cpu_load"]
    where = f"N = {n_label(d.n)}, float32" + (
        "" if doc["targets"]["at_reference"] else " (indicative: not the reference size)"
    )
    flags = ["`--quick`"] * cfg["quick"] + ["sizes " + ", ".join(n_label(n) for n in d.sizes)]
    flags += ["`--only " + ",".join(cfg["only"]) + "`"] if cfg["only"] else []
    fields = {
        "title": "GPU" + (f" ({m['cuda']['name']})" if m["cuda"] else "") if doc["device"] == "cuda" else "CPU",
        "kind": "the complete default run" if cfg["is_default"] else f"**a partial run** ({'; '.join(flags)})",
        "commit": (git["commit"] or "unknown")[:12] + (" (uncommitted changes)" if git["dirty"] else ""),
        "date": m["date_utc"],
        "duration": doc["duration_s"],
        "busy": "" if busy is None or busy <= 0.25 * cpus else (
            f"**The machine was busy during this run**: other processes kept {busy:.2f} of its {cpus} CPUs busy on "
            "average. Contention slows torch's multi-threaded ops (the floor's copy, the torch-based peers) most, so "
            "read efficiencies and ratios beside the 'spread' column and the per-size 'other load' rows.\n\n"),
        "partial": "" if cfg["is_default"] else (
            "Sizes or repeats differ from the default: the figures below are indicative, and the targets are "
            + ("evaluated at the reference size but with fewer samples." if doc["targets"]["at_reference"]
               else f"evaluated at N = {n_label(d.n)}, not {n_label(cfg['reference_n'])}.") + "\n\n"),
        "where": where, "targets": _targets(d), "machine": _machine(d), "traffic": _traffic_prose(d),
        "repeats": cfg["repeats"], "rounds": cfg["rounds"], "min_sample_ms": cfg["min_sample_s"] * 1e3,
        "sets": " On the card, consecutive calls cycle through several input sets so that together they exceed twice "
        "the L2." if doc["device"] == "cuda" else "",
        "bandwidth": _bandwidth(d), "n": n_label(d.n), "all_cases": _all_cases(d),
        "bars": "".join(f"![{p}]({p})\n\n" for p in plots if "bars" in p),
        "curves": "".join(f"![{p}]({p})\n\n" for p in plots if "bars" not in p),
        "sweep": _sweep(d), "slow_max_n": n_label(cfg["slow_max_n"]), "reference_n": n_label(cfg["reference_n"]),
        "caches": _caches(d), "ratios": _ratios(d), "codegen": _codegen(d), "dtype0": d.dtypes[0],
        "latency": _latency(d), "flops": _flops(d), "setup": _setup(d), "compose": _compose(d),
        "b_cq": d.bytes("compose_quaternion"), "b_cm": d.bytes("compose_matrix"), "verdict": _verdict(d),
        "acc_n": doc["accuracy"]["n"], "acc_ref": doc["accuracy"]["reference"], "acc_eps": doc["accuracy"]["reference_eps"],
        "accuracy": _accuracy(d), "steps": doc["drift"]["steps"], "angle": doc["drift"]["angle"],
        "chains": doc["drift"]["chains"], "drift": _drift(d), "endtoend": _endtoend(d), "notes": _notes(d),
    }  # fmt: skip
    return TEMPLATE.format(**fields)


# --- plots ----------------------------------------------------------------------------------

PANELS = (  # title, case groups, floor traffic
    ("one quaternion per point", ("form", "peer"), "forward"),
    ("one shared quaternion", ("shared", "shared-peer"), "shared"),
    ("forward + backward", ("grad", "grad-peer"), "forward_backward"),
)
LIBRARY = {"form", "out", "shared", "grad", "threads", "half", "graph"}


def target_line(doc: dict) -> tuple[float, str] | None:
    """The efficiency target the plots draw: the fastest method's bound at the reference N, from the JSON."""
    r = next((r for r in doc["targets"]["rows"] if r["id"] == "fastest_efficiency"), None)
    n = n_label(doc["config"]["reference_n"])
    return (r["threshold"], f"target at N={n} ({r['threshold']:g})") if r and r["threshold"] else None


def plots(doc: dict, out: Path, prefix: str) -> list[Path]:
    """``<p>-time_per_point.png`` and ``<p>-efficiency.png`` (log-log against N, per panel and dtype,
    the floor dotted) and ``<p>-bars.png`` (every case at the evaluation size)."""
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    d = Doc(doc)
    colors = [plt.get_cmap("tab10")(i) for i in range(10)] + [plt.get_cmap("Dark2")(i) for i in range(8)]
    aim = target_line(doc)
    where = doc["machine"]["cuda"]["name"] if doc["machine"]["cuda"] else doc["machine"]["cpu_model"]
    paths = []
    for key in ("time_per_point", "efficiency"):
        panels = [p for p in PANELS if any(d.case[c]["group"] in p[1] for c in d.names["sweep"])]
        fig, axes = plt.subplots(len(panels), len(d.dtypes), figsize=(7 * len(d.dtypes) + 2.6, 4.6 * len(panels)),
                                 squeeze=False, constrained_layout=True)  # fmt: skip
        for row, (title, groups, floor) in enumerate(panels):
            for col, dt in enumerate(d.dtypes):
                ax, lowest = axes[row][col], 1.0
                for i, c in enumerate(c for c in d.names["sweep"] if d.case[c]["group"] in groups):
                    pts = [
                        (n, r["ns_per_point"] if key != "efficiency" else r["efficiency"])
                        for n in d.sizes
                        if (r := d.row(c, n, dt))
                    ]
                    if pts := [(n, y) for n, y in pts if y is not None]:
                        lib = d.case[c]["group"] in LIBRARY
                        ax.plot(*zip(*pts), label=c, color=colors[i % len(colors)], linestyle="-" if lib else "--",
                                marker="o" if lib else "s", markersize=3.5, linewidth=1.6 if lib else 1.2)  # fmt: skip
                        lowest = min(lowest, *(y for _, y in pts))
                if key == "time_per_point":
                    if fl := [
                        (n, f["time_s"]["median"] / n * 1e9) for n in d.sizes if (f := d.floors.get((floor, n, dt)))
                    ]:
                        ax.plot(
                            *zip(*fl),
                            color="black",
                            linestyle=":",
                            linewidth=2.0,
                            label="floor (copy of the same bytes)",
                        )
                    ax.set_ylabel("time per point (ns)")
                else:
                    ax.axhline(1.0, color="black", linestyle=":", linewidth=1.5, label="floor (= 1)")
                    if row == 0 and aim:
                        ax.axhline(aim[0], color="gray", linestyle="-.", linewidth=1.0, label=aim[1])
                    ax.set_ylim(max(lowest / 1.5, 1e-4), 1.6)
                    ax.set_ylabel("efficiency (floor / time, log scale)")
                ax.set(xscale="log", yscale="log", xlabel="N (points)", title=f"{title}, {dt}")
                ax.grid(True, which="both", alpha=0.3)
                if col == len(d.dtypes) - 1 and ax.get_legend_handles_labels()[0]:  # outside the last panel
                    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        what = "time per point" if key == "time_per_point" else "efficiency"
        fig.suptitle(f"quatbatch {'GPU' if doc['device'] == 'cuda' else 'CPU'} benchmark: {what} against N ({where})")
        paths.append(out / f"{prefix}-{key}.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    fig, axes = plt.subplots(1, len(d.dtypes), figsize=(8 * len(d.dtypes), 9), squeeze=False, constrained_layout=True)
    order = list(d.k["groups"])
    for col, dt in enumerate(d.dtypes):
        rows = sorted((r for r in doc["results"] if r["suite"] == "sweep" and r["n"] == d.n and r["dtype"] == dt),
                      key=lambda r: (order.index(r["group"]), r["ns_per_point"]))  # fmt: skip
        ax = axes[0][col]
        if not rows:
            ax.set_visible(False)
            continue
        y = list(range(len(rows)))[::-1]
        ax.barh(y, [r["ns_per_point"] for r in rows], color=[colors[order.index(r["group"]) % 10] for r in rows])
        ax.set_yticks(y, [r["case"] for r in rows], fontsize=8)
        for yi, r in zip(y, rows):
            eff = f"  (eff {r['efficiency']:.2f})" if r["efficiency"] is not None else ""
            ax.text(r["ns_per_point"] * 1.05, yi, f"{r['ns_per_point']:.3g} ns{eff}", va="center", fontsize=7)
        if f := d.floors.get(("forward", d.n, dt)):
            ax.axvline(f["time_s"]["median"] / d.n * 1e9, color="black", linestyle=":", label="forward floor (copy)")
            ax.legend(fontsize=8, loc="lower right")
        ax.set(xscale="log", xlabel="time per point (ns, log scale)", title=f"N = {d.n:,}, {dt}")
        ax.set_xlim(right=max(r["ns_per_point"] for r in rows) * 6)
        ax.grid(True, axis="x", which="both", alpha=0.3)
    fig.suptitle("All cases at one size (colour: group; efficiency = floor / time against each case's own bytes)")
    paths.append(out / f"{prefix}-bars.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
