"""The benchmark package's own logic: FLOP counts, traffic and floors, the timing loop, the targets
table, the JSON schema, rendering from the JSON alone, and a smoke run of ``python -m benchmarks
--quick`` whose report ``--render`` must re-create byte for byte. Nothing here asserts on a time."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import types
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import warp as wp

import quatbatch as qb
from benchmarks import accuracy, cases, config, flops, machine, render, report, run, targets
from quatbatch._rotation import library_kernel
from quatbatch.kernels import quaternion, rotation

REPO = Path(__file__).resolve().parent.parent
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# ------------------------------------------------------------------------------------------
# FLOP counts: the symbolic counter against counts made by hand
# ------------------------------------------------------------------------------------------

#: (mul, add, div) of the compiled code: shared subexpressions, dead code dropped, IEEE zeros kept.
#: dot3 = 3 mul + 2 add; cross = 6 mul + 3 add; Hamilton product = scalar p0 q0 - pv.qv (4 mul,
#: 3 add) + vector p0 qv + q0 pv + pv x qv (12 mul, 9 add).
HAND_COUNTS = {
    # 16 unique products, 12 adds: the textbook count
    "compose/quaternion": (16, 12, 0),
    # 27 products, 18 adds: three dot products per row
    "compose/matrix": (27, 18, 0),
    # a = q (0, v): a full product, 16 mul 12 add (q0*0 and 0*qv run: IEEE); b = a q*: its scalar
    # part is dead, the vector part 12 mul 9 add; q* costs 3 negations
    "rotate/sandwich+unit": (28, 21, 0),
    # (w^2 - u.u) v: 4 mul 3 add + 3 mul; 2w (u x v): 1 + 6 + 3 mul, 3 add; 2(u.v) u: 3 + 1 + 3 mul,
    # 2 add; two vector sums: 6 add -> 24 mul, 14 add; + ||q||^2: its four squares shared with w^2
    # and u.u (0 mul) but summed in another order (3 add), then 1 division (its reciprocal) and 3 mul
    "rotate/rodrigues": (27, 17, 1),
    # the unit matrix: 9 unique products (xx yy zz xy xz yz wx wy wz), 9 doublings, 12 adds; R v: 9 mul 6 add
    "rotate/matrix+unit": (27, 18, 0),
    "apply_matrix": (9, 6, 0),
    # shared quaternion, the operations that depend on the point: rodrigues keeps 19 mul 11 add and
    # the 3 scalings by 1/||q||^2; the matrix form keeps R v only
    "rotate/rodrigues@shared": (22, 11, 0),
    "rotate/matrix@shared": (9, 6, 0),
    # zeros folded: the sandwich's first product loses q0*0 and 0*qv (4 mul, 4 add; its 0 - q.v
    # becomes a negation)
    "rotate/sandwich+unit@folded": (24, 17, 0),
}


@pytest.mark.parametrize("name", sorted(HAND_COUNTS))
def test_flop_counter_matches_hand_counts(name):
    base, _, variant = name.partition("@")
    _, _, fn, kinds, point = next(f for f in flops.FORMULAS if f[0] == base)
    if variant == "shared":
        c = flops.count(fn, kinds, depends_on=point)
    else:
        c = flops.count(fn, kinds, fold_zeros=variant == "folded")
    assert (c.mul, c.add, c.div) == HAND_COUNTS[name]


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


def test_counter_counts_comparisons_and_both_sides_of_a_select():
    def f(a, b):
        return flops._WP.where(a > b, a * a, b * b)

    c = flops.count(f, ("scalar", "scalar"))
    assert (c.mul, c.cmp) == (2, 1)


def test_flop_table_rows_are_complete():
    rows = flops.table()
    names = [r["name"] for r in rows]
    assert len(names) == len(set(names)) and "rotate_axis_angle" in names and "renormalize/matrix" in names
    for r in rows:
        assert r["compiled"]["flops"] == r["compiled"]["mul"] + r["compiled"]["add"] + r["compiled"]["div"]
        assert r["zeros_folded"]["flops"] <= r["compiled"]["flops"]
    assert quaternion.hamilton_product and rotation.rotate_matrix  # the formulas counted are the library's


# ------------------------------------------------------------------------------------------
# Traffic and floors
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "key, f32_bytes, working_set",
    [
        ("forward", 40, 10),  # 16 B quaternion + 12 B point read, 12 B written
        ("shared", 24, 6),  # 12 B read + 12 B written
        ("matrix", 60, 15),  # 36 B matrix + 12 B point read, 12 B written
        ("forward_backward", 108, 20),  # 40 B forward + (16 + 12 + 12) B read, (16 + 12) B written
        ("compose_quaternion", 48, 12),
        ("compose_matrix", 108, 27),
        ("half", 20, 5),  # float16 storage in a float32 block: half the forward bytes
    ],
)
def test_traffic_bytes_and_working_set(key, f32_bytes, working_set):
    t = cases.traffic(key)
    assert cases.bytes_per_point(t, 4) == f32_bytes and cases.bytes_per_point(t, 8) == 2 * f32_bytes
    assert t["working_set"] == working_set


def test_every_case_has_known_traffic():
    for c in cases.CASES:
        assert c.traffic is None or c.traffic in cases.TRAFFIC, c.name
    assert {c.group for c in cases.CASES} <= set(cases.GROUPS)


def test_floor_copies_half_of_each_pass_each_way():
    t = cases.traffic("forward_backward")
    fn = cases.floor_callable(t, 10, torch.float64, "cpu")
    pairs = next(c.cell_contents for c in fn.__closure__ if isinstance(c.cell_contents, list))
    assert [p[0].numel() for p in pairs] == [50, 85]  # (7 + 3) / 2 and (10 + 7) / 2 scalars per point
    assert sum(2 * p[0].numel() for p in pairs) * 8 == cases.bytes_per_point(t, 8) * 10
    fn()
    assert all(torch.equal(src, dst) for src, dst in pairs)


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

    def fn(self):
        self.calls += 1


def test_calibrate_picks_enough_calls_per_sample():
    clock = FakeClock(1e-5)
    inner, per_call = run.calibrate([clock.fn], clock, min_sample_s=1e-3)
    assert per_call == pytest.approx(1e-5) and inner == 100


def test_samples_cycle_through_input_sets():
    clock, seen = FakeClock(1e-3), []
    fns = [lambda i=i: (seen.append(i), clock.fn()) for i in range(3)]
    assert run.take_samples(fns, clock, inner=4, count=2) == [pytest.approx(1e-3)] * 2
    assert seen == [0, 1, 2, 0, 1, 2, 0, 1]


def test_sample_plan_respects_budget_and_floor():
    assert run.sample_plan(0.001, 1, repeats=9, budget_s=1.0) == 9
    assert run.sample_plan(0.5, 1, repeats=9, budget_s=1.0) == 3  # never fewer than 3
    assert run.sample_plan(0.1, 1, repeats=9, budget_s=0.5) == 5


def test_summarize():
    s = run.summarize([3.0, 1.0, 2.0, 4.0, 5.0], inner=7)
    assert s == {"median": 3.0, "min": 1.0, "p25": 2.0, "p75": 4.0, "samples": 5, "inner": 7}


def test_clocks_per_device():
    assert run.Clock(torch.device("cpu")).name == "time.perf_counter"
    assert run.Clock(torch.device("cuda")).name == "torch.cuda.Event"  # built without a card


def test_sets_needed():
    cpu, cuda = torch.device("cpu"), torch.device("cuda")
    assert cases.sets_needed(cpu, 400_000, 50_000_000) == 1
    assert cases.sets_needed(cuda, 400_000, 50_000_000) == 250  # twice the L2
    assert cases.sets_needed(cuda, 10**9, 50_000_000) == 1
    assert cases.sets_needed(cuda, 100, 50_000_000) == 256  # capped


def test_other_load_from_snapshots():
    # 2 CPU-seconds busy in 1 s of wall time, 1 of them ours: one CPU busy with other work
    assert machine.other_load((10.0, 2.0, 5.0), (12.0, 3.0, 6.0)) == pytest.approx(1.0)
    assert machine.other_load((float("nan"), 0.0, 0.0), (float("nan"), 1.0, 1.0)) is None
    assert len(machine.cpu_snapshot()) == 3


def test_codegen_counts_packed_and_scalar_instructions(monkeypatch):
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
    assert len(machine.PACKED.findall(listing)) == 3 and len(machine.SCALAR.findall(listing)) == 2
    qb.rotate(qb.random(8), torch.randn(8, 3))  # builds and loads the library's CPU module
    kernel, none = library_kernel(wp.float32), {"packed": None, "scalar": None}
    counts = machine.count_instructions(kernel)
    assert counts["packed"] > 0 and counts["scalar"] >= 0  # the library's loop is vectorised (objdump: binutils)
    never_built = types.SimpleNamespace(module=types.SimpleNamespace(execs={}), key="k")
    assert machine.count_instructions(never_built) == none  # no object file: no counts
    monkeypatch.setattr(machine.shutil, "which", lambda tool: None)
    assert machine.count_instructions(kernel) == none  # no objdump: no counts


# ------------------------------------------------------------------------------------------
# Config and cases
# ------------------------------------------------------------------------------------------


def test_parse_sizes():
    assert config.parse_sizes("1e3, 4e6,1_000,64") == (64, 1000, 4_000_000)


@pytest.mark.parametrize("text", ["", "abc", "1.5", "0", "-3", "1e3,,x"])
def test_parse_sizes_rejects(text):
    with pytest.raises(ValueError, match="--sizes"):
        config.parse_sizes(text)


def test_defaults():
    cpu, gpu = config.defaults("cpu"), config.defaults("cuda")
    assert cpu.sizes[0] == 1_000 and cpu.sizes[-1] == 4_000_000  # L1 to DRAM, a few minutes on two cores
    assert cpu.reference_n == 4_000_000 and cpu.reference_n in cpu.sizes
    assert cpu.to_dict()["is_default"] and not config.defaults("cpu", quick=True).to_dict()["is_default"]
    assert gpu.sizes[0] == 10_000 and gpu.sizes[-1] == 100_000_000 and gpu.latency_sizes == (64, 1024)
    assert gpu.reference_n == 32_000_000 and gpu.reference_n in gpu.sizes
    assert report.REPORT_PREFIX[gpu.device] == "gpu" and report.REPORT_PREFIX[cpu.device] == "cpu"
    assert config.defaults("cpu", quick=True).out != cpu.out  # quick runs never write over the committed report
    with pytest.raises(ValueError, match=r"`device`.*'gpu'"):
        config.defaults("gpu")
    # an --only that names no pattern is written as null, like a run without --only
    assert replace(cpu, only=()).to_dict()["only"] is None and replace(cpu, only=("a*",)).to_dict()["only"] == ["a*"]


def test_slow_tier_sizes():
    c = config.defaults("cpu")
    slow = config.sizes_for(c, "slow")
    assert max(n for n in slow if n != c.reference_n) <= c.slow_max_n and c.reference_n in slow


def test_case_names_selectable():
    assert {c.name for c in cases.select("cpu", ["rotate/*"])} == {
        f"rotate/{m}{u}" for m in cases.METHODS for u in ("", "+unit")
    }
    assert all("cpu" in c.devices for c in cases.select("cpu"))
    assert "peer/scipy" not in {c.name for c in cases.select("cuda")}
    assert f"graph/{qb.DEFAULT_METHOD}" in {c.name for c in cases.select("cuda", ["graph/*"])}


_CASE_DEVICES = [pytest.param(c, "cpu", id=f"{c.name}-cpu") for c in cases.CASES if "cpu" in c.devices] + [
    pytest.param(
        c, "cuda", id=f"{c.name}-cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA")
    )
    for c in cases.CASES
    if "cuda" in c.devices
]


@pytest.mark.parametrize(("case", "device"), _CASE_DEVICES)
def test_every_case_runs_on_tiny_inputs(case, device):
    x = cases.Inputs(8, torch.float64, torch.device(device), seed=0)
    out = case.build(x)()
    if case.reference is not None:
        assert tuple(np.shape(out.detach() if isinstance(out, torch.Tensor) else out)) == (8, 3)
        assert accuracy.errors(case, x)["max_rel"] < 1e-12  # float64: every case rotates correctly


def test_a_case_that_fails_in_the_accuracy_table_is_recorded_not_fatal():
    # on a card, a broken peer once ended the run here, after every timing had been taken
    def broken(x):
        raise RuntimeError("no such device")

    bad = cases.Case("peer/broken", "a peer that raises", "peer", broken, "forward", reference=cases.PP)
    skipped: list = []
    rows = accuracy.accuracy_table([bad, cases.by_name("rotate/rodrigues")], 16, [torch.float64], "cpu", skipped)
    assert [r["case"] for r in rows] == ["rotate/rodrigues"] and rows[0]["max_rel"] < 1e-12
    assert skipped == [{"case": "peer/broken", "suite": "accuracy", "n": 16, "dtype": "float64",
                        "reason": "RuntimeError('no such device')"}]  # fmt: skip


def test_one_thread_case_restores_the_thread_count():
    before = qb.get_num_threads()
    cases.by_name(f"threads/{qb.DEFAULT_METHOD}@1").build(cases.Inputs(8, torch.float32, "cpu"))()
    assert qb.get_num_threads() == before


def test_drift_shapes():
    d = accuracy.drift(steps=100, chains=2, dtypes=[torch.float32], device=torch.device("cpu"))
    assert d["checkpoints"] == [1, 10, 100] and len(d["rows"]) == 4  # quaternion / matrix x renormalised or not
    for r in d["rows"]:
        assert len(r["median"]) == 3 and all(np.isfinite(r["max"]))
        assert r["max"][-1] < 1e-3  # 100 float32 steps stay close to a rotation


# ------------------------------------------------------------------------------------------
# Targets
# ------------------------------------------------------------------------------------------


def _result(case, n, t, eff=None, suite="sweep", dtype="float32"):
    stats = {"median": t, "min": t, "p25": t, "p75": t, "samples": 3, "inner": 1}
    row = {"n": n, "dtype": dtype, "time_s": stats, "bytes_per_point": 40, "working_set_bytes": 40 * n}
    row |= {"cache_level": "DRAM", "sets": 1, "other_load": 0.1, "suite": suite, "case": case}
    row |= {"group": cases.by_name(case).group, "ns_per_point": t / n * 1e9, "floor_s": t * eff if eff else None}
    return row | {"efficiency": eff}


def _synthetic_results(n=4_000_000, dtype="float32"):
    rows = []
    for m, t in (("sandwich", 3.0), ("rodrigues", 2.0), ("matrix", 2.5)):
        rows.append(_result(f"rotate/{m}", n, t, eff=0.7 * 2.0 / t, dtype=dtype))
        rows.append(_result(f"rotate/{m}+unit", n, t * 0.9, eff=0.7 * 2.0 / (0.9 * t), dtype=dtype))
        rows.append(_result(f"grad/{m}", n, t * 3.0, eff=0.3, dtype=dtype))
        rows.append(_result(f"shared/{m}", n, t / 2, dtype=dtype))
        rows.append(_result(f"out/shared-{m}", n, t / 2.5, eff=0.5 if m == "rodrigues" else 0.4, dtype=dtype))
    rows += [
        _result("apply_matrix", n, 4.0, eff=0.5, dtype=dtype),
        _result("peer/warp-quat_rotate", n, 5.0, dtype=dtype),
        _result("peer/roma", n, 40.0, dtype=dtype),  # 40 / 3.0 = 13x over the slowest variant
        _result("shared-peer/points@R.T", n, 1.5, dtype=dtype),
        _result("threads/rodrigues@1", n, 3.6, dtype=dtype),
        _result("reference/new-output", n, 1.0, dtype=dtype),
        _result("rotate/rodrigues", 64, 20e-6, suite="latency", dtype=dtype),
        _result("peer/isaaclab-style", 64, 50e-6, suite="latency", dtype=dtype),
        _result("peer/pytorch3d-style", 64, 80e-6, suite="latency", dtype=dtype),
    ]
    return rows


def _rows(results, device="cpu", sizes=(1000, 4_000_000), reference=4_000_000):
    return {r["id"]: r for r in targets.evaluate(results, sizes, [64], reference, device)["rows"]}


def test_targets_evaluate():
    ev = targets.evaluate(_synthetic_results(), [1000, 4_000_000], [64], 4_000_000)
    rows = {r["id"]: r for r in ev["rows"]}
    assert ev["at_reference"] and ev["n"] == 4_000_000
    assert rows["fastest_efficiency"]["value"] == pytest.approx(0.7) and rows["fastest_efficiency"]["passed"]
    assert "rotate/rodrigues" in rows["fastest_efficiency"]["detail"]
    assert rows["vs_warp_builtin"]["value"] == pytest.approx(2.5) and rows["vs_warp_builtin"]["passed"]
    assert rows["vs_roma"]["value"] == pytest.approx(40 / 3.0) and rows["vs_roma"]["passed"]
    assert "rotate/sandwich " in rows["vs_roma"]["detail"]  # the slowest variant decides
    assert rows["shared_vs_matmul"]["value"] == pytest.approx(1.5) and rows["shared_vs_matmul"]["passed"]
    assert rows["backward_ratio"]["value"] == pytest.approx(3.0) and rows["backward_ratio"]["passed"]
    assert rows["small_batch"]["value"] == pytest.approx(0.4) and rows["small_batch"]["passed"]
    assert "peer/isaaclab-style" in rows["small_batch"]["detail"]  # the faster plain-torch baseline
    assert rows["small_batch_vs_pytorch3d-style"]["value"] == pytest.approx(0.25)
    assert rows["threads"]["value"] == pytest.approx(1.8) and rows["threads"]["passed"] is None
    assert rows["shared_efficiency_out"]["value"] == pytest.approx(0.5)  # the fastest: out/shared-rodrigues


def test_targets_fail_and_missing():
    res = _synthetic_results()
    for r in res:
        if r["case"] == "peer/roma":
            r["time_s"]["median"] = 20.0  # only 6.7x over the slowest variant
        if r["case"] == "grad/matrix":
            r["time_s"]["median"] = 11.0  # 4.4x its forward
    rows = _rows([r for r in res if r["case"] != "peer/warp-quat_rotate"])
    assert rows["vs_roma"]["passed"] is False
    assert rows["backward_ratio"]["passed"] is False and rows["backward_ratio"]["detail"].startswith("grad/matrix")
    assert rows["vs_warp_builtin"]["passed"] is None and rows["vs_warp_builtin"]["value"] is None
    # "slowest" needs every case: without one variant the roma row is not measured, not passed
    assert _rows([r for r in res if r["case"] != "rotate/matrix+unit"])["vs_roma"]["value"] is None


def test_targets_bounds_per_device():
    cpu, cuda = _rows(_synthetic_results()), _rows(_synthetic_results(32_000_000), "cuda", (32_000_000,), 32_000_000)
    assert (cpu["fastest_efficiency"]["threshold"], cpu["fastest_efficiency"]["aim"]) == (0.6, 0.8)
    assert cuda["fastest_efficiency"]["threshold"] == 0.8 and cuda["fastest_efficiency"]["n"] == 32_000_000
    assert cuda["backward_ratio"]["threshold"] == 3.0 and cuda["vs_warp_builtin"]["threshold"] is None
    # the shared-quaternion aims are read from the table like their siblings', on both devices
    assert cpu["shared_efficiency_out"]["aim"] == cpu["shared_efficiency"]["aim"] == 0.8
    assert cuda["shared_efficiency_out"]["threshold"] == cuda["shared_efficiency"]["threshold"] == 0.8


def test_targets_off_reference_size_are_indicative():
    ev = targets.evaluate(_synthetic_results(n=10_000), [1000, 10_000], [64], 4_000_000)
    assert ev["n"] == 10_000 and not ev["at_reference"]


# ------------------------------------------------------------------------------------------
# The JSON schema, and rendering from the JSON alone
# ------------------------------------------------------------------------------------------


def _synthetic_doc(n=4_000_000, dtypes=("float32",), device="cpu"):
    cfg = config.defaults(device)
    results = [r for dt in dtypes for r in _synthetic_results(n, dt)]
    t = {"median": 1.4, "min": 1.3, "p25": 1.35, "p75": 1.5, "samples": 9, "inner": 1}
    floors = [
        {"n": n, "dtype": dt, "time_s": t, "bytes_per_point": 40, "working_set_bytes": 40 * n, "cache_level": "L3"}
        | {"sets": 1, "other_load": None, "name": "floor/forward", "traffic": "forward", "bandwidth_gbs": 0.114}
        for dt in dtypes
    ]
    info = machine.describe(torch.device("cpu"))
    info |= {"load_average_end": info["load_average_start"], "other_cpu_load": 1.5}  # busy: the report must say so
    acc = {
        "case": "rotate/rodrigues",
        "dtype": "float32",
        "max_rel": 1e-7,
        "rms_rel": 5e-8,
        "max_eps": 0.8,
        "rms_eps": 0.4,
    }
    drift = {"method": "quaternion", "renormalize": False, "dtype": "float32", "metric": "m", "median": [0.0] * 3}
    names = [c.name for c in cases.CASES]
    return {
        "schema": "quatbatch-benchmark",
        "schema_version": run.SCHEMA_VERSION,
        "device": device,
        "config": cfg.to_dict() | {"is_default": True, "sizes": [1000, n], "dtypes": list(dtypes), "reference_n": n},
        "constants": run.constants(),
        "machine": info,
        "clock": "time.perf_counter",
        "duration_s": 1.0,
        "floors": floors,
        "results": results,
        "skipped": [],
        "cases": [
            {"name": c.name, "label": c.label, "group": c.group, "tier": c.tier, "traffic": c.traffic, "note": c.note}
            for c in cases.CASES
        ],
        "flops": flops.table(),
        "accuracy": {"n": 10, "reference": "numpy.longdouble", "reference_eps": accuracy.extended_eps(), "rows": [acc]},
        "drift": {
            "steps": 100,
            "chains": 2,
            "angle": 1e-3,
            "checkpoints": [1, 10, 100],
            "rows": [drift | {"max": [0.0] * 3}],
        },
        "codegen": [{"case": "codegen/library", "kernel": "k", "packed": 98, "scalar": 156}]
        * ("codegen/library" in names),
        "targets": targets.evaluate(results, [1000, n], cfg.latency_sizes, n, device),
        "endtoend": None,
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
        (lambda d: d["constants"].pop("default_method"), r"\$\.constants: missing keys \['default_method'\]"),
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
    names = {p.name for p in report.write(doc, tmp_path)}
    assert names == {
        f"cpu-{x}" for x in ("results.json", "report.md", "time_per_point.png", "efficiency.png", "bars.png")
    } | {"report.md"}
    loaded = json.loads((tmp_path / "cpu-results.json").read_text())
    report.validate(loaded)
    assert loaded["results"][0]["efficiency"] is None
    md = (tmp_path / "cpu-report.md").read_text()
    for section in ("## Speed targets", "## Machine", "## The note's argument in numbers", "## Accuracy",
                    "### Drift under composition", "## Small batches", "## Code generation on the CPU",
                    "**Against the note.**", "**pass**", "The machine was busy", "## Notes"):  # fmt: skip
        assert section in md, section
    assert "{" not in md.replace("{}", "")  # every template field filled
    assert "cpu-report.md" in (tmp_path / "report.md").read_text()
    for name in names - {"cpu-results.json", "cpu-report.md", "report.md"}:
        assert (tmp_path / name).read_bytes()[:8] == PNG_MAGIC


def test_render_reads_constants_and_bytes_from_the_json():
    doc = report.finite(_synthetic_doc())
    doc["constants"]["default_method"] = "sandwich"  # an old run's default, unlike today's library
    for r in doc["results"]:
        r["case"] = r["case"].replace("threads/rodrigues@1", "threads/sandwich@1")
    doc["cases"].append(doc["cases"][-1] | {"name": "threads/sandwich@1", "group": "threads"})
    doc["constants"]["traffic"]["forward"]["passes"] = [[8, 3]]  # an old run's bytes
    md = render.markdown(doc, [])
    assert "1 thread / default threads (`sandwich`)" in md
    assert "forward: q 16 B + v 12 B read, out 12 B written (44 B)" in md
    assert "44 for the quaternion forms" in md


def test_mmap_note_counts_the_dtype_of_the_output():
    # 2e6 points: a float32 (N, 3) result is 24 MB, under glibc's 32 MiB threshold; float64's 48 MB is above
    md = render.markdown(report.finite(_synthetic_doc(2_000_000, ("float32", "float64"))), [])
    notes = md.split("## Notes")[1]
    f32, f64 = (
        next(ln for ln in notes.splitlines() if ln.startswith(f"- {dt}: a fresh")) for dt in ("float32", "float64")
    )
    assert "mmap threshold" not in f32 and "mmap threshold" in f64


def test_the_end_to_end_section_is_rendered_from_the_json():
    doc = report.finite(_synthetic_doc())
    run_ = {"wall_s": 0.8, "walls_s": [0.8], "peak_rss_bytes": 193e6, "first_byte_s": 0.5}
    doc["endtoend"] = {"quatbatch": run_, "bare_import": run_ | {"peak_rss_bytes": 63e6, "first_byte_s": None}}
    doc["endtoend"] |= {"pcl": {"found": False, "reason": "pcl_transform_point_cloud not found on PATH"}}
    doc["endtoend"] |= {"points": 1000, "repeats": 1, "speedup": None, "rss_over_bare_bytes": 130e6}
    doc["endtoend"] |= {"targets": {"speedup_min": 2.0, "rss_over_bare_max_bytes": 150e6, "first_byte_max_s": 1.0}}
    doc["endtoend"] |= {"commands": {"quatbatch": ["quatbatch", "rotate"]}, "versions": {"numpy": "2"}}
    doc["endtoend"] |= {"machine": {"cpus": 2, "load_1min": 0.5}}
    report.validate(doc)
    md = render.markdown(doc, [])
    assert "## End to end against PCL" in md and "PCL skipped: pcl_transform_point_cloud not found" in md
    assert md.index("## End to end against PCL") < md.index("## Notes")
    assert "## End to end" not in render.markdown(report.finite(_synthetic_doc()), [])


def test_plot_target_line_is_the_device_bound():
    cpu, gpu = _synthetic_doc(), _synthetic_doc(32_000_000, device="cuda")
    assert render.target_line(cpu) == (0.6, "target at N=4e6 (0.6)")
    assert render.target_line(gpu) == (0.8, "target at N=3.2e7 (0.8)")


def test_no_reference_to_missing_design_doc():
    benchmarks = REPO / "benchmarks"
    for path in [*benchmarks.glob("*.py"), benchmarks / "report_template.md", REPO / "tests" / "test_benchmarks.py"]:
        text = path.read_text()
        assert "DESIGN" + ".md" not in text and "the " + "lead" not in text, path


# ------------------------------------------------------------------------------------------
# Smoke: the main-job command, quick, and its report re-rendered from the JSON
# ------------------------------------------------------------------------------------------


def _benchmarks(*args):
    proc = subprocess.run([sys.executable, "-m", "benchmarks", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=600, env=dict(os.environ, PYTHONUNBUFFERED="1"))  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_main_quick_then_render_byte_for_byte(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _benchmarks("--quick", "--out", str(a), "--no-progress")
    doc = json.loads((a / "cpu-results.json").read_text())
    report.validate(doc)
    assert doc["skipped"] == [], doc["skipped"]
    assert doc["config"]["quick"] and not doc["config"]["is_default"]
    assert {r["case"] for r in doc["results"]} == {c.name for c in cases.select("cpu")}
    assert all(r["time_s"]["median"] > 0 for r in doc["results"])
    md = (a / "cpu-report.md").read_text()
    assert "a partial run" in md and "## Speed targets" in md
    import matplotlib.image

    for name in ("cpu-time_per_point.png", "cpu-efficiency.png", "cpu-bars.png"):
        img = matplotlib.image.imread(a / name)
        assert img.ndim == 3 and img.shape[0] > 100
    _benchmarks("--render", str(a / "cpu-results.json"), "--out", str(b))
    for name in ("cpu-report.md", "cpu-results.json", "report.md"):
        assert (b / name).read_bytes() == (a / name).read_bytes(), name
