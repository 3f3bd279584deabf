"""What every point-file format shares: the errors, the streaming interface, exact reads, atomic output.

A format module (``ply.py``, ``npy.py``, ...) reads its header in a ``PointFile.open`` classmethod
and writes the rotated file in ``PointFile.stream``; this module gives them the pieces that do not
depend on the format. Plain numpy and the standard library: nothing here imports torch.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

#: ``transform(v)``: an ``(n, 3)`` native-endian float array in, the transformed points out, in
#: ``v``'s dtype (rounded once from the precision it computes in). It may write them into ``v``
#: itself and return ``v``, so callers pass an array they own, of the stored type or wider
#: (float64 for float16 storage, so that storing the result is its only other rounding).
Transform = Callable[[np.ndarray], np.ndarray]
#: called with the number of points just written, after each chunk
OnChunk = Callable[[int], None]


class InputError(ValueError):
    """A file that cannot be read as points; the message names the file and what is wrong."""


class OutputError(ValueError):
    """A path that cannot be written as a point file; the message names it and what is wrong."""


@dataclass
class PointFile:
    """A point file whose header has been read: what ``stream`` will rotate, and how much."""

    path: Path
    #: how many points (vertices) rotate
    count: int
    #: the native float type ``transform`` receives the coordinates in (the stored type, but
    #: float64 for float16); the output stores them back in the file's own type
    coord_dtype: np.dtype
    #: what rotates, for messages: ``["x, y, z", "nx, ny, nz"]``
    rotated: list[str]

    @classmethod
    def open(cls, path: Path) -> PointFile:
        """Read the header of ``path`` and check that it can be rotated (nothing else is read)."""
        raise NotImplementedError

    def stream(
        self,
        dst: BinaryIO,
        transform: Transform,
        chunk_size: int,
        on_chunk: OnChunk,
        directions: Transform | None = None,
    ) -> None:
        """Write the transformed file to ``dst``, reading ``chunk_size`` points at a time.

        ``transform`` moves the positions; ``directions`` (default: ``transform``) turns the
        direction vectors (normals), which a rigid transform rotates but never translates.
        """
        raise NotImplementedError


def native(dtype: np.dtype) -> np.dtype:
    return dtype.newbyteorder("=")


def as_bytes(a: np.ndarray) -> np.ndarray:
    """The raw bytes of a C-contiguous array, as a flat uint8 view (records and 2-D alike)."""
    return a.reshape(-1).view(np.uint8)


def read_exact(src: BinaryIO, buf: np.ndarray, path: Path) -> None:
    """Fill ``buf`` from ``src`` (``readinto`` may return short on pipes and network files)."""
    view = as_bytes(buf).data
    got = 0
    while got < len(view):
        n = src.readinto(view[got:])  # type: ignore[attr-defined]  # typing.BinaryIO omits it
        if not n:
            raise InputError(f"{path}: unexpected end of file")
        got += n


def copy_exact(src: BinaryIO, dst: BinaryIO, n: int, path: Path) -> None:
    while n > 0:
        block = src.read(min(n, 1 << 20))
        if not block:
            raise InputError(f"{path}: unexpected end of file")
        dst.write(block)
        n -= len(block)


def file_size(f: BinaryIO) -> int:
    return os.fstat(f.fileno()).st_size


# -------------------------------------------------------------------------------------------
# Kinds of file: only regular files are read and replaced
# -------------------------------------------------------------------------------------------

_KINDS = (
    (stat.S_ISDIR, "directory"),
    (stat.S_ISFIFO, "FIFO (named pipe)"),
    (stat.S_ISSOCK, "socket"),
    (stat.S_ISCHR, "character device"),
    (stat.S_ISBLK, "block device"),
)


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "special file")


def _not_regular(verb: str, path: Path, mode: int) -> str:
    """``cannot read in.ply: Is a FIFO (named pipe), not a regular file``, naming a link's target."""
    kind = _kind(mode)
    if os.path.islink(path):
        return f"cannot {verb} {path}: it links to {os.path.realpath(path)}, a {kind}, not a regular file"
    if kind == "directory":  # as the system says it (EISDIR)
        return f"cannot {verb} {path}: Is a directory"
    return f"cannot {verb} {path}: Is a {kind}, not a regular file"


def open_input(path: Path) -> BinaryIO:
    """Open a regular file for reading, refusing every other kind before it is opened.

    A FIFO with no writer would block ``open`` forever, a device could be read without end or
    with side effects (a tape rewinds), a directory cannot be read at all. The kind is checked
    with ``stat`` first (links followed); the file is then opened non-blocking and checked again
    on the open descriptor, so one swapped in between cannot block or be read either.

    Raises:
        InputError: ``path`` is not a regular file; the message names its kind (and a link's target).
        OSError: it cannot be opened (missing, no permission, ...).
    """
    mode = os.stat(path).st_mode
    if not stat.S_ISREG(mode):
        raise InputError(_not_regular("read", path, mode))
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise InputError(_not_regular("read", path, mode))
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)  # no effect on regular files, but reads are plain again
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def output_target(path: Path) -> Path:
    """The file that writing ``path`` replaces: links followed, a regular file or absent.

    Replacing ``path`` is a rename over it, so whatever ``path`` resolves to would become a
    regular file: a device node, a FIFO or a socket must be refused before anything is written
    (as root, an OUT that links to /dev/null would otherwise replace /dev/null). Through a link,
    the target is written and the link kept.

    Returns:
        The resolved path, whose directory exists.

    Raises:
        OutputError: the target exists and is not a regular file, or its directory does not exist.
        OSError: the target cannot be examined (a loop of links, no permission, ...).
    """
    real = Path(os.path.realpath(path))
    try:
        mode = os.stat(real).st_mode
    except (FileNotFoundError, NotADirectoryError):
        mode = None
    if mode is not None and not stat.S_ISREG(mode):
        raise OutputError(_not_regular("write", path, mode))
    if not real.parent.is_dir():
        what = "is not a directory" if real.parent.exists() else "does not exist"
        raise OutputError(f"cannot write {path}: directory {real.parent} {what}")
    return real


# -------------------------------------------------------------------------------------------
# Atomic output
# -------------------------------------------------------------------------------------------


def _new_file_mode(path: Path) -> int:
    """The permissions ``open(path, "w")`` would give: the existing file's, else 0o666 less umask."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


@contextlib.contextmanager
def atomic_output(path: Path) -> Iterator[BinaryIO]:
    """A temporary file next to ``path`` that replaces ``path`` only if the block succeeds.

    The data are fsynced before the rename, so a crash leaves the old file or the complete new
    one, never a torn one. On any exception (``KeyboardInterrupt`` and signals turned into
    exceptions included) the temporary file is removed and ``path`` is untouched. Only a kill that
    cannot be caught (SIGKILL, power loss) can leave a ``.NAME.*.quatbatch-tmp`` file behind.

    Args:
        path: the file to write; its directory must exist.

    Yields:
        A binary file open for writing (and reading).
    """
    mode = _new_file_mode(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".quatbatch-tmp")
    try:
        with os.fdopen(fd, "w+b") as f:  # readable too: the LAS writer reads back what laspy wrote
            yield f
            f.flush()
            os.fchmod(f.fileno(), mode)  # mkstemp creates 0o600
            os.fsync(f.fileno())
        # what was checked before writing (output_target) may have been replaced since
        with contextlib.suppress(FileNotFoundError):
            mode = os.lstat(path).st_mode
            if not stat.S_ISREG(mode):
                raise OutputError(_not_regular("write", path, mode))
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    # make the rename itself durable
    with contextlib.suppress(OSError):
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
