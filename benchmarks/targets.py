"""The speed targets, as data: one row per target, evaluated on one run's float32 medians.

A row's value is ``numerator / denominator`` (times of the same run), or the efficiency of a case. A side is
``(how, cases)``: ``fastest`` (the smallest median measured), ``slowest`` (the largest) or ``each`` (paired
with the other side's cases one to one, or each with its single one; the worst ratio counts); ``slowest`` and
``each`` need every case measured. Rows are evaluated at ``Config.reference_n`` (4e6 on the CPU, 3.2e7 on
CUDA), else at the run's largest size and marked indicative, the ``latency`` suite's at 64 points. A row whose
cases were not measured (``--only``) shows ``passed: None``; a ``None`` bound makes it information only.

Readings of the wording: "the fastest method" is the fastest normalising form (``assume_unit`` False); roma
runs its cheapest call (``is_normalized=True``) and the slowest of the six method x ``assume_unit`` variants
decides; "well under plain torch" at 64 points is at most half the time of the faster plain-torch peer.
"""

from __future__ import annotations

from collections.abc import Sequence

import quatbatch as qb

from .cases import DEFAULT, METHODS, OPS

FORMS = [f"rotate/{m}" for m in METHODS]
TORCH = ["peer/isaaclab-style", "peer/pytorch3d-style"]
FAST_FRAME_OPS = ["multiply", "conjugate", "inverse", "normalize", "to_matrix"]
FRAME_OPS = [*FAST_FRAME_OPS, "from_matrix", "to_axis_angle", "from_axis_angle", "from_euler_zxz", "to_euler_zxz"]
FRAMES, FRAMES_ROMA = [f"frames/{op}" for op in FRAME_OPS], [f"frames-peer/{op}-roma" for op in FRAME_OPS]
INTERP_OPS = ["slerp", "from_euler", "to_euler", "from_rotvec", "to_rotvec"]
POSE_FORMS = ["poses/transform+out", *(f"poses/transform-{m}+out" for m in METHODS if m != DEFAULT)]
ROTATE = ("fastest", [f"rotate/{DEFAULT}"])

# fmt: off
#: id, description, suite, numerator (or the cases whose efficiency counts), denominator (None: efficiency),
#: comparison, {device: (bound, aim)} (absent: information)
TARGETS = [
    ("fastest_efficiency", "fastest qb.rotate method: efficiency (floor / time)", "sweep",
     ("fastest", FORMS), None, ">=", {"cpu": (0.6, 0.8), "cuda": (0.8, None)}),
    ("fastest_efficiency_out", "fastest qb.rotate method into out= (allocated once): efficiency (floor / time)",
     "sweep", ("fastest", [f"out/{m}" for m in METHODS]), None, ">=", {"cpu": (0.6, 0.8), "cuda": (0.8, None)}),
    ("vs_warp_builtin", "fastest method vs a plain Warp kernel calling wp.quat_rotate: speed-up", "sweep",
     ("fastest", ["peer/warp-quat_rotate"]), ("fastest", FORMS), ">=", {"cpu": (2.0, None)}),
    ("vs_roma", "every method, with and without assume_unit, vs roma.quat_action: smallest speed-up", "sweep",
     ("fastest", ["peer/roma"]), ("slowest", FORMS + [f + "+unit" for f in FORMS]), ">=", {"cpu": (10.0, None)}),
    ("vs_plain_torch", "every method vs the fastest plain-torch re-implementation: smallest speed-up", "sweep",
     ("fastest", TORCH), ("slowest", FORMS), ">=", {"cuda": (5.0, None)}),
    ("shared_vs_matmul", "one shared quaternion vs torch points @ R.T: speed-up", "sweep",
     ("fastest", ["shared-peer/points@R.T"]), ("fastest", [f"shared/{m}" for m in METHODS]), ">=",
     {"cpu": (1.0, None), "cuda": (1.0, None)}),
    ("shared_efficiency_out", "one shared quaternion into out=: efficiency of the fastest method (floor / time)",
     "sweep", ("fastest", [f"out/shared-{m}" for m in METHODS]), None, ">=", {"cpu": (None, 0.8), "cuda": (0.8, None)}),
    ("shared_efficiency", "one shared quaternion: efficiency of the fastest method (floor / time)", "sweep",
     ("fastest", [f"shared/{m}" for m in METHODS]), None, ">=", {"cpu": (None, 0.8), "cuda": (0.8, None)}),
    ("backward_ratio", "forward + backward / forward (worst method)", "sweep",
     ("each", [f"grad/{m}" for m in METHODS]), ("each", FORMS), "<=", {"cpu": (4.0, None), "cuda": (3.0, None)}),
    ("small_batch", "qb.rotate on 64 points vs plain torch: time ratio", "latency",
     ROTATE, ("fastest", TORCH), "<=", {"cpu": (0.5, None)}),
    *((f"small_batch_vs_{p.split('/')[1]}", f"qb.rotate on 64 points vs {p}: time ratio", "latency",
       ROTATE, ("fastest", [p]), "<=", {}) for p in TORCH),
    ("graph_speedup", "qb.rotate on 64 points: launched directly / replayed from a CUDA graph", "latency",
     ROTATE, ("fastest", [f"graph/{DEFAULT}"]), ">=", {}),
    ("half_speedup", "float16 storage vs float32, fastest method of each, per-point quaternions: speed-up", "sweep",
     ("fastest", FORMS), ("fastest", [f"half/{m}" for m in METHODS]), ">=", {"cuda": (1.6, None)}),
    ("threads", f"1 thread / {qb.get_num_threads()} threads: time ratio", "sweep",
     ("fastest", [f"threads/{DEFAULT}@1"]), ROTATE, ">=", {}),
    # frames: each op into out= beside its own floor, against roma, and its fixed cost at 64
    *((f"efficiency_out_{op}", f"qb.{op} into out=: efficiency (floor / time)", "sweep",
       ("fastest", [f"{group}/{op}+out"]), None, ">=", {"cpu": (0.6 if op in FAST_FRAME_OPS else 0.4, None)})
      for group, ops in (("frames", FRAME_OPS + ["apply_matrix"]), ("interp", INTERP_OPS)) for op in ops),
    ("efficiency_out_from_matrix_valid", "qb.from_matrix(assume_valid=True) into out=: efficiency (floor / time)",
     "sweep", ("fastest", ["frames/from_matrix-valid+out"]), None, ">=", {}),
    ("frames_vs_roma", "every frame op vs roma's equivalent at N = 1e6: smallest speed-up", "sweep:1000000",
     ("each", FRAMES_ROMA), ("each", FRAMES), ">=", {"cpu": (5.0, None)}),
    ("frames_fixed_cost", "every frame op on 64 elements vs qb.rotate on 64 points: worst time ratio", "latency",
     ("each", FRAMES), ROTATE, "<=", {"cpu": (1.25, None)}),
    ("frames_vs_torch_64", "normalize and conjugate on 64 vs F.normalize and torch.cat: worst time ratio", "latency",
     ("each", ["frames/normalize", "frames/conjugate"]),
     ("each", ["frames-peer/normalize-F.normalize", "frames-peer/conjugate-torch-cat"]), "<=", {"cpu": (1.0, None)}),
    ("frames_vs_roma_64", "every frame op on 64 elements vs roma's: worst time ratio", "latency",
     ("each", FRAMES), ("each", FRAMES_ROMA), "<=", {"cpu": (1.0, None)}),
    *((f"backward_vs_isaaclab_{n}", f"qb.rotate forward + backward on {n} points vs the Isaac-Lab-style peer's: "
       "time ratio", f"latency:{n}", ("fastest", [f"grad/{DEFAULT}"]), ("fastest", ["grad-peer/isaaclab-style"]),
       "<=", {"cpu": (1.0, None)}) for n in (64, 1024)),
    # poses
    ("pose_efficiency_out", "fastest transform form into out=: efficiency (floor / time)", "sweep",
     ("fastest", POSE_FORMS), None, ">=", {"cpu": (0.6, None)}),
    ("pose_vs_4x4", "every transform form into out= vs the plain-torch 4x4 product, per-point poses: smallest speed-up",
     "sweep", ("fastest", ["poses-peer/transform-4x4-pytorch3d-style"]), ("slowest", POSE_FORMS), ">=",
     {"cpu": (10.0, None)}),
    ("pose_shared_vs_4x4", "one shared pose into out= vs the plain-torch 4x4 product: speed-up", "sweep",
     ("fastest", ["poses-peer/transform-shared-4x4"]), ("fastest", ["poses/transform-shared+out"]), ">=",
     {"cpu": (1.0, None)}),
    # interpolation, averaging, conversions: each against its fastest peer at 1e6
    *((f"{op}_vs_peers", f"qb.{op} vs its fastest peer at N = 1e6: speed-up", "sweep:1000000",
       ("fastest", [f"interp-peer/{op}-{p}" for p in peers]), ("fastest", [f"interp/{op}"]), ">=", {"cpu": (5.0, None)})
      for op, (*_, peers) in OPS["interp"].items() if peers),
]
# fmt: on


def _pick(side, times: dict) -> list[tuple[str, float]] | None:
    """The (case, time) pairs a side stands for, or None when what it needs was not measured."""
    how, names = side
    got = [(c, times[c]) for c in names if times.get(c)]
    if how == "fastest":
        return [min(got, key=lambda x: x[1])] if got else None
    if len(got) < len(names):
        return None
    return [max(got, key=lambda x: x[1])] if how == "slowest" else got


def evaluate(results: Sequence[dict], sizes, latency_sizes, reference_n: int, device: str = "cpu") -> dict:
    """The pass/fail table, ``{"n", "at_reference", "rows"}``, with ``device``'s bounds."""
    at_reference = reference_n in sizes
    n = reference_n if at_reference else max(sizes, default=None)
    small = 64 if 64 in latency_sizes else min(latency_sizes, default=None)
    rows = []
    for tid, description, suite, num, den, op, bounds in TARGETS:
        suite, _, at = suite.partition(":")  # "latency:1024", "sweep:1000000": a size of its own
        size = int(at) if at else n if suite == "sweep" else small
        got = [r for r in results if r["suite"] == suite and r["n"] == size and r["dtype"] == "float32"]
        times = {r["case"]: r["time_s"]["median"] for r in got}
        a, b = _pick(num, times), den and _pick(den, times)
        value, detail = None, "not measured"
        if den is None and a:
            value = next(r["efficiency"] for r in got if r["case"] == a[0][0])
            detail = f"{a[0][0]} {a[0][1] / size * 1e9:.3g} ns per point"
        elif a and b:  # "each" and "each" pair one to one; a single case pairs with each of the other side
            pairs = zip(a, b) if len(a) == len(b) else [(x, y) for x in a for y in b]
            ratios = [(x[1] / y[1], x, y) for x, y in pairs]
            value, x, y = (max if op == "<=" else min)(ratios, key=lambda r: r[0])
            unit, scale = ("us per call", 1e6) if suite == "latency" else ("ns per point", 1e9 / size)
            detail = f"{x[0]} {x[1] * scale:.3g} vs {y[0]} {y[1] * scale:.3g} {unit}"
            if len(ratios) > 1:
                detail += "; " + ", ".join(f"{p[0]}/{q[0]} {r:.2f}" for r, p, q in ratios)
        bound, aim = bounds.get(device, (None, None))
        passed = None if value is None or bound is None else bool(value >= bound if op == ">=" else value <= bound)
        rows.append(dict(id=tid, description=description, value=value, op=op, threshold=bound, aim=aim,
                         passed=passed, detail=detail, n=size))  # fmt: skip
    return {"n": n, "at_reference": at_reference, "rows": rows}
