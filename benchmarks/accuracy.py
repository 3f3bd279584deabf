"""Accuracy of each form against an extended-precision reference, and the drift experiment.

Errors. Every case's output on the same inputs is compared with the rotation of those inputs
computed in numpy's ``longdouble`` (80-bit extended on x86-64: 64-bit mantissa, about 2000 times
finer than float64), so float64 results are judged against something more precise than
themselves. The inputs are first rounded to the dtype measured, and the reference rotates the
rounded values (normalised in extended precision): what is measured is the arithmetic's error,
not the input's rounding. The reference is written here on purpose, independently of the
library's kernels, so a bug shared by both could not hide. Per point the error is
``|v' - v'_ref| / |v|``; the table gives its maximum and RMS, also in units of the dtype's eps.

Drift. ``steps`` small rotations (angle ``DRIFT_ANGLE`` about a random axis per chain) are
composed by the quaternion product and by the 3x3 matrix product, with and without
renormalising after every step, in one Warp kernel (``warp_kernels.py``) that runs one chain per
thread. The report gives ``| |q| - 1 |`` and ``||R^T R - I||_F`` (computed in float64 from the
stored products) at each power of ten of steps, the median and worst over chains.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import warp as wp

import quatbatch as qb
from quatbatch._runtime import warp_device
from quatbatch._torch import device_name

from . import warp_kernels
from .cases import Case, Inputs

#: angle of each composed step, radians (about 0.06 degrees: "small rotations")
DRIFT_ANGLE = 1e-3

_EXT = np.longdouble


def extended_eps() -> float:
    """The unit roundoff of the reference's precision (float64's if longdouble is double)."""
    return float(np.finfo(_EXT).eps)


def _matrix_of(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of the (normalised) scalar-first quaternions ``q``, in extended
    precision: the reference, deliberately not the library's code."""
    q = q.astype(_EXT)
    q = q / np.sqrt((q * q).sum(-1, keepdims=True))
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _axis_angle_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """R of a rotation by ``angle`` about ``axis`` (normalised), extended precision, from the
    half-angle quaternion."""
    axis = axis.astype(_EXT)
    axis = axis / np.sqrt((axis * axis).sum(-1, keepdims=True))
    half = angle.astype(_EXT) / 2
    q = np.concatenate([np.cos(half)[..., None], np.sin(half)[..., None] * axis], -1)
    return _matrix_of(q)


def reference(case: Case, x: Inputs) -> np.ndarray:
    """The extended-precision rotated points ``case`` should return on inputs ``x``."""
    v = x.points.detach().cpu().numpy().astype(_EXT)
    if case.reference == "per_point":
        m = _matrix_of(x.q.cpu().numpy())
    elif case.reference == "shared":
        m = _matrix_of(x.q_shared.cpu().numpy())[None]
    elif case.reference == "axis_angle":
        axis, angle = x.axis_angle
        m = _axis_angle_matrix(axis.cpu().numpy(), angle.cpu().numpy())
    else:
        raise ValueError(f"case {case.name!r} has no reference")
    return np.einsum("nij,nj->ni", m, v)


def errors(case: Case, x: Inputs) -> dict:
    """Max and RMS of ``|v' - v'_ref| / |v|`` for one case on inputs ``x``."""
    out = case.build(x)()
    out = out.detach().cpu().numpy() if isinstance(out, torch.Tensor) else np.asarray(out)
    ref = reference(case, x)
    v = x.points.detach().cpu().numpy().astype(_EXT)
    rel = np.sqrt(((out.astype(_EXT) - ref) ** 2).sum(-1)) / np.sqrt((v * v).sum(-1))
    eps = float(torch.finfo(x.dtype).eps)
    max_rel, rms_rel = float(rel.max()), float(np.sqrt((rel * rel).mean()))
    return {
        "case": case.name,
        "dtype": str(x.dtype).removeprefix("torch."),
        "max_rel": max_rel,
        "rms_rel": rms_rel,
        "max_eps": max_rel / eps,
        "rms_eps": rms_rel / eps,
    }


def accuracy_table(cases: list[Case], n: int, dtypes: list[torch.dtype], device: torch.device) -> list[dict]:
    """Errors of every case that rotates points, in each dtype, on ``n`` points."""
    rows = []
    for dtype in dtypes:
        x = Inputs(n, dtype, device, seed=1234)
        for case in cases:
            if case.reference is not None:
                rows.append(errors(case, x))
    return rows


# ------------------------------------------------------------------------------------------
# Drift
# ------------------------------------------------------------------------------------------


def checkpoints(steps: int) -> list[int]:
    """1, 10, 100, ... up to ``steps`` (and ``steps`` itself)."""
    out = [10**k for k in range(int(math.log10(steps)) + 1) if 10**k <= steps]
    if out[-1] != steps:
        out.append(steps)
    return out


def _steps(chains: int, dtype: torch.dtype, device: torch.device, seed: int = 7):
    g = torch.Generator().manual_seed(seed)
    axis = torch.randn(chains, 3, dtype=torch.float64, generator=g)
    angle = torch.full((chains,), DRIFT_ANGLE, dtype=torch.float64)
    dq = qb.from_axis_angle(axis, angle).to(dtype)  # rounded to the dtype once, then used as is
    dr = qb.to_matrix(dq)
    return dq.to(device).contiguous(), dr.to(device).contiguous()


def drift(steps: int, chains: int, dtypes: list[torch.dtype], device: torch.device) -> dict:
    """The drift experiment: rows for quaternion/matrix x renormalised or not x dtype."""
    marks = checkpoints(steps)
    between = np.diff([0, *marks]).astype(np.int32)
    wdev = warp_device(device_name(torch.device(device)))  # resolves a bare "cuda" to the current device
    # on a card, launch on torch's stream: the step tensors were just copied there by torch
    stream = wp.stream_from_torch(torch.cuda.current_stream(device)) if device.type == "cuda" else None
    rows = []
    for dtype in dtypes:
        scalar = wp.float64 if dtype == torch.float64 else wp.float32
        dq, dr = _steps(chains, dtype, device)
        gaps = wp.from_torch(torch.as_tensor(between, device=device), dtype=wp.int32, requires_grad=False)
        for renorm in (False, True):
            q_out = torch.empty(chains, len(marks), 4, dtype=dtype, device=device)
            r_out = torch.empty(chains, len(marks), 3, 3, dtype=dtype, device=device)
            wp.launch(
                warp_kernels.quaternion_chain,
                dim=chains,
                inputs=[
                    wp.from_torch(dq, dtype=warp_kernels.VEC4[scalar], requires_grad=False),
                    gaps,
                    int(renorm),
                    wp.from_torch(q_out, dtype=warp_kernels.VEC4[scalar], requires_grad=False),
                ],
                device=wdev,
                stream=stream,
            )
            wp.launch(
                warp_kernels.matrix_chain,
                dim=chains,
                inputs=[
                    wp.from_torch(dr, dtype=warp_kernels.MAT33[scalar], requires_grad=False),
                    gaps,
                    int(renorm),
                    wp.from_torch(r_out, dtype=warp_kernels.MAT33[scalar], requires_grad=False),
                ],
                device=wdev,
                stream=stream,
            )
            wp.synchronize_device(wdev)  # the CPU reads the products next
            q64 = q_out.cpu().double().numpy()
            r64 = r_out.cpu().double().numpy()
            q_err = np.abs(np.sqrt((q64 * q64).sum(-1)) - 1.0)  # (chains, checkpoints)
            gram = np.einsum("ckji,ckjl->ckil", r64, r64) - np.eye(3)
            r_err = np.sqrt((gram * gram).sum((-1, -2)))
            for method, err, metric in (("quaternion", q_err, "| |q| - 1 |"), ("matrix", r_err, "||R^T R - I||_F")):
                rows.append(
                    {
                        "method": method,
                        "renormalize": renorm,
                        "dtype": str(dtype).removeprefix("torch."),
                        "metric": metric,
                        "median": [float(x) for x in np.median(err, axis=0)],
                        "max": [float(x) for x in err.max(axis=0)],
                    }
                )
    return {"steps": steps, "chains": chains, "angle": DRIFT_ANGLE, "checkpoints": marks, "rows": rows}
