"""``python -m benchmarks``: measure, then write the report (see ``benchmarks/__init__.py``).

Examples::

    python -m benchmarks                      # the default CPU run (a few minutes on two cores)
    python -m benchmarks --quick              # seconds: tiny sizes, few repeats (what CI runs)
    python -m benchmarks --sizes 1e4,1e6 --dtype float32 --only 'rotate/*,peer/roma'
    python -m benchmarks --device cuda        # on a card: CUDA events, N from 1e4 to 1e8
    python -m benchmarks --render benchmarks/results/cpu-results.json   # re-write report and plots
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from .config import defaults, parse_sizes


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks",
        description="Benchmark quatbatch's rotation forms against peers and the memory floor; write the report.",
    )
    p.add_argument("--quick", action="store_true", help="tiny sizes and few repeats: a smoke run in seconds")
    p.add_argument("--sizes", type=str, help="comma-separated N of the sweep, e.g. 1e3,1e4,4e6")
    p.add_argument("--dtype", choices=("float32", "float64", "both"), default="both")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--out", type=Path, help="output folder (default benchmarks/results, or results/quick with --quick)")
    p.add_argument("--repeats", type=int, help="samples per case and size (default: 9 on the CPU, 25 on CUDA)")
    p.add_argument("--only", type=str, help="comma-separated glob patterns of case names, e.g. 'rotate/*,peer/*'")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.add_argument(
        "--render",
        type=Path,
        metavar="JSON",
        help="measure nothing: re-write the report and plots of a saved <cpu|gpu>-results.json (into --out, default its folder)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from . import cases

    if args.list:
        for c in cases.select(args.device):
            print(f"{c.name:32s} {c.group:12s} {c.tier:5s} {c.label}")
        return 0
    if args.render:
        import json

        from . import report

        doc = json.loads(args.render.read_text())
        for path in report.write(doc, args.out or args.render.parent, make_plots=not args.no_plots):
            print(path)
        return 0
    config = defaults(args.device, args.quick)
    changes = {}
    try:
        if args.sizes:
            changes["sizes"] = parse_sizes(args.sizes)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.dtype != "both":
        changes["dtypes"] = (args.dtype,)
    if args.out:
        changes["out"] = args.out
    if args.repeats is not None:
        if args.repeats < 1:
            print("error: --repeats must be at least 1", file=sys.stderr)
            return 2
        changes["repeats"] = args.repeats
    if args.only:
        changes["only"] = tuple(p.strip() for p in args.only.split(",") if p.strip())
        if not cases.select(args.device, changes["only"]):
            print(f"error: --only {args.only!r} matches no case (see --list)", file=sys.stderr)
            return 2
    config = dataclasses.replace(config, **changes)

    from . import report
    from .run import run

    doc = run(config, progress=not args.no_progress)
    written = report.write(doc, config.out, make_plots=not args.no_plots)
    for path in written:
        print(path)
    failed = [r["id"] for r in doc["targets"]["rows"] if r["passed"] is False]
    print(
        f"done in {doc['duration_s']:.0f} s; targets failed: {', '.join(failed) if failed else 'none'}"
        + ("" if doc["targets"]["at_reference"] else " (indicative: not at the reference size)"),
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
