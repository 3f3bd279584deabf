"""PLY files, binary (either byte order) and ASCII, rotated chunk by chunk.

Only the properties that rotate are parsed (``x, y, z`` and, when present, the normal
``nx, ny, nz``); every other byte is copied: the header with its comments and ``obj_info``, every
other element (faces, edges, ...), every other vertex property (colours, ...), in their order.
At most one chunk of points is in memory at a time, whatever the file's size.
"""

from __future__ import annotations

import io
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Literal

import numpy as np
import plyfile

from .. import _compat
from .common import (
    InputError,
    OnChunk,
    PointFile,
    Transform,
    as_bytes,
    copy_exact,
    file_size,
    native,
    open_input,
    read_exact,
)

#: the vertex properties that rotate, as triples; all other properties are copied
ROTATED_TRIPLES = (("x", "y", "z"), ("nx", "ny", "nz"))

#: The most of a file read as its header, and the longest header line. Real headers are a few
#: hundred bytes; plyfile's parser reads one byte at a time (about 0.6 s a megabyte), so an
#: unbounded header (a 20 MB line without a newline) took seconds to refuse.
MAX_HEADER_BYTES = 1 << 16
MAX_HEADER_LINE = 1 << 13


def _read_header(f: BinaryIO, path: Path) -> bytes:
    """The header's bytes, through the newline after ``end_header``, read with bounds.

    A file that ends within the header, or does not start with ``ply`` and a newline, is given
    back as read so far: plyfile's parser then says what is wrong, on which line.

    Raises:
        InputError: a header line longer than ``MAX_HEADER_LINE``, or no ``end_header`` line in
            the first ``MAX_HEADER_BYTES`` bytes.
    """
    head = f.read(MAX_HEADER_BYTES + 1)
    # the first line fixes the newline, as in plyfile: LF, CRLF or CR
    newline = next((nl for nl in (b"\r\n", b"\n", b"\r") if head.startswith(b"ply" + nl)), None)
    if newline is None:
        return head[:MAX_HEADER_BYTES]
    pos, line = 0, 0
    while True:
        line += 1
        end = head.find(newline, pos, pos + MAX_HEADER_LINE + len(newline))
        if end < 0:
            if len(head) - pos > MAX_HEADER_LINE:
                raise InputError(f"{path}: malformed PLY header: line {line} is longer than {MAX_HEADER_LINE} bytes")
            if len(head) > MAX_HEADER_BYTES:
                raise InputError(
                    f"{path}: malformed PLY header: no end_header line in its first {MAX_HEADER_BYTES} bytes"
                )
            return head  # the file ends within the header
        if head[pos:end] == b"end_header":
            return head[: end + len(newline)]
        pos = end + len(newline)


def _lines(header: bytes) -> list[tuple[int, list[str]]]:
    """The header's lines as (line number, words), split at the newline its first line ends with."""
    newline = next((nl for nl in (b"\r\n", b"\n", b"\r") if header.startswith(b"ply" + nl)), b"\n")
    text = header.decode("ascii", errors="replace")
    return [(n, line.split()) for n, line in enumerate(text.split(newline.decode())[:-1], 1)]


def _repeated_name(lines: list[tuple[int, list[str]]]) -> str | None:
    """Where the header names an element twice, or one element's property twice (plyfile refuses
    both with a ValueError that names neither), as ``line N: ...``; None if it does not."""
    elements: set[str] = set()
    element, properties = "", set[str]()
    for n, words in lines:
        if words[:1] == ["element"] and len(words) > 1:
            if words[1] in elements:
                return f"line {n}: a second element named {words[1]!r}"
            element, properties = words[1], set()
            elements.add(element)
        elif words[:1] == ["property"] and len(words) > 2:
            if words[-1] in properties:
                return f"line {n}: element {element!r} has two properties named {words[-1]!r}"
            properties.add(words[-1])
    return None


class _Lines:
    """The lines of a binary stream, each with its ending: LF, CRLF or a lone CR (old Mac files),
    the universal newlines plyfile reads ASCII rows with (``bytes.splitlines``), read a block at a time."""

    def __init__(self, src: BinaryIO, block: int = 1 << 20) -> None:
        self.src, self.block = src, block
        self.lines: list[bytes] = []
        self.next = 0
        self.carry = b""  # a line that may go on in the next block

    def readline(self) -> bytes:
        """The next line with its ending, or ``b""`` at the end of the stream."""
        if self.next == len(self.lines) and not self._fill():
            return b""
        self.next += 1
        return self.lines[self.next - 1]

    def _fill(self) -> bool:
        while True:
            block = self.src.read(self.block)
            data, self.carry = self.carry + block, b""
            if not block:  # the end: what is left is the last line, without an ending
                self.lines, self.next = ([data] if data else []), 0
                return bool(data)
            lines = data.splitlines(keepends=True)
            if not lines[-1].endswith(b"\n"):  # no ending yet, or a CR that a LF may follow
                self.carry = lines.pop()
            if lines:
                self.lines, self.next = lines, 0
                return True

    def rest(self) -> Iterator[bytes]:
        """The bytes not yet returned as lines, to the end of the stream."""
        yield b"".join(self.lines[self.next :]) + self.carry
        self.lines, self.next, self.carry = [], 0, b""
        while block := self.src.read(self.block):
            yield block


@dataclass
class PlyFile(PointFile):
    """A PLY file: its header's bytes, where the vertex data start, and which properties rotate."""

    text: bool = False
    header: bytes = b""
    #: how many lines the header has (LF, CRLF or CR)
    header_lines: int = 0
    #: binary: byte offset of the vertex element; ASCII: number of lines before it after the header
    vertex_start: int = 0
    #: the vertex element's record dtype in the file's byte order (binary files)
    record: np.dtype = field(default_factory=lambda: np.dtype("u1"))
    #: vertex property names in file order, and each rotated triple with its stored dtypes
    names: list[str] = field(default_factory=list)
    triples: list[tuple[tuple[str, str, str], np.dtype]] = field(default_factory=list)

    @classmethod
    def open(cls, path: Path) -> PlyFile:
        with open_input(path) as f:
            return cls._open(f, path)

    @classmethod
    def _open(cls, f: BinaryIO, path: Path) -> PlyFile:
        header = _read_header(f, path)
        stream = io.BytesIO(header)
        try:
            # plyfile's header parser on its own, without PlyData.read: read() would parse every
            # element (a Python loop per face for list properties) only for us to copy the bytes.
            ply = _compat.parse_ply_header(stream)
        except plyfile.PlyHeaderParseError as e:
            raise InputError(f"{path}: malformed PLY header: {e}") from None
        except UnicodeDecodeError:
            raise InputError(f"{path}: malformed PLY header: it is not ASCII text") from None
        except ValueError as e:  # plyfile's bare "two properties with same name" and the like
            raise InputError(f"{path}: malformed PLY header: {_repeated_name(_lines(header)) or e}") from None
        header = header[: stream.tell()]
        header_len = len(header)
        size = file_size(f)
        lines = _lines(header)
        repeated = _repeated_name(lines)  # in case a plyfile release lets them through
        if repeated:
            raise InputError(f"{path}: malformed PLY header: {repeated}")

        elements = list(ply.elements)
        for i, element in enumerate(elements):
            if element.count < 0:  # plyfile reads "element vertex -5" as it stands
                line = [n for n, words in lines if words[:1] == ["element"]][i]
                raise InputError(
                    f"{path}: malformed PLY header: line {line}: element {element.name!r} "
                    f"has a negative count ({element.count})"
                )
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
            triples.append((triple, native(np.result_type(*dtypes))))

        common = dict(
            path=path,
            count=vertex.count,
            coord_dtype=triples[0][1],
            rotated=[", ".join(t) for t, _ in triples],
            text=ply.text,
            header=header,
            header_lines=len(lines),
            names=prop_names,
            triples=triples,
        )
        if ply.text:
            # ASCII rows are one line each, so what precedes the vertices is a count of lines.
            return cls(vertex_start=sum(e.count for e in elements[:index]), **common)

        for before in elements[:index]:
            if any(isinstance(p, plyfile.PlyListProperty) for p in before.properties):
                # Its length is known only by reading every row: a layout no common tool writes.
                raise InputError(
                    f"{path}: element {before.name!r}, which has list properties, comes before 'vertex'; "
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
        _check_binary_size(f, path, elements, ply.byte_order, header_len, size)
        return cls(vertex_start=start, record=record, **common)

    def stream(
        self,
        dst: BinaryIO,
        transform: Transform,
        chunk_size: int,
        on_chunk: OnChunk,
        directions: Transform | None = None,
    ) -> None:
        # x, y, z move with transform; the normals nx, ny, nz turn with directions
        turns = [transform if names[0] == "x" else directions or transform for names, _ in self.triples]
        with open_input(self.path) as src:
            if self.text:
                self._stream_ascii(src, dst, turns, chunk_size, on_chunk)
            else:
                self._stream_binary(src, dst, turns, chunk_size, on_chunk)
                # whatever follows the vertex element (faces, ...) is copied as it is
                shutil.copyfileobj(src, dst, 1 << 20)

    def _stream_binary(self, src, dst, turns, chunk_size, on_chunk) -> None:
        copy_exact(src, dst, self.vertex_start, self.path)  # header and any elements before
        # Plain reads into one reused buffer rather than a memory map: pages of a mapped file count
        # in the process's resident set once touched, so mapping a large file grows RSS to its size.
        buf = np.empty(min(chunk_size, self.count), self.record)
        # The common point cloud, records of exactly native x, y, z of one type: the buffer is
        # already an (n, 3) array, so skip the copies out of and back into the records.
        (names0, dtype0), *_ = self.triples
        plain = self.record == np.dtype([(n, dtype0) for n in names0])
        for start in range(0, self.count, chunk_size):
            rows = buf[: min(chunk_size, self.count - start)]
            read_exact(src, rows, self.path)
            if plain:
                v = rows.view(dtype0).reshape(-1, 3)
                r = turns[0](v)  # in the read buffer itself, or copied there
                if r is not v:
                    v[...] = r
                dst.write(as_bytes(rows))
                on_chunk(len(rows))
                continue
            for (names, dtype), turn in zip(self.triples, turns):
                v = np.empty((len(rows), 3), dtype)
                for i, n in enumerate(names):
                    v[:, i] = rows[n]
                r = turn(v)
                for i, n in enumerate(names):
                    rows[n] = r[:, i]  # cast to the stored type and byte order; others untouched
            dst.write(as_bytes(rows))
            on_chunk(len(rows))

    def _stream_ascii(self, src, dst, turns, chunk_size, on_chunk) -> None:
        # Streamed line by line: an ASCII PLY row is one line, so chunks of lines are chunks of
        # vertices. Only the rotated tokens are re-formatted; the others are copied as they were
        # written (tokens are re-joined with single spaces).
        dst.write(src.read(len(self.header)))
        reader = _Lines(src)
        line_no = self.header_lines
        for _ in range(self.vertex_start):
            line = reader.readline()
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
                line = reader.readline()
                body = line.rstrip(b"\r\n")
                tokens = body.split()
                if len(tokens) != width:
                    where = f"line {line_no + k + 1}"
                    if not line:
                        raise InputError(f"{self.path}: unexpected end of file at {where} (vertex {start + k})")
                    raise InputError(f"{self.path}: {where}: expected {width} vertex values, got {len(tokens)}")
                rows.append(tokens)
                ends.append(line[len(body) :])
            for cols, (_, dtype), turn in zip(columns, self.triples, turns):
                try:
                    v = np.array([[row[c] for c in cols] for row in rows], dtype=np.float64).astype(dtype)
                except ValueError:
                    raise self._not_a_number(rows, cols, line_no) from None
                r = np.asarray(turn(v)).astype(dtype)
                # enough digits to read back as the same value of the stored type (repr: the fewest)
                fmt = "{:.9g}" if dtype.itemsize == 4 else "{!r}"
                text = [fmt.format(x).encode() for x in r.reshape(-1).tolist()]
                for k, row in enumerate(rows):
                    for i, c in enumerate(cols):
                        row[c] = text[3 * k + i]
            dst.writelines(b" ".join(row) + end for row, end in zip(rows, ends))
            line_no += n
            on_chunk(n)
        # whatever follows the vertex element (faces, ...) is copied as it is
        dst.writelines(reader.rest())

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
# Binary layout: every element's bytes, to the end of the file exactly
# -------------------------------------------------------------------------------------------

#: bytes read at a time while walking the rows of an element with list properties
_WALK_BLOCK = 1 << 22


def _declared(elements) -> str:
    """``100 vertices, 5 'edge' rows``: what a header declares, for messages."""
    return ", ".join(f"{e.count} vertices" if e.name == "vertex" else f"{e.count} {e.name!r} rows" for e in elements)


def _check_binary_size(f: BinaryIO, path: Path, elements, byte_order: str, header_len: int, size: int) -> None:
    """Refuse a binary PLY whose size is not exactly its header plus the bytes of every element.

    A count in the header that does not match the data would otherwise be read as it says: with
    more vertices declared than written, the faces that follow would be "rotated" as points. A
    fixed-size element takes ``count * record size`` bytes; an element with list properties
    takes what its rows' lengths say, so those rows are walked (:func:`_list_element_end`).
    """
    if not any(isinstance(p, plyfile.PlyListProperty) for e in elements for p in e.properties):
        need = header_len + sum(e.count * e.dtype(byte_order).itemsize for e in elements)
        if size < need:
            raise InputError(
                f"{path}: truncated: the header declares {_declared(elements)} ({need} bytes with the header) "
                f"but the file has {size} bytes"
            )
        if size > need:
            raise InputError(
                f"{path}: the header declares {_declared(elements)} ({need} bytes with the header) "
                f"but the file has {size} bytes, {size - need} more than its elements hold"
            )
        return
    end = header_len
    for i, e in enumerate(elements):
        if any(isinstance(p, plyfile.PlyListProperty) for p in e.properties):
            end = _list_element_end(f, path, e, byte_order, end, size)
            continue
        end += e.count * e.dtype(byte_order).itemsize
        if end > size:
            raise InputError(
                f"{path}: truncated: the header declares {_declared(elements[: i + 1])} ({end} bytes with the header "
                f"and the elements before) but the file has {size} bytes"
            )
    if end != size:
        raise InputError(
            f"{path}: the header's elements end at byte {end} but the file has {size} bytes, "
            f"{size - end} more than they hold"
        )


def _list_element_end(f: BinaryIO, path: Path, element, byte_order: str, start: int, size: int) -> int:
    """Where a binary element with list properties that begins at byte ``start`` ends.

    A row's size depends on its list lengths, so the rows are walked in order, each row's lengths
    read from the file, a block at a time. After a row, the rows that follow with the same lengths
    (a run of triangles, say) are checked at once with numpy and skipped, so a mesh of triangles
    costs one numpy comparison per block; where runs are short (mixed polygons), the next rows are
    walked one by one before numpy is tried again.

    Raises:
        InputError: a row that ends past the end of the file, or a negative list length.
    """
    order: Literal["little", "big"] = (
        "little" if byte_order == "<" or (byte_order == "=" and np.little_endian) else "big"
    )
    # each list property: (fixed bytes before it in the row, length size, signed length, item size, name)
    lists: list[tuple[int, int, bool, int, str]] = []
    fixed = 0
    for prop in element.properties:
        if isinstance(prop, plyfile.PlyListProperty):
            length = np.dtype(prop.len_dtype)
            lists.append((fixed, length.itemsize, length.kind == "i", np.dtype(prop.val_dtype).itemsize, prop.name))
            fixed = 0
        else:
            fixed += np.dtype(prop.val_dtype).itemsize
    tail = fixed  # fixed bytes after the last list

    def row_end(buf: bytes, q: int, stop: int, row: int) -> int:
        """The end of the row at ``q`` in ``buf``, or -1 where the row does not end by ``stop``."""
        for before, length_size, signed, item_size, name in lists:
            q += before
            if q + length_size > stop:
                return -1
            n = buf[q] if length_size == 1 else int.from_bytes(buf[q : q + length_size], order)
            if signed and n >= 1 << (8 * length_size - 1):
                n -= 1 << (8 * length_size)
                raise InputError(
                    f"{path}: element {element.name!r} row {row + 1}: list {name!r} has a negative length ({n})"
                )
            q += length_size + n * item_size
        q += tail
        return q if q <= stop else -1

    def run_length(buf: bytes, q: int, stride: int, m: int) -> int:
        """How many of the ``m`` rows from ``q`` (``stride`` bytes apart) have the lengths of the row before."""
        rows = np.frombuffer(buf, np.uint8, m * stride, q).reshape(m, stride)
        same = np.ones(m, dtype=bool)
        offset = 0
        for before, length_size, _, item_size, _ in lists:
            offset += before
            raw = np.frombuffer(buf, np.uint8, length_size, q - stride + offset)
            same &= (rows[:, offset : offset + length_size] == raw).all(axis=1)
            n = int.from_bytes(raw.tobytes(), order)
            offset += length_size + n * item_size
        return m if same.all() else int(same.argmin())

    def past_the_end(row: int) -> InputError:
        return InputError(
            f"{path}: truncated: the file ({size} bytes) ends in row {row + 1} of the {element.count} the header "
            f"declares for element {element.name!r}"
        )

    def long_row_end(q: int, row: int) -> int:
        """The end of the row at byte ``q`` of the file, longer than a block: its lengths read one by one."""
        for before, length_size, signed, item_size, name in lists:
            q += before
            if q + length_size > size:
                raise past_the_end(row)
            f.seek(q)
            n = int.from_bytes(f.read(length_size), order, signed=signed)
            if n < 0:
                raise InputError(
                    f"{path}: element {element.name!r} row {row + 1}: list {name!r} has a negative length ({n})"
                )
            q += length_size + n * item_size
        if q + tail > size:
            raise past_the_end(row)
        return q + tail

    end, row, one_by_one = start, 0, 0
    while row < element.count:
        f.seek(end)
        buf = f.read(min(_WALK_BLOCK, size - end))
        q, stop = 0, len(buf)
        while row < element.count:
            r = row_end(buf, q, stop, row)
            if r < 0:
                break
            stride, q, row = r - q, r, row + 1
            if one_by_one:
                one_by_one -= 1
                continue
            m = min(element.count - row, (stop - q) // stride)
            if m:
                run = run_length(buf, q, stride, m)
                q, row = q + run * stride, row + run
                one_by_one = 256 if run < 16 else 0
        if q == 0:  # not one whole row in the block: a row longer than the block, or past the end
            if stop == size - end:
                raise past_the_end(row)
            end, row = long_row_end(end, row), row + 1
        else:
            end += q
    return end
