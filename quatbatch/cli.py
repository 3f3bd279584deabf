"""The ``quatbatch`` command: rotate the points of a PLY or ``.npy`` file, streamed and atomic.

    quatbatch rotate IN OUT (--quat W,X,Y,Z | --axis-angle X,Y,Z,ANGLE | --euler-zxz PHI,THETA,PSI)

The file is read and rotated ``--chunk-size`` points at a time, so memory stays bounded whatever
its size. OUT is written to a temporary file beside it and renamed over it only once complete: a
failure, Ctrl-C, SIGTERM or any other catchable signal that would end the process leaves OUT as it
was (absent, or its old contents) and IN untouched. IN must be a regular file, OUT (links
followed) a regular file or a new name.
Errors are one line on stderr and a nonzero exit status: 2 for bad arguments, 1 for unreadable or
unsupported input and failed output, 128 + N when stopped by signal N.

The rotation follows the library's convention: quaternions are scalar first ``(w, x, y, z)``,
rotation is active on column vectors, ``--frame`` applies the coordinate-frame rotation
``q^-1 v q`` instead of ``q v q^-1``.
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
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

import quatbatch as qb

from . import io as qio

METHODS = ("sandwich", "rodrigues", "matrix")
DTYPES = {"float32": torch.float32, "float64": torch.float64}
DEFAULT_CHUNK_SIZE = 1_000_000

EXAMPLES = """\
examples:
  quatbatch rotate bunny.ply turned.ply --axis-angle 0,0,1,90 --degrees
  quatbatch rotate scan.ply scan.ply --in-place --euler-zxz 0.1,0.2,0.3
  quatbatch rotate points.npy out.npy --quat=-0.5,0.5,0.5,0.5 --frame --dtype float32

Quaternions are scalar first (w, x, y, z); any nonzero length stands for the rotation of q/|q|.
The rotation is active (q v q^-1); --frame expresses the points in the rotated frame (q^-1 v q).
PLY: x, y, z and, when present, nx, ny, nz rotate; every other byte (header, comments, faces,
colours, other properties) is copied unchanged. .npy: an array of shape (..., 3).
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


class _Parser(argparse.ArgumentParser):
    """argparse, but an error is one line (no usage block) raised to ``main`` rather than exiting."""

    def error(self, message: str):
        raise UsageError(message, self.prog)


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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``quatbatch`` command.

    Returns:
        An ``argparse.ArgumentParser`` whose ``error`` raises :class:`UsageError`.
    """
    parser = _Parser(prog="quatbatch", description="Batched quaternion rotation of point files.", allow_abbrev=False)
    parser.add_argument("--version", action="version", version=f"quatbatch {qb.__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = commands.add_parser(
        "rotate",
        help="rotate the points of a PLY or .npy file",
        description="Rotate the points (and normals) of a PLY or .npy file, chunk by chunk, into OUT.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        allow_abbrev=False,
    )
    p.add_argument("input", metavar="IN", type=Path, help="a .ply (binary or ASCII) or .npy file")
    p.add_argument("output", metavar="OUT", type=Path, nargs="?", help="where to write; the same type as IN")

    rotation = p.add_argument_group("rotation (exactly one)")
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
    rotation.add_argument(
        "--degrees", action="store_true", help="the angles of --axis-angle or --euler-zxz are degrees"
    )
    rotation.add_argument("--frame", action="store_true", help="coordinate-frame rotation q^-1 v q (undoes q v q^-1)")

    compute = p.add_argument_group("computation")
    compute.add_argument(
        "--method", choices=METHODS, default=qb.DEFAULT_METHOD, help=f"rotation form (default: {qb.DEFAULT_METHOD})"
    )
    compute.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="where to rotate (default: cpu)")
    compute.add_argument(
        "--dtype",
        choices=tuple(DTYPES),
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
    compute.add_argument("--threads", type=_positive_int, metavar="N", help="CPU threads (default: torch's count)")

    output = p.add_argument_group("output")
    output.add_argument("--in-place", action="store_true", help="replace IN itself (OUT omitted, or OUT is IN)")
    output.add_argument("--quiet", "-q", action="store_true", help="no progress bar and no summary line")
    return parser


#: options whose values may start with "-": argparse takes "-0.5,0.5,0.5,0.5" for an option (it is
#: not a plain negative number) and would report "expected one argument" for "--quat -0.5,..."
_VALUE_OPTIONS = ("--quat", "--axis-angle", "--euler-zxz")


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
    if args.quat is not None:
        if args.degrees:
            raise UsageError("argument --degrees: applies to --axis-angle and --euler-zxz, not to --quat")
        if not any(args.quat):  # quatbatch would give NaN points for it
            raise UsageError("argument --quat: the zero quaternion 0,0,0,0 is not a rotation")
    if args.axis_angle is not None:
        *axis, angle = args.axis_angle
        if not any(axis) and angle != 0:
            raise UsageError("argument --axis-angle: the axis 0,0,0 has no direction")


def _quaternion(args: argparse.Namespace) -> torch.Tensor:
    """The one rotation the options describe, as a float64 unit quaternion ``(w, x, y, z)``.

    Vectors are scaled by their largest component first: ``|q|^2`` overflows from about 1e154
    and underflows below 1e-154, where ``q/|q|`` would come out as zeros or NaN; so any finite
    nonzero ``--quat`` (or axis) is its rotation.
    """
    to_radians = math.radians if args.degrees else float
    if args.quat is not None:
        q = torch.tensor(args.quat, dtype=torch.float64)
        q = q / q.abs().max()
    elif args.axis_angle is not None:
        *axis, angle = args.axis_angle
        axis = torch.tensor(axis, dtype=torch.float64)
        if bool(axis.any()):  # a zero axis is allowed with a zero angle: the identity
            axis = axis / axis.abs().max()
        q = qb.from_axis_angle(axis, to_radians(angle))
    else:
        phi, theta, psi = (to_radians(a) for a in args.euler_zxz)
        q = qb.from_euler_zxz(torch.tensor(phi, dtype=torch.float64), theta, psi)
    return qb.normalize(q)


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
            qb.normalize(torch.ones(4, dtype=torch.float64))
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        text = captured.read().decode(errors="replace")
    for line in text.splitlines():
        if _NO_DRIVER_WARNING not in line:
            _say(line)


def _device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        why = "this torch is a CPU-only build" if torch.version.cuda is None else "no CUDA device is visible"
        raise CliError(f"--device cuda: CUDA is not available ({why}, torch {torch.__version__})")
    return torch.device(name)


def _same_file(a: Path, b: Path) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)  # hard links: other names, one inode
    except OSError:
        return False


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
    try:
        return qio.output_target(out)  # a regular file or none; a link's target
    except qio.OutputError as e:
        raise CliError(str(e)) from None
    except OSError as e:
        raise CliError(f"cannot write {out}: {e.strerror or e}") from None


def _transform(q: torch.Tensor, args: argparse.Namespace, device: torch.device) -> qio.Transform:
    """``(n, 3)`` numpy points to rotated numpy points, computed on ``device`` in ``--dtype``."""
    rotate = qb.rotate_frame if args.frame else qb.rotate
    # float64 by default even for float32 files: the result is then the float64 rotation rounded
    # once to the stored type (a quarter turn about z leaves z bit for bit), where float32
    # arithmetic is off by an ulp or two. It costs little beside reading and writing the file.
    dtype = DTYPES[args.dtype]
    q_compute = q.to(device, dtype)

    def transform(v: np.ndarray) -> np.ndarray:
        points = torch.from_numpy(v).to(device, dtype)
        return rotate(q_compute, points, method=args.method).cpu().numpy()

    return transform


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
    ending = []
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
def _signals_as_exceptions() -> Iterator[None]:
    """Turn the first of the signals that would end the process (:func:`_ending_signals`) into
    :class:`_Signalled`, so that the cleanup code runs; ignore later ones, so that a second
    Ctrl-C cannot interrupt the cleanup the first one started. The handlers are given back after."""
    if threading.current_thread() is not threading.main_thread():  # signal.signal needs it
        yield
        return
    fired: list[int] = []

    def handler(signum, frame):
        if not fired:
            fired.append(signum)
            raise _Signalled(signum)

    previous = {}
    try:
        for s in _ending_signals():
            previous[s] = signal.signal(s, handler)
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _say(message: str) -> None:
    print(" ".join(message.split("\n")), file=sys.stderr, flush=True)


def _rotate_command(args: argparse.Namespace) -> int:
    # cheap checks first: bad values, files and paths are reported before any Warp work
    _check_rotation(args)
    try:
        source = qio.open_points(args.input)
    except qio.InputError as e:
        raise CliError(str(e)) from None
    except OSError as e:
        raise CliError(f"cannot read {args.input}: {e.strerror or e}") from None
    out = _output_path(args)
    device = _device(args.device)
    _start_warp_quietly()
    q = _quaternion(args)
    if args.threads is not None:
        qb.set_num_threads(args.threads)
    transform = _transform(q, args, device)

    began = time.perf_counter()
    # disable=None: tqdm shows itself only on a terminal; delay: and only for runs over a second
    with tqdm(
        total=source.count,
        unit="pt",
        unit_scale=True,
        desc=args.input.name,
        file=sys.stderr,
        disable=True if args.quiet else None,
        delay=1.0,
        leave=False,
    ) as bar:
        try:
            with qio.atomic_output(out) as dst:
                source.stream(dst, transform, args.chunk_size, bar.update)
        except qio.InputError as e:
            raise CliError(f"{e}; {args.output or args.input} left unchanged") from None
        except qio.OutputError as e:
            raise CliError(f"{e}; nothing was written") from None
        except OSError as e:
            raise CliError(f"cannot write {args.output or args.input}: {e.strerror or e}") from None
    if not args.quiet:
        elapsed = time.perf_counter() - began
        _say(
            f"quatbatch: rotated {source.count:,} points ({'; '.join(source.rotated)}) "
            f"from {args.input} into {args.output or args.input} in {elapsed:.2f} s"
        )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``quatbatch`` command line.

    Args:
        argv: the arguments after the program name (default: ``sys.argv[1:]``).

    Returns:
        The exit status: 0 on success, 1 for unreadable input or failed output, 2 for bad
        arguments, 128 + N when stopped by signal N. Errors print one line on stderr.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        with _signals_as_exceptions():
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
        _say(f"quatbatch: stopped by {_signal_name(e.signum)}; nothing was written")
        return 128 + e.signum
    except KeyboardInterrupt:  # before the handlers are in place, or in a thread, which has none
        _say("quatbatch: stopped by SIGINT; nothing was written")
        return 128 + signal.SIGINT
    except Exception as e:  # a bug: still one line, never a traceback
        _say(f"quatbatch: error: unexpected {type(e).__name__}: {e}")
        return 1


if __name__ == "__main__":
    sys.exit(main())
