"""``python -m benchmarks``: measure, then write the JSON and the report rendered from it.

python -m benchmarks                      # the default CPU run (a few minutes on two cores)
python -m benchmarks --quick              # seconds: tiny sizes, few repeats (what CI runs)
python -m benchmarks --sizes 1e4,1e6 --dtype float32 --only 'rotate/*,peer/roma'
python -m benchmarks --device cuda        # on a card: CUDA events, N from 1e4 to 1e8
python -m benchmarks --render benchmarks/results/cpu-results.json   # re-write report and plots
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from pathlib import Path

from .config import defaults, parse_sizes


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0].replace("`", ""))
    add = p.add_argument
    add("--quick", action="store_true", help="tiny sizes and few repeats: a smoke run in seconds")
    add("--sizes", type=str, help="comma-separated N of the sweep, e.g. 1e3,1e4,4e6")
    add("--dtype", choices=("float32", "float64", "both"), default="both", help="the dtypes measured (default both)")
    add("--device", choices=("cpu", "cuda"), default="cpu", help="where to measure (default cpu)")
    add("--out", type=Path, help="output folder (default benchmarks/results, or results/quick with --quick)")
    repeats = f"{defaults('cpu').repeats} on the CPU, {defaults('cuda').repeats} on CUDA"
    add("--repeats", type=int, help=f"samples per case and size (default: {repeats})")
    add("--only", type=str, help="comma-separated glob patterns of case names, e.g. 'rotate/*,peer/*'")
    add("--list", action="store_true", help="list the cases and exit")
    add("--render", type=Path, metavar="JSON", help="measure nothing: re-write the report and plots of a saved "
        "<cpu|gpu>-results.json (into --out, default its folder)")  # fmt: skip
    add("--endtoend", type=int, default=0, metavar="POINTS", help="also run the command line against PCL on a "
        "cloud of this many points (benchmarks/endtoend.py; 0: skip, the default)")  # fmt: skip
    add("--no-progress", action="store_true", help="no progress bar")
    add("--no-plots", action="store_true", help="skip the PNG plots")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from . import cases, report

    if args.list:
        for c in cases.select(args.device):
            print(f"{c.name:32s} {c.group:12s} {c.tier:5s} {c.label}")
        return 0
    if args.render:
        doc, out = json.loads(args.render.read_text()), args.out or args.render.parent
        print(*report.write(doc, out, not args.no_plots), sep="\n")
        return 0
    config = defaults(args.device, args.quick)
    only = tuple(p.strip() for p in args.only.split(",") if p.strip()) if args.only else config.only
    try:
        sizes = parse_sizes(args.sizes) if args.sizes else config.sizes
        if args.repeats is not None and args.repeats < 1:
            raise ValueError("--repeats must be at least 1")
        if args.only and not cases.select(args.device, only):
            raise ValueError(f"--only {args.only!r} matches no case (see --list)")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    dtypes = (args.dtype,) if args.dtype != "both" else config.dtypes
    changes = {"sizes": sizes, "dtypes": dtypes, "only": only, "repeats": args.repeats or config.repeats}
    config = dataclasses.replace(config, out=args.out or config.out, **changes)
    import warp

    from .run import run

    warp.config.log_level = warp.LOG_WARNING  # the benchmark's own Warp kernels would log each module load
    doc = run(config, progress=not args.no_progress)
    if args.endtoend > 0:
        from . import endtoend

        with tempfile.TemporaryDirectory() as tmp:
            doc["endtoend"] = endtoend.measure(args.endtoend, Path(tmp))
    print(*report.write(doc, config.out, make_plots=not args.no_plots), sep="\n")
    failed = ", ".join(r["id"] for r in doc["targets"]["rows"] if r["passed"] is False) or "none"
    indicative = "" if doc["targets"]["at_reference"] else " (indicative: not at the reference size)"
    print(f"done in {doc['duration_s']:.0f} s; targets failed: {failed}{indicative}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
