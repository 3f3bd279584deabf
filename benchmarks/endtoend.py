"""End to end against PCL: ``quatbatch rotate`` on a binary PLY beside ``pcl_transform_point_cloud``
(Debian's pcl-tools) on the same cloud as binary PCD, each a fresh process, back to back.

``measure(points, workdir)`` writes the cloud (float32 x, y, z; one quaternion; the command's default
float64 compute), reads both files once into the page cache, then per repeat runs each command with
its output removed and ``sync`` done first (neither pays for the other's writeback): wall time from
fork to exit, peak RSS (``wait4``), and for quatbatch the time to the first byte of its output (its
temporary file beside OUT, polled every 0.5 ms); the same for a bare ``import quatbatch.numpy``.
Without pcl-tools the PCL fields say why. ``markdown(result)`` renders the report's section
(``python -m benchmarks --endtoend POINTS``). PCL's ``-quat`` takes x, y, z, w.
"""

from __future__ import annotations

import json
import math
import os
import platform
import shlex
import shutil
import statistics
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

Q = np.array([0.3, -0.5, 0.7, 0.2]) / math.sqrt(0.87)  # (w, x, y, z), a generic rotation
PCL = "pcl_transform_point_cloud"
TARGETS = {"speedup_min": 2.0, "rss_over_bare_max_bytes": 150e6, "first_byte_max_s": 1.0}


def _write_cloud(n: int, ply: Path, pcd: Path) -> None:
    rng = np.random.default_rng(0)
    fields = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
    ply_head = f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\n" + "".join(
        f"property float {c}\n" for c in "xyz"
    )
    pcd_head = f"VERSION 0.7\n{fields}WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    with open(ply, "wb") as a, open(pcd, "wb") as b:
        a.write((ply_head + "end_header\n").encode())
        b.write(pcd_head.encode())
        for start in range(0, n, 1 << 20):
            block = rng.normal(scale=10.0, size=(min(1 << 20, n - start), 3)).astype("<f4").tobytes()
            a.write(block)
            b.write(block)


#: Each command runs under this small launcher (python -S, 10 MB): Linux carries a parent's resident
#: set into a forked child's peak RSS (``ru_maxrss``), so a child of this 100+ MB process would
#: report at least that. It prints the wall seconds from spawn to exit, the child's peak RSS and
#: the seconds to the first non-empty output file in the watched folder (hidden temporaries too).
_LAUNCHER = """
import json, os, subprocess, sys, time
watch, argv = sys.argv[1], sys.argv[2:]
first = None
began = time.perf_counter()
proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
while True:
    pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
    if pid:
        break
    if watch and first is None:
        with os.scandir(watch) as entries:
            if any(e.name.startswith((".out.", "out.")) and e.stat().st_size > 0 for e in entries):
                first = time.perf_counter() - began
    time.sleep(0.0005)
wall = time.perf_counter() - began
err = proc.stderr.read().decode(errors="replace").strip()
print(json.dumps({"wall_s": wall, "peak_rss_bytes": usage.ru_maxrss * 1024, "first_byte_s": first,
                  "status": os.waitstatus_to_exitcode(status), "stderr": err}))
"""


def _run(argv: list[str], watch: Path | None = None) -> dict:
    """One process, through the launcher: wall seconds, peak RSS bytes, seconds to first output byte."""
    out = subprocess.run(
        [sys.executable, "-S", "-c", _LAUNCHER, str(watch or ""), *argv], capture_output=True, text=True, check=True
    )
    result = json.loads(out.stdout)
    if result.pop("status") != 0:
        raise RuntimeError(f"{argv[0]} failed: {result['stderr']}")
    del result["stderr"]
    return result


def _fresh(*paths: Path) -> None:
    for p in paths:
        p.unlink(missing_ok=True)
    os.sync()


def _summary(runs: list[dict]) -> dict:
    walls = [r["wall_s"] for r in runs]
    firsts = [r["first_byte_s"] for r in runs if r["first_byte_s"] is not None]
    return {
        "wall_s": statistics.median(walls),
        "walls_s": walls,
        "peak_rss_bytes": max(r["peak_rss_bytes"] for r in runs),
        "first_byte_s": statistics.median(firsts) if firsts else None,
    }


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _pcl_version() -> str | None:
    query = ["dpkg-query", "-W", "-f=${Version}", "pcl-tools"]
    return (
        subprocess.run(query, capture_output=True, text=True).stdout.strip() or None if shutil.which(query[0]) else None
    )


def measure(points: int, workdir: Path, repeats: int = 3) -> dict:
    """The comparison on a cloud of ``points`` float32 points written in ``workdir``, as JSON: ``quatbatch``,
    ``pcl`` (``found``, ``reason``) and ``bare_import`` each with ``wall_s`` (median), ``walls_s``,
    ``peak_rss_bytes`` (max), ``first_byte_s`` (median); ``speedup`` (PCL's median wall over quatbatch's, or
    None), ``rss_over_bare_bytes``, ``targets``, ``commands``, ``versions``."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    ply, pcd = workdir / "cloud.ply", workdir / "cloud.pcd"
    out_ply, out_pcd = workdir / "out.ply", workdir / "out.pcd"
    _write_cloud(points, ply, pcd)
    sizes = {"ply": ply.stat().st_size, "pcd": pcd.stat().st_size}
    for p in (ply, pcd):  # into the page cache
        with open(p, "rb") as f:
            while f.read(1 << 24):
                pass
    w, x, y, z = (f"{v:.17g}" for v in Q)
    script = shutil.which("quatbatch", path=os.path.dirname(sys.executable))
    qb_cmd = [script] if script else [sys.executable, "-m", "quatbatch"]
    qb_cmd += ["rotate", str(ply), str(out_ply), f"--quat={w},{x},{y},{z}", "--quiet"]
    pcl = shutil.which(PCL)
    pcl_cmd = [pcl, str(pcd), str(out_pcd), "-quat", f"{x},{y},{z},{w}"] if pcl else None
    bare_cmd = [sys.executable, "-c", "import quatbatch.numpy"]
    runs: dict[str, list[dict]] = {"quatbatch": [], "pcl": [], "bare_import": []}
    # a first run of each, not measured: Warp compiles its kernels into its cache on a new machine,
    # and both programs' libraries come into the page cache
    _run(qb_cmd, workdir)
    if pcl_cmd:
        _run(pcl_cmd)
    for _ in range(repeats):
        _fresh(out_ply, out_pcd)
        runs["quatbatch"].append(_run(qb_cmd, workdir))
        if pcl_cmd:
            _fresh(out_ply, out_pcd)
            runs["pcl"].append(_run(pcl_cmd, workdir))
        runs["bare_import"].append(_run(bare_cmd))
    _fresh(out_ply, out_pcd, ply, pcd)
    result = {name: _summary(r) for name, r in runs.items() if r}
    result["pcl"] = {
        "found": bool(pcl),
        "reason": None if pcl else f"{PCL} not found on PATH (apt-get install pcl-tools)",
    }
    result["pcl"] |= _summary(runs["pcl"]) if pcl_cmd else {}
    qb, bare = result["quatbatch"], result["bare_import"]
    result.update(
        points=points,
        repeats=repeats,
        input_bytes=sizes,
        speedup=result["pcl"]["wall_s"] / qb["wall_s"] if pcl_cmd else None,
        rss_over_bare_bytes=qb["peak_rss_bytes"] - bare["peak_rss_bytes"],
        targets=TARGETS,
        commands={"quatbatch": qb_cmd, "pcl": pcl_cmd, "bare_import": bare_cmd},
        versions={k: _version(k) for k in ("quatbatch", "warp-lang", "numpy")}
        | {"python": platform.python_version(), "pcl-tools": _pcl_version() if pcl else None},
        machine={"cpus": os.cpu_count(), "load_1min": os.getloadavg()[0]},
    )
    return result


def markdown(result: dict) -> list[str]:
    """The report's section: the table, the targets and the commands (or why PCL was skipped)."""
    qb, pcl, bare, t, mb = result["quatbatch"], result["pcl"], result["bare_import"], result["targets"], 1e6
    first = f"{qb['first_byte_s']:.2f} s" if qb["first_byte_s"] is not None else "n/a"
    lines = [
        "## End to end against PCL",
        "",
        f"One process per run, start to exit, {result['points']:,} float32 points from the page cache, one "
        f"quaternion, the default float64 compute; median of {result['repeats']} runs back to back "
        f"(load {result['machine']['load_1min']:.2f} on {result['machine']['cpus']} CPUs).",
        "",
        *([f"PCL skipped: {pcl['reason']}.", ""] if not pcl["found"] else []),
        "| | wall | peak RSS | first output byte |",
        "| --- | --- | --- | --- |",
        f"| `quatbatch rotate` (binary PLY) | {qb['wall_s']:.2f} s | {qb['peak_rss_bytes'] / mb:.0f} MB | {first} |",
        *([f"| `{PCL}` (binary PCD) | {pcl['wall_s']:.2f} s | {pcl['peak_rss_bytes'] / mb:.0f} MB | |"] if pcl["found"] else []),
        f'| `python -c "import quatbatch.numpy"` | {bare["wall_s"]:.2f} s | {bare["peak_rss_bytes"] / mb:.0f} MB | |',
        "",
    ]  # fmt: skip
    verdict = {True: "pass", False: "**fail**"}
    over, checks = result["rss_over_bare_bytes"], []
    if result["speedup"] is not None:
        ok = result["speedup"] >= t["speedup_min"]
        checks.append(f"speed-up over PCL {result['speedup']:.2f}x (>= {t['speedup_min']:g}x: {verdict[ok]})")
    ok = over <= t["rss_over_bare_max_bytes"]
    checks.append(
        f"RSS over a bare import {over / mb:.0f} MB (<= {t['rss_over_bare_max_bytes'] / mb:.0f} MB: {verdict[ok]})"
    )
    if qb["first_byte_s"] is not None:
        ok = qb["first_byte_s"] < t["first_byte_max_s"]
        checks.append(f"first output byte {qb['first_byte_s']:.2f} s (< {t['first_byte_max_s']:g} s: {verdict[ok]})")
    lines += ["; ".join(checks) + ".", "", "Commands:", ""]
    lines += [f"- {name}: `{shlex.join(cmd)}`" for name, cmd in result["commands"].items() if cmd]
    return lines + ["", f"Versions: {', '.join(f'{k} {v}' for k, v in result['versions'].items() if v)}.", ""]
