"""The report and plots, rendered from the result document alone: every constant they need is read from
the JSON, never from today's library, so ``--render`` re-creates a report byte for byte. The markdown's
prose is ``report_template.md``: raw figures are its ``{doc[...]}`` fields, tables and lists built here."""

from __future__ import annotations

import re
from pathlib import Path


def _sections(text: str) -> dict[str, str]:
    """The template file's sections by name: the text under each ``<!-- name -->`` line."""
    parts = re.split(r"^<!-- (\w+) -->\n", text.replace("\\\n", ""), flags=re.MULTILINE)
    return {name: body.rstrip("\n") for name, body in zip(parts[1::2], parts[2::2])}


TEXT = _sections(Path(__file__).with_name("report_template.md").read_text())
NOTE_FORMS = ("rotate/rodrigues", "rotate/sandwich", "rotate/matrix", "apply_matrix")


def n_label(n) -> str:
    """4000000 -> '4e6', 32000000 -> '3.2e7', 1000 -> '1e3', 64 -> '64', 1024 -> '1024'."""
    if n is None:
        return "-"
    e = len(str(n)) - 1
    return f"{n / 10**e:g}e{e}" if n >= 1000 and n % 10 ** (e - 1) == 0 else str(n)


def _unit(x, units, last):
    return "-" if x is None else next((f"{x / k:.3g} {u}" for u, k in units if x >= k), last(x))


def t_label(s) -> str:
    return _unit(s, (("s", 1.0), ("ms", 1e-3), ("us", 1e-6)), lambda s: f"{s / 1e-9:.3g} ns")


def b_label(b) -> str:
    return _unit(b, (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)), lambda b: f"{b:.0f} B")


def num(x, digits: int = 2) -> str:
    if x is None:
        return "-"
    if x != 0 and abs(x) >= 1e4:
        return f"{x:.{digits}g}"
    return f"{x:.1e}" if x != 0 and abs(x) < 10 ** -(digits + 1) else f"{x:.{digits}f}"


def ratio(a, b) -> str:
    return f"{a / b:.2f}" if a and b else ""


def table(header, rows) -> str:
    return "\n".join("| " + " | ".join(r) + " |" for r in [header, ["---"] * len(header), *rows])


def grid(header, keys, cols, cell, label=lambda k: f"`{k}`") -> str:
    """A table of ``cell(key, col)`` per key and column, without the keys whose cells are all empty."""
    rows = [[label(k)] + [cell(k, c) for c in cols] for k in keys]
    return table(header, [r for r in rows if any(r[1:])])


class Doc:
    """The result document with lookups by (case, n, dtype, suite)."""

    def __init__(self, doc: dict):
        self.doc, self.cfg, self.k = doc, doc["config"], doc["constants"]
        self.dtypes, self.sizes, self.n = self.cfg["dtypes"], self.cfg["sizes"], doc["targets"]["n"]
        self.rows = {(r["suite"], r["case"], r["n"], r["dtype"]): r for r in doc["results"]}
        self.floors = {(f["traffic"], f["n"], f["dtype"]): f for f in doc["floors"]}
        self.case, self.flops = {c["name"]: c for c in doc["cases"]}, {r["name"]: r for r in doc["flops"]}
        order = list(self.k["groups"])
        self.names = {}
        for s in ("sweep", "latency"):
            seen = dict.fromkeys(r["case"] for r in doc["results"] if r["suite"] == s)
            self.names[s] = sorted(seen, key=lambda c: order.index(self.case[c]["group"]))

    def row(self, case, n, dtype="float32", suite="sweep"):
        return self.rows.get((suite, case, n, dtype))

    def time(self, case, n, dtype="float32", suite="sweep"):
        r = self.row(case, n, dtype, suite)
        return r["time_s"]["median"] if r else None

    def ns(self, case, n, dtype="float32", empty="-") -> str:
        r = self.row(case, n, dtype)
        return num(r["ns_per_point"], 3) if r else empty

    def bytes(self, traffic: str, dtype: str = "float32") -> int:
        return round(sum(map(sum, self.k["traffic"][traffic]["passes"])) * self.k["itemsize"][dtype])

    def floor_ns(self, traffic, n, dtype):
        f = self.floors.get((traffic, n, dtype))
        return f and f["time_s"]["median"] / n * 1e9

    def fastest_form(self, n, dtype):
        return min(filter(None, (self.time(f"rotate/{m}", n, dtype) for m in self.k["methods"])), default=None)


def _traffic(d: Doc) -> str:
    def side(s: str, scale: float) -> str:  # "q4v3" -> "q 16 B + v 12 B"
        return " + ".join(
            f"{a} {float(k) * d.k['itemsize']['float32'] * scale:g} B" for a, k in re.findall(r"([A-Za-z]+)([\d.]+)", s)
        )

    out = []
    for key, t in d.k["traffic"].items():
        passes = (
            "{} read, {} written".format(*(side(s, t["scale"]) for s in p.split(">"))) for p in t["spec"].split(";")
        )
        out.append(f"{key.replace('_', ' ')}: {'; then '.join(passes)} ({d.bytes(key)} B)")
    return "; ".join(out)


def _targets(d: Doc) -> str:
    rows = []
    for r in d.doc["targets"]["rows"]:
        info = r["threshold"] is None
        result = "info" if info else {True: "**pass**", False: "**FAIL**", None: "n/a"}[r["passed"]]
        bound = "-" if info else f"{r['op']} {num(r['threshold'])}"
        detail = f"N={n_label(r['n'])}; {r['detail']}"
        rows.append([r["description"], num(r["value"]), bound, num(r["aim"]), result, detail])
    return table(["target", "measured", "bound", "aim", "result", "detail"], rows)


def _machine(d: Doc) -> dict:
    m, card = d.doc["machine"], ""
    times = lambda c: f" x{c['total_bytes'] // c['size_bytes']}" if c["total_bytes"] != c["size_bytes"] else ""  # noqa: E731
    caches = [f"L{c['level']} {b_label(c['size_bytes'])}{times(c)}" for c in m["caches"]]
    if c := m["cuda"]:
        card = f"- Card: **{c['name']}** (compute {c['capability']}, {b_label(c['memory_bytes'])}, L2 {b_label(c['l2_bytes'])}, "
        card += f"{c['multiprocessors']} SMs, CUDA {c['cuda_runtime']})\n"
    load = lambda x: "/".join(f"{v:.2f}" for v in x) if x else "-"  # noqa: E731
    return {
        "caches": ", ".join(caches) or "unknown", "memory": b_label(m["memory_bytes"]), "card": card, "v": m["versions"],
        "dirty": ", **with uncommitted changes**" if m["git"]["dirty"] else ", clean tree",
        "load0": load(m["load_average_start"]), "load1": load(m["load_average_end"]),
        "other": "-" if m["other_cpu_load"] is None else f"{m['other_cpu_load']:.2f}",
        "malloc": m["malloc_env"] or "none set (glibc defaults)", "argv": " ".join(["python -m benchmarks", *m["argv"]]),
    }  # fmt: skip


def _bandwidth(d: Doc) -> str:
    if not (fl := [f for f in d.doc["floors"] if f["traffic"] == "forward"]):
        return ""
    best, big = max(fl, key=lambda f: f["bandwidth_gbs"]), max(fl, key=lambda f: (f["n"], f["dtype"]))
    text = TEXT["bandwidth"].format(best=best, n=n_label(best["n"]), ws=b_label(best["working_set_bytes"]))
    if big is not best:
        text += TEXT["bandwidth_largest"].format(big=big, n=n_label(big["n"]))
    return text + ".\n"


def _per_dtype(d: Doc, *what) -> list[str]:
    return [f"{dt} {w}" for dt in d.dtypes for w in what]


def _all_cases(d: Doc) -> str:
    n, rows = d.n, []
    for c in [*d.names["sweep"], None]:  # None: the forward floor
        got = {dt: d.row(c, n, dt) if c else d.floors.get(("forward", n, dt)) for dt in d.dtypes}
        if not any(got.values()):
            continue
        row = [f"`{c}`", d.case[c]["group"]] if c else ["floor (copy of the forward bytes)", "floor"]
        for dt, r in got.items():
            f = d.fastest_form(n, dt)
            if r is None or c is None:
                row += [t_label(r["time_s"]["median"] / n), "1.00", "-"] if r else ["-", "-", "-"]
            else:
                rel = f"{r['time_s']['median'] / f:.2f}x" if f else "-"
                row += [t_label(r["ns_per_point"] * 1e-9), num(r["efficiency"]), rel]
        r = got.get("float32") or next(r for r in got.values() if r)
        t = r["time_s"]
        ws = f"{b_label(r['working_set_bytes'])} ({r['cache_level']})" if r["working_set_bytes"] else "-"
        rows.append(row + [f"{(t['p75'] - t['p25']) / t['median']:.0%} ({t['samples']})", ws])
    header = ["case", "group", *_per_dtype(d, "per point", "efficiency", "vs fastest form")]
    return table(header + ["spread", "working set (float32)"], rows)


def _sweep(d: Doc) -> str:
    header, out = ["case"] + [n_label(n) for n in d.sizes], []
    labels = {"floor": "floor (copy, forward bytes)", "load": "other load (CPUs busy with other processes)"}
    for dt in d.dtypes:

        def ns(c, n, dt=dt):
            if c not in labels:
                return d.ns(c, n, dt, "")
            if not (f := d.floors.get(("forward", n, dt))):
                return ""
            if c == "floor":
                return num(d.floor_ns("forward", n, dt), 3)
            return "" if f["other_load"] is None else num(f["other_load"])

        def eff(c, n, dt=dt):
            return "" if (r := d.row(c, n, dt)) is None or r["efficiency"] is None else num(r["efficiency"])

        keys, label = [*d.names["sweep"], *labels], lambda c: labels.get(c, f"`{c}`")
        out += [f"### {dt}: nanoseconds per point", grid(header, keys, d.sizes, ns, label)]
        out += [f"### {dt}: efficiency (floor / time)", grid(header, d.names["sweep"], d.sizes, eff)]
    return "\n\n".join(out) + "\n\n"


def _working_sets(d: Doc) -> str:
    def cell(n, dt):
        f = d.floors.get(("forward", n, dt))
        return f"{b_label(f['working_set_bytes'])} ({f['cache_level']})" if f else "-"

    return grid(["N", *d.dtypes], d.sizes, d.dtypes, cell, n_label)


def _ratios(d: Doc) -> str:
    m0, ms = d.k["default_method"], d.k["methods"]
    pairs = [(f"`shared/{m}` speed-up over `points @ R.T`", "shared-peer/points@R.T", f"shared/{m}") for m in ms]
    pairs += [(f"`grad/{m}` / `rotate/{m}` (fwd+bwd / fwd)", f"grad/{m}", f"rotate/{m}") for m in ms]
    pairs += [(f"1 thread / default threads (`{m0}`)", f"threads/{m0}@1", f"rotate/{m0}")]
    pairs += [(f"`grad-peer/isaaclab-style` / `grad/{m0}`", "grad-peer/isaaclab-style", f"grad/{m0}")]
    keys = [(dt, *p) for dt in d.dtypes for p in pairs]
    cell = lambda k, n: ratio(d.time(k[2], n, k[0]), d.time(k[3], n, k[0]))  # noqa: E731
    return grid(["ratio"] + [n_label(n) for n in d.sizes], keys, d.sizes, cell, lambda k: f"{k[0]}: {k[1]}")


def _codegen(d: Doc) -> str:
    rows = []
    for r in d.doc["codegen"]:
        row = [f"`{r['case']}`", f"{r['packed']} / {r['scalar']}" if r["packed"] is not None else "n/a"]
        for dt in d.dtypes:
            t = d.time(r["case"], d.n, dt)
            row += [t_label(t / d.n) if t else "", ratio(t, d.time("codegen/library", d.n, dt))]
        rows.append(row)
    header = ["variant", "packed / scalar instructions", *_per_dtype(d, "per point", "time / library's")]
    return TEXT["codegen"].format(table=table(header, rows)) + "\n\n" if rows else ""


def _latency(d: Doc) -> str:
    sizes, dt, names = d.cfg["latency_sizes"], d.dtypes[0], d.names["latency"]
    cell = lambda c, n: t_label(d.time(c, n, dt, "latency"))  # noqa: E731
    return grid(["case"] + [f"N = {n}" for n in sizes], names, sizes, cell) if names else "(not measured)"


def _counts(r: dict, *keys) -> list[str]:
    return [f"`{r['name']}` ({r['label']})"] + [str(r["compiled"][k]) for k in keys] + [f"**{r['compiled']['flops']}**"]


def _flops(d: Doc) -> str:
    shown, rows = sorted({max((s for s in d.sizes if s <= 100_000), default=min(d.sizes)), d.n} - {None}), []
    for r in (r for r in d.doc["flops"] if r["name"].startswith(("rotate", "apply"))):
        row = _counts(r, "mul", "add", "div")
        row.insert(4, f"{r['compiled']['sqrt']}/{r['compiled']['trig']}")
        shared = r["per_point_shared"]
        row += [str(r["zeros_folded"]["flops"]), str(shared["flops"]) if shared else "-"]
        row += [str(d.bytes((d.case.get(r["name"]) or {}).get("traffic") or "forward"))]
        rows.append(row + [d.ns(r["name"], x) for x in shown])
    header = ["form", "mul", "add", "div", "sqrt/trig", "flops", "zeros folded", "shared q", "bytes/pt f32"]
    return table(header + [f"f32 ns/pt at N={n_label(x)}" for x in shown], rows)


def _compose(d: Doc) -> tuple[str, str]:
    c = [d.flops[k]["compiled"] | {"name": k} for k in ("to_matrix", "to_matrix+unit")]
    setup = "; ".join(f"`{r['name']}` {r['mul']} mul + {r['add']} add + {r['div']} div" for r in c)
    measured = [s for s in d.sizes if d.row("compose/quaternion", s)]
    size, rows = d.n if d.n in measured else max(measured, default=None), []
    for k in ("compose/quaternion", "compose/matrix", "renormalize/quaternion", "renormalize/matrix"):
        m = d.row(k, size) if size else None
        rows.append(_counts(d.flops[k], "mul", "add", "div", "sqrt") + [d.ns(k, size), num(m and m["efficiency"])])
    header = ["operation", "mul", "add", "div", "sqrt", "flops", f"f32 ns each at N={n_label(size)}", "efficiency"]
    return setup, table(header, rows)


def _verdict(d: Doc) -> str:
    n, f = d.n, {k: d.flops[k]["compiled"]["flops"] for k in NOTE_FORMS}
    if not all(d.time(k, n) for k in NOTE_FORMS):
        return TEXT["verdict_missing"]
    q, mat = d.k["itemsize"]["float32"] * 4, d.k["itemsize"]["float32"] * 9
    lines = [TEXT["verdict"].format(f=f, forward=d.bytes("forward"), matrix=d.bytes("matrix"), mat=mat, q=q)]
    wins, spots = dict.fromkeys(NOTE_FORMS, 0), 0
    for dt in d.dtypes:
        if all((t := {k: d.time(k, n, dt) for k in NOTE_FORMS}).values()):
            order = ", ".join(f"`{k}` {d.ns(k, n, dt)} ns" for k in sorted(t, key=t.get))
            lines.append(TEXT["verdict_measured"].format(n=n_label(n), dtype=dt, order=order))
        for size in (s for s in d.sizes if s >= 100_000):  # where per-call costs no longer dominate
            if all((t := {k: d.time(k, size, dt) for k in NOTE_FORMS}).values()):
                wins[min(t, key=t.get)] += 1
                spots += 1
    quat, matw = wins["rotate/rodrigues"] + wins["rotate/sandwich"], wins["rotate/matrix"] + wins["apply_matrix"]
    if spots:
        counts = ", ".join(f"`{k}` {wins[k]}" for k in NOTE_FORMS)
        lines.append(TEXT["verdict_wins"].format(spots=spots, counts=counts))
        most = " (mostly R given, the cheapest arithmetic)" if wins["apply_matrix"] >= wins["rotate/matrix"] else ""
        which = "quaternion" if quat > matw else "matrix" if matw > quat else "split"
        lines.append(TEXT[f"verdict_{which}"].format(quat=quat, mat=matw, spots=spots, f=f, most=most))
    t = [d.time(k, n) for k in NOTE_FORMS]
    best = max(filter(None, (d.row(k, n)["efficiency"] for k in NOTE_FORMS)), default=None)
    lines.append(TEXT["verdict_close"].format(n=n_label(n), spread=max(t) / min(t) - 1, best=num(best)))
    if all((ts := {k: d.time(k, n) for k in ("shared/rodrigues", "shared/matrix", "shared/sandwich")}).values()):
        order = sorted(ts, key=ts.get)
        pp = {k: (d.flops[k.replace("shared", "rotate")]["per_point_shared"] or {}).get("flops") for k in ts}
        times = ", ".join(f"`{k}` {num(ts[k] / n * 1e9, 3)} ns" for k in order)
        end = "; the matrix is fastest, as the arithmetic predicts." if order[0] == "shared/matrix" else "."
        fields = {"pp": pp, "bytes": d.bytes("shared"), "n": n_label(n), "times": times, "end": end}
        lines.append(TEXT["verdict_shared"].format(**fields))
    return "\n".join(lines + _pose_verdict(d))


def _pose_verdict(d: Doc) -> list[str]:
    """The note's claim for rigid transforms: R(q) v + t in the three forms against the 4x4 product."""
    n, default = d.n, d.k["default_method"]
    cases = {f"poses/transform-{m}": f"poses/transform{'' if m == default else '-' + m}+out" for m in d.k["methods"]}
    cases |= {k: k + "+out" for k in ("poses/apply_homogeneous", "poses/dual_quaternion_transform")}
    if not all(k in d.flops for k in cases) or not all(d.time(c, n) for c in cases.values()):
        return []
    t = {k: d.time(c, n) for k, c in cases.items()}
    order = ", ".join(f"`{cases[k]}` {num(t[k] / n * 1e9, 3)} ns" for k in sorted(t, key=t.get))
    counts = ", ".join(f"{k.split('/')[1]} {d.flops[k]['compiled']['flops']}" for k in cases)
    best, peer = min(t, key=t.get), d.time("poses-peer/transform-4x4-pytorch3d-style", n)
    verdict = "agrees with the note" if best == "poses/apply_homogeneous" else "disagrees with the note"
    fields = {k: d.bytes(k) for k in ("pose", "homogeneous", "dual")} | {"counts": counts, "order": order}
    fields |= {"n": n_label(n), "verdict": verdict, "best": cases[best], "peer": num(peer and peer / n * 1e9, 3)}
    return [TEXT["verdict_pose"].format(**fields)]


def _accuracy(d: Doc) -> tuple[str, str]:
    by: dict = {}
    for r in d.doc["accuracy"]["rows"]:
        by.setdefault(r["case"], {})[r["dtype"]] = r
    cols = [(dt, w) for dt in d.dtypes for w in ("max", "rms")]
    cell = lambda c, k: num(by[c][k[0]][f"{k[1]}_eps"]) if k[0] in by[c] else "-"  # noqa: E731
    acc = grid(["case", *(f"{dt} {w.replace('rms', 'RMS')} (eps)" for dt, w in cols)], by, cols, cell)
    marks, rows = d.doc["drift"]["checkpoints"], d.doc["drift"]["rows"]
    show = [i for i, m in enumerate(marks) if m in (100, 10_000) or i == len(marks) - 1]
    cell = lambda r, i: f"{r['median'][i]:.1e} ({r['max'][i]:.1e})"  # noqa: E731
    label = lambda r: f"{r['method']} | {'yes' if r['renormalize'] else 'no'} | {r['dtype']}"  # noqa: E731
    header = ["product", "renormalised", "dtype", *(f"after {marks[i]:,}" for i in show)]
    return acc, grid(header, rows, show, cell, label)


def _notes(d: Doc) -> str:
    lines = [f"- `{c['name']}`: {c['note'].rstrip('.')}." for c in d.doc["cases"] if c["note"]]
    if slow := ", ".join(f"`{c['name']}`" for c in d.doc["cases"] if c["tier"] == "slow"):
        top, ref = n_label(d.cfg["slow_max_n"]), n_label(d.cfg["reference_n"])
        lines.append(TEXT["note_slow"].format(top=top, ref=ref, slow=slow))
    if upto := ", ".join(f"`{c['name']}`" for c in d.doc["cases"] if c["tier"] == "upto"):
        lines.append(TEXT["note_upto"].format(top=n_label(d.cfg["slow_max_n"]), upto=upto))
    for dt in d.dtypes:
        alloc, best = d.time("reference/new-output", d.n, dt), d.fastest_form(d.n, dt)
        if alloc and best:
            size, mmap = 3 * d.k["itemsize"][dt] * d.n, d.k["mmap_threshold_bytes"]  # the (N, 3) result
            fields = {"dtype": dt, "size": b_label(size), "alloc": t_label(alloc), "n": n_label(d.n)}
            line = TEXT["note_output"].format(**fields, share=alloc / best, best=t_label(best))
            if d.doc["device"] == "cpu" and size > mmap:
                line += " " + TEXT["note_mmap"].format(mib=mmap >> 20)
            lines.append(line)
    for s in d.doc["skipped"]:
        lines.append(f"- **Skipped** `{s['case']}` ({s['suite']}, N = {n_label(s['n'])}, {s['dtype']}): {s['reason']}")
    return "\n".join(lines)


def markdown(doc: dict, plots: list[str]) -> str:
    """The whole report (``plots``: the PNG file names to link)."""
    from .endtoend import markdown as endtoend

    d, cfg, m = Doc(doc), doc["config"], doc["machine"]
    cpus, busy, at_ref = m["usable_cpus"] or 1, m["other_cpu_load"], doc["targets"]["at_reference"]
    flags = ["`--quick`"] * cfg["quick"] + ["sizes " + ", ".join(n_label(n) for n in d.sizes)]
    flags += ["`--only " + ",".join(cfg["only"]) + "`"] if cfg["only"] else []
    at = (
        "the reference size but with fewer samples"
        if at_ref
        else f"N = {n_label(d.n)}, not {n_label(cfg['reference_n'])}"
    )
    setup, compose = _compose(d)
    accuracy, drift = _accuracy(d)
    fields = {
        "doc": doc, "m": m, "cfg": cfg, "acc": doc["accuracy"], "drift": doc["drift"], **_machine(d),
        "title": f"GPU ({m['cuda']['name']})" if m["cuda"] else "GPU" if doc["device"] == "cuda" else "CPU",
        "kind": "the complete default run" if cfg["is_default"] else f"**a partial run** ({'; '.join(flags)})",
        "commit": (m["git"]["commit"] or "unknown")[:12] + (" (uncommitted changes)" if m["git"]["dirty"] else ""),
        "busy": TEXT["busy"].format(load=busy, cpus=cpus) + "\n\n" if busy is not None and busy > 0.25 * cpus else "",
        "partial": "" if cfg["is_default"] else TEXT["partial"].format(at=at) + "\n\n",
        "where": f"N = {n_label(d.n)}, float32" + ("" if at_ref else " (indicative: not the reference size)"),
        "targets": _targets(d), "traffic": _traffic(d), "sample_ms": cfg["min_sample_s"] * 1e3,
        "sets": " " + TEXT["sets"] if doc["device"] == "cuda" else "",
        "bandwidth": _bandwidth(d), "n": n_label(d.n), "all_cases": _all_cases(d),
        "bars": "".join(f"![{p}]({p})\n\n" for p in plots if "bars" in p),
        "curves": "".join(f"![{p}]({p})\n\n" for p in plots if "bars" not in p),
        "sweep": _sweep(d), "slow_max_n": n_label(cfg["slow_max_n"]), "reference_n": n_label(cfg["reference_n"]),
        "working_sets": _working_sets(d), "ratios": _ratios(d), "codegen": _codegen(d), "dtype0": d.dtypes[0],
        "latency": _latency(d), "flops": _flops(d), "setup": setup, "rv": d.flops["apply_matrix"]["compiled"],
        "compose": compose, "b_cq": d.bytes("compose_quaternion"), "b_cm": d.bytes("compose_matrix"),
        "verdict": _verdict(d), "accuracy": accuracy, "drift_table": drift, "notes": _notes(d),
        "endtoend": endtoend(doc["endtoend"]) + "\n\n" if doc["endtoend"] else "",
    }  # fmt: skip
    return TEXT["report"].format(**fields) + "\n"


PANELS = (  # title, case groups, floor traffic
    ("one quaternion per point", ("form", "peer"), "forward"),
    ("one shared quaternion", ("shared", "shared-peer"), "shared"),
    ("forward + backward", ("grad", "grad-peer"), "forward_backward"),
)
DOTTED = {"color": "black", "linestyle": ":"}  # the floor in every plot
LIBRARY = {"form", "out", "shared", "grad", "threads", "half", "graph"}


def target_line(doc: dict) -> tuple[float, str] | None:
    """The efficiency target the plots draw: the fastest method's bound at the reference N, from the JSON."""
    r = next((r for r in doc["targets"]["rows"] if r["id"] == "fastest_efficiency"), None)
    n = n_label(doc["config"]["reference_n"])
    return (r["threshold"], f"target at N={n} ({r['threshold']:g})") if r and r["threshold"] else None


def plots(doc: dict, out: Path, prefix: str) -> list[Path]:
    """``<p>-time_per_point.png``, ``<p>-efficiency.png`` (log-log against N, per panel and dtype, the floor
    dotted) and ``<p>-bars.png`` (every case at the evaluation size, by dtype)."""
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    d, paths, aim = Doc(doc), [], target_line(doc)
    colors = [plt.get_cmap("tab10")(i) for i in range(10)] + [plt.get_cmap("Dark2")(i) for i in range(8)]
    where = doc["machine"]["cuda"]["name"] if doc["machine"]["cuda"] else doc["machine"]["cpu_model"]
    panels = [p for p in PANELS if any(d.case[c]["group"] in p[1] for c in d.names["sweep"])] or PANELS[:1]

    def save(fig, name):
        paths.append(out / f"{prefix}-{name}.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)

    for key in ("time_per_point", "efficiency"):
        eff, size = key == "efficiency", (7 * len(d.dtypes) + 2.6, 4.6 * len(panels))
        fig, axes = plt.subplots(len(panels), len(d.dtypes), figsize=size, squeeze=False, constrained_layout=True)
        for row, (title, groups, floor) in enumerate(panels):
            for col, dt in enumerate(d.dtypes):
                ax, lowest = axes[row][col], 1.0
                for i, c in enumerate(c for c in d.names["sweep"] if d.case[c]["group"] in groups):
                    ys = [(n, r[key if eff else "ns_per_point"]) for n in d.sizes if (r := d.row(c, n, dt))]
                    if pts := [(n, y) for n, y in ys if y is not None]:
                        lib = d.case[c]["group"] in LIBRARY
                        style = {"linestyle": "-" if lib else "--", "marker": "o" if lib else "s"}
                        style |= {"linewidth": 1.6 if lib else 1.2, "color": colors[i % len(colors)]}
                        ax.plot(*zip(*pts), label=c, markersize=3.5, **style)
                        lowest = min(lowest, *(y for _, y in pts))
                if eff:
                    ax.axhline(1.0, **DOTTED, linewidth=1.5, label="floor (= 1)")
                    if row == 0 and aim:
                        ax.axhline(aim[0], color="gray", linestyle="-.", linewidth=1.0, label=aim[1])
                    ax.set_ylim(max(lowest / 1.5, 1e-4), 1.6)
                elif fl := [(n, y) for n in d.sizes if (y := d.floor_ns(floor, n, dt))]:
                    ax.plot(*zip(*fl), **DOTTED, linewidth=2.0, label="floor (copy of the same bytes)")
                ylabel = "efficiency (floor / time, log scale)" if eff else "time per point (ns)"
                ax.set(xscale="log", yscale="log", xlabel="N (points)", ylabel=ylabel, title=f"{title}, {dt}")
                ax.grid(True, which="both", alpha=0.3)
                if col == len(d.dtypes) - 1 and ax.get_legend_handles_labels()[0]:  # outside the last panel
                    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        what = key.replace("_", " ")
        fig.suptitle(f"quatbatch {'GPU' if doc['device'] == 'cuda' else 'CPU'} benchmark: {what} against N ({where})")
        save(fig, key)
    fig, axes = plt.subplots(1, len(d.dtypes), figsize=(8 * len(d.dtypes), 9), squeeze=False, constrained_layout=True)
    order = list(d.k["groups"])
    for ax, dt in zip(axes[0], d.dtypes):
        rows = [r for r in doc["results"] if r["suite"] == "sweep" and r["n"] == d.n and r["dtype"] == dt]
        rows.sort(key=lambda r: (order.index(r["group"]), r["ns_per_point"]))
        if not rows:
            ax.set_visible(False)
            continue
        y = list(range(len(rows)))[::-1]
        ax.barh(y, [r["ns_per_point"] for r in rows], color=[colors[order.index(r["group"]) % 10] for r in rows])
        ax.set_yticks(y, [r["case"] for r in rows], fontsize=8)
        for yi, r in zip(y, rows):
            eff = f"  (eff {r['efficiency']:.2f})" if r["efficiency"] is not None else ""
            ax.text(r["ns_per_point"] * 1.05, yi, f"{r['ns_per_point']:.3g} ns{eff}", va="center", fontsize=7)
        if x := d.floor_ns("forward", d.n, dt):
            ax.axvline(x, **DOTTED, label="forward floor (copy)")
            ax.legend(fontsize=8, loc="lower right")
        ax.set(xscale="log", xlabel="time per point (ns, log scale)", title=f"N = {d.n:,}, {dt}")
        ax.set_xlim(right=max(r["ns_per_point"] for r in rows) * 6)
        ax.grid(True, axis="x", which="both", alpha=0.3)
    fig.suptitle("All cases at one size (colour: group; efficiency = floor / time against each case's own bytes)")
    save(fig, "bars")
    return paths
