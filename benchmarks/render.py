"""The report and plots, rendered from the result document alone: every constant they need is read from
the JSON, never from today's library, so ``--render`` re-creates a report byte for byte. The prose is
``report_template.md``; this module builds its tables and picks its sentences."""

from __future__ import annotations

import re
import shlex
import string
from pathlib import Path


def _sections(text: str) -> dict[str, str]:
    """The template's sections by name: the text under each ``<!-- name -->`` line."""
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


def _unit(x, *units) -> str:
    """``x`` in the largest of ``units`` ((name, size), largest first) it reaches, else the last."""
    if x is None:
        return "-"
    name, size = next((u for u in units if x >= u[1]), units[-1])
    return f"{x / size:.3g} {name}"


def t_label(s) -> str:
    return _unit(s, ("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9))


def b_label(b) -> str:
    return _unit(b, ("GB", 1e9), ("MB", 1e6), ("kB", 1e3), ("B", 1))


class _Formatter(string.Formatter):
    """``str.format`` with the template's conversions: ``!n`` a size (4e6), ``!t`` seconds, ``!b`` bytes."""

    def convert_field(self, value, conversion):
        label = {"n": n_label, "t": t_label, "b": b_label}.get(conversion or "")
        return label(value) if label else super().convert_field(value, conversion)


def fill(section: str, **fields) -> str:
    """The template's ``section`` with ``fields`` filled in."""
    return _Formatter().format(TEXT[section], **fields)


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
    """The result document with lookups by (case, N, dtype, suite), and one method per generated part."""

    def __init__(self, doc: dict):
        self.doc, self.cfg, self.k = doc, doc["config"], doc["constants"]
        self.dtypes, self.sizes, self.n = self.cfg["dtypes"], self.cfg["sizes"], doc["targets"]["n"]
        self.rows = {(r["suite"], r["case"], r["n"], r["dtype"]): r for r in doc["results"]}
        self.floors = {(f["traffic"], f["n"], f["dtype"]): f for f in doc["floors"]}
        self.case, self.flops = {c["name"]: c for c in doc["cases"]}, {r["name"]: r for r in doc["flops"]}
        order, self.names = list(self.k["groups"]), {}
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

    def traffic(self) -> str:
        """Each traffic pattern's bytes per point in float32, operand by operand."""
        item, out = self.k["itemsize"]["float32"], []
        for key, t in self.k["traffic"].items():
            passes = []
            for p in t["spec"].split(";"):  # "q4 v3 > out3" -> "q 16 B + v 12 B read, out 12 B written"
                sides = [re.findall(r"([A-Za-z]+)([\d.]+)", s) for s in p.split(">")]
                read, written = (" + ".join(f"{a} {float(k) * item * t['scale']:g} B" for a, k in s) for s in sides)
                passes.append(f"{read} read, {written} written")
            out.append(f"{key.replace('_', ' ')}: {'; then '.join(passes)} ({self.bytes(key)} B)")
        return "; ".join(out)

    def targets(self) -> str:
        rows = []
        for r in self.doc["targets"]["rows"]:
            info = r["threshold"] is None
            result = "info" if info else {True: "**pass**", False: "**FAIL**", None: "n/a"}[r["passed"]]
            bound, detail = "-" if info else f"{r['op']} {num(r['threshold'])}", f"N={n_label(r['n'])}; {r['detail']}"
            rows.append([r["description"], num(r["value"]), bound, num(r["aim"]), result, detail])
        return table(["target", "measured", "bound", "aim", "result", "detail"], rows)

    def machine(self) -> dict:
        m, caches = self.doc["machine"], []
        for c in m["caches"]:
            times = f" x{c['total_bytes'] // c['size_bytes']}" if c["total_bytes"] != c["size_bytes"] else ""
            caches.append(f"L{c['level']} {b_label(c['size_bytes'])}{times}")

        def load(x):
            return "/".join(f"{v:.2f}" for v in x) if x else "-"

        return {
            "caches": ", ".join(caches) or "unknown", "v": m["versions"], "load0": load(m["load_average_start"]),
            "card": fill("card", c=m["cuda"]) + "\n" if m["cuda"] else "", "load1": load(m["load_average_end"]),
            "dirty": ", **with uncommitted changes**" if m["git"]["dirty"] else ", clean tree",
            "other": "-" if m["other_cpu_load"] is None else f"{m['other_cpu_load']:.2f}",
            "malloc": m["malloc_env"] or "none set (glibc defaults)", "argv": " ".join(["python -m benchmarks", *m["argv"]]),
        }  # fmt: skip

    def bandwidth(self) -> str:
        if not (fl := [f for f in self.doc["floors"] if f["traffic"] == "forward"]):
            return ""
        best, big = max(fl, key=lambda f: f["bandwidth_gbs"]), max(fl, key=lambda f: (f["n"], f["dtype"]))
        return fill("bandwidth", best=best) + (fill("bandwidth_largest", big=big) if big is not best else "") + ".\n"

    def all_cases(self) -> str:
        n, rows = self.n, []
        for c in [*self.names["sweep"], None]:  # None: the forward floor
            got = {dt: self.row(c, n, dt) if c else self.floors.get(("forward", n, dt)) for dt in self.dtypes}
            if not any(got.values()):
                continue
            row = [f"`{c}`", self.case[c]["group"]] if c else ["floor (copy of the forward bytes)", "floor"]
            for dt, r in got.items():
                if r is None or c is None:
                    row += [t_label(r["time_s"]["median"] / n), "1.00", "-"] if r else ["-", "-", "-"]
                else:
                    rel = f"{r['time_s']['median'] / f:.2f}x" if (f := self.fastest_form(n, dt)) else "-"
                    row += [t_label(r["ns_per_point"] * 1e-9), num(r["efficiency"]), rel]
            r = got.get("float32") or next(r for r in got.values() if r)
            t, ws = r["time_s"], r["working_set_bytes"]
            ws = f"{b_label(ws)} ({r['cache_level']})" if ws else "-"
            rows.append(row + [f"{(t['p75'] - t['p25']) / t['median']:.0%} ({t['samples']})", ws])
        header = [
            "case",
            "group",
            *(f"{dt} {w}" for dt in self.dtypes for w in ("per point", "efficiency", "vs fastest form")),
        ]
        return table(header + ["spread", "working set (float32)"], rows)

    def sweep(self) -> str:
        """Per dtype: time per point of every case against N, with the forward floor, its working set and the
        other load as rows; then the efficiencies."""
        header, out = ["case"] + [n_label(n) for n in self.sizes], []
        labels = {
            "floor": "floor (copy, forward bytes)",
            "working set": "forward working set (smallest cache level holding it)",
            "load": "other load (CPUs busy with other processes)",
        }
        for dt in self.dtypes:

            def ns(c, n, dt=dt):
                if c not in labels:
                    return self.ns(c, n, dt, "")
                if not (f := self.floors.get(("forward", n, dt))):
                    return ""
                if c == "floor":
                    return num(self.floor_ns("forward", n, dt), 3)
                if c == "working set":
                    return f"{b_label(f['working_set_bytes'])} ({f['cache_level']})"
                return "" if f["other_load"] is None else num(f["other_load"])

            def eff(c, n, dt=dt):
                return "" if (r := self.row(c, n, dt)) is None or r["efficiency"] is None else num(r["efficiency"])

            keys, label = [*self.names["sweep"], *labels], lambda c: labels.get(c, f"`{c}`")
            out += [f"### {dt}: nanoseconds per point", grid(header, keys, self.sizes, ns, label)]
            out += [f"### {dt}: efficiency (floor / time)", grid(header, self.names["sweep"], self.sizes, eff)]
        return "\n\n".join(out) + "\n\n"

    def ratios(self) -> str:
        m0, ms = self.k["default_method"], self.k["methods"]
        pairs = [(f"`shared/{m}` speed-up over `points @ R.T`", "shared-peer/points@R.T", f"shared/{m}") for m in ms]
        pairs += [(f"`grad/{m}` / `rotate/{m}` (fwd+bwd / fwd)", f"grad/{m}", f"rotate/{m}") for m in ms]
        pairs += [(f"1 thread / default threads (`{m0}`)", f"threads/{m0}@1", f"rotate/{m0}")]
        pairs += [(f"`grad-peer/isaaclab-style` / `grad/{m0}`", "grad-peer/isaaclab-style", f"grad/{m0}")]
        keys = [(dt, *p) for dt in self.dtypes for p in pairs]

        def cell(k, n):
            return ratio(self.time(k[2], n, k[0]), self.time(k[3], n, k[0]))

        return grid(["ratio"] + [n_label(n) for n in self.sizes], keys, self.sizes, cell, lambda k: f"{k[0]}: {k[1]}")

    def codegen(self) -> str:
        rows = []
        for r in self.doc["codegen"]:
            row = [f"`{r['case']}`", f"{r['packed']} / {r['scalar']}" if r["packed"] is not None else "n/a"]
            for dt in self.dtypes:
                t = self.time(r["case"], self.n, dt)
                row += [t_label(t / self.n) if t else "", ratio(t, self.time("codegen/library", self.n, dt))]
            rows.append(row)
        header = [
            "variant",
            "packed / scalar instructions",
            *(f"{dt} {w}" for dt in self.dtypes for w in ("per point", "time / library's")),
        ]
        return fill("codegen", table=table(header, rows)) + "\n\n" if rows else ""

    def latency(self) -> str:
        sizes, dt, names = self.cfg["latency_sizes"], self.dtypes[0], self.names["latency"]
        cell = lambda c, n: t_label(self.time(c, n, dt, "latency"))  # noqa: E731
        return grid(["case"] + [f"N = {n}" for n in sizes], names, sizes, cell) if names else "(not measured)"

    @staticmethod
    def counts(r: dict, *keys) -> list[str]:
        c = r["compiled"]
        return [f"`{r['name']}` ({r['label']})", *(str(c[k]) for k in keys), f"**{c['flops']}**"]

    def flop_table(self) -> str:
        shown = sorted({max((s for s in self.sizes if s <= 100_000), default=min(self.sizes)), self.n} - {None})
        rows = []
        for r in (r for r in self.doc["flops"] if r["name"].startswith(("rotate", "apply"))):
            row, c, shared = self.counts(r, "mul", "add", "div"), r["compiled"], r["per_point_shared"]
            row.insert(4, f"{c['sqrt']}/{c['trig']}")
            row += [str(r["zeros_folded"]["flops"]), str(shared["flops"]) if shared else "-"]
            row += [str(self.bytes((self.case.get(r["name"]) or {}).get("traffic") or "forward"))]
            rows.append(row + [self.ns(r["name"], x) for x in shown])
        header = ["form", "mul", "add", "div", "sqrt/trig", "flops", "zeros folded", "shared q", "bytes/pt f32"]
        return table(header + [f"f32 ns/pt at N={n_label(x)}" for x in shown], rows)

    def compose(self) -> tuple[str, str]:
        c = [self.flops[k]["compiled"] | {"name": k} for k in ("to_matrix", "to_matrix+unit")]
        setup = "; ".join(f"`{r['name']}` {r['mul']} mul + {r['add']} add + {r['div']} div" for r in c)
        measured = [s for s in self.sizes if self.row("compose/quaternion", s)]
        size, rows = self.n if self.n in measured else max(measured, default=None), []
        for k in ("compose/quaternion", "compose/matrix", "renormalize/quaternion", "renormalize/matrix"):
            eff = (self.row(k, size) or {}).get("efficiency") if size else None
            rows.append(self.counts(self.flops[k], "mul", "add", "div", "sqrt") + [self.ns(k, size), num(eff)])
        header = ["operation", "mul", "add", "div", "sqrt", "flops", f"f32 ns each at N={n_label(size)}", "efficiency"]
        return setup, table(header, rows)

    def verdict(self) -> str:
        """The note's claim (the matrix is the efficient form) against this run's counts and times."""
        n, f = self.n, {k: self.flops[k]["compiled"]["flops"] for k in NOTE_FORMS}
        if not all(self.time(k, n) for k in NOTE_FORMS):
            return TEXT["verdict_missing"]
        q, mat = self.k["itemsize"]["float32"] * 4, self.k["itemsize"]["float32"] * 9
        lines = [fill("verdict", f=f, forward=self.bytes("forward"), matrix=self.bytes("matrix"), mat=mat, q=q)]
        wins, spots = dict.fromkeys(NOTE_FORMS, 0), 0
        for dt in self.dtypes:
            if all((t := {k: self.time(k, n, dt) for k in NOTE_FORMS}).values()):
                order = ", ".join(f"`{k}` {self.ns(k, n, dt)} ns" for k in sorted(t, key=t.get))
                lines.append(fill("verdict_measured", n=n, dtype=dt, order=order))
            for size in (s for s in self.sizes if s >= 100_000):  # where per-call costs no longer dominate
                if all((t := {k: self.time(k, size, dt) for k in NOTE_FORMS}).values()):
                    wins[min(t, key=t.get)] += 1
                    spots += 1
        quat, matw = wins["rotate/rodrigues"] + wins["rotate/sandwich"], wins["rotate/matrix"] + wins["apply_matrix"]
        if spots:
            lines.append(fill("verdict_wins", spots=spots, counts=", ".join(f"`{k}` {wins[k]}" for k in NOTE_FORMS)))
            most = " (mostly R given, the cheapest arithmetic)" if wins["apply_matrix"] >= wins["rotate/matrix"] else ""
            which = "quaternion" if quat > matw else "matrix" if matw > quat else "split"
            lines.append(fill(f"verdict_{which}", quat=quat, mat=matw, spots=spots, f=f, most=most))
        t = [self.time(k, n) for k in NOTE_FORMS]
        best = max(filter(None, (self.row(k, n)["efficiency"] for k in NOTE_FORMS)), default=None)
        lines.append(fill("verdict_close", n=n, spread=max(t) / min(t) - 1, best=num(best)))
        if all((ts := {k: self.time(k, n) for k in ("shared/rodrigues", "shared/matrix", "shared/sandwich")}).values()):
            order = sorted(ts, key=ts.get)
            pp = {k: (self.flops[k.replace("shared", "rotate")]["per_point_shared"] or {}).get("flops") for k in ts}
            times = ", ".join(f"`{k}` {num(ts[k] / n * 1e9, 3)} ns" for k in order)
            end = "; the matrix is fastest, as the arithmetic predicts." if order[0] == "shared/matrix" else "."
            lines.append(fill("verdict_shared", pp=pp, bytes=self.bytes("shared"), n=n, times=times, end=end))
        return "\n".join(lines + self.pose_verdict())

    def pose_verdict(self) -> list[str]:
        """The note's claim for rigid transforms: R(q) v + t in the three forms against the 4x4 product."""
        n, m0 = self.n, self.k["default_method"]
        cases = {f"poses/transform-{m}": f"poses/transform{'' if m == m0 else '-' + m}+out" for m in self.k["methods"]}
        cases |= {k: k + "+out" for k in ("poses/apply_homogeneous", "poses/dual_quaternion_transform")}
        if not all(k in self.flops for k in cases) or not all(self.time(c, n) for c in cases.values()):
            return []
        t = {k: self.time(c, n) for k, c in cases.items()}
        best, peer = min(t, key=t.get), self.time("poses-peer/transform-4x4-pytorch3d-style", n)
        fields = {k: self.bytes(k) for k in ("pose", "homogeneous", "dual")} | {"n": n, "best": cases[best]}
        fields["counts"] = ", ".join(f"{k.split('/')[1]} {self.flops[k]['compiled']['flops']}" for k in cases)
        fields["order"] = ", ".join(f"`{cases[k]}` {num(t[k] / n * 1e9, 3)} ns" for k in sorted(t, key=t.get))
        fields["verdict"] = "agrees with" if best == "poses/apply_homogeneous" else "disagrees with"
        return [fill("verdict_pose", **fields, peer=num(peer and peer / n * 1e9, 3))]

    def accuracy(self) -> tuple[str, str]:
        by: dict = {}
        for r in self.doc["accuracy"]["rows"]:
            by.setdefault(r["case"], {})[r["dtype"]] = r
        cols = [(dt, w) for dt in self.dtypes for w in ("max", "rms")]
        header = ["case", *(f"{dt} {w.replace('rms', 'RMS')} (eps)" for dt, w in cols)]

        def eps(c, k):
            return num(by[c][k[0]][f"{k[1]}_eps"]) if k[0] in by[c] else "-"

        def drifted(r, i):
            return f"{r['median'][i]:.1e} ({r['max'][i]:.1e})"

        marks, rows = self.doc["drift"]["checkpoints"], self.doc["drift"]["rows"]
        show = [i for i, m in enumerate(marks) if m in (100, 10_000) or i == len(marks) - 1]
        drift_header = ["product", "renormalised", "dtype", *(f"after {marks[i]:,}" for i in show)]
        label = lambda r: f"{r['method']} | {'yes' if r['renormalize'] else 'no'} | {r['dtype']}"  # noqa: E731
        return grid(header, by, cols, eps), grid(drift_header, rows, show, drifted, label)

    def notes(self) -> str:
        cases, top = self.doc["cases"], self.cfg["slow_max_n"]
        lines = [f"- `{c['name']}`: {c['note'].rstrip('.')}." for c in cases if c["note"]]
        if slow := ", ".join(f"`{c['name']}`" for c in cases if c["tier"] == "slow"):
            lines.append(fill("note_slow", top=top, ref=self.cfg["reference_n"], slow=slow))
        if upto := ", ".join(f"`{c['name']}`" for c in cases if c["tier"] == "upto"):
            lines.append(fill("note_upto", top=top, upto=upto))
        for dt in self.dtypes:
            alloc, best = self.time("reference/new-output", self.n, dt), self.fastest_form(self.n, dt)
            if alloc and best:
                size, mmap = 3 * self.k["itemsize"][dt] * self.n, self.k["mmap_threshold_bytes"]  # the (N, 3) result
                line = fill("note_output", dtype=dt, size=size, alloc=alloc, n=self.n, share=alloc / best, best=best)
                if self.doc["device"] == "cpu" and size > mmap:
                    line += " " + fill("note_mmap", mib=mmap >> 20)
                lines.append(line)
        for s in self.doc["skipped"]:
            lines.append(
                f"- **Skipped** `{s['case']}` ({s['suite']}, N = {n_label(s['n'])}, {s['dtype']}): {s['reason']}"
            )
        return "\n".join(lines)


def _endtoend(result: dict) -> str:
    """The end-to-end section: the table, the targets and the commands (or why PCL was skipped)."""
    qb, pcl, bare, mb = result["quatbatch"], result["pcl"], result["bare_import"], 1e6
    first = f"{qb['first_byte_s']:.2f} s" if qb["first_byte_s"] is not None else "n/a"
    rows = [("`quatbatch rotate` (binary PLY)", qb, first), ('`python -c "import quatbatch.numpy"`', bare, "")]
    rows[1:1] = [("`pcl_transform_point_cloud` (binary PCD)", pcl, "")] if pcl["found"] else []
    ok, over, t = {True: "pass", False: "**fail**"}, result["rss_over_bare_bytes"], result["targets"]
    top, fastest, checks = t["rss_over_bare_max_bytes"], t["first_byte_max_s"], []
    if (s := result["speedup"]) is not None:
        checks.append(f"speed-up over PCL {s:.2f}x (>= {t['speedup_min']:g}x: {ok[s >= t['speedup_min']]})")
    checks.append(f"RSS over a bare import {over / mb:.0f} MB (<= {top / mb:.0f} MB: {ok[over <= top]})")
    if (f := qb["first_byte_s"]) is not None:
        checks.append(f"first output byte {f:.2f} s (< {fastest:g} s: {ok[f < fastest]})")
    cells = [[name, f"{r['wall_s']:.2f} s", f"{r['peak_rss_bytes'] / mb:.0f} MB", f] for name, r, f in rows]
    return fill(
        "endtoend",
        r=result,
        skipped="" if pcl["found"] else f"PCL skipped: {pcl['reason']}.\n\n",
        table=table(["", "wall", "peak RSS", "first output byte"], cells),
        checks="; ".join(checks),
        commands="\n".join(f"- {name}: `{shlex.join(cmd)}`" for name, cmd in result["commands"].items() if cmd),
        versions=", ".join(f"{k} {v}" for k, v in result["versions"].items() if v),
    )


def markdown(doc: dict, plots: list[str]) -> str:
    """The whole report (``plots``: the PNG file names to link)."""
    d, cfg, m = Doc(doc), doc["config"], doc["machine"]
    cpus, busy, at_ref = m["usable_cpus"] or 1, m["other_cpu_load"], doc["targets"]["at_reference"]
    flags = ["`--quick`"] * cfg["quick"] + ["sizes " + ", ".join(n_label(n) for n in d.sizes)]
    flags += ["`--only " + ",".join(cfg["only"]) + "`"] if cfg["only"] else []
    at = (
        "the reference size but with fewer samples"
        if at_ref
        else f"N = {n_label(d.n)}, not {n_label(cfg['reference_n'])}"
    )
    (setup, compose), (accuracy, drift) = d.compose(), d.accuracy()
    fields = {
        "doc": doc, "m": m, "cfg": cfg, "acc": doc["accuracy"], "drift": doc["drift"], **d.machine(), "n": d.n,
        "title": f"GPU ({m['cuda']['name']})" if m["cuda"] else "GPU" if doc["device"] == "cuda" else "CPU",
        "kind": "the complete default run" if cfg["is_default"] else f"**a partial run** ({'; '.join(flags)})",
        "commit": (m["git"]["commit"] or "unknown")[:12] + (" (uncommitted changes)" if m["git"]["dirty"] else ""),
        "busy": fill("busy", load=busy, cpus=cpus) + "\n\n" if busy is not None and busy > 0.25 * cpus else "",
        "partial": "" if cfg["is_default"] else fill("partial", at=at) + "\n\n",
        "where": f"N = {n_label(d.n)}, float32" + ("" if at_ref else " (indicative: not the reference size)"),
        "targets": d.targets(), "traffic": d.traffic(), "sample_ms": cfg["min_sample_s"] * 1e3,
        "sets": " " + TEXT["sets"] if doc["device"] == "cuda" else "", "bandwidth": d.bandwidth(),
        "all_cases": d.all_cases(), "bars": "".join(f"![{p}]({p})\n\n" for p in plots if "bars" in p),
        "curves": "".join(f"![{p}]({p})\n\n" for p in plots if "bars" not in p), "sweep": d.sweep(),
        "ratios": d.ratios(), "codegen": d.codegen(), "dtype0": d.dtypes[0],
        "latency": d.latency(), "flops": d.flop_table(), "setup": setup, "rv": d.flops["apply_matrix"]["compiled"],
        "compose": compose, "b_cq": d.bytes("compose_quaternion"), "b_cm": d.bytes("compose_matrix"),
        "verdict": d.verdict(), "accuracy": accuracy, "drift_table": drift, "notes": d.notes(),
        "endtoend": _endtoend(doc["endtoend"]) + "\n\n" if doc["endtoend"] else "",
    }  # fmt: skip
    return fill("report", **fields) + "\n"


PANELS = (  # title, case groups, floor traffic
    ("one quaternion per point", ("form", "peer"), "forward"),
    ("one shared quaternion", ("shared", "shared-peer"), "shared"),
    ("forward + backward", ("grad", "grad-peer"), "forward_backward"),
)
DOTTED = {"color": "black", "linestyle": ":"}  # the floor in every plot
LIBRARY = {"form", "out", "shared", "grad", "threads", "half", "graph"}  # solid lines; the peers dashed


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
            e = f"  (eff {r['efficiency']:.2f})" if r["efficiency"] is not None else ""
            ax.text(r["ns_per_point"] * 1.05, yi, f"{r['ns_per_point']:.3g} ns{e}", va="center", fontsize=7)
        if floor_ns := d.floor_ns("forward", d.n, dt):
            ax.axvline(floor_ns, **DOTTED, label="forward floor (copy)")
            ax.legend(fontsize=8, loc="lower right")
        ax.set(xscale="log", xlabel="time per point (ns, log scale)", title=f"N = {d.n:,}, {dt}")
        ax.set_xlim(right=max(r["ns_per_point"] for r in rows) * 6)
        ax.grid(True, axis="x", which="both", alpha=0.3)
    fig.suptitle("All cases at one size (colour: group; efficiency = floor / time against each case's own bytes)")
    save(fig, "bars")
    return paths
