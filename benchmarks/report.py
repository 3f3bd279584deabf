"""The files a run writes (``<p>``: ``cpu`` or ``gpu``): ``<p>-results.json``, the product (every figure and
the constants needed to render it); ``<p>-report.md`` and ``<p>-{time_per_point,efficiency,bars}.png``
rendered from it alone (``render.py``); ``report.md``, an index. Its schema (version 2; seconds; ``null``
where not measured or not finite) is ``SPECS``, ``key:type`` per field: ``s`` str, ``i`` int, ``f`` number,
``b`` bool, ``l`` list, ``d`` dict, ``?`` nullable, an upper-case name a nested object, ``[X]`` a list of X.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from . import render

REPORT_PREFIX = {"cpu": "cpu", "cuda": "gpu"}  # one report name per device, inside the output folder
SPECS = {
    "STATS": "median:f min:f p25:f p75:f samples:i inner:i",
    "COUNTS": "mul:i add:i div:i neg:i sqrt:i trig:i cmp:i flops:i",
    "TRAFFIC": "spec:s scale:f passes:l working_set:f",
    "CONSTANTS": "default_method:s methods:l groups:d traffic:d itemsize:d mmap_threshold_bytes:i",
    "CACHE": "level:i size_bytes:i shared_by_cpus:i? total_bytes:i",
    "GIT": "commit:s? dirty:b? branch:s?",
    "MACHINE": "date_utc:s hostname:s os:s python:s cpu_model:s logical_cpus:i? usable_cpus:i? caches:[CACHE] "
    "memory_bytes:i? torch_threads:i quatbatch_threads:i load_average_start:l? load_average_end:l? "
    "other_cpu_load:f? versions:d malloc_env:d argv:l git:GIT device:s cuda:d?",
    "FLOOR": "n:i dtype:s time_s:STATS bytes_per_point:i working_set_bytes:i cache_level:s sets:i other_load:f? "
    "name:s traffic:s bandwidth_gbs:f",
    "RESULT": "n:i dtype:s time_s:STATS bytes_per_point:i? working_set_bytes:i? cache_level:s? sets:i other_load:f? "
    "suite:s case:s group:s ns_per_point:f floor_s:f? efficiency:f?",
    "SKIPPED": "case:s suite:s n:i dtype:s reason:s",
    "CASE": "name:s label:s group:s tier:s traffic:s? note:s",
    "FLOP": "name:s label:s function:s compiled:COUNTS zeros_folded:COUNTS per_point_shared:COUNTS?",
    "ACCURACY_ROW": "case:s dtype:s max_rel:f? rms_rel:f? max_eps:f? rms_eps:f?",
    "ACCURACY": "n:i reference:s reference_eps:f rows:[ACCURACY_ROW]",
    "DRIFT_ROW": "method:s renormalize:b dtype:s metric:s median:l max:l",
    "DRIFT": "steps:i chains:i angle:f checkpoints:l rows:[DRIFT_ROW]",
    "CODEGEN": "case:s kernel:s packed:i? scalar:i?",
    "TARGET": "id:s description:s value:f? op:s threshold:f? aim:f? passed:b? detail:s n:i?",
    "TARGETS": "n:i? at_reference:b rows:[TARGET]",
    "DOC": "schema:s schema_version:i device:s config:d constants:CONSTANTS machine:MACHINE clock:s duration_s:f "
    "floors:[FLOOR] results:[RESULT] skipped:[SKIPPED] cases:[CASE] flops:[FLOP] accuracy:ACCURACY drift:DRIFT "
    "codegen:[CODEGEN] targets:TARGETS endtoend:d?",
}
_TYPES = {"s": (str,), "i": (int,), "f": (int, float), "b": (bool,), "l": (list,), "d": (dict,)}


def validate(doc, kind: str = "DOC", path: str = "$") -> None:
    """Check ``doc`` against ``SPECS[kind]``: every key present with its type, no other key (else a
    ``ValueError`` naming the first offending path)."""
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected an object, got {type(doc).__name__}")
    spec = dict(item.split(":") for item in SPECS[kind].split())
    missing, extra = [k for k in spec if k not in doc], [k for k in doc if k not in spec]
    if missing or extra:
        raise ValueError(f"{path}: missing keys {missing}, unexpected keys {extra}")
    for key, t in spec.items():
        value, where, t = doc[key], f"{path}.{key}", t.rstrip("?")
        if value is None and spec[key].endswith("?"):
            continue
        if t in SPECS:
            validate(value, t, where)
        elif t.startswith("[") and isinstance(value, list):
            for i, item in enumerate(value):
                validate(item, t[1:-1], f"{where}[{i}]")
        elif (isinstance(value, bool) and t != "b") or not isinstance(value, _TYPES.get(t, ())):
            raise ValueError(f"{where}: expected {t}, got {type(value).__name__} ({value!r:.60})")


def finite(doc):
    """A copy of ``doc`` with non-finite floats replaced by None (JSON has no NaN)."""
    if isinstance(doc, (dict, list, tuple)):
        return {k: finite(v) for k, v in doc.items()} if isinstance(doc, dict) else [finite(v) for v in doc]
    return None if isinstance(doc, float) and not math.isfinite(doc) else doc


def write(doc: dict, out: Path, make_plots: bool = True) -> list[Path]:
    """Validate ``doc``, write its JSON, then render the report and plots from that JSON text (what
    ``--render`` reads back), and the index."""
    text = json.dumps(finite(doc), indent=1, allow_nan=False) + "\n"
    validate(doc := json.loads(text))
    (out := Path(out)).mkdir(parents=True, exist_ok=True)
    prefix = REPORT_PREFIX[doc["device"]]
    (out / f"{prefix}-results.json").write_text(text)
    plots = render.plots(doc, out, prefix) if make_plots else []
    (out / f"{prefix}-report.md").write_text(render.markdown(doc, [p.name for p in plots]))
    return [out / f"{prefix}-results.json", *plots, out / f"{prefix}-report.md", write_index(out)]


def write_index(out: Path) -> Path:
    """``report.md``: links to the per-device reports in ``out``."""
    lines = ["# quatbatch benchmark reports", "", "Written by `python -m benchmarks` (see the README).", ""]
    for device, prefix in REPORT_PREFIX.items():
        if (path := out / f"{prefix}-report.md").exists():
            first = next((ln for ln in path.read_text().splitlines() if ln.startswith("> ")), "")
            lines.append(f"- [{prefix}-report.md]({prefix}-report.md) (`--device {device}`) {first[2:]}")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return out / "report.md"
