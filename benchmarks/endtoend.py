"""End to end against PCL: ``quatbatch rotate`` on a binary PLY beside ``pcl_transform_point_cloud``
(Debian's pcl-tools) on the same cloud as binary PCD, each a fresh process, back to back, from the
page cache, outputs removed and ``sync`` done before each run (neither pays for the other's writeback).
Without pcl-tools the PCL fields say why. PCL's ``-quat`` takes x, y, z, w."""

from __future__ import annotations

import json
import math
import os
import platform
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


def _write_cloud(n: int, ply: Path, pcd: Path) -> None:
    """The same float32 x, y, z points as binary PLY and binary PCD."""
    ply_head = f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\n"
    ply_head += "".join(f"property float {c}\n" for c in "xyz") + "end_header\n"
    pcd_head = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
    pcd_head += f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    rng = np.random.default_rng(0)
    with open(ply, "wb") as a, open(pcd, "wb") as b:
        a.write(ply_head.encode())
        b.write(pcd_head.encode())
        for start in range(0, n, 1 << 20):
            block = rng.normal(scale=10.0, size=(min(1 << 20, n - start), 3)).astype("<f4").tobytes()
            a.write(block)
            b.write(block)


def _run(argv: list[str], watch: Path | None = None) -> dict:
    """One process, through the launcher: wall seconds, peak RSS bytes, seconds to first output byte."""
    cmd = [sys.executable, "-S", "-c", _LAUNCHER, str(watch or ""), *argv]
    result = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
    if result.pop("status") != 0:
        raise RuntimeError(f"{argv[0]} failed: {result['stderr']}")
    del result["stderr"]
    return result


def _summary(runs: list[dict]) -> dict:
    walls, firsts = [r["wall_s"] for r in runs], [r["first_byte_s"] for r in runs if r["first_byte_s"] is not None]
    peak, first = max(r["peak_rss_bytes"] for r in runs), statistics.median(firsts) if firsts else None
    return {"wall_s": statistics.median(walls), "walls_s": walls, "peak_rss_bytes": peak, "first_byte_s": first}


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _pcl_version() -> str | None:
    if not shutil.which("dpkg-query"):
        return None
    out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "pcl-tools"], capture_output=True, text=True)
    return out.stdout.strip() or None


def _fresh(*paths: Path) -> None:
    for p in paths:
        p.unlink(missing_ok=True)
    os.sync()


def measure(points: int, workdir: Path, repeats: int = 3) -> dict:
    """The comparison on a cloud of ``points`` points in ``workdir``, as JSON: ``quatbatch``, ``pcl`` (with
    ``found``, ``reason``) and ``bare_import`` (``import quatbatch.numpy``) each with ``wall_s`` (median),
    ``walls_s``, ``peak_rss_bytes`` (max), ``first_byte_s`` (median; the output folder polled every 0.5 ms);
    ``speedup`` (PCL's wall over quatbatch's, or None), ``rss_over_bare_bytes``, ``targets``, ``commands``."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    ply, pcd, out_ply, out_pcd = (workdir / f for f in ("cloud.ply", "cloud.pcd", "out.ply", "out.pcd"))
    _write_cloud(points, ply, pcd)
    sizes = {"ply": ply.stat().st_size, "pcd": pcd.stat().st_size}
    for p in (ply, pcd):  # into the page cache
        with open(p, "rb") as f:
            while f.read(1 << 24):
                pass
    w, x, y, z = (f"{v:.17g}" for v in Q)
    script, pcl = shutil.which("quatbatch", path=os.path.dirname(sys.executable)), shutil.which(PCL)
    cmds = {"quatbatch": [script] if script else [sys.executable, "-m", "quatbatch"]}
    cmds["quatbatch"] += ["rotate", str(ply), str(out_ply), f"--quat={w},{x},{y},{z}", "--quiet"]
    cmds["pcl"] = [pcl, str(pcd), str(out_pcd), "-quat", f"{x},{y},{z},{w}"] if pcl else None
    cmds["bare_import"] = [sys.executable, "-c", "import quatbatch.numpy"]
    for name in ("quatbatch", "pcl"):  # not measured: Warp compiles its kernels into its cache on a new machine,
        if cmds[name]:  # and both programs' libraries come into the page cache
            _run(cmds[name])
    runs = {name: [] for name, cmd in cmds.items() if cmd}
    for _ in range(repeats):
        for name, done in runs.items():
            if name != "bare_import":
                _fresh(out_ply, out_pcd)
            done.append(_run(cmds[name], workdir if name != "bare_import" else None))
    _fresh(out_ply, out_pcd, ply, pcd)
    result = {name: _summary(r) for name, r in runs.items()}
    reason = None if pcl else f"{PCL} not found on PATH (apt-get install pcl-tools)"
    result["pcl"] = {"found": bool(pcl), "reason": reason} | result.get("pcl", {})
    qb, bare = result["quatbatch"], result["bare_import"]
    speedup = result["pcl"]["wall_s"] / qb["wall_s"] if pcl else None
    result |= {"points": points, "repeats": repeats, "input_bytes": sizes, "speedup": speedup}
    result |= {"rss_over_bare_bytes": qb["peak_rss_bytes"] - bare["peak_rss_bytes"], "targets": TARGETS}
    versions = {k: _version(k) for k in ("quatbatch", "warp-lang", "numpy")} | {"python": platform.python_version()}
    result |= {"commands": cmds, "versions": versions | {"pcl-tools": _pcl_version() if pcl else None}}
    return result | {"machine": {"cpus": os.cpu_count(), "load_1min": os.getloadavg()[0]}}
