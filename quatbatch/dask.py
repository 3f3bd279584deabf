"""Rotating Dask arrays block by block: ``quatbatch.dask.rotate(points, q)``.

Each block of ``points`` (chunked along its leading axes, whole along the last) goes through
:func:`quatbatch.numpy.rotate` or :func:`quatbatch.numpy.rotate_frame` on the worker that holds it
(on CUDA: through the torch API, which equals it bit for bit), so the work spreads over a Dask
cluster the way the data do. Same convention as the library: quaternions scalar first
``(w, x, y, z)``, points ``(..., 3)``, active rotation on column vectors; a zero quaternion gives
NaN in its rows.

On the CPU neither this module nor its tasks import torch; ``device="cuda"`` (or a torch tensor
as ``q``) does. Needs the optional extra: ``pip install "quatbatch[dask]"``. ``import quatbatch``
does not import this module (nor Dask).
"""

from __future__ import annotations

import math
import numbers
import re
import sys
import threading
from typing import TYPE_CHECKING

import numpy as np

try:
    import dask.array as da
except ImportError as e:  # pragma: no cover - depends on the environment
    raise ImportError('quatbatch.dask needs Dask: pip install "quatbatch[dask]"') from e

from . import numpy as qbn
from ._rotation import DEFAULT_METHOD

if TYPE_CHECKING:
    import torch

__all__ = ["rotate"]

_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))
#: the devices quatbatch's kernels run on, spelled as torch spells them
_DEVICE = re.compile(r"(cpu|cuda)(:\d+)?")

#: One quatbatch call at a time per process. Two threads making the first call of a kernel variant
#: at once can fail inside Warp (a KeyError from its module hashing; reproduced with two plain
#: threads, and under Dask's threaded scheduler), and a CPU call replays a recorded launch whose
#: argument descriptors it rewrites in place. Serialising costs little: one call already spreads
#: a large block over quatbatch's own CPU threads (quatbatch.numpy.set_num_threads).
_call_lock = threading.Lock()


def _torch():
    """torch, if this process has imported it (a tensor or torch.device can only come from it)."""
    return sys.modules.get("torch")


def _rotate_block(points, q, *, frame, method, assume_unit, device):
    """One block: numpy in, numpy out (module level so that worker processes can unpickle it)."""
    if device.startswith("cpu"):
        rotate = qbn.rotate_frame if frame else qbn.rotate
        with _call_lock:
            return rotate(np.asarray(q, points.dtype), points, method=method, assume_unit=assume_unit)
    import torch

    import quatbatch as qb

    # torch wants writable memory (it warns otherwise); blocks of a read-only source (a memmap, a
    # broadcast quaternion) are copied, the others are used in place. quatbatch never writes to them.
    p = torch.from_numpy(np.require(points, requirements=("C", "W"))).to(device)
    qt = torch.from_numpy(np.require(q, dtype=points.dtype, requirements=("C", "W"))).to(device)
    rotate_t = qb.rotate_frame if frame else qb.rotate
    with _call_lock:
        out = rotate_t(qt, p, method=method, assume_unit=assume_unit)
    return out.cpu().numpy()


def _device(device) -> str:
    """``device`` as the string each block is moved to: a CPU or CUDA device, checked here."""
    torch = _torch()
    if torch is not None and isinstance(device, torch.device):
        parsed = str(device)
    elif isinstance(device, str):
        parsed = device
    else:
        raise TypeError(f"Expected `device` to be a str or torch.device, got {type(device).__name__} {device!r}.")
    if not _DEVICE.fullmatch(parsed):  # quatbatch's kernels run on these two
        raise ValueError(f"Expected `device` to be 'cpu', 'cuda' or 'cuda:N', got {device!r}.")
    return parsed


def _real_array(q):
    """``q`` as a numpy or Dask array of real numbers (floats or integers), refusing what is not.

    ``np.asarray(q, dtype=float)`` would take a None as NaN and drop the imaginary part of a
    complex number with only a warning; those are refused here, with the element's index.
    """
    torch = _torch()
    if torch is not None and isinstance(q, torch.Tensor):
        q = q.detach().cpu()
        q = (q.to(torch.float64) if q.is_floating_point() else q).numpy()  # numpy has no bfloat16
    elif q is None or isinstance(q, (str, bytes)):
        got = "None" if q is None else f"{type(q).__name__} {q!r}"
        raise TypeError(
            f"Expected `q` to be an array of quaternions (numpy, torch, Dask or nested sequences of numbers), got {got}."
        )
    elif not isinstance(q, da.Array):
        try:
            q = np.asarray(q)
        except ValueError as e:  # ragged nesting
            raise ValueError(
                f"Expected `q` to be an array of shape (..., 4), got a nested sequence that is not one ({e})."
            ) from None
    kind = q.dtype.kind
    if kind == "O" and isinstance(q, np.ndarray):
        for index, value in np.ndenumerate(q):
            if not isinstance(value, numbers.Real) or isinstance(value, (bool, np.bool_)):
                where = ", ".join(map(str, index))
                raise TypeError(f"Expected `q` to hold real numbers, got {value!r} at q[{where}].")
        return q.astype(np.float64)
    if kind not in "fiu":
        what = {"c": "complex numbers", "b": "booleans", "U": "strings", "S": "strings"}.get(kind, "values")
        raise TypeError(f"Expected `q` to hold real numbers, got {what} ({q.dtype.str if kind in 'US' else q.dtype}).")
    return q


def rotate(
    points,
    q,
    *,
    frame: bool = False,
    method: str = DEFAULT_METHOD,
    assume_unit: bool = False,
    device: str | torch.device = "cpu",
) -> da.Array:
    """Rotate a Dask array of points, each block with :func:`quatbatch.numpy.rotate` where it lives.

    Lazy: returns a Dask array with the chunks of ``points``; nothing is computed until the caller
    computes it (on whichever scheduler or ``distributed`` cluster is active).

    Args:
        points: ``(..., 3)`` float32 or float64 Dask array (or numpy array, wrapped with Dask's
            default chunks). The last axis is made one chunk if it is not. Chunks of unknown
            size (nan, as a boolean mask leaves them) are kept as they are.
        q: one quaternion ``(4,)``, or quaternions ``(..., 4)`` whose batch shape broadcasts to the
            batch shape of ``points`` (one per point, say): scalar first ``(w, x, y, z)``, any
            nonzero length. A numpy, torch or Dask array (or nested sequences) of real numbers;
            cast to the dtype of ``points``.
        frame: apply the coordinate-frame rotation ``q^-1 v q`` (:func:`quatbatch.rotate_frame`)
            instead of ``q v q^-1``.
        method: ``"sandwich"``, ``"rodrigues"`` or ``"matrix"`` (see :func:`quatbatch.rotate`).
        assume_unit: use the unit-only shortcuts; wrong unless ``|q| = 1``.
        device: where each block is rotated: ``"cpu"`` through quatbatch.numpy, without torch;
            ``"cuda"`` copies it there and back through the torch API.

    Returns:
        A Dask array of the shape, chunks and dtype of ``points``.

    Raises:
        ValueError: ``points`` not ``(..., 3)``, ``q`` not ``(..., 4)`` or not broadcasting to the
            points, an unknown ``method``, a ``device`` other than CPU or CUDA; one quaternion per
            point where the sizes of the points' chunks are unknown (after a boolean mask: call
            ``points.compute_chunk_sizes()`` first; one quaternion needs no sizes).
        TypeError: ``points`` not float32 or float64, ``q`` not real numbers (a string, None in
            it, complex numbers), ``frame``/``assume_unit`` not bools, ``device`` not a str or
            ``torch.device``.
    """
    points = points if isinstance(points, da.Array) else da.asarray(points)
    if points.ndim == 0 or points.shape[-1] != 3:
        raise ValueError(f"Expected `points` to have shape (..., 3), got {tuple(points.shape)}.")
    if points.dtype not in _DTYPES:
        raise TypeError(f"Expected `points` to be float32 or float64, got {points.dtype}.")
    if not isinstance(frame, bool):
        raise TypeError(f"Expected `frame` to be a bool, got {type(frame).__name__}.")
    device = _device(device)
    q = _real_array(q).astype(points.dtype)
    if q.ndim == 0 or q.shape[-1] != 4:
        raise ValueError(f"Expected `q` to have shape (..., 4), got {tuple(q.shape)}.")
    batch, q_batch = tuple(points.shape[:-1]), tuple(q.shape[:-1])
    if len(q_batch) > len(batch) or any(
        n != 1 and m != n and not (math.isnan(m) or math.isnan(n)) for m, n in zip(batch[::-1], q_batch[::-1])
    ):
        raise ValueError(
            f"Expected the batch shape of `q` {tuple(q.shape)} to broadcast to that of `points` {tuple(points.shape)}."
        )
    # The library checks method, assume_unit and dtypes with its own messages: ask it now, on
    # empty inputs, rather than in the first block on some worker.
    check = qbn.rotate_frame if frame else qbn.rotate
    check(np.zeros((0, 4), points.dtype), np.zeros((0, 3), points.dtype), method=method, assume_unit=assume_unit)

    points = points.rechunk({points.ndim - 1: 3})
    kwargs = dict(frame=frame, method=method, assume_unit=assume_unit, device=device)
    # token: the name the graph and dashboard show for these tasks
    common = dict(token="quatbatch-rotate", dtype=points.dtype, meta=np.empty((0,) * points.ndim, dtype=points.dtype))
    if all(n == 1 for n in q_batch):  # one quaternion: a constant of every task, not an array to align
        q = np.asarray(q.compute() if isinstance(q, da.Array) else q).reshape(4)
        # map_blocks keeps the blocks as they are, unknown sizes (nan, after a boolean mask) included
        return da.map_blocks(_rotate_block, points, q=q, **common, **kwargs)

    # One quaternion per point (or per row, column, ...): q's blocks must match the points' along
    # every axis where q has more than one, so those sizes must be known; along the others q keeps
    # its size 1 (one chunk), which blockwise hands to every block and the library broadcasts.
    lead = len(batch) - len(q_batch)  # q's batch axes are the points' last ones
    for name, array, first in (("points", points, lead), ("q", q, 0)):
        for axis, n in enumerate(q_batch):
            if isinstance(array, da.Array) and n != 1 and any(math.isnan(c) for c in array.chunks[first + axis]):
                raise ValueError(
                    f"Expected `{name}` to have known chunk sizes along axis {first + axis}, where `q` has one "
                    f"quaternion per point, got {array.chunks[first + axis]}; call .compute_chunk_sizes() on it "
                    "first, or pass one quaternion of shape (4,)."
                )
    q = q.reshape((1,) * lead + tuple(q.shape))
    chunks = tuple((1,) if n == 1 else points.chunks[axis] for axis, n in enumerate(q.shape[:-1])) + ((4,),)
    q = q.rechunk(chunks) if isinstance(q, da.Array) else da.from_array(q, chunks=chunks)
    # Blockwise over the batch axes, which points and q share; their last axes (3 and 4) differ,
    # so they get indices of their own, each a single chunk.
    batch_index = "abcdefghijklmnopqrstuvw"[: len(batch)]
    return da.blockwise(
        _rotate_block,
        batch_index + "y",
        points,
        batch_index + "y",
        q,
        batch_index + "z",
        concatenate=True,
        **common,
        **kwargs,
    )
