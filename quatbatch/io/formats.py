"""Which format reads a file: one entry per suffix. A new format is a module and a line here."""

from __future__ import annotations

from pathlib import Path

from .common import InputError, PointFile
from .las import LasFile
from .npy import NpyFile
from .ply import PlyFile

#: the point-file formats by suffix (lower case); LAS and LAZ are one format (the header says
#: whether the points are compressed), and the output keeps the input's compression
FORMATS: dict[str, type[PointFile]] = {".ply": PlyFile, ".npy": NpyFile, ".las": LasFile, ".laz": LasFile}
SUFFIXES = tuple(FORMATS)


def open_points(path: Path) -> PointFile:
    """Read the header of a point file and check that quatbatch can rotate it.

    Args:
        path: a ``.ply`` (binary little- or big-endian, or ASCII), ``.npy``, ``.las`` or ``.laz`` file.

    Returns:
        A :class:`PointFile` describing it; nothing but the header has been read.

    Raises:
        InputError: an unsupported suffix, a malformed header, no ``x, y, z``, non-float
            coordinates, a wrong shape, a file shorter than its header says, or a LAS file of a
            kind quatbatch does not rewrite (COPC, internal waveforms).
        OSError: the file cannot be opened or read.
    """
    kind = FORMATS.get(path.suffix.lower())
    if kind is None:
        raise InputError(
            f"{path}: unsupported file type {path.suffix or '(no suffix)'!r}; expected one of {', '.join(SUFFIXES)}"
        )
    return kind.open(path)
