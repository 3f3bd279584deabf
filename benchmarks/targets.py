"""The issue's speed targets, evaluated on one run's measurements.

Each target is a ratio of two medians measured in the same run (absolute times mean little on
a shared machine), compared with a threshold. They are evaluated in float32 at
``Config.reference_n`` (4e6); a run without that size (``--quick``, ``--sizes``) evaluates them at
its largest size and marks them indicative. A target whose inputs were not measured (``--only``)
shows ``passed: None``.

Readings of the issue's wording, stated once here and in the report:

* "the fastest method": the fastest of ``sandwich``, ``rodrigues``, ``matrix`` with the default
  ``assume_unit=False`` (the normalising forms every user gets);
* "at least 10x faster than roma": against roma's cheapest call (``is_normalized=True``), for
  each of the six method x ``assume_unit`` variants, so the slowest variant decides;
* "one shared quaternion ... at least as fast as points @ R.T": the fastest method, q of shape (4,);
* "forward plus backward within 4x of the forward": the worst of the three methods;
* "a call on 64 points well under a pure-torch implementation's": at most half the time of the
  faster plain-torch re-implementation (Isaac-Lab-style or pytorch3d-style).

On CUDA (``--device cuda``, the GPU issue) the bounds differ and are evaluated at N = 3.2e7: the
fastest method at 0.8 of the copy floor; every method at least 5x faster than the fastest
plain-torch peer; one shared quaternion at 0.8 of its floor and at least as fast as
``points @ R.T``; forward + backward within 3x; float16 storage at least 1.6x faster than
float32 (the fastest method of each). The Warp-builtin, roma, small-batch and CUDA-graph rows
are shown there for information.
"""

from __future__ import annotations

from collections.abc import Sequence

import quatbatch as qb

from .cases import METHODS

PURE_TORCH = ("peer/isaaclab-style", "peer/pytorch3d-style")

#: per device: (bound, aim) of each target; a None bound makes the row information only
BOUNDS = {
    "cpu": {
        "fastest_efficiency": (0.6, 0.8),
        "vs_warp_builtin": (2.0, None),
        "vs_roma": (10.0, None),
        "vs_plain_torch": (None, None),
        "shared_efficiency": (None, 0.8),
        "shared_vs_matmul": (1.0, None),
        "backward_ratio": (4.0, None),
        "small_batch": (0.5, None),
        "half_speedup": (None, None),
    },
    "cuda": {
        "fastest_efficiency": (0.8, None),
        "vs_warp_builtin": (None, None),
        "vs_roma": (None, None),
        "vs_plain_torch": (5.0, None),
        "shared_efficiency": (0.8, None),
        "shared_vs_matmul": (1.0, None),
        "backward_ratio": (3.0, None),
        "small_batch": (None, None),
        "half_speedup": (1.6, None),
    },
}


class Lookup:
    """Medians by (suite, case, n, dtype)."""

    def __init__(self, results: Sequence[dict]):
        self._t = {(r["suite"], r["case"], r["n"], r["dtype"]): r for r in results}

    def row(self, case: str, n: int, dtype: str = "float32", suite: str = "sweep") -> dict | None:
        return self._t.get((suite, case, n, dtype))

    def time(self, case: str, n: int, dtype: str = "float32", suite: str = "sweep") -> float | None:
        r = self.row(case, n, dtype, suite)
        return r["time_s"]["median"] if r else None

    def efficiency(self, case: str, n: int, dtype: str = "float32", suite: str = "sweep") -> float | None:
        r = self.row(case, n, dtype, suite)
        return r.get("efficiency") if r else None


def evaluation_size(sizes: Sequence[int], reference_n: int) -> tuple[int | None, bool]:
    """(the N targets are evaluated at, whether it is the reference size)."""
    if reference_n in sizes:
        return reference_n, True
    return (max(sizes), False) if sizes else (None, False)


def _fastest(look: Lookup, names: Sequence[str], n: int) -> tuple[str | None, float | None]:
    timed = [(look.time(c, n), c) for c in names]
    timed = [(t, c) for t, c in timed if t is not None]
    if not timed:
        return None, None
    t, c = min(timed)
    return c, t


def _row(tid, description, value, op, threshold, detail, n, aim=None):
    if value is None or threshold is None:
        passed = None
    elif op == ">=":
        passed = bool(value >= threshold)
    else:
        passed = bool(value <= threshold)
    return {
        "id": tid,
        "description": description,
        "value": value,
        "op": op,
        "threshold": threshold,
        "aim": aim,
        "passed": passed,
        "detail": detail,
        "n": n,
    }


def evaluate(
    results: Sequence[dict],
    sizes: Sequence[int],
    latency_sizes: Sequence[int],
    reference_n: int,
    device: str = "cpu",
) -> dict:
    """The pass/fail table, as ``{"n", "at_reference", "rows"}``, with ``device``'s bounds."""
    bounds = BOUNDS[device]
    look = Lookup(results)
    n, at_reference = evaluation_size(sizes, reference_n)
    rows = []
    forms = [f"rotate/{m}" for m in METHODS]
    variants = forms + [f + "+unit" for f in forms]

    best, t_best = _fastest(look, forms, n)
    eff = look.efficiency(best, n) if best else None
    rows.append(
        _row(
            "fastest_efficiency",
            "fastest qb.rotate method: efficiency (floor / time)",
            eff,
            ">=",
            bounds["fastest_efficiency"][0],
            f"{best} (per-point quaternions, float32)" if best else "not measured",
            n,
            aim=bounds["fastest_efficiency"][1],
        )
    )

    # the same, writing into an output allocated once: what the kernel itself reaches, without
    # the page faults of a fresh large result (the floor's copy has its destination allocated too)
    best_out, _ = _fastest(look, [f"out/{m}" for m in METHODS], n)
    rows.append(
        _row(
            "fastest_efficiency_out",
            "fastest qb.rotate method into out= (allocated once): efficiency (floor / time)",
            look.efficiency(best_out, n) if best_out else None,
            ">=",
            bounds["fastest_efficiency"][0],
            f"{best_out} (per-point quaternions, float32)" if best_out else "not measured",
            n,
            aim=bounds["fastest_efficiency"][1],
        )
    )

    t_warp = look.time("peer/warp-quat_rotate", n)
    rows.append(
        _row(
            "vs_warp_builtin",
            "fastest method vs a plain Warp kernel calling wp.quat_rotate: speed-up",
            t_warp / t_best if t_warp and t_best else None,
            ">=",
            bounds["vs_warp_builtin"][0],
            f"{best} vs peer/warp-quat_rotate" if best else "not measured",
            n,
        )
    )

    t_roma = look.time("peer/roma", n)
    speedups = [(t_roma / look.time(v, n), v) for v in variants if t_roma and look.time(v, n)]
    worst = min(speedups) if speedups else (None, None)
    rows.append(
        _row(
            "vs_roma",
            "every method, with and without assume_unit, vs roma.quat_action: smallest speed-up",
            worst[0] if len(speedups) == len(variants) else None,
            ">=",
            bounds["vs_roma"][0],
            f"slowest variant: {worst[1]}" if worst[1] else "not measured",
            n,
        )
    )

    torch_peers = [(look.time(c, n), c) for c in PURE_TORCH if look.time(c, n)]
    t_torch, torch_peer = min(torch_peers) if torch_peers else (None, None)
    method_times = [(look.time(f, n), f) for f in forms if look.time(f, n)]
    t_slowest, slowest = max(method_times) if method_times else (None, None)
    rows.append(
        _row(
            "vs_plain_torch",
            "every method vs the fastest plain-torch re-implementation: smallest speed-up",
            t_torch / t_slowest if t_torch and len(method_times) == len(forms) else None,
            ">=",
            bounds["vs_plain_torch"][0],
            f"slowest method: {slowest} vs {torch_peer}" if slowest and torch_peer else "not measured",
            n,
        )
    )

    shared_best, t_shared = _fastest(look, [f"shared/{m}" for m in METHODS], n)
    t_mm = look.time("shared-peer/points@R.T", n)
    shared_eff = look.efficiency(shared_best, n) if shared_best else None
    rows.append(
        _row(
            "shared_vs_matmul",
            "one shared quaternion vs torch points @ R.T: speed-up",
            t_mm / t_shared if t_mm and t_shared else None,
            ">=",
            bounds["shared_vs_matmul"][0],
            f"{shared_best}" if shared_best else "not measured",
            n,
        )
    )
    shared_out, _ = _fastest(look, [f"out/shared-{m}" for m in METHODS], n)
    rows.append(
        _row(
            "shared_efficiency_out",
            "one shared quaternion into out=: efficiency of the fastest method (floor / time)",
            look.efficiency(shared_out, n) if shared_out else None,
            ">=",
            bounds["shared_efficiency"][0],
            f"{shared_out}" if shared_out else "not measured",
            n,
            aim=0.8,
        )
    )
    rows.append(
        _row(
            "shared_efficiency",
            "one shared quaternion: efficiency of the fastest method (floor / time)",
            shared_eff,
            ">=",
            bounds["shared_efficiency"][0],
            f"{shared_best}" if shared_best else "not measured",
            n,
            aim=bounds["shared_efficiency"][1],
        )
    )

    ratios = []
    for m in METHODS:
        fwd, both = look.time(f"rotate/{m}", n), look.time(f"grad/{m}", n)
        if fwd and both:
            ratios.append((both / fwd, m))
    worst_grad = max(ratios) if ratios else (None, None)
    rows.append(
        _row(
            "backward_ratio",
            "forward + backward / forward (worst method)",
            worst_grad[0] if len(ratios) == len(METHODS) else None,
            "<=",
            bounds["backward_ratio"][0],
            f"worst: {worst_grad[1]}; " + ", ".join(f"{m} {r:.2f}" for r, m in sorted(ratios, key=lambda x: x[1]))
            if ratios
            else "not measured",
            n,
        )
    )

    small = 64 if 64 in latency_sizes else (min(latency_sizes) if latency_sizes else None)
    default = f"rotate/{qb.DEFAULT_METHOD}"
    t_qb = look.time(default, small, suite="latency") if small else None
    torch_name, t_torch = _fastest_latency(look, small)
    rows.append(
        _row(
            "small_batch",
            f"qb.rotate on {small} points vs plain torch: time ratio",
            t_qb / t_torch if t_qb and t_torch else None,
            "<=",
            bounds["small_batch"][0],
            f"{default} {t_qb * 1e6:.1f} us vs {torch_name} {t_torch * 1e6:.1f} us per call"
            if t_qb and t_torch
            else "not measured",
            small,
        )
    )
    # The same call against each re-implementation: "a pure-torch implementation" is either
    # (pytorch3d's two Hamilton products, or Isaac Lab's lean cross-product form).
    for peer in PURE_TORCH:
        t_peer = look.time(peer, small, suite="latency") if small else None
        rows.append(
            _row(
                f"small_batch_vs_{peer.split('/')[1]}",
                f"qb.rotate on {small} points vs {peer}: time ratio (information)",
                t_qb / t_peer if t_qb and t_peer else None,
                "<=",
                None,
                f"{t_qb * 1e6:.1f} us vs {t_peer * 1e6:.1f} us per call" if t_qb and t_peer else "not measured",
                small,
            )
        )

    # CUDA graphs at the small sizes: the replayed call against the same call launched directly
    t_graph = look.time(f"graph/{qb.DEFAULT_METHOD}", small, suite="latency") if small else None
    t_graph_peer = min(
        (t for t in (look.time(f"graph/{p.split('/')[1]}", small, suite="latency") for p in PURE_TORCH) if t),
        default=None,
    )
    rows.append(
        _row(
            "graph_speedup",
            f"qb.rotate on {small} points: launched directly / replayed from a CUDA graph (information)",
            t_qb / t_graph if t_qb and t_graph else None,
            ">=",
            None,
            f"{t_qb * 1e6:.1f} us direct, {t_graph * 1e6:.1f} us replayed; fastest plain-torch peer replayed: "
            + (f"{t_graph_peer * 1e6:.1f} us" if t_graph_peer else "not measured")
            if t_qb and t_graph
            else "not measured",
            small,
        )
    )

    best_half, t_half = _fastest(look, [f"half/{m}" for m in METHODS], n)
    rows.append(
        _row(
            "half_speedup",
            "float16 storage vs float32, fastest method of each, per-point quaternions: speed-up",
            t_best / t_half if t_best and t_half else None,
            ">=",
            bounds["half_speedup"][0],
            f"{best_half} vs {best}" if best_half and best else "not measured",
            n,
        )
    )

    t1 = look.time(f"threads/{qb.DEFAULT_METHOD}@1", n)
    tn = look.time(default, n)
    rows.append(
        _row(
            "threads",
            f"1 thread / {qb.get_num_threads()} threads: time ratio (information: the issue asks for the figure)",
            t1 / tn if t1 and tn else None,
            ">=",
            None,
            f"{default}",
            n,
        )
    )
    return {"n": n, "at_reference": at_reference, "rows": rows}


def _fastest_latency(look: Lookup, n: int | None) -> tuple[str | None, float | None]:
    if n is None:
        return None, None
    timed = [(look.time(c, n, suite="latency"), c) for c in PURE_TORCH]
    timed = [(t, c) for t, c in timed if t]
    if not timed:
        return None, None
    t, c = min(timed)
    return c, t
