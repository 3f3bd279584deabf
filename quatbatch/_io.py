"""Point files rotated chunk by chunk for the command line: PLY (binary and ASCII) and ``.npy``.

Only the properties that rotate are parsed (``x, y, z`` and, when present, the normal
``nx, ny, nz``); every other byte is copied: the header with its comments and ``obj_info``, every
other element (faces, edges, ...), every other vertex property (colours, ...), in their order.
At most one chunk of points is in memory at a time, whatever the file's size.

Nothing here imports torch: the caller hands in ``transform``, a function from an ``(n, 3)`` float
array to the rotated ``(n, 3)`` array, so this module is plain numpy and plyfile.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np
import plyfile

#: ``transform(v)``: an ``(n, 3)`` native-endian float array in, the rotated ``(n, 3)`` array out
Transform = Callable[[np.ndarray], np.ndarray]
#: called with the number of points just written, after each chunk
OnChunk = Callable[[int], None]

#: the vertex properties that rotate, as triples; all other properties are copied
ROTATED_TRIPLES = (("x", "y", "z"), ("nx", "ny", "nz"))

SUFFIXES = (".ply", ".npy")


class InputError(ValueError):
    """A file that cannot be read as points; the message names the file and what is wrong."""


def _native(dtype: np.dtype) -> np.dtype:
    return dtype.newbyteorder("=")


# -------------------------------------------------------------------------------------------
# Opening: read and check the header only, so that bad input fails before any output exists
# -------------------------------------------------------------------------------------------


def open_points(path: Path) -> PointFile:
    """Read the header of a point file and check that quatbatch can rotate it.

    Args:
        path: a ``.ply`` (binary little- or big-endian, or ASCII) or ``.npy`` file.

    Returns:
        A :class:`PointFile` describing it; nothing but the header has been read.

    Raises:
        InputError: an unsupported suffix, a malformed header, no ``x, y, z``, non-float
            coordinates, a wrong shape, or a file shorter than its header says.
        OSError: the file cannot be opened or read.
    """
    suffix = path.suffix.lower()
    if suffix == ".ply":
        return PlyFile.open(path)
    if suffix == ".npy":
        return NpyFile.open(path)
    raise InputError(
        f"{path}: unsupported file type {path.suffix or '(no suffix)'!r}; expected one of {', '.join(SUFFIXES)}"
    )


@dataclass
class PointFile:
    """A point file whose header has been read: what ``stream`` will rotate, and how much."""

    path: Path
    #: how many points (vertices) rotate
    count: int
    #: the native float type ``transform`` receives the coordinates in (the stored type, but
    #: float32 for float16); the output stores them back in the file's own type
    coord_dtype: np.dtype
    #: what rotates, for messages: ``["x, y, z", "nx, ny, nz"]``
    rotated: list[str]

    def stream(self, dst: BinaryIO, transform: Transform, chunk_size: int, on_chunk: OnChunk) -> None:
        """Write the rotated file to ``dst``, reading and rotating ``chunk_size`` points at a time."""
        raise NotImplementedError


def _read_exact(src: BinaryIO, buf: np.ndarray, path: Path) -> None:
    """Fill ``buf`` from ``src`` (``readinto`` may return short on pipes and network files)."""
    view = memoryview(_as_bytes(buf))
    got = 0
    while got < len(view):
        n = src.readinto(view[got:])
        if not n:
            raise InputError(f"{path}: unexpected end of file")
        got += n


def _as_bytes(a: np.ndarray) -> np.ndarray:
    """The raw bytes of a C-contiguous array, as a flat uint8 view (records and 2-D alike)."""
    return a.reshape(-1).view(np.uint8)


def _copy_exact(src: BinaryIO, dst: BinaryIO, n: int, path: Path) -> None:
    while n > 0:
        block = src.read(min(n, 1 << 20))
        if not block:
            raise InputError(f"{path}: unexpected end of file")
        dst.write(block)
        n -= len(block)


def _file_size(f: BinaryIO) -> int:
    return os.fstat(f.fileno()).st_size


# -------------------------------------------------------------------------------------------
# PLY
# -------------------------------------------------------------------------------------------


@dataclass
class PlyFile(PointFile):
    """A PLY file: its header's bytes, where the vertex data start, and which properties rotate."""

    text: bool = False
    header: bytes = b""
    #: binary: byte offset of the vertex element; ASCII: number of lines before it after the header
    vertex_start: int = 0
    #: the vertex element's record dtype in the file's byte order (binary files)
    record: np.dtype = field(default_factory=lambda: np.dtype("u1"))
    #: vertex property names in file order, and each rotated triple with its stored dtypes
    names: list[str] = field(default_factory=list)
    triples: list[tuple[tuple[str, str, str], np.dtype]] = field(default_factory=list)

    @classmethod
    def open(cls, path: Path) -> PlyFile:
        with open(path, "rb") as f:
            try:
                # plyfile's header parser on its own, without PlyData.read: read() would parse every
                # element (a Python loop per face for list properties) only for us to copy the bytes.
                ply = plyfile.PlyData._parse_header(f)
            except plyfile.PlyHeaderParseError as e:
                raise InputError(f"{path}: malformed PLY header: {e}") from None
            except UnicodeDecodeError:
                raise InputError(f"{path}: malformed PLY header: it is not ASCII text") from None
            header_len = f.tell()
            f.seek(0)
            header = f.read(header_len)
            size = _file_size(f)

        elements = list(ply.elements)
        names = [e.name for e in elements]
        if "vertex" not in names:
            raise InputError(f"{path}: no 'vertex' element (elements: {', '.join(names) or 'none'})")
        index = names.index("vertex")
        vertex = elements[index]
        props = list(vertex.properties)
        prop_names = [p.name for p in props]
        lists = [p.name for p in props if isinstance(p, plyfile.PlyListProperty)]
        if lists:
            raise InputError(
                f"{path}: vertex property {lists[0]!r} is a list; quatbatch rotates scalar properties only"
            )

        triples = []
        for triple in ROTATED_TRIPLES:
            present = [n for n in triple if n in prop_names]
            if triple[0] == "x" and len(present) < 3:
                missing = ", ".join(n for n in triple if n not in prop_names)
                raise InputError(
                    f"{path}: vertex element has no {missing} (properties: {', '.join(prop_names) or 'none'})"
                )
            if 0 < len(present) < 3:
                missing = ", ".join(n for n in triple if n not in prop_names)
                raise InputError(f"{path}: vertex element has {', '.join(present)} but no {missing}")
            if not present:
                continue
            dtypes = [np.dtype(vertex.ply_property(n).val_dtype) for n in triple]
            for n, dt in zip(triple, dtypes):
                if dt.kind != "f":
                    raise InputError(
                        f"{path}: vertex property {n!r} is {dt.name}; quatbatch rotates float or double properties only"
                    )
            triples.append((triple, _native(np.result_type(*dtypes))))

        common = dict(
            path=path,
            count=vertex.count,
            coord_dtype=triples[0][1],
            rotated=[", ".join(t) for t, _ in triples],
            text=ply.text,
            header=header,
            names=prop_names,
            triples=triples,
        )
        if ply.text:
            # ASCII rows are one line each, so what precedes the vertices is a count of lines.
            return cls(vertex_start=sum(e.count for e in elements[:index]), **common)

        for e in elements[:index]:
            if any(isinstance(p, plyfile.PlyListProperty) for p in e.properties):
                # Its length is known only by reading every row: a layout no common tool writes.
                raise InputError(
                    f"{path}: element {e.name!r}, which has list properties, comes before 'vertex'; "
                    "quatbatch needs the vertex element first or after fixed-size elements"
                )
        record = vertex.dtype(ply.byte_order)
        start = header_len + sum(e.count * e.dtype(ply.byte_order).itemsize for e in elements[:index])
        need = start + vertex.count * record.itemsize
        if size < need:
            raise InputError(
                f"{path}: truncated: the header declares {vertex.count} vertices ({need} bytes with the header) "
                f"but the file has {size} bytes"
            )
        return cls(vertex_start=start, record=record, **common)

    def stream(self, dst: BinaryIO, transform: Transform, chunk_size: int, on_chunk: OnChunk) -> None:
        with open(self.path, "rb") as src:
            if self.text:
                self._stream_ascii(src, dst, transform, chunk_size, on_chunk)
            else:
                self._stream_binary(src, dst, transform, chunk_size, on_chunk)
            # whatever follows the vertex element (faces, ...) is copied as it is
            shutil.copyfileobj(src, dst, 1 << 20)

    def _stream_binary(self, src, dst, transform, chunk_size, on_chunk) -> None:
        _copy_exact(src, dst, self.vertex_start, self.path)  # header and any elements before
        # Plain reads into one reused buffer rather than a memory map: pages of a mapped file count
        # in the process's resident set once touched, so mapping a large file grows RSS to its size.
        buf = np.empty(min(chunk_size, self.count), self.record)
        # The common point cloud, records of exactly native x, y, z of one type: the buffer is
        # already an (n, 3) array, so skip the copies out of and back into the records.
        (names0, dtype0), *_ = self.triples
        plain = self.record == np.dtype([(n, dtype0) for n in names0])
        for start in range(0, self.count, chunk_size):
            rows = buf[: min(chunk_size, self.count - start)]
            _read_exact(src, rows, self.path)
            if plain:
                dst.write(np.ascontiguousarray(transform(rows.view(dtype0).reshape(-1, 3)), dtype0))
                on_chunk(len(rows))
                continue
            for names, dtype in self.triples:
                v = np.empty((len(rows), 3), dtype)
                for i, n in enumerate(names):
                    v[:, i] = rows[n]
                r = transform(v)
                for i, n in enumerate(names):
                    rows[n] = r[:, i]  # cast to the stored type and byte order; others untouched
            dst.write(_as_bytes(rows))
            on_chunk(len(rows))

    def _stream_ascii(self, src, dst, transform, chunk_size, on_chunk) -> None:
        # Streamed line by line: an ASCII PLY row is one line, so chunks of lines are chunks of
        # vertices. Only the rotated tokens are re-formatted; the others are copied as they were
        # written (tokens are re-joined with single spaces).
        dst.write(src.read(len(self.header)))
        line_no = self.header.count(b"\n")
        for _ in range(self.vertex_start):
            line = src.readline()
            if not line:
                raise InputError(f"{self.path}: unexpected end of file at line {line_no + 1}")
            dst.write(line)
            line_no += 1
        columns = [[self.names.index(n) for n in names] for names, _ in self.triples]
        width = len(self.names)
        for start in range(0, self.count, chunk_size):
            n = min(chunk_size, self.count - start)
            rows, ends = [], []
            for k in range(n):
                line = src.readline()
                tokens = line.split()
                if len(tokens) != width:
                    where = f"line {line_no + k + 1}"
                    if not line:
                        raise InputError(f"{self.path}: unexpected end of file at {where} (vertex {start + k})")
                    raise InputError(f"{self.path}: {where}: expected {width} vertex values, got {len(tokens)}")
                rows.append(tokens)
                ends.append(b"\r\n" if line.endswith(b"\r\n") else b"\n" if line.endswith(b"\n") else b"")
            for cols, (_, dtype) in zip(columns, self.triples):
                try:
                    v = np.array([[row[c] for c in cols] for row in rows], dtype=np.float64).astype(dtype)
                except ValueError:
                    raise self._not_a_number(rows, cols, line_no) from None
                r = np.asarray(transform(v)).astype(dtype)
                # enough digits to read back as the same value of the stored type (repr: the fewest)
                fmt = "{:.9g}" if dtype.itemsize == 4 else "{!r}"
                text = [fmt.format(x).encode() for x in r.reshape(-1).tolist()]
                for k, row in enumerate(rows):
                    for i, c in enumerate(cols):
                        row[c] = text[3 * k + i]
            dst.writelines(b" ".join(row) + end for row, end in zip(rows, ends))
            line_no += n
            on_chunk(n)

    def _not_a_number(self, rows, cols, line_no) -> InputError:
        """The error for the first token of ``rows`` at ``cols`` that is not a number."""
        for k, row in enumerate(rows):
            for c in cols:
                try:
                    float(row[c])
                except ValueError:
                    return InputError(
                        f"{self.path}: line {line_no + k + 1}: {self.names[c]} is {row[c].decode(errors='replace')!r}, "
                        "not a number"
                    )
        return InputError(f"{self.path}: a coordinate that is not a number near line {line_no + 1}")


# -------------------------------------------------------------------------------------------
# .npy
# -------------------------------------------------------------------------------------------


@dataclass
class NpyFile(PointFile):
    """A ``.npy`` array of shape ``(..., 3)``: its shape, stored dtype, layout and data offset."""

    shape: tuple[int, ...] = ()
    dtype: np.dtype = field(default_factory=lambda: np.dtype("f4"))
    fortran: bool = False
    data_start: int = 0

    @classmethod
    def open(cls, path: Path) -> NpyFile:
        fmt = np.lib.format
        with open(path, "rb") as f:
            try:
                version = fmt.read_magic(f)
                if version == (1, 0):
                    shape, fortran, dtype = fmt.read_array_header_1_0(f)
                elif version == (2, 0):
                    shape, fortran, dtype = fmt.read_array_header_2_0(f)
                else:
                    raise InputError(f"{path}: unsupported .npy format version {version[0]}.{version[1]}")
            except (ValueError, SyntaxError) as e:
                if isinstance(e, InputError):
                    raise
                raise InputError(f"{path}: not a valid .npy file: {e}") from None
            data_start = f.tell()
            size = _file_size(f)

        if dtype.kind != "f" or dtype.itemsize not in (2, 4, 8):
            raise InputError(f"{path}: expected a float16, float32 or float64 array, got {dtype}")
        if len(shape) == 0 or shape[-1] != 3:
            raise InputError(f"{path}: expected an array of shape (..., 3), got {tuple(shape)}")
        if fortran and len(shape) > 2:
            raise InputError(
                f"{path}: a Fortran-ordered array of shape {tuple(shape)}; quatbatch reads those only in 2-D"
            )
        need = data_start + math.prod(shape) * dtype.itemsize
        if size < need:
            raise InputError(
                f"{path}: truncated: the header declares shape {tuple(shape)} ({need} bytes with the header) "
                f"but the file has {size} bytes"
            )
        native = _native(dtype)
        return cls(
            path=path,
            count=math.prod(shape[:-1]),
            coord_dtype=native if dtype.itemsize > 2 else np.dtype("f4"),
            rotated=["x, y, z"],
            shape=tuple(shape),
            dtype=dtype,
            fortran=bool(fortran and len(shape) == 2),
            data_start=data_start,
        )

    def stream(self, dst: BinaryIO, transform: Transform, chunk_size: int, on_chunk: OnChunk) -> None:
        # The output is always C-ordered: np.load gives the same array back either way.
        header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": self.shape}
        try:
            np.lib.format.write_array_header_1_0(dst, header)
        except ValueError:  # a header too long for version 1.0
            np.lib.format.write_array_header_2_0(dst, header)
        rows_buf = np.empty((min(chunk_size, self.count), 3), self.dtype)
        col_buf = np.empty(min(chunk_size, self.count), self.dtype) if self.fortran else None
        with open(self.path, "rb") as src:
            src.seek(self.data_start)
            for start in range(0, self.count, chunk_size):
                n = min(chunk_size, self.count - start)
                rows = rows_buf[:n]
                if self.fortran:
                    # column-major (N, 3): three runs of N values, one per coordinate
                    for i in range(3):
                        src.seek(self.data_start + (i * self.count + start) * self.dtype.itemsize)
                        _read_exact(src, col_buf[:n], self.path)
                        rows[:, i] = col_buf[:n]
                else:
                    _read_exact(src, rows, self.path)
                rows[...] = transform(rows.astype(self.coord_dtype, copy=False))
                dst.write(_as_bytes(rows))
                on_chunk(n)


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
        A binary file open for writing.
    """
    mode = _new_file_mode(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".quatbatch-tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fchmod(f.fileno(), mode)  # mkstemp creates 0o600
            os.fsync(f.fileno())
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
