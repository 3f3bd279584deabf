"""LAS and LAZ point clouds (ASPRS LAS 1.0-1.4), rotated chunk by chunk in world coordinates.

Read with laspy's chunk iterator and written with its chunked writer (LAZ through lazrs). A LAS
point stores ``X, Y, Z`` as int32 on a grid: the world coordinate is ``X * scale + offset``. Each
chunk's ``X, Y, Z`` become float64 world coordinates, are transformed, and go back to the grid
(rounded to the nearest grid point); every other field of every point record is copied bit for
bit, and so are the VLRs and EVLRs. In the waveform point formats (4, 5, 9, 10) the return's
direction ``x_t, y_t, z_t`` rotates too.

The header is kept, with these exceptions: its bounds are the written points' (laspy's writer
grows them chunk by chunk, and recounts the points by return), and its scales and offsets are
re-chosen only where the rotated points would not fit the int32 grid (:func:`output_grid`).

laspy is imported on the first LAS file, so a run on PLY or ``.npy`` files never loads it.
"""

from __future__ import annotations

import copy
import io
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from .common import InputError, OnChunk, PointFile, Transform, file_size, open_input

#: the direction of a waveform return (point formats 4, 5, 9, 10): rotated, never translated
WAVE_DIRECTION = ("x_t", "y_t", "z_t")
#: int32, the type of X, Y, Z in every point format
GRID_MIN, GRID_MAX = -(2**31), 2**31 - 1
#: grid steps kept free at either end of int32 when deciding whether the rotated points fit
#: (the header's bounds are doubles rounded from the grid, and the rotation rounds once more)
GRID_MARGIN = 1024
#: the bytes of the public header block copied back from the input after laspy has written its
#: own: signature, file source ID, global encoding, GUID, version, system identifier,
#: generating software, creation date, header size (laspy writes today's date where the input's
#: is zero, and re-encodes the two strings); and, from LAS 1.4 on, the legacy point counts, which
#: laspy writes as zeros
KEPT_HEADER_BYTES = (slice(0, 96),)
KEPT_HEADER_BYTES_14 = (slice(0, 96), slice(107, 131))
#: the VLR that a LAZ file's compressor writes for itself: the output's own, never the input's
LASZIP_VLR = (b"laszip encoded", 22204)
#: the size of a VLR's header, before its data
VLR_HEADER = 54


def _laspy():
    try:
        import laspy
    except ImportError:  # pragma: no cover - laspy is a dependency
        raise InputError('reading LAS and LAZ files needs laspy: pip install "laspy[lazrs]"') from None
    return laspy


def _can_decompress(laspy) -> bool:
    return any(b.is_available() for b in laspy.LazBackend.detect_available())


@dataclass
class LasFile(PointFile):
    """A LAS or LAZ file whose header (and VLRs, EVLRs) laspy has read."""

    #: laspy's ``LasHeader`` of the input, EVLRs included
    header: Any = None
    #: the input's header and VLRs as they are on disk (what quatbatch keeps comes from them)
    raw_header: bytes = b""
    compressed: bool = False
    #: the point format's dimension names, for messages and the waveform direction
    dimensions: list[str] = field(default_factory=list)

    @classmethod
    def open(cls, path: Path) -> LasFile:
        laspy = _laspy()
        with open_input(path) as f:
            if f.read(4) != b"LASF":
                raise InputError(f"{path}: not a LAS file: it does not start with 'LASF'")
            f.seek(0)
            try:
                reader = laspy.open(f, closefd=False)  # reads the header, VLRs and EVLRs only
            except laspy.errors.FileVersionNotSupported as e:
                raise InputError(f"{path}: LAS version {e} is not supported (laspy reads 1.1 to 1.4)") from None
            except (laspy.LaspyException, ValueError, OSError, EOFError, struct.error) as e:
                raise InputError(f"{path}: malformed LAS header: {e}") from None
            header = reader.header
            size = file_size(f)
            f.seek(0)
            raw = f.read(header.offset_to_point_data)
        fmt = header.point_format
        count = int(header.point_count)
        if header.are_points_compressed and not _can_decompress(laspy):
            raise InputError(f'{path}: a LAZ file; reading it needs lazrs: pip install "laspy[lazrs]"')
        if not header.are_points_compressed:
            need = header.offset_to_point_data + count * fmt.size
            if size < need:
                raise InputError(
                    f"{path}: truncated: the header declares {count} points of {fmt.size} bytes "
                    f"({need} bytes with the header) but the file has {size} bytes"
                )
        if any(v.user_id == "copc" for v in header.vlrs):
            raise InputError(
                f"{path}: a COPC file (its points ordered in an octree that the rotation would break); "
                "quatbatch rotates plain LAS and LAZ files"
            )
        if header.global_encoding.waveform_data_packets_internal:
            raise InputError(
                f"{path}: its waveform data packets are stored inside the file; quatbatch rotates LAS files "
                "whose waveforms are external (or absent)"
            )
        scales, offsets = np.asarray(header.scales, np.float64), np.asarray(header.offsets, np.float64)
        if not (np.isfinite(scales).all() and (scales > 0).all() and np.isfinite(offsets).all()):
            raise InputError(f"{path}: malformed LAS header: scales {list(scales)} and offsets {list(offsets)}")
        mins, maxs = np.asarray(header.mins, np.float64), np.asarray(header.maxs, np.float64)
        if count and not (np.isfinite(mins).all() and np.isfinite(maxs).all() and (mins <= maxs).all()):
            raise InputError(
                f"{path}: its header's bounds (min {_xyz(mins)}, max {_xyz(maxs)}) are not valid; quatbatch "
                "needs them to choose the output's offsets"
            )
        names = list(fmt.dimension_names)
        rotated = ["x, y, z"] + ([", ".join(WAVE_DIRECTION)] if all(n in names for n in WAVE_DIRECTION) else [])
        return cls(
            path=path,
            count=count,
            coord_dtype=np.dtype(np.float64),
            rotated=rotated,
            header=header,
            raw_header=raw,
            compressed=bool(header.are_points_compressed),
            dimensions=names,
        )

    @property
    def version(self) -> tuple[int, int]:
        return self.header.version.major, self.header.version.minor

    def stream(
        self,
        dst: BinaryIO,
        transform: Transform,
        chunk_size: int,
        on_chunk: OnChunk,
        directions: Transform | None = None,
    ) -> None:
        laspy = _laspy()
        directions = directions or transform
        header = self.header
        scales = np.asarray(header.scales, np.float64)
        offsets = np.asarray(header.offsets, np.float64)
        new_scales, new_offsets = output_grid(
            np.asarray(header.mins, np.float64), np.asarray(header.maxs, np.float64), scales, offsets, transform
        )
        out_header = copy.deepcopy(header)
        out_header.scales, out_header.offsets = new_scales, new_offsets
        wave = len(self.rotated) > 1
        written = 0
        with open_input(self.path) as src:
            try:
                reader = laspy.open(src, closefd=False)
            except (laspy.LaspyException, ValueError, OSError, EOFError) as e:
                raise InputError(f"{self.path}: malformed LAS header: {e}") from None
            evlrs = reader.header.evlrs
            with laspy.open(dst, mode="w", header=out_header, do_compress=self.compressed, closefd=False) as writer:
                chunks = reader.chunk_iterator(chunk_size)
                while True:
                    try:
                        points = next(chunks, None)
                    except Exception as e:  # laspy's, lazrs's (LazrsError is a RuntimeError), numpy's
                        raise InputError(
                            f"{self.path}: its point data is unreadable from point {written + 1} on "
                            f"({type(e).__name__}: {e})"
                        ) from None
                    if points is None:
                        break
                    n = len(points)
                    if n == 0:
                        break
                    a = points.array
                    xyz = np.empty((n, 3), np.float64)
                    for i, name in enumerate("XYZ"):
                        np.multiply(a[name], scales[i], out=xyz[:, i])
                        xyz[:, i] += offsets[i]
                    moved = transform(xyz)
                    for i, name in enumerate("XYZ"):
                        a[name] = self._to_grid(moved[:, i], new_scales[i], new_offsets[i], "XYZ"[i], written)
                    if wave:
                        d = np.stack([a[n] for n in WAVE_DIRECTION], axis=-1).astype(np.float64)
                        r = directions(d)
                        for i, name in enumerate(WAVE_DIRECTION):
                            a[name] = r[:, i]
                    # the record is on the output's grid now: laspy must not rescale it
                    points.scales, points.offsets = new_scales, new_offsets
                    writer.write_points(points)
                    written += n
                    on_chunk(n)
                if written != self.count:
                    raise InputError(
                        f"{self.path}: unexpected end of file: {written} of the {self.count} points its header declares"
                    )
                if evlrs:
                    writer.write_evlrs(evlrs)
        self._put_back(dst)

    def _put_back(self, dst: BinaryIO) -> None:
        """Where laspy's writer re-derived what quatbatch keeps, put the input's bytes back.

        The header's fields listed in ``KEPT_HEADER_BYTES`` (``_14``); and every VLR, header and
        data, but LAZ's own: laspy's writer updates an extra-bytes VLR's minimum and maximum
        from the chunks it writes (wrongly so: it keeps the last chunk's), and the extra bytes
        are copied unchanged, so their statistics are the input's.
        """
        end = dst.tell()
        dst.flush()
        dst.seek(0)
        head = dst.read(375)
        kept = KEPT_HEADER_BYTES_14 if self.version >= (1, 4) else KEPT_HEADER_BYTES
        for part in kept:
            dst.seek(part.start)
            dst.write(self.raw_header[part])
        ours = _vlr_spans(dst, head)
        theirs = _vlr_spans(io.BytesIO(self.raw_header), self.raw_header)
        for key, start, data in ours:
            if key == LASZIP_VLR:
                continue
            match = next((t for t in theirs if t[0] == key and len(t[2]) == len(data)), None)
            if match is None:  # cannot happen: the writer writes the input's VLRs, in order
                continue
            theirs.remove(match)
            if match[2] != data:
                dst.seek(start)
                dst.write(match[2])
        dst.seek(end)

    def _to_grid(self, values: np.ndarray, scale: float, offset: float, axis: str, first: int) -> np.ndarray:
        """World coordinates to the int32 grid ``round((v - offset) / scale)``, or an InputError."""
        grid = np.rint((values - offset) / scale)
        bad = ~((grid >= GRID_MIN) & (grid <= GRID_MAX))
        if bad.any():
            i = int(bad.argmax())
            raise InputError(
                f"{self.path}: point {first + i + 1} lies outside the bounds in its header (min "
                f"{_xyz(self.header.mins)}, max {_xyz(self.header.maxs)}): rotated, its {axis.lower()} = "
                f"{values[i]!r} does not fit the output's int32 grid (scale {scale!r}, offset {offset!r})"
            )
        return grid.astype(np.int32)


def _vlr_spans(f: BinaryIO, head: bytes) -> list[tuple[tuple[bytes, int], int, bytes]]:
    """The VLRs of a LAS file: ``((user ID, record ID), offset, bytes)`` for each, read from ``f``
    as the header ``head`` (its first bytes) lays them out."""
    header_size = int.from_bytes(head[94:96], "little")
    count = int.from_bytes(head[100:104], "little")
    out = []
    pos = header_size
    for _ in range(count):
        f.seek(pos)
        top = f.read(VLR_HEADER)
        if len(top) < VLR_HEADER:
            break
        length = int.from_bytes(top[20:22], "little")
        data = top + f.read(length)
        out.append(((top[2:18].rstrip(b"\0"), int.from_bytes(top[18:20], "little")), pos, data))
        pos += VLR_HEADER + length
    return out


def _xyz(v) -> str:
    return "(" + ", ".join(f"{float(x):.17g}" for x in v) + ")"


def output_grid(
    mins: np.ndarray,
    maxs: np.ndarray,
    scales: np.ndarray,
    offsets: np.ndarray,
    transform: Callable[[np.ndarray], np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """The scales and offsets of the output: the input's, unless the rotated points need others.

    The rotated points lie in the bounding box of the 8 rotated corners of the header's bounds.
    Per axis, where that box fits the int32 grid of the input's scale and offset (with
    ``GRID_MARGIN`` steps to spare at either end), both are kept. Where it does not, the offset
    moves to the grid point nearest the box's centre (``offset + k * scale``, k an integer), so
    that the grid's points, and so every value the input could hold, stay the same; only where
    the box is wider than the whole int32 range (it is at most sqrt(3) times the bounds'
    diagonal) does the scale grow, to the first of 2, 5, 10, 20, 50, ... times its value that
    fits, the offset again on the grid.

    Returns:
        ``(scales, offsets)``, float64 arrays of 3.
    """
    scales, offsets = np.array(scales, np.float64), np.array(offsets, np.float64)
    if not (mins <= maxs).all():  # no points (laspy writes zeros then, or the extremes)
        return scales, offsets
    corners = np.array([[x, y, z] for x in (mins[0], maxs[0]) for y in (mins[1], maxs[1]) for z in (mins[2], maxs[2])])
    moved = np.asarray(transform(corners), np.float64)
    lo, hi = moved.min(axis=0), moved.max(axis=0)
    for i in range(3):
        s, o = scales[i], offsets[i]
        if _fits(lo[i], hi[i], s, o):
            continue
        step = 1
        while (hi[i] - lo[i]) / (s * step) > (GRID_MAX - GRID_MIN) - 4 * GRID_MARGIN:
            step = _next_step(step)
        centre = (lo[i] + hi[i]) / 2
        k = round((centre - o) / (s * step)) * step
        scales[i] = s * step
        offsets[i] = o + k * s
        if not _fits(lo[i], hi[i], scales[i], offsets[i]):  # cannot happen but for rounding
            raise InputError(f"no int32 grid holds the rotated coordinates {lo[i]!r} to {hi[i]!r}")
    return scales, offsets


def _fits(lo: float, hi: float, scale: float, offset: float) -> bool:
    return (lo - offset) / scale >= GRID_MIN + GRID_MARGIN and (hi - offset) / scale <= GRID_MAX - GRID_MARGIN


def _next_step(step: int) -> int:
    """1, 2, 5, 10, 20, 50, ...: the factors a scale grows by, so that 0.001 becomes 0.002, 0.005, 0.01."""
    digits = int(math.log10(step))
    lead = step // 10**digits
    return {1: 2, 2: 5, 5: 10}[lead] * 10**digits
