"""Every private attribute of a dependency that quatbatch uses, each behind a feature check.

A release of a dependency that renames or changes one of these fails here, in one function with a
clear message naming the installed version (and in ``tests/test_compat.py``), rather than deep in
a user's call. One section per library; add new internals to the section of their library.
"""

from __future__ import annotations

import importlib.metadata
from typing import BinaryIO

# -------------------------------------------------------------------------------------------
# plyfile
# -------------------------------------------------------------------------------------------


def _plyfile_version() -> str:
    try:
        return importlib.metadata.version("plyfile")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - installed without metadata
        return "(unknown version)"


def parse_ply_header(stream: BinaryIO):
    """Parse a PLY header from ``stream`` with plyfile's own parser, without reading any data.

    Uses ``plyfile.PlyData._parse_header`` (private, the same from plyfile 1.0 to 1.1): the public
    ``PlyData.read`` would also parse every element (a Python loop per face for list properties)
    only for quatbatch to copy those bytes. ``stream`` is left just after ``end_header``.

    Args:
        stream: a binary stream at the start of the file.

    Returns:
        A ``plyfile.PlyData`` whose elements carry names, counts and properties but no data.

    Raises:
        plyfile.PlyHeaderParseError: the header is malformed (plyfile's own message).
        RuntimeError: this plyfile has no such parser, or it returned something else: an
            incompatible plyfile release, named in the message.
    """
    import plyfile

    parse = getattr(getattr(plyfile, "PlyData", None), "_parse_header", None)
    if not callable(parse):
        raise RuntimeError(
            f"plyfile {_plyfile_version()} has no PlyData._parse_header, the header parser quatbatch "
            "reads PLY files with (plyfile 1.0 to 1.1 have it); install plyfile>=1.0,<2"
        )
    ply = parse(stream)
    if not isinstance(ply, plyfile.PlyData) or not all(
        hasattr(e, "count") and hasattr(e, "properties") for e in getattr(ply, "elements", None) or ()
    ):
        raise RuntimeError(
            f"plyfile {_plyfile_version()}: PlyData._parse_header returned {type(ply).__name__}, not the "
            "PlyData of elements quatbatch expects (plyfile 1.0 to 1.1); install plyfile>=1.0,<2"
        )
    return ply
