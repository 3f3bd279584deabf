""".npy arrays of shape ``(..., 3)``, float16/32/64, C or Fortran order, rotated chunk by chunk."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from .common import InputError, OnChunk, PointFile, Transform, as_bytes, file_size, native, open_input, read_exact

#: the longest .npy header read: numpy's own default limit (``max_header_size``); a (..., 3) array's
#: header is under 200 bytes
MAX_HEADER_BYTES = 10_000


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
        with open_input(path) as f:
            try:
                version = fmt.read_magic(f)
                if version not in ((1, 0), (2, 0)):
                    raise InputError(f"{path}: unsupported .npy format version {version[0]}.{version[1]}")
                # numpy reads the whole header (up to 4 GB in version 2.0) before it checks its
                # length against max_header_size: check the length field first
                raw = f.read(2 if version == (1, 0) else 4)
                length = int.from_bytes(raw, "little")
                if length > MAX_HEADER_BYTES:
                    raise InputError(
                        f"{path}: not a valid .npy file: a header of {length} bytes, more than the "
                        f"{MAX_HEADER_BYTES} quatbatch reads"
                    )
                f.seek(-len(raw), 1)  # numpy reads the field again (and says if it was cut short)
                read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
                shape, fortran, dtype = read(f, max_header_size=MAX_HEADER_BYTES)
            except (ValueError, SyntaxError) as e:
                if isinstance(e, InputError):
                    raise
                raise InputError(f"{path}: not a valid .npy file: {e}") from None
            data_start = f.tell()
            size = file_size(f)

        if any(n < 0 for n in shape):  # numpy's header reader lets them through
            raise InputError(f"{path}: not a valid .npy file: its shape {tuple(shape)} has a negative dimension")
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
        stored = native(dtype)
        return cls(
            path=path,
            count=math.prod(shape[:-1]),
            coord_dtype=stored if dtype.itemsize > 2 else np.dtype("f8"),
            rotated=["x, y, z"],
            shape=tuple(shape),
            dtype=dtype,
            fortran=bool(fortran and len(shape) == 2),
            data_start=data_start,
        )

    def stream(
        self,
        dst: BinaryIO,
        transform: Transform,
        chunk_size: int,
        on_chunk: OnChunk,
        directions: Transform | None = None,
    ) -> None:
        # (..., 3) positions only: directions has nothing to turn
        # The output is always C-ordered: np.load gives the same array back either way.
        header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": self.shape}
        try:
            np.lib.format.write_array_header_1_0(dst, header)
        except ValueError:  # a header too long for version 1.0
            np.lib.format.write_array_header_2_0(dst, header)
        rows_buf = np.empty((min(chunk_size, self.count), 3), self.dtype)
        col_buf = np.empty(min(chunk_size, self.count), self.dtype) if self.fortran else None
        with open_input(self.path) as src:
            src.seek(self.data_start)
            for start in range(0, self.count, chunk_size):
                n = min(chunk_size, self.count - start)
                rows = rows_buf[:n]
                if col_buf is not None:
                    # column-major (N, 3): three runs of N values, one per coordinate
                    for i in range(3):
                        src.seek(self.data_start + (i * self.count + start) * self.dtype.itemsize)
                        read_exact(src, col_buf[:n], self.path)
                        rows[:, i] = col_buf[:n]
                else:
                    read_exact(src, rows, self.path)
                r = transform(rows.astype(self.coord_dtype, copy=False))
                if r is not rows:
                    rows[...] = r
                dst.write(as_bytes(rows).data)
                on_chunk(n)
