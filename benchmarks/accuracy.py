"""Accuracy of each form against an extended-precision reference, and the drift experiment.

The reference rotates the same inputs (as rounded to the dtype measured) in numpy's ``longdouble``
(80-bit on x86-64), written here independently of the library's kernels so a bug shared by both could
not hide. Drift: ``steps`` small rotations composed by the quaternion and the 3x3 matrix product, with
and without renormalising, one chain per Warp thread, measured at each power of ten of steps."""

from __future__ import annotations

import math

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


def _ext(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().numpy().astype(_EXT)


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
    if case.reference == "per_point":
        m = _matrix_of(_ext(x.q))
    elif case.reference == "shared":
        m = _matrix_of(_ext(x.q_shared))[None]
    elif case.reference == "axis_angle":  # from the half-angle quaternion of the normalised axis
        axis, angle = (_ext(t) for t in x.axis_angle)
        axis = axis / np.sqrt((axis * axis).sum(-1, keepdims=True))
        m = _matrix_of(np.concatenate([np.cos(angle / 2)[..., None], np.sin(angle / 2)[..., None] * axis], -1))
    else:
        raise ValueError(f"case {case.name!r} has no reference")
    return np.einsum("nij,nj->ni", m, _ext(x.points))


def errors(case: Case, x: Inputs) -> dict:
    """Max and RMS of ``|v' - v'_ref| / |v|`` for one case on inputs ``x``, also in units of the dtype's eps."""
    out, v = case.build(x)(), _ext(x.points)
    out = _ext(out) if isinstance(out, torch.Tensor) else np.asarray(out).astype(_EXT)
    rel = np.sqrt(((out - reference(case, x)) ** 2).sum(-1)) / np.sqrt((v * v).sum(-1))
    eps, max_rel, rms_rel = float(torch.finfo(x.dtype).eps), float(rel.max()), float(np.sqrt((rel * rel).mean()))
    row = {"case": case.name, "dtype": str(x.dtype).removeprefix("torch."), "max_rel": max_rel, "rms_rel": rms_rel}
    return row | {"max_eps": max_rel / eps, "rms_eps": rms_rel / eps}


def accuracy_table(
    cases: list[Case], n: int, dtypes: list[torch.dtype], device: torch.device, skipped: list
) -> list[dict]:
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
    marks = [10**k for k in range(int(math.log10(steps)) + 1) if 10**k <= steps]
    marks += [steps] if marks[-1] != steps else []
    wdev = warp_device(device_name(torch.device(device)))  # resolves a bare "cuda" to the current device
    # on a card, launch on torch's stream: the step tensors were just copied there by torch
    stream = wp.stream_from_torch(torch.cuda.current_stream(device)) if device.type == "cuda" else None
    gaps = torch.as_tensor(np.diff([0, *marks]).astype(np.int32), device=device)  # steps between checkpoints
    axis = torch.randn(chains, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(7))
    rows = []
    for dtype in dtypes:
        scalar = wp.float64 if dtype == torch.float64 else wp.float32
        dq = qb.from_axis_angle(axis, torch.full((chains,), DRIFT_ANGLE, dtype=torch.float64)).to(dtype)
        kinds = {
            "quaternion": (dq, wk.quaternion_chain, wk.VEC4),
            "matrix": (qb.to_matrix(dq), wk.matrix_chain, wk.MAT33),
        }
        for renorm in (False, True):
            for method, (step, kernel, wtype) in kinds.items():
                step = step.to(device).contiguous()
                out = torch.empty(chains, len(marks), *step.shape[1:], dtype=dtype, device=device)
                args = [wp.from_torch(t, dtype=wtype[scalar], requires_grad=False) for t in (step, out)]
                args[1:1] = [wp.from_torch(gaps), int(renorm)]
                wp.launch(kernel, dim=chains, inputs=args, device=wdev, stream=stream)
                wp.synchronize_device(wdev)  # the CPU reads the products next
                p = out.cpu().double().numpy()
                if method == "quaternion":
                    err, metric = np.abs(np.sqrt((p * p).sum(-1)) - 1.0), "| |q| - 1 |"  # (chains, checkpoints)
                else:
                    gram = np.einsum("ckji,ckjl->ckil", p, p) - np.eye(3)
                    err, metric = np.sqrt((gram * gram).sum((-1, -2))), "||R^T R - I||_F"
                row = {"method": method, "renormalize": renorm, "dtype": str(dtype).removeprefix("torch.")}
                rows.append(row | {"metric": metric, "median": np.median(err, 0).tolist(), "max": err.max(0).tolist()})
    return {"steps": steps, "chains": chains, "angle": DRIFT_ANGLE, "checkpoints": marks, "rows": rows}
