"""The ``quatbatch`` command: rotate the points of PLY, ``.npy``, LAS and LAZ files, streamed and atomic.

    quatbatch rotate IN OUT          ROTATION [options]
    quatbatch rotate IN --in-place   ROTATION [options]
    quatbatch rotate IN... --out-dir DIR ROTATION [options]

    ROTATION: --quat W,X,Y,Z | --axis-angle X,Y,Z,ANGLE | --euler-zxz PHI,THETA,PSI | --matrix FILE,
              then --translate X,Y,Z if given (x' = R x + t; --frame: the inverse)

Each file is read and rotated ``--chunk-size`` points at a time, so memory stays bounded whatever
its size. Each output is written to a temporary file beside it and renamed over it only once
complete: a failure, Ctrl-C, SIGTERM or any other catchable signal that would end the process
leaves it as it was (absent, or its old contents) and its input untouched. Inputs must be regular
files, outputs (links followed) regular files or new names. With several inputs (``--out-dir``),
each one that fails is reported and leaves no output; the others still finish.
Errors are one line on stderr and a nonzero exit status: 2 for bad arguments, 1 for unreadable or
unsupported input and failed output (with several inputs: any of them), 128 + N when stopped by
signal N.

The rotation follows the library's convention: quaternions are scalar first ``(w, x, y, z)``,
rotation is active on column vectors, ``--frame`` applies the coordinate-frame rotation
``q^-1 v q`` instead of ``q v q^-1``.

Start-up: the rotation runs on ``quatbatch.numpy`` (Warp kernels on numpy arrays), so a CPU run
never imports torch; ``--device cuda`` does. This module imports only the standard library at the
top; :func:`main` imports numpy, Warp and the file formats once its signal handling is in place,
so that a Ctrl-C in that half second ends with one line too. (The console script's entry point is
:func:`main` itself.)
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import quatbatch  # its torch API loads lazily: importing the package costs nothing

if TYPE_CHECKING:
    import numpy as np

    from . import io as qio
    from . import numpy as qbn
else:  # set by _import_libraries(), called by main()
    np = qbn = qio = None

DTYPES = ("float32", "float64")
#: points read, rotated and written at a time: 3 MB of float32 x, y, z. Larger chunks are no
#: faster (the rotation runs in cache-sized blocks whatever the chunk), only larger in memory.
DEFAULT_CHUNK_SIZE = 250_000

EXAMPLES = """\
examples:
  quatbatch rotate bunny.ply turned.ply --axis-angle 0,0,1,90 --degrees
  quatbatch rotate scan.ply scan.ply --in-place --euler-zxz 0.1,0.2,0.3
  quatbatch rotate points.npy out.npy --quat=-0.5,0.5,0.5,0.5 --frame --dtype float32
  quatbatch rotate tiles/*.laz --out-dir turned/ --axis-angle 0,0,1,-12.5 --degrees
  quatbatch rotate scan.las world.las --matrix camera_to_world.txt
  quatbatch rotate scan.las local.las --quat 1,0,0,0 --translate=-500000,-5400000,0

Quaternions are scalar first (w, x, y, z); any nonzero length stands for the rotation of q/|q|.
The rotation is active (q v q^-1); --frame expresses the points in the rotated frame (q^-1 v q).
PLY: x, y, z and, when present, nx, ny, nz rotate; every other byte (header, comments, faces,
colours, other properties) is copied unchanged. .npy: an array of shape (..., 3). LAS/LAZ: X, Y, Z
rotate in world coordinates (scale and offset applied); every other field, the VLRs and EVLRs are
copied; the header's bounds are updated, its scales and offsets kept unless the rotated points
would not fit them.
"""


class UsageError(Exception):
    """Bad arguments: reported as ``PROG: error: MESSAGE`` with exit status 2."""

    def __init__(self, message: str, prog: str = "quatbatch rotate") -> None:
        super().__init__(message)
        self.prog = prog


class CliError(Exception):
    """Input that cannot be rotated, or output that cannot be written: exit status 1."""


class _Signalled(BaseException):
    """A signal that would end the process, raised where the program is, so cleanup code runs."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum
        #: what the message says after "stopped by SIGNAL"
        self.tail = "; nothing was written"


class _Parser(argparse.ArgumentParser):
    """argparse, but an error is one line (no usage block) raised to ``main`` rather than exiting."""

    def error(self, message: str):
        raise UsageError(message, self.prog)


def _import_libraries() -> None:
    """numpy, ``quatbatch.numpy`` (and so Warp) and ``quatbatch.io``, as globals of this module:
    about half a second, most of it Warp's import. Never torch; tqdm only for a progress bar."""
    global np, qbn, qio
    if qio is None:
        import numpy

        from . import io
        from . import numpy as front

        np, qbn, qio = numpy, front, io


def _numbers(count: int, spelled: str):
    """An argparse type: ``count`` finite numbers separated by commas (or spaces)."""

    def parse(text: str) -> list[float]:
        parts = [p for p in re.split(r"[,\s]+", text.strip()) if p]
        try:
            values = [float(p) for p in parts]
        except ValueError:
            values = []
        if len(values) != count or not all(map(math.isfinite, values)):
            raise argparse.ArgumentTypeError(f"expected {count} finite numbers {spelled}, got {text!r}")
        return values

    return parse


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


USAGE = (
    "quatbatch rotate (IN OUT | IN --in-place | IN... --out-dir DIR)\n"
    "                 (--quat W,X,Y,Z | --axis-angle X,Y,Z,ANGLE | --euler-zxz PHI,THETA,PSI | --matrix FILE)\n"
    "                 [--translate X,Y,Z] [options]"
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``quatbatch`` command.

    Returns:
        An ``argparse.ArgumentParser`` whose ``error`` raises :class:`UsageError`.
    """
    from ._rotation import DEFAULT_METHOD, METHODS  # the library's own: Warp is imported by then

    parser = _Parser(prog="quatbatch", description="Batched quaternion rotation of point files.", allow_abbrev=False)
    parser.add_argument("--version", action="version", version=f"quatbatch {quatbatch.__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = commands.add_parser(
        "rotate",
        help="rotate the points of PLY, .npy, LAS or LAZ files",
        description="Rotate the points (and normals) of point files, chunk by chunk: IN into OUT, IN into "
        "itself, or each IN into DIR under its own name.",
        usage=USAGE,
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        allow_abbrev=False,
    )
    p.add_argument(
        "paths",
        metavar="IN [OUT]",
        type=Path,
        nargs="+",
        help="a .ply (binary or ASCII), .npy, .las or .laz file, and where to write it (the same type); "
        "with --out-dir, every path is an input",
    )

    rotation = p.add_argument_group("rotation (exactly one), and translation")
    which = rotation.add_mutually_exclusive_group(required=True)
    which.add_argument("--quat", type=_numbers(4, "W,X,Y,Z"), metavar="W,X,Y,Z", help="a quaternion, scalar first")
    which.add_argument(
        "--axis-angle",
        type=_numbers(4, "X,Y,Z,ANGLE"),
        metavar="X,Y,Z,ANGLE",
        help="ANGLE radians, right-handed about the axis (X, Y, Z)",
    )
    which.add_argument(
        "--euler-zxz",
        type=_numbers(3, "PHI,THETA,PSI"),
        metavar="PHI,THETA,PSI",
        help="PHI about Z, then THETA about X, then PSI about Z, all fixed axes (radians)",
    )
    which.add_argument(
        "--matrix",
        type=Path,
        metavar="FILE",
        help="a rigid transform [[R, t], [0, 0, 0, 1]]: a 4x4 text file (numbers separated by spaces or "
        "commas) or .npy; R orthonormal to 1e-6",
    )
    rotation.add_argument(
        "--translate",
        type=_numbers(3, "X,Y,Z"),
        metavar="X,Y,Z",
        help="then translate by (X, Y, Z): x' = R x + t (normals are rotated, never translated)",
    )
    rotation.add_argument(
        "--degrees", action="store_true", help="the angles of --axis-angle or --euler-zxz are degrees"
    )
    rotation.add_argument(
        "--frame",
        action="store_true",
        help="the inverse: coordinate-frame rotation q^-1 v q (undoes q v q^-1); with a translation x = R^-1 (x' - t)",
    )

    compute = p.add_argument_group("computation")
    compute.add_argument(
        "--method", choices=METHODS, default=DEFAULT_METHOD, help=f"rotation form (default: {DEFAULT_METHOD})"
    )
    compute.add_argument(
        "--device",
        choices=("cpu", "cuda"),
        default="cpu",
        help="where to rotate (default: cpu; cuda imports torch)",
    )
    compute.add_argument(
        "--dtype",
        choices=DTYPES,
        default="float64",
        help="compute precision (default: float64, so each stored value is rounded once; float32 is "
        "faster); the output keeps the file's types",
    )
    compute.add_argument(
        "--chunk-size",
        type=_positive_int,
        default=DEFAULT_CHUNK_SIZE,
        metavar="N",
        help=f"points per chunk, which bounds memory (default: {DEFAULT_CHUNK_SIZE:,})",
    )
    compute.add_argument(
        "--threads", type=_positive_int, metavar="N", help="CPU threads (default: the CPUs this process may use)"
    )

    output = p.add_argument_group("output")
    where = output.add_mutually_exclusive_group()
    where.add_argument("--in-place", action="store_true", help="replace IN itself (OUT omitted, or OUT is IN)")
    where.add_argument(
        "--out-dir",
        type=Path,
        metavar="DIR",
        help="write each IN to DIR under its own name (DIR is created if its parent exists)",
    )
    output.add_argument("--quiet", "-q", action="store_true", help="no progress bar and no summary line")
    return parser


#: options whose values may start with "-": argparse takes "-0.5,0.5,0.5,0.5" for an option (it is
#: not a plain negative number) and would report "expected one argument" for "--quat -0.5,..."
_VALUE_OPTIONS = ("--quat", "--axis-angle", "--euler-zxz", "--translate")


def _join_option_values(argv: Sequence[str]) -> list[str]:
    """Rewrite ``--quat VALUE`` as ``--quat=VALUE``, which argparse reads whatever VALUE starts with."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--":
            out.extend(argv[i:])
            break
        if a in _VALUE_OPTIONS and i + 1 < len(argv):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def _check_rotation(args: argparse.Namespace) -> None:
    """Refuse option values that describe no rotation (before any Warp work)."""
    if args.matrix is not None:
        if args.degrees:
            raise UsageError("argument --degrees: applies to --axis-angle and --euler-zxz, not to --matrix")
        if args.translate is not None:
            raise UsageError(
                "argument --translate: not allowed with argument --matrix (its last column is the translation)"
            )
        args.rigid = _read_matrix(args.matrix)
    if args.quat is not None:
        if args.degrees:
            raise UsageError("argument --degrees: applies to --axis-angle and --euler-zxz, not to --quat")
        if not any(args.quat):  # quatbatch would give NaN points for it
            raise UsageError("argument --quat: the zero quaternion 0,0,0,0 is not a rotation")
    if args.axis_angle is not None:
        *axis, angle = args.axis_angle
        if not any(axis) and angle != 0:
            raise UsageError("argument --axis-angle: the axis 0,0,0 has no direction")


#: how far from orthonormal the rotation block of ``--matrix`` may be: ``max |R^T R - I|``
ORTHONORMAL_TOLERANCE = 1e-6


def _read_matrix(path: Path) -> np.ndarray:
    """The 4x4 float64 matrix of ``--matrix``, checked to be a rigid transform, or a UsageError."""
    try:
        if path.suffix.lower() == ".npy":
            m = np.load(path, allow_pickle=False)
        else:
            with open(path, encoding="utf-8") as f:
                rows = [
                    line.replace(",", " ").split() for line in f if line.strip() and not line.lstrip().startswith("#")
                ]
            m = np.array([[float(x) for x in row] for row in rows]) if len({len(r) for r in rows}) <= 1 else None
            if m is None:
                raise UsageError(f"argument --matrix: {path}: its rows have different lengths")
    except OSError as e:
        raise UsageError(f"argument --matrix: cannot read {path}: {e.strerror or e}") from None
    except ValueError as e:  # a word among the numbers; a .npy that is not one
        raise UsageError(f"argument --matrix: {path}: not a matrix of numbers ({e})") from None
    if m.shape != (4, 4):
        raise UsageError(f"argument --matrix: {path}: expected a 4x4 matrix, got shape {m.shape}")
    if m.dtype.kind not in "fiu" or not np.isfinite(m).all():
        raise UsageError(f"argument --matrix: {path}: expected finite real numbers, got {m.dtype} {m.tolist()}")
    m = m.astype(np.float64)
    if not (m[3] == [0, 0, 0, 1]).all():
        raise UsageError(f"argument --matrix: {path}: its last row is {' '.join(f'{x:g}' for x in m[3])}, not 0 0 0 1")
    r = m[:3, :3]
    error = float(np.abs(r.T @ r - np.eye(3)).max())
    if error > ORTHONORMAL_TOLERANCE:
        raise UsageError(
            f"argument --matrix: {path}: its rotation block is not orthonormal "
            f"(max |R^T R - I| = {error:.2g}, more than {ORTHONORMAL_TOLERANCE:g})"
        )
    if np.linalg.det(r) < 0:
        raise UsageError(
            f"argument --matrix: {path}: its rotation block is a reflection (determinant -1), not a rotation"
        )
    return m


def _pose(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray | None]:
    """The transform the options describe: a float64 unit quaternion ``(w, x, y, z)`` and the
    translation (None where there is none, so that the points are rotated and nothing else)."""
    if args.matrix is not None:
        m = args.rigid  # read and checked by _check_rotation
        t = m[:3, 3].copy()
        return qbn.normalize(qbn.from_matrix(np.ascontiguousarray(m[:3, :3]))), (t if t.any() else None)
    t = None if args.translate is None or not any(args.translate) else np.array(args.translate, np.float64)
    return _quaternion(args), t


def _quaternion(args: argparse.Namespace) -> np.ndarray:
    """The one rotation the options describe, as a float64 unit quaternion ``(w, x, y, z)``.

    Vectors are scaled by their largest component first: ``|q|^2`` overflows from about 1e154
    and underflows below 1e-154, where ``q/|q|`` would come out as zeros or NaN; so any finite
    nonzero ``--quat`` (or axis) is its rotation.
    """
    to_radians = math.radians if args.degrees else float
    if args.quat is not None:
        q = np.array(args.quat, dtype=np.float64)
        q = q / np.abs(q).max()
    elif args.axis_angle is not None:
        *axis, angle = args.axis_angle
        axis = np.array(axis, dtype=np.float64)
        if axis.any():  # a zero axis is allowed with a zero angle: the identity
            axis = axis / np.abs(axis).max()
        q = qbn.from_axis_angle(axis, to_radians(angle))
    else:
        phi, theta, psi = (to_radians(a) for a in args.euler_zxz)
        q = qbn.from_euler_zxz(np.array(phi, dtype=np.float64), theta, psi)
    return qbn.normalize(q)


#: the line Warp's native library prints at initialisation on machines without a GPU driver
_NO_DRIVER_WARNING = "Could not find or load the NVIDIA CUDA driver"


def _start_warp_quietly() -> None:
    """Initialise Warp (through a tiny public op) with its no-GPU-driver line kept off stderr.

    Warp's native code prints that line on every CPU-only machine, which would make it the first
    line of every run's output there, ``--quiet`` or not. It writes to file descriptor 2 directly,
    so it is caught there; anything else printed meanwhile is passed on.
    """
    sys.stderr.flush()
    with tempfile.TemporaryFile() as captured:
        saved = os.dup(2)
        os.dup2(captured.fileno(), 2)
        try:
            qbn.normalize(np.ones(4, dtype=np.float64))
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        text = captured.read().decode(errors="replace")
    for line in text.splitlines():
        if _NO_DRIVER_WARNING not in line:
            _say(line)


def _check_cuda() -> None:
    """``--device cuda``: import torch (only then) and check that it has a CUDA device."""
    import torch

    if not torch.cuda.is_available():
        why = "this torch is a CPU-only build" if torch.version.cuda is None else "no CUDA device is visible"
        raise CliError(f"--device cuda: CUDA is not available ({why}, torch {torch.__version__})")


def _same_file(a: Path, b: Path) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)  # hard links: other names, one inode
    except OSError:
        return False


#: points rotated per kernel launch on the CPU: a float64 block of them (1.5 MB) stays in the
#: core's cache between the conversion in, the rotation and the conversion out
CPU_BLOCK = 65_536


def _transform(q: np.ndarray, t: np.ndarray | None, args: argparse.Namespace):
    """``(n, 3)`` numpy points to transformed numpy points of their own dtype (see
    :data:`quatbatch.io.Transform`): ``R x + t`` (``qb.transform``), or ``R x`` where ``t`` is
    None (``qb.rotate``); with ``--frame`` their inverses. Computed in ``--dtype`` on ``--device``.

    On the CPU through ``quatbatch.numpy``, in place: in ``CPU_BLOCK`` points at a time, through
    one small buffer of the compute dtype where the points' dtype is another. On CUDA through the
    torch API, whose results equal quatbatch.numpy's bit for bit.
    """
    # float64 by default even for float32 files: the result is then the float64 rotation rounded
    # once to the stored type (a quarter turn about z leaves z bit for bit), where float32
    # arithmetic is off by an ulp or two. It costs little beside reading and writing the file.
    dtype = np.dtype(args.dtype)
    if args.device == "cuda":
        import torch

        import quatbatch as qb

        def on(x: np.ndarray):
            return torch.from_numpy(x).to("cuda", getattr(torch, args.dtype))

        q_cuda, t_cuda = on(q), None if t is None else on(t)
        if t is None:
            rotate_t = qb.rotate_frame if args.frame else qb.rotate
        else:
            move = qb.transform_inverse if args.frame else qb.transform

            def rotate_t(q_, v_, method):
                return move(q_, t_cuda, v_, method=method)

        def on_cuda(v: np.ndarray) -> np.ndarray:
            points = on(np.ascontiguousarray(v))
            return rotate_t(q_cuda, points, method=args.method).cpu().numpy().astype(v.dtype, copy=False)

        return on_cuda

    q_compute = q.astype(dtype)
    if t is None:
        rotate = qbn.rotate_frame if args.frame else qbn.rotate
    else:
        move, t_compute = (qbn.transform_inverse if args.frame else qbn.transform), t.astype(dtype)

        def rotate(q_, v_, method, out):
            return move(q_, t_compute, v_, method=method, out=out)

    scratch = np.empty((CPU_BLOCK, 3), dtype)

    def on_cpu(v: np.ndarray) -> np.ndarray:
        if v.dtype == dtype and v.flags.c_contiguous and v.flags.writeable:
            return rotate(q_compute, v, method=args.method, out=v)
        for start in range(0, len(v), CPU_BLOCK):
            block = v[start : start + CPU_BLOCK]
            b = scratch[: len(block)]
            np.copyto(b, block)
            rotate(q_compute, b, method=args.method, out=b)
            np.copyto(block, b, casting="same_kind")  # the one rounding to v's dtype
        return v

    return on_cpu


# -------------------------------------------------------------------------------------------
# Inputs and outputs
# -------------------------------------------------------------------------------------------


@dataclass
class _Job:
    """One input file and where it goes."""

    input: Path
    #: the output as the user named it (for messages)
    output: Path
    #: the file that writing it replaces (links followed), once checked
    target: Path | None = None
    #: its ``quatbatch.io.PointFile``, once its header has been read
    source: Any = None


def _open(path: Path):
    """The input's header read and checked (``quatbatch.io.open_points``), or a CliError."""
    try:
        return qio.open_points(path)
    except qio.InputError as e:
        raise CliError(str(e)) from None
    except OSError as e:
        raise CliError(f"cannot read {path}: {e.strerror or e}") from None


def _target(out: Path) -> Path:
    try:
        return qio.output_target(out)  # a regular file or none; a link's target
    except qio.OutputError as e:
        raise CliError(str(e)) from None
    except OSError as e:
        raise CliError(f"cannot write {out}: {e.strerror or e}") from None


def _output_path(args: argparse.Namespace) -> Path:
    """OUT, checked against IN and ``--in-place``, with symbolic links followed."""
    inp, out = args.input, args.output
    if args.in_place:
        if out is not None and not _same_file(inp, out):
            raise UsageError(f"argument --in-place: rewrites IN itself, but OUT {out} is another file")
        out = inp
    elif out is None:
        raise UsageError("the following arguments are required: OUT (or --in-place to rewrite IN)")
    elif _same_file(inp, out):
        raise UsageError(f"OUT {out} is IN {inp}; pass --in-place to rewrite it")
    if out.suffix.lower() != inp.suffix.lower():
        raise UsageError(f"OUT {out} must be a {inp.suffix} file like IN; quatbatch does not convert formats")
    return _target(out)


def _out_dir_jobs(args: argparse.Namespace) -> list[_Job]:
    """``IN... --out-dir DIR``: each IN to DIR under its own name, refused where two inputs would
    meet in one output or an output would replace an input."""
    jobs: list[_Job] = []
    by_name: dict[str, Path] = {}
    for inp in args.paths:
        out = args.out_dir / inp.name
        if inp.name in by_name:
            raise UsageError(f"argument --out-dir: {by_name[inp.name]} and {inp} would both be written to {out}")
        by_name[inp.name] = inp
        jobs.append(_Job(inp, out))
    for job in jobs:
        for inp in args.paths:
            if _same_file(inp, job.output):
                raise UsageError(f"argument --out-dir: {job.output} would replace IN {inp}; choose another directory")
    return jobs


def _make_out_dir(path: Path) -> None:
    """DIR as a directory: there already (links followed), or made now (its parent must exist)."""
    if os.path.isdir(path):
        return
    try:
        os.mkdir(path)
    except FileExistsError:
        if not os.path.isdir(path):
            raise CliError(f"cannot write to {path}: it exists and is not a directory") from None
    except OSError as e:
        raise CliError(f"cannot create {path}: {e.strerror or e}") from None


def _write(job: _Job, transforms, chunk_size: int, on_chunk, several: bool) -> None:
    """Stream one file into its output, atomically; a CliError names what failed."""
    positions, directions = transforms
    try:
        assert job.target is not None  # set by the planning pass, before any writing
        with qio.atomic_output(job.target) as dst:
            job.source.stream(dst, positions, chunk_size, on_chunk, directions)
    except qio.InputError as e:
        raise CliError(f"{e}; {job.output} left unchanged") from None
    except qio.OutputError as e:
        raise CliError(f"{e}; {job.output} left unchanged" if several else f"{e}; nothing was written") from None
    except OSError as e:
        raise CliError(f"cannot write {job.output}: {e.strerror or e}") from None


def _prepare(args: argparse.Namespace):
    """Warp started, the transform built, the threads set: the functions every chunk goes
    through, ``(positions, directions)``; directions is None (the same) without a translation."""
    _start_warp_quietly()
    q, t = _pose(args)
    if args.threads is not None:
        qbn.set_num_threads(args.threads)
    return _transform(q, t, args), None if t is None else _transform(q, None, args)


def _verb(args: argparse.Namespace) -> str:
    return "rotated" if args.translate is None and args.matrix is None else "transformed"


class _NoBar:
    """What a progress bar is asked to do, where none is shown (``--quiet``, or no terminal)."""

    def __enter__(self) -> _NoBar:
        return self

    def __exit__(self, *exc) -> None:
        pass

    def update(self, n: int) -> None:
        pass

    def set_description_str(self, desc: str, refresh: bool = True) -> None:
        pass


def _bar(args: argparse.Namespace, total: int, desc: str):
    """A tqdm bar on stderr, shown only on a terminal (as tqdm's ``disable=None`` would: tqdm is
    not even imported otherwise) and only for runs over a second (``delay``)."""
    if args.quiet or not sys.stderr.isatty():
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="pt", unit_scale=True, desc=desc, file=sys.stderr, delay=1.0, leave=False)


def _rotate_command(args: argparse.Namespace) -> int:
    # cheap checks first: bad values, files and paths are reported before any Warp work
    _check_rotation(args)
    if args.out_dir is not None:
        return _rotate_into_dir(args)
    if len(args.paths) > 2:
        raise UsageError(f"{len(args.paths)} paths: IN OUT for one file; several inputs need --out-dir DIR")
    args.input, args.output = args.paths[0], args.paths[1] if len(args.paths) == 2 else None
    job = _Job(args.input, args.output or args.input)
    job.source = _open(args.input)
    job.target = _output_path(args)
    if args.device == "cuda":
        _check_cuda()
    transforms = _prepare(args)

    began = time.perf_counter()
    with _bar(args, job.source.count, args.input.name) as bar:
        _write(job, transforms, args.chunk_size, bar.update, several=False)
    if not args.quiet:
        elapsed = time.perf_counter() - began
        _say(
            f"quatbatch: {_verb(args)} {job.source.count:,} points ({'; '.join(job.source.rotated)}) "
            f"from {args.input} into {job.output} in {elapsed:.2f} s"
        )
    return 0


def _rotate_into_dir(args: argparse.Namespace) -> int:
    """Several inputs: each that fails is reported on its own line and leaves no output; the
    others go on. One progress bar over all the points; exit status 1 if any file failed."""
    jobs = _out_dir_jobs(args)
    _make_out_dir(args.out_dir)
    if args.device == "cuda":
        _check_cuda()
    failed: list[_Job] = []

    def fail(job: _Job, message: str) -> None:
        failed.append(job)
        _say(f"quatbatch: error: {message}")

    ready = []
    for job in jobs:
        try:
            job.source = _open(job.input)
            job.target = _target(job.output)
        except CliError as e:
            fail(job, str(e))
            continue
        ready.append(job)
    transforms = _prepare(args) if ready else None

    began = time.perf_counter()
    points = finished = 0
    try:
        with _bar(args, sum(j.source.count for j in ready), "") as bar:
            for job in ready:
                bar.set_description_str(job.input.name, refresh=False)
                try:
                    _write(job, transforms, args.chunk_size, bar.update, several=True)
                except CliError as e:
                    fail(job, str(e))
                    continue
                except Exception as e:  # a bug, or a library's own error: this file fails, the others go on
                    fail(job, f"{job.input}: unexpected {type(e).__name__}: {e}; {job.output} left unchanged")
                    continue
                finished += 1
                points += job.source.count
    except _Signalled as e:  # in a file (whose temporary is gone) or between two
        if finished:
            e.tail = (
                f"; the {finished} of {len(jobs)} files finished before it are in {args.out_dir}, "
                "nothing else was written"
            )
        raise
    if not args.quiet:
        elapsed = time.perf_counter() - began
        files = f"{finished} of {len(jobs)} files" if failed else f"{finished} file{'s' * (finished != 1)}"
        _say(
            f"quatbatch: {_verb(args)} {points:,} points in {files} into {args.out_dir} in {elapsed:.2f} s"
            + (f"; {len(failed)} failed" if failed else "")
        )
    return 1 if failed else 0


# -------------------------------------------------------------------------------------------
# Signals
# -------------------------------------------------------------------------------------------


#: Signals whose default action does not end the process (ignore, stop, continue), and the two
#: that cannot be caught. Python cannot ask the system for a signal's default action, so these
#: are named; everything else signal.valid_signals() lists ends the process by default.
_NOT_ENDING = ("SIGCHLD", "SIGCLD", "SIGCONT", "SIGURG", "SIGWINCH", "SIGTSTP", "SIGTTIN", "SIGTTOU", "SIGINFO")
_UNCATCHABLE = ("SIGKILL", "SIGSTOP")
#: The faults a bad instruction raises (and abort()): a Python handler runs only once the C code
#: that faulted returns, which it does not, so they keep their default (and faulthandler's).
_FAULTS = ("SIGSEGV", "SIGBUS", "SIGFPE", "SIGILL", "SIGTRAP", "SIGSYS", "SIGEMT", "SIGABRT", "SIGIOT")


def _ending_signals() -> list[int]:
    """Every signal that would end this process now and that a handler can catch.

    From ``signal.valid_signals()`` (real-time signals included), less the signals that do not
    end a process by default, the uncatchable and the faults; and only those this process leaves
    at their default action (SIGINT's is Python's KeyboardInterrupt handler). An ignored signal
    stays ignored: Python ignores SIGPIPE (a write to a closed pipe raises instead), ``nohup``
    ignores SIGHUP; a handler someone else installed stays theirs.
    """
    skip = {getattr(signal, n) for n in _NOT_ENDING + _UNCATCHABLE + _FAULTS if hasattr(signal, n)}
    ending: list[int] = []
    for s in sorted(signal.valid_signals()):
        if s in skip:
            continue
        try:
            handler = signal.getsignal(s)
        except (OSError, ValueError):
            continue
        if handler is signal.SIG_DFL or (s == signal.SIGINT and handler is signal.default_int_handler):
            ending.append(s)
    return ending


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:  # real-time signals between SIGRTMIN and SIGRTMAX have no names of their own
        rtmin = getattr(signal, "SIGRTMIN", None)
        return f"SIGRTMIN+{signum - rtmin}" if rtmin is not None and signum > rtmin else f"signal {signum}"


@contextlib.contextmanager
def _signals_as_exceptions() -> Iterator[list[int]]:
    """Turn the first of the signals that would end the process (:func:`_ending_signals`) into
    :class:`_Signalled`, so that the cleanup code runs; ignore later ones, so that a second
    Ctrl-C cannot interrupt the cleanup the first one started. The handlers are given back after.

    Yields:
        The signals that came (the first only), so that one whose exception a library swallowed
        can still be acted on.
    """
    fired: list[int] = []
    if threading.current_thread() is not threading.main_thread():  # signal.signal needs it
        yield fired
        return

    def handler(signum, frame):
        if not fired:
            fired.append(signum)
            raise _Signalled(signum)

    previous = {}
    try:
        for s in _ending_signals():
            previous[s] = signal.signal(s, handler)
        yield fired
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _say(message: str) -> None:
    """One line on stderr (above the progress bar, if one is shown)."""
    line = " ".join(message.split("\n"))
    tqdm = sys.modules.get("tqdm")
    if tqdm is not None and getattr(tqdm, "tqdm", None) is not None and tqdm.tqdm._instances:
        tqdm.tqdm.write(line, file=sys.stderr)
    else:
        print(line, file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``quatbatch`` command line (the console script's entry point).

    Args:
        argv: the arguments after the program name (default: ``sys.argv[1:]``).

    Returns:
        The exit status: 0 on success, 1 for unreadable input or failed output (with several
        inputs: any of them), 2 for bad arguments, 128 + N when stopped by signal N. Errors
        print one line on stderr.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        with _signals_as_exceptions() as fired:
            try:
                _import_libraries()
            except _Signalled as e:
                e.tail = " while starting; nothing was written"
                raise
            if fired:
                # A signal came while a library imported, and the library swallowed the exception
                # (torch's C code clears any error its import of numpy raises, say): stop anyway.
                stopped = _Signalled(fired[0])
                stopped.tail = " while starting; nothing was written"
                raise stopped
            try:
                args, extra = build_parser().parse_known_args(_join_option_values(argv))
            except SystemExit as e:  # --help and --version print and exit 0
                return e.code if isinstance(e.code, int) else 0
            if extra:  # reported by the command's parser, as other errors of its arguments are
                raise UsageError(f"unrecognized arguments: {' '.join(extra)}", f"quatbatch {args.command}")
            return _rotate_command(args)
    except UsageError as e:
        _say(f"{e.prog}: error: {e}")
        return 2
    except CliError as e:
        _say(f"quatbatch: error: {e}")
        return 1
    except _Signalled as e:
        _say(f"quatbatch: stopped by {_signal_name(e.signum)}{e.tail}")
        return 128 + e.signum
    except KeyboardInterrupt:  # before the handlers are in place, or in a thread, which has none
        _say("quatbatch: stopped by SIGINT; nothing was written")
        return 128 + signal.SIGINT
    except Exception as e:  # a bug: still one line, never a traceback
        _say(f"quatbatch: error: unexpected {type(e).__name__}: {e}")
        return 1


def console() -> NoReturn:
    """The ``quatbatch`` console script and ``python -m quatbatch``: :func:`main`, then exit at once.

    Python's finalisation after a run takes about 0.2 s more (the destructors of Warp's native
    libraries among it), a tenth of the whole run on a large file. Every output is complete and
    synced by then, so the process flushes stdout and stderr and ends with ``os._exit``.
    """
    status = main()
    if "logging" in sys.modules:  # laspy logs through it
        sys.modules["logging"].shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):  # a closed pipe, say
            stream.flush()
    os._exit(status)


if __name__ == "__main__":
    console()
