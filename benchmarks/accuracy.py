"""Accuracy of each form against an extended-precision reference, and the drift experiment.

The reference rotates the same inputs (as rounded to the dtype measured) in numpy's ``longdouble``
(80-bit on x86-64), written here independently of the library's kernels so a bug shared by both could
not hide. Drift: ``steps`` small rotations composed by the quaternion and the 3x3 matrix product, with
and without renormalising, one chain per Warp thread, measured at each power of ten of steps."""

from __future__ import annotations

import numpy as np
import torch
import warp as wp

import quatbatch as qb
from quatbatch._runtime import warp_device
from quatbatch._torch import device_name

from . import warp_kernels as wk
from .cases import Case, Inputs

DRIFT_ANGLE = 1e-3  # radians per composed step (about 0.06 degrees)
_EXT = np.longdouble


def extended_eps() -> float:
    """The unit roundoff of the reference's precision (float64's if longdouble is double)."""
    return float(np.finfo(_EXT).eps)


def _ext(t) -> np.ndarray:
    return np.asarray(t.detach().cpu() if isinstance(t, torch.Tensor) else t).astype(_EXT)


def _matrix_of(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of the normalised scalar-first ``q``, in extended precision."""
    w, x, y, z = np.moveaxis(q / np.sqrt((q * q).sum(-1, keepdims=True)), -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def reference(case: Case, x: Inputs) -> np.ndarray:
    """The extended-precision rotated points ``case`` should return on inputs ``x``."""
    if case.reference == "axis_angle":  # from the half-angle quaternion of the normalised axis
        axis, angle = (_ext(t) for t in x.axis_angle)
        axis = axis / np.sqrt((axis * axis).sum(-1, keepdims=True))
        q = np.concatenate([np.cos(angle / 2)[..., None], np.sin(angle / 2)[..., None] * axis], -1)
    elif case.reference in ("per_point", "shared"):
        q = _ext(x.q if case.reference == "per_point" else x.q_shared[None])
    else:
        raise ValueError(f"case {case.name!r} has no reference")
    return np.einsum("nij,nj->ni", _matrix_of(q), _ext(x.points))


def errors(case: Case, x: Inputs) -> dict:
    """Max and RMS of ``|v' - v'_ref| / |v|`` for one case on inputs ``x``, also in units of the dtype's eps."""
    out, v = _ext(case.build(x)()), _ext(x.points)
    rel = np.sqrt(((out - reference(case, x)) ** 2).sum(-1)) / np.sqrt((v * v).sum(-1))
    eps, max_rel, rms_rel = float(torch.finfo(x.dtype).eps), float(rel.max()), float(np.sqrt((rel * rel).mean()))
    row = {"case": case.name, "dtype": str(x.dtype).removeprefix("torch."), "max_rel": max_rel, "rms_rel": rms_rel}
    return row | {"max_eps": max_rel / eps, "rms_eps": rms_rel / eps}


def accuracy_table(cases: list[Case], n: int, dtypes: list[torch.dtype], device, skipped: list) -> list[dict]:
    """Errors of every case that rotates points, in each dtype, on ``n`` points; a case that raises is
    recorded in ``skipped`` (as the sweep records it), never the end of the run and its timings."""
    rows = []
    for dt in dtypes:
        x = Inputs(n, dt, device, seed=1234)
        for c in (c for c in cases if c.reference):
            try:
                rows.append(errors(c, x))
            except Exception as exc:  # an optional peer missing or broken
                dtype = str(dt).removeprefix("torch.")
                skipped.append({"case": c.name, "suite": "accuracy", "n": n, "dtype": dtype, "reason": repr(exc)})
    return rows


def drift(steps: int, chains: int, dtypes: list[torch.dtype], device: torch.device) -> dict:
    """Rows for quaternion/matrix x renormalised or not x dtype: ``| |q| - 1 |`` or ``||R^T R - I||_F``
    (in float64) at 1, 10, 100, ... ``steps``, median and worst over chains."""
    marks = sorted({10**k for k in range(len(str(steps)))} | {steps})  # 1, 10, 100, ... up to steps, and steps
    wdev = warp_device(device_name(torch.device(device)))  # resolves a bare "cuda" to the current device
    # on a card, launch on torch's stream: the step tensors were just copied there by torch
    stream = wp.stream_from_torch(torch.cuda.current_stream(device)) if device.type == "cuda" else None
    gaps = wp.from_torch(torch.as_tensor(np.diff([0, *marks]).astype(np.int32), device=device))  # steps apart
    axis = torch.randn(chains, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(7))
    rows = []
    for dtype in dtypes:
        scalar = wp.float64 if dtype == torch.float64 else wp.float32
        dq = qb.from_axis_angle(axis, torch.full((chains,), DRIFT_ANGLE, dtype=torch.float64)).to(dtype)
        ins = [s.to(device).contiguous() for s in (dq, qb.to_matrix(dq))]
        wtypes = [wk.VEC4[scalar], wk.MAT33[scalar]] * 2  # of the steps, then of the products
        for renorm in (False, True):
            outs = [torch.empty(chains, len(marks), *s.shape[1:], dtype=dtype, device=device) for s in ins]
            arrays = [wp.from_torch(t, dtype=w, requires_grad=False) for t, w in zip(ins + outs, wtypes)]
            wp.launch(wk.drift_chains, dim=chains, inputs=[*arrays, gaps, int(renorm)], device=wdev, stream=stream)
            wp.synchronize_device(wdev)  # the CPU reads the products next
            q, r = (o.cpu().double().numpy() for o in outs)
            gram = np.einsum("ckji,ckjl->ckil", r, r) - np.eye(3)
            for method, metric, err in (  # err: (chains, checkpoints)
                ("quaternion", "| |q| - 1 |", np.abs(np.sqrt((q * q).sum(-1)) - 1.0)),
                ("matrix", "||R^T R - I||_F", np.sqrt((gram * gram).sum((-1, -2)))),
            ):
                row = {"method": method, "renormalize": renorm, "dtype": str(dtype).removeprefix("torch.")}
                rows.append(row | {"metric": metric, "median": np.median(err, 0).tolist(), "max": err.max(0).tolist()})
    return {"steps": steps, "chains": chains, "angle": DRIFT_ANGLE, "checkpoints": marks, "rows": rows}
