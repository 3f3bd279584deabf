"""The benchmark package's own logic: FLOP counts, floors, the JSON schema, the targets, and a
smoke run of ``python -m benchmarks --quick``. Nothing here asserts on a time."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from benchmarks import accuracy, cases, config, flops, report, targets, timing
from benchmarks import floor as floor_mod
from benchmarks.inputs import Inputs, sets_needed
from quatbatch.kernels import quaternion, rotation

REPO = Path(__file__).resolve().parent.parent
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# ------------------------------------------------------------------------------------------
# FLOP counts
# ------------------------------------------------------------------------------------------


def _counted(name: str) -> flops.OpCount:
    base, _, variant = name.partition("@")
    rows = {f.name: f for f in flops.ROTATION_FORMULAS + flops.COMPOSITION_FORMULAS}
    f = rows[base]
    if variant == "shared":
        return flops.count(f.fn, f.kinds, depends_on=f.point_arg)
    return flops.count(f.fn, f.kinds, fold_zeros=variant == "folded")


@pytest.mark.parametrize("name", sorted(flops.HAND_COUNTS))
def test_flop_counts_match_hand_counts(name):
    c = _counted(name)
    assert (c.mul, c.add, c.div) == flops.HAND_COUNTS[name]


def test_textbook_composition_counts():
    # the figures: 16 mul + 12 add vs 27 mul + 18 add
    q = flops.count(quaternion.hamilton_product, ("quat", "quat"))
    m = flops.count(lambda a, b: a @ b, ("mat33", "mat33"))
    assert (q.mul, q.add, q.flops) == (16, 12, 28)
    assert (m.mul, m.add, m.flops) == (27, 18, 45)


def test_counter_shares_subexpressions_and_drops_dead_code():
    def f(a, b):
        unused = a * a * a  # noqa: F841  dead: never reaches the result
        return a * b + b * a  # one product (a*b is b*a), one add

    c = flops.count(f, ("scalar", "scalar"))
    assert (c.mul, c.add) == (1, 1)


def test_counter_keeps_ieee_zeros_unless_folding():
    def f(a):
        return a * flops.Scalar(0.0) + a

    assert flops.count(f, ("scalar",)).mul == 1
    folded = flops.count(f, ("scalar",), fold_zeros=True)
    assert (folded.mul, folded.add) == (0, 0)


def test_counter_separates_point_work_for_a_shared_quaternion():
    # R v with R built from q: only the 9 mul + 6 add of R v depend on the point
    c = flops.count(rotation.rotate_matrix, ("quat", "vec3"), depends_on=1)
    assert (c.mul, c.add, c.div) == (9, 6, 0)


def test_flop_table_rows_are_complete():
    rows = flops.table()
    names = [r["name"] for r in rows]
    assert len(names) == len(set(names))
    for r in rows:
        assert r["compiled"]["flops"] == r["compiled"]["mul"] + r["compiled"]["add"] + r["compiled"]["div"]
        assert r["zeros_folded"]["flops"] <= r["compiled"]["flops"]


# ------------------------------------------------------------------------------------------
# Floors
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "traffic, f32_bytes",
    [
        (floor_mod.FORWARD, 40),  # 16 B quaternion + 12 B point read, 12 B written (DESIGN.md)
        (floor_mod.SHARED, 24),  # 12 B read + 12 B written
        (floor_mod.MATRIX, 60),  # 36 B matrix + 12 B point read, 12 B written
        (floor_mod.FORWARD_BACKWARD, 108),  # 40 B forward + (16 + 12 + 12) B read, (16 + 12) B written
        (floor_mod.COMPOSE_QUATERNION, 48),
        (floor_mod.COMPOSE_MATRIX, 108),
    ],
)
def test_floor_bytes(traffic, f32_bytes):
    assert traffic.bytes_per_point(4) == f32_bytes
    assert traffic.bytes_per_point(8) == 2 * f32_bytes


def test_floor_copy_reads_and_writes_half_each():
    # 20 B read + 20 B written per point in float32 for the forward rotation
    assert floor_mod.FORWARD.copy_elements(1000) == (5000,)
    # an odd number of scalars per pass stays exact over the batch: 17 / 2 * 1000
    assert floor_mod.FORWARD_BACKWARD.copy_elements(1000) == (5000, 8500)
    assert sum(2 * e * 4 for e in floor_mod.FORWARD_BACKWARD.copy_elements(1000)) == 108 * 1000


def test_floor_working_set_matches_the_case():
    # the copy's source + destination span what the rotation touches: inputs + output
    n = 1000
    (elements,) = floor_mod.FORWARD.copy_elements(n)
    assert 2 * elements * 4 == floor_mod.FORWARD.working_set_bytes(n, 4)


def test_floor_callable_copies_every_pass():
    pairs = floor_mod.floor_buffers(floor_mod.FORWARD_BACKWARD, 10, torch.float64, "cpu")
    assert [p[0].numel() for p in pairs] == [50, 85]
    floor_mod.floor_callable(pairs)()
    for src, dst in pairs:
        assert torch.equal(src, dst)


def test_efficiency():
    assert floor_mod.efficiency(1.0, 2.0) == 0.5
    assert floor_mod.efficiency(None, 2.0) is None
    assert floor_mod.efficiency(1.0, 0.0) is None


# ------------------------------------------------------------------------------------------
# Timing logic (a fake clock: no real time involved)
# ------------------------------------------------------------------------------------------


class FakeClock:
    """Every call of a case 'takes' ``per_call`` seconds."""

    name = "fake"

    def __init__(self, per_call):
        self.per_call, self.calls = per_call, 0

    def synchronize(self):
        pass

    def elapsed(self, loop):
        before = self.calls
        loop()
        return (self.calls - before) * self.per_call


def _counting_fn(clock):
    def fn():
        clock.calls += 1

    return fn


def test_calibrate_picks_enough_calls_per_sample():
    clock = FakeClock(1e-5)
    inner, per_call = timing.calibrate([_counting_fn(clock)], clock, min_sample_s=1e-3)
    assert per_call == pytest.approx(1e-5)
    assert inner == 100


def test_samples_cycle_through_input_sets():
    clock = FakeClock(1e-3)
    seen = []
    fns = [lambda i=i: (seen.append(i), _counting_fn(clock)()) for i in range(3)]
    out = timing.take_samples(fns, clock, inner=4, count=2)
    assert out == [pytest.approx(1e-3)] * 2
    assert seen == [0, 1, 2, 0, 1, 2, 0, 1]


def test_sample_plan_respects_budget_and_floor():
    assert timing.sample_plan(0.001, 1, repeats=9, budget_s=1.0) == 9
    assert timing.sample_plan(0.5, 1, repeats=9, budget_s=1.0) == 3  # never fewer than 3
    assert timing.sample_plan(0.1, 1, repeats=9, budget_s=0.5) == 5


def test_summarize():
    s = timing.summarize([3.0, 1.0, 2.0, 4.0, 5.0], inner=7)
    assert (s.median, s.min, s.samples, s.inner) == (3.0, 1.0, 5, 7)
    assert s.p25 == 2.0 and s.p75 == 4.0


def test_sets_needed():
    cpu, cuda = torch.device("cpu"), torch.device("cuda")
    assert sets_needed(cpu, 400_000, 50_000_000) == 1
    assert sets_needed(cuda, 400_000, 50_000_000) == 250  # twice the L2
    assert sets_needed(cuda, 10**9, 50_000_000) == 1
    assert sets_needed(cuda, 100, 50_000_000) == 256  # capped


def test_other_load_from_snapshots():
    from benchmarks import machine

    # 2 CPU-seconds busy in 1 s of wall time, 1 of them ours: one CPU busy with other work
    assert machine.other_load((10.0, 2.0, 5.0), (12.0, 3.0, 6.0)) == pytest.approx(1.0)
    assert machine.other_load((float("nan"), 0.0, 0.0), (float("nan"), 1.0, 1.0)) is None
    assert len(machine.cpu_snapshot()) == 3


# ------------------------------------------------------------------------------------------
# Config
# ------------------------------------------------------------------------------------------


def test_parse_sizes():
    assert config.parse_sizes("1e3, 4e6,1_000,64") == (64, 1000, 4_000_000)


@pytest.mark.parametrize("text", ["", "abc", "1.5", "0", "-3", "1e3,,x"])
def test_parse_sizes_rejects(text):
    with pytest.raises(ValueError, match="--sizes"):
        config.parse_sizes(text)


def test_defaults():
    cpu = config.defaults("cpu")
    assert cpu.sizes[0] == 1_000 and cpu.sizes[-1] == 10_000_000 and config.REFERENCE_N in cpu.sizes
    assert cpu.is_default and not config.defaults("cpu", quick=True).is_default
    gpu = config.defaults("cuda")
    assert gpu.sizes[0] == 10_000 and gpu.sizes[-1] == 100_000_000 and gpu.latency_sizes == (64, 1024)
    assert gpu.report_prefix == "gpu" and cpu.report_prefix == "cpu"
    # quick runs never write over the committed report
    assert config.defaults("cpu", quick=True).out != cpu.out


def test_slow_tier_sizes():
    c = config.defaults("cpu")
    slow = config.sizes_for(c, "slow")
    assert max(n for n in slow if n != c.reference_n) <= c.slow_max_n and c.reference_n in slow


# ------------------------------------------------------------------------------------------
# Cases
# ------------------------------------------------------------------------------------------


def test_case_names_unique_and_selectable():
    names = [c.name for c in cases.CASES]
    assert len(names) == len(set(names))
    assert {c.name for c in cases.select("cpu", ["rotate/*"])} == {
        f"rotate/{m}{u}" for m in cases.METHODS for u in ("", "+unit")
    }
    assert all("cpu" in c.devices for c in cases.select("cpu"))
    assert "peer/scipy" not in {c.name for c in cases.select("cuda")}


_CASE_DEVICES = [pytest.param(c, "cpu", id=f"{c.name}-cpu") for c in cases.CASES if "cpu" in c.devices] + [
    pytest.param(
        c,
        "cuda",
        id=f"{c.name}-cuda",
        marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device"),
    )
    for c in cases.CASES
    if "cuda" in c.devices
]


@pytest.mark.parametrize(("case", "device"), _CASE_DEVICES)
def test_every_case_runs_on_tiny_inputs(case, device):
    x = Inputs(8, torch.float64, torch.device(device), seed=0)
    out = case.build(x)()
    if case.reference is not None:
        assert tuple(np.shape(out.detach() if isinstance(out, torch.Tensor) else out)) == (8, 3)
        err = accuracy.errors(case, x)
        assert err["max_rel"] < 1e-12  # float64: every case rotates correctly


def test_one_thread_case_restores_the_thread_count():
    import quatbatch as qb

    before = qb.get_num_threads()
    cases.by_name(f"threads/{qb.DEFAULT_METHOD}@1").build(Inputs(8, torch.float32, torch.device("cpu")))()
    assert qb.get_num_threads() == before


def test_drift_shapes():
    d = accuracy.drift(steps=100, chains=2, dtypes=[torch.float32], device=torch.device("cpu"))
    assert d["checkpoints"] == [1, 10, 100]
    assert len(d["rows"]) == 4  # quaternion / matrix x renormalised or not
    for r in d["rows"]:
        assert len(r["median"]) == 3 and all(np.isfinite(r["max"]))
        assert r["max"][-1] < 1e-3  # 100 float32 steps stay close to a rotation


# ------------------------------------------------------------------------------------------
# Targets
# ------------------------------------------------------------------------------------------


def _result(case, n, t, eff=None, suite="sweep", dtype="float32"):
    return {
        "suite": suite,
        "case": case,
        "group": cases.by_name(case).group,
        "label": case,
        "n": n,
        "dtype": dtype,
        "time_s": {"median": t, "min": t, "p25": t, "p75": t, "samples": 3, "inner": 1},
        "ns_per_point": t / n * 1e9,
        "bytes_per_point": 40,
        "working_set_bytes": 40 * n,
        "cache_level": "DRAM",
        "sets": 1,
        "floor_s": t * eff if eff else None,
        "efficiency": eff,
        "other_load": 0.1,
    }


def _synthetic_results(n=4_000_000):
    rows = []
    for m, t in (("sandwich", 3.0), ("rodrigues", 2.0), ("matrix", 2.5)):
        rows.append(_result(f"rotate/{m}", n, t, eff=0.7 * 2.0 / t))
        rows.append(_result(f"rotate/{m}+unit", n, t * 0.9, eff=0.7 * 2.0 / (0.9 * t)))
        rows.append(_result(f"grad/{m}", n, t * 3.0, eff=0.3))
        rows.append(_result(f"shared/{m}", n, t / 2))
    rows += [
        _result("peer/warp-quat_rotate", n, 5.0),
        _result("peer/roma", n, 40.0),  # 40 / 3.0 = 13x over the slowest variant
        _result("shared-peer/points@R.T", n, 1.5),
        _result("threads/rodrigues@1", n, 3.6),
        _result("rotate/rodrigues", 64, 20e-6, suite="latency"),
        _result("peer/isaaclab-style", 64, 50e-6, suite="latency"),
        _result("peer/pytorch3d-style", 64, 80e-6, suite="latency"),
    ]
    return rows


def test_targets_evaluate():
    ev = targets.evaluate(_synthetic_results(), [1000, 4_000_000], [64], 4_000_000)
    rows = {r["id"]: r for r in ev["rows"]}
    assert ev["at_reference"] and ev["n"] == 4_000_000
    assert rows["fastest_efficiency"]["value"] == pytest.approx(0.7) and rows["fastest_efficiency"]["passed"]
    assert "rodrigues" in rows["fastest_efficiency"]["detail"]
    assert rows["vs_warp_builtin"]["value"] == pytest.approx(2.5) and rows["vs_warp_builtin"]["passed"]
    assert rows["vs_roma"]["value"] == pytest.approx(40 / 3.0) and rows["vs_roma"]["passed"]
    assert "rotate/sandwich" in rows["vs_roma"]["detail"]
    assert rows["shared_vs_matmul"]["value"] == pytest.approx(1.5) and rows["shared_vs_matmul"]["passed"]
    assert rows["backward_ratio"]["value"] == pytest.approx(3.0) and rows["backward_ratio"]["passed"]
    assert rows["small_batch"]["value"] == pytest.approx(0.4) and rows["small_batch"]["passed"]
    assert "peer/isaaclab-style" in rows["small_batch"]["detail"]  # the faster plain-torch baseline
    assert rows["threads"]["value"] == pytest.approx(1.8) and rows["threads"]["passed"] is None


def test_targets_fail_and_missing():
    res = _synthetic_results()
    for r in res:
        if r["case"] == "peer/roma":
            r["time_s"]["median"] = 20.0  # only 6.7x over the slowest variant
        if r["case"] == "grad/matrix":
            r["time_s"]["median"] = 11.0  # 4.4x its forward
    res = [r for r in res if r["case"] != "peer/warp-quat_rotate"]
    rows = {r["id"]: r for r in targets.evaluate(res, [4_000_000], [64], 4_000_000)["rows"]}
    assert rows["vs_roma"]["passed"] is False
    assert rows["backward_ratio"]["passed"] is False and "worst: matrix" in rows["backward_ratio"]["detail"]
    assert rows["vs_warp_builtin"]["passed"] is None and rows["vs_warp_builtin"]["value"] is None


def test_targets_off_reference_size_are_indicative():
    res = _synthetic_results(n=10_000)
    ev = targets.evaluate(res, [1000, 10_000], [64], 4_000_000)
    assert ev["n"] == 10_000 and not ev["at_reference"]


# ------------------------------------------------------------------------------------------
# JSON schema and the report writer
# ------------------------------------------------------------------------------------------


def _synthetic_doc():
    cfg = config.defaults("cpu")
    results = _synthetic_results()
    floors = [
        {
            "n": 4_000_000,
            "dtype": "float32",
            "name": "floor/7r3w",
            "passes": [[7, 3]],
            "bytes_per_point": 40,
            "working_set_bytes": 160_000_000,
            "cache_level": "L3",
            "sets": 1,
            "time_s": {"median": 1.4, "min": 1.3, "p25": 1.35, "p75": 1.5, "samples": 9, "inner": 1},
            "bandwidth_gbs": 0.114,
            "other_load": None,
        }
    ]
    from benchmarks import machine

    info = machine.describe(torch.device("cpu"))
    info["load_average_end"] = info["load_average_start"]
    info["other_cpu_load"] = 1.5  # busy: the report must say so
    return {
        "schema": "quatbatch-benchmark",
        "schema_version": 1,
        "device": "cpu",
        "config": cfg.to_dict() | {"is_default": True},
        "machine": info,
        "clock": "time.perf_counter",
        "duration_s": 1.0,
        "floors": floors,
        "results": results,
        "skipped": [],
        "cases": [
            {"name": c.name, "label": c.label, "group": c.group, "tier": c.tier, "note": c.note} for c in cases.CASES
        ],
        "flops": {"rows": flops.table(), "hand_counts": {k: list(v) for k, v in flops.HAND_COUNTS.items()}},
        "accuracy": {
            "n": 10,
            "reference": "numpy.longdouble",
            "reference_eps": accuracy.extended_eps(),
            "rows": [
                {
                    "case": "rotate/rodrigues",
                    "dtype": "float32",
                    "max_rel": 1e-7,
                    "rms_rel": 5e-8,
                    "max_eps": 0.8,
                    "rms_eps": 0.4,
                }
            ],
        },
        "drift": {
            "steps": 100,
            "chains": 2,
            "angle": 1e-3,
            "checkpoints": [1, 10, 100],
            "rows": [
                {
                    "method": "quaternion",
                    "renormalize": False,
                    "dtype": "float32",
                    "metric": "m",
                    "median": [0.0] * 3,
                    "max": [0.0] * 3,
                }
            ],
        },
        "codegen": [{"case": "codegen/library", "kernel": "k", "packed": 98, "scalar": 156}],
        "targets": targets.evaluate(results, cfg.sizes, cfg.latency_sizes, cfg.reference_n),
    }


def test_schema_accepts_a_synthetic_document():
    report.validate(_synthetic_doc())


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d.pop("results"), "missing keys"),
        (lambda d: d["results"][0].update(extra=1), "unexpected keys"),
        (lambda d: d["results"][0]["time_s"].update(median="fast"), r"\$\.results\[0\]\.time_s\.median"),
        (lambda d: d["targets"]["rows"][0].update(passed="yes"), "passed"),
        (lambda d: d["floors"][0].update(n=True), "got bool"),
    ],
)
def test_schema_rejects(mutate, message):
    doc = copy.deepcopy(_synthetic_doc())
    mutate(doc)
    with pytest.raises(ValueError, match=message):
        report.validate(doc)


def test_report_writer_on_a_synthetic_document(tmp_path):
    doc = _synthetic_doc()
    doc["results"][0]["efficiency"] = float("nan")  # JSON has no NaN: written as null
    written = report.write(doc, tmp_path)
    names = {p.name for p in written}
    assert {
        "cpu-results.json",
        "cpu-report.md",
        "report.md",
        "cpu-time_per_point.png",
        "cpu-efficiency.png",
        "cpu-bars.png",
    } <= names
    loaded = json.loads((tmp_path / "cpu-results.json").read_text())
    report.validate(loaded)
    assert loaded["results"][0]["efficiency"] is None
    md = (tmp_path / "cpu-report.md").read_text()
    for section in (
        "## Speed targets",
        "## Machine",
        "## The note's argument in numbers",
        "## Accuracy",
        "**pass**",
        "The machine was busy",
    ):
        assert section in md
    assert "cpu-report.md" in (tmp_path / "report.md").read_text()
    for p in written:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == PNG_MAGIC


# ------------------------------------------------------------------------------------------
# Smoke: the main-job command, quick
# ------------------------------------------------------------------------------------------


def test_main_quick_smoke(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks", "--quick", "--out", str(tmp_path), "--no-progress"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    doc = json.loads((tmp_path / "cpu-results.json").read_text())
    report.validate(doc)
    assert doc["skipped"] == [], doc["skipped"]
    assert doc["config"]["quick"] and not doc["config"]["is_default"]
    measured = {r["case"] for r in doc["results"]}
    assert measured == {c.name for c in cases.select("cpu")}
    assert all(r["time_s"]["median"] > 0 for r in doc["results"])
    md = (tmp_path / "cpu-report.md").read_text()
    assert "a partial run" in md and "## Speed targets" in md
    import matplotlib.image

    for name in ("cpu-time_per_point.png", "cpu-efficiency.png", "cpu-bars.png"):
        img = matplotlib.image.imread(tmp_path / name)
        assert img.ndim == 3 and img.shape[0] > 100


def test_codegen_counts_packed_and_scalar_instructions():
    from benchmarks import codegen

    listing = "\n".join(
        [
            "  40: vmulps %zmm1,%zmm2,%zmm3",
            "  46: vfmadd231ps %ymm1,%ymm2,%ymm3",
            "  4c: vmulss %xmm1,%xmm2,%xmm3",
            "  52: vaddsd %xmm1,%xmm2,%xmm3",
            "  58: vmovups (%rax),%zmm1",  # a move, not arithmetic
            "  5e: vdivpd %zmm1,%zmm2,%zmm3",
        ]
    )
    assert len(codegen.PACKED.findall(listing)) == 3
    assert len(codegen.SCALAR.findall(listing)) == 2
    assert codegen.count(None) is None
