"""The result document's schema, and the files a run writes: JSON, markdown, PNG plots.

Files, in the output folder (``<p>`` is ``cpu`` or ``gpu``):

* ``<p>-results.json``: the raw figures, schema below;
* ``<p>-report.md``: the report;
* ``<p>-time_per_point.png``, ``<p>-efficiency.png``, ``<p>-bars.png``: the plots;
* ``report.md``: an index of the per-device reports present in the folder.

JSON schema (``schema_version`` 1; times in seconds; ``null`` where a figure was not measured or
is not finite):

* ``schema`` ("quatbatch-benchmark"), ``schema_version``, ``device`` ("cpu" / "cuda"),
  ``clock`` (what timed it), ``duration_s``;
* ``config``: the run's settings (``Config``), plus ``is_default``;
* ``machine``: CPU model, CPUs, caches, memory, threads, versions, allocator environment, git
  commit and dirtiness, date, load averages, ``other_cpu_load`` (CPUs other processes kept busy
  during the run, on average), the card (``cuda``) if any;
* ``floors[]``: ``n, dtype, name, passes [[read, written] scalars per point], bytes_per_point,
  working_set_bytes, cache_level, sets, time_s {median, min, p25, p75, samples, inner},
  bandwidth_gbs, other_load``;
* ``results[]``: ``suite ("sweep" / "latency"), case, group, label, n, dtype, time_s {...},
  ns_per_point, bytes_per_point, working_set_bytes, cache_level, sets, floor_s, efficiency,
  other_load`` (CPUs other processes kept busy while that size was measured);
* ``skipped[]``: ``case, suite, n, dtype, reason`` (a case that could not run);
* ``cases[]``: ``name, label, group, tier, note``;
* ``flops``: ``rows[] {name, label, function, compiled, zeros_folded, per_point_shared}`` with
  counts ``{mul, add, div, neg, sqrt, trig, cmp, flops}``, and ``hand_counts {name: [mul, add, div]}``;
* ``accuracy``: ``n, reference, reference_eps, rows[] {case, dtype, max_rel, rms_rel, max_eps, rms_eps}``;
* ``drift``: ``steps, chains, angle, checkpoints[], rows[] {method, renormalize, dtype, metric,
  median[], max[]}`` (one value per checkpoint);
* ``targets``: ``n, at_reference, rows[] {id, description, value, op, threshold, aim, passed,
  detail, n}``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from . import plots
from .config import REPORT_PREFIX

NUM = (int, float)
OPT_NUM = (int, float, type(None))
OPT_INT = (int, type(None))
OPT_STR = (str, type(None))

STATS = {"median": NUM, "min": NUM, "p25": NUM, "p75": NUM, "samples": int, "inner": int}
COUNTS = {"mul": int, "add": int, "div": int, "neg": int, "sqrt": int, "trig": int, "cmp": int, "flops": int}

SCHEMA = {
    "schema": str,
    "schema_version": int,
    "device": str,
    "clock": str,
    "duration_s": NUM,
    "config": dict,
    "machine": {
        "date_utc": str,
        "hostname": str,
        "os": str,
        "python": str,
        "cpu_model": str,
        "logical_cpus": OPT_INT,
        "usable_cpus": OPT_INT,
        "caches": [{"level": int, "size_bytes": int, "shared_by_cpus": int, "total_bytes": int}],
        "memory_bytes": OPT_INT,
        "torch_threads": int,
        "quatbatch_threads": int,
        "load_average_start": (list, type(None)),
        "load_average_end": (list, type(None)),
        "other_cpu_load": OPT_NUM,
        "versions": dict,
        "malloc_env": dict,
        "argv": list,
        "git": {"commit": OPT_STR, "dirty": (bool, type(None)), "branch": OPT_STR},
        "device": str,
        "cuda": (dict, type(None)),
    },
    "floors": [
        {
            "n": int,
            "dtype": str,
            "name": str,
            "passes": list,
            "bytes_per_point": int,
            "working_set_bytes": int,
            "cache_level": str,
            "sets": int,
            "time_s": STATS,
            "bandwidth_gbs": NUM,
            "other_load": OPT_NUM,
        }
    ],
    "results": [
        {
            "suite": str,
            "case": str,
            "group": str,
            "label": str,
            "n": int,
            "dtype": str,
            "time_s": STATS,
            "ns_per_point": NUM,
            "bytes_per_point": OPT_INT,
            "working_set_bytes": OPT_INT,
            "cache_level": OPT_STR,
            "sets": int,
            "floor_s": OPT_NUM,
            "efficiency": OPT_NUM,
            "other_load": OPT_NUM,
        }
    ],
    "skipped": [{"case": str, "suite": str, "n": int, "dtype": str, "reason": str}],
    "cases": [{"name": str, "label": str, "group": str, "tier": str, "note": str}],
    "flops": {
        "rows": [
            {
                "name": str,
                "label": str,
                "function": str,
                "compiled": COUNTS,
                "zeros_folded": COUNTS,
                "per_point_shared": (COUNTS, type(None)),
            }
        ],
        "hand_counts": dict,
    },
    "accuracy": {
        "n": int,
        "reference": str,
        "reference_eps": NUM,
        "rows": [
            {"case": str, "dtype": str, "max_rel": OPT_NUM, "rms_rel": OPT_NUM, "max_eps": OPT_NUM, "rms_eps": OPT_NUM}
        ],
    },
    "drift": {
        "steps": int,
        "chains": int,
        "angle": NUM,
        "checkpoints": list,
        "rows": [{"method": str, "renormalize": bool, "dtype": str, "metric": str, "median": list, "max": list}],
    },
    "codegen": [{"case": str, "kernel": str, "packed": OPT_INT, "scalar": OPT_INT}],
    "targets": {
        "n": OPT_INT,
        "at_reference": bool,
        "rows": [
            {
                "id": str,
                "description": str,
                "value": OPT_NUM,
                "op": str,
                "threshold": OPT_NUM,
                "aim": OPT_NUM,
                "passed": (bool, type(None)),
                "detail": str,
                "n": OPT_INT,
            }
        ],
    },
}


def validate(doc, spec=SCHEMA, path: str = "$") -> None:
    """Check ``doc`` against ``spec``: every documented key present with its type, no other keys
    in documented objects. Raises ``ValueError`` naming the first offending path."""
    if isinstance(spec, dict):
        if not isinstance(doc, dict):
            raise ValueError(f"{path}: expected an object, got {type(doc).__name__}")
        missing = [k for k in spec if k not in doc]
        extra = [k for k in doc if k not in spec]
        if missing or extra:
            raise ValueError(f"{path}: missing keys {missing}, unexpected keys {extra}")
        for k, sub in spec.items():
            validate(doc[k], sub, f"{path}.{k}")
    elif isinstance(spec, list):
        if not isinstance(doc, list):
            raise ValueError(f"{path}: expected a list, got {type(doc).__name__}")
        for i, item in enumerate(doc):
            validate(item, spec[0], f"{path}[{i}]")
    elif isinstance(spec, tuple) and any(isinstance(s, dict) for s in spec):
        # an object or null
        if doc is None and type(None) in spec:
            return
        validate(doc, next(s for s in spec if isinstance(s, dict)), path)
    else:
        types_ = spec if isinstance(spec, tuple) else (spec,)
        if isinstance(doc, bool) and bool not in types_:
            raise ValueError(f"{path}: expected {types_}, got bool")
        if not isinstance(doc, types_):
            raise ValueError(f"{path}: expected {[t.__name__ for t in types_]}, got {type(doc).__name__} ({doc!r:.60})")


def finite(doc):
    """A copy of ``doc`` with non-finite floats replaced by None (JSON has no NaN)."""
    if isinstance(doc, dict):
        return {k: finite(v) for k, v in doc.items()}
    if isinstance(doc, list):
        return [finite(v) for v in doc]
    if isinstance(doc, float) and not math.isfinite(doc):
        return None
    return doc


def write(doc: dict, out: Path, make_plots: bool = True) -> list[Path]:
    """Validate ``doc`` and write the JSON, the markdown report, the plots and the index."""
    from .markdown import render

    doc = finite(doc)
    validate(doc)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    prefix = REPORT_PREFIX[doc["device"]]
    written = []
    json_path = out / f"{prefix}-results.json"
    json_path.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    written.append(json_path)
    pngs = plots.plot_all(doc, out, prefix) if make_plots else []
    written += pngs
    md_path = out / f"{prefix}-report.md"
    md_path.write_text(render(doc, [p.name for p in pngs]))
    written.append(md_path)
    written.append(write_index(out))
    return written


def write_index(out: Path) -> Path:
    """``report.md``: links to the per-device reports in ``out``."""
    lines = ["# quatbatch benchmark reports", "", "Written by `python -m benchmarks` (see the README).", ""]
    for device, prefix in REPORT_PREFIX.items():
        path = out / f"{prefix}-report.md"
        if path.exists():
            first = next((ln for ln in path.read_text().splitlines() if ln.startswith("> ")), "")
            lines.append(f"- [{prefix}-report.md]({prefix}-report.md) (`--device {device}`) {first[2:]}")
    index = out / "report.md"
    index.write_text("\n".join(lines) + "\n")
    return index
