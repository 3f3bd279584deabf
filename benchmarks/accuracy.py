"""Accuracy of each form against an extended-precision reference, and the drift experiment.

Errors: every case's output is compared with the rotation of the same inputs (as rounded to the
dtype measured) computed in numpy's ``longdouble`` (80-bit extended on x86-64, about 2000 times finer
than float64), written here independently of the library's kernels so a bug shared by both could
not hide. Per point ``|v' - v'_ref| / |v|``: its maximum and RMS, also in units of the dtype's eps.

Drift: ``steps`` rotations by ``DRIFT_ANGLE`` about a random axis per chain, composed by the
quaternion product and by the 3x3 matrix product, with and without renormalising after every step,
one chain per Warp thread (``warp_kernels.py``); ``| |q| - 1 |`` and ``||R^T R - I||_F`` (in float64)
at each power of ten of steps, median and worst over chains.
"""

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


def _matrix_of(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of the normalised scalar-first ``q``, in extended precision."""
    q = q.astype(_EXT)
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
        m = _matrix_of(x.q.cpu().numpy())
    elif case.reference == "shared":
        m = _matrix_of(x.q_shared.cpu().numpy())[None]
    elif case.reference == "axis_angle":  # from the half-angle quaternion of the normalised axis
        axis, angle = (t.cpu().numpy().astype(_EXT) for t in x.axis_angle)
        axis = axis / np.sqrt((axis * axis).sum(-1, keepdims=True))
        m = _matrix_of(np.concatenate([np.cos(angle / 2)[..., None], np.sin(angle / 2)[..., None] * axis], -1))
    else:
        raise ValueError(f"case {case.name!r} has no reference")
    return np.einsum("nij,nj->ni", m, x.points.detach().cpu().numpy().astype(_EXT))


def errors(case: Case, x: Inputs) -> dict:
    """Max and RMS of ``|v' - v'_ref| / |v|`` for one case on inputs ``x``."""
    out = case.build(x)()
    out = (out.detach().cpu().numpy() if isinstance(out, torch.Tensor) else np.asarray(out)).astype(_EXT)
    v = x.points.detach().cpu().numpy().astype(_EXT)
    rel = np.sqrt(((out - reference(case, x)) ** 2).sum(-1)) / np.sqrt((v * v).sum(-1))
    eps, max_rel, rms_rel = float(torch.finfo(x.dtype).eps), float(rel.max()), float(np.sqrt((rel * rel).mean()))
    dtype = str(x.dtype).removeprefix("torch.")
    return {"case": case.name, "dtype": dtype, "max_rel": max_rel, "rms_rel": rms_rel} | {
        "max_eps": max_rel / eps,
        "rms_eps": rms_rel / eps,
    }


def accuracy_table(cases: list[Case], n: int, dtypes: list[torch.dtype], device: torch.device) -> list[dict]:
    """Errors of every case that rotates points, in each dtype, on ``n`` points."""
    return [errors(c, x) for dt in dtypes for x in [Inputs(n, dt, device, seed=1234)] for c in cases if c.reference]


def checkpoints(steps: int) -> list[int]:
    """1, 10, 100, ... up to ``steps`` (and ``steps`` itself)."""
    out = [10**k for k in range(int(math.log10(steps)) + 1) if 10**k <= steps]
    return out if out[-1] == steps else [*out, steps]


def drift(steps: int, chains: int, dtypes: list[torch.dtype], device: torch.device) -> dict:
    """The drift experiment: rows for quaternion/matrix x renormalised or not x dtype."""
    marks = checkpoints(steps)
    wdev = warp_device(device_name(torch.device(device)))  # resolves a bare "cuda" to the current device
    # on a card, launch on torch's stream: the step tensors were just copied there by torch
    stream = wp.stream_from_torch(torch.cuda.current_stream(device)) if device.type == "cuda" else None
    gaps = torch.as_tensor(np.diff([0, *marks]).astype(np.int32), device=device)
    g = torch.Generator().manual_seed(7)
    axis = torch.randn(chains, 3, dtype=torch.float64, generator=g)
    rows = []
    for dtype in dtypes:
        scalar = wp.float64 if dtype == torch.float64 else wp.float32
        dq = qb.from_axis_angle(axis, torch.full((chains,), DRIFT_ANGLE, dtype=torch.float64)).to(dtype)
        steps_of = {"quaternion": dq.to(device).contiguous(), "matrix": qb.to_matrix(dq).to(device).contiguous()}
        for renorm in (False, True):
            for method, kernel, wtype in (
                ("quaternion", wk.quaternion_chain, wk.VEC4),
                ("matrix", wk.matrix_chain, wk.MAT33),
            ):
                step = steps_of[method]
                out = torch.empty(chains, len(marks), *step.shape[1:], dtype=dtype, device=device)
                args = [
                    wp.from_torch(step, dtype=wtype[scalar], requires_grad=False),
                    wp.from_torch(gaps, dtype=wp.int32),
                ]
                args += [int(renorm), wp.from_torch(out, dtype=wtype[scalar], requires_grad=False)]
                wp.launch(kernel, dim=chains, inputs=args, device=wdev, stream=stream)
                wp.synchronize_device(wdev)  # the CPU reads the products next
                p = out.cpu().double().numpy()
                if method == "quaternion":
                    err, metric = np.abs(np.sqrt((p * p).sum(-1)) - 1.0), "| |q| - 1 |"  # (chains, checkpoints)
                else:
                    gram = np.einsum("ckji,ckjl->ckil", p, p) - np.eye(3)
                    err, metric = np.sqrt((gram * gram).sum((-1, -2))), "||R^T R - I||_F"
                rows.append({"method": method, "renormalize": renorm, "dtype": str(dtype).removeprefix("torch.")} | {
                    "metric": metric, "median": np.median(err, axis=0).tolist(), "max": err.max(axis=0).tolist()
                })  # fmt: skip
    return {"steps": steps, "chains": chains, "angle": DRIFT_ANGLE, "checkpoints": marks, "rows": rows}
