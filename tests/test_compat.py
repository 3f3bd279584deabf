"""``quatbatch._compat``: the private attributes of dependencies, each checked where it is used.

A dependency release that changes one of them fails here first, with its version in the message.
"""

from __future__ import annotations

import importlib.metadata
import io

import plyfile
import pytest

from quatbatch import _compat

PLYFILE_VERSION = importlib.metadata.version("plyfile")

HEADER = b"ply\nformat binary_little_endian 1.0\ncomment c\nelement vertex 7\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"


def test_plyfile_header_parser_reads_a_header_and_no_more():
    """The internal as quatbatch uses it: counts, properties, and the stream left after the header."""
    stream = io.BytesIO(HEADER + b"\x00" * 100)
    ply = _compat.parse_ply_header(stream)  # a RuntimeError here names the plyfile release
    assert stream.tell() == len(HEADER)
    assert not ply.text and ply.byte_order == "<"
    assert [(e.name, e.count) for e in ply.elements] == [("vertex", 7), ("face", 2)]
    assert [p.name for p in ply["vertex"].properties] == ["x", "y", "z"]
    assert isinstance(ply["face"].properties[0], plyfile.PlyListProperty)
    assert ply.comments == ["c"]


def test_plyfile_header_parser_raises_plyfiles_own_error():
    with pytest.raises(plyfile.PlyHeaderParseError, match="expected 'ply'"):
        _compat.parse_ply_header(io.BytesIO(b"OFF\n"))


def test_plyfile_without_the_internal_fails_clearly_naming_its_version(monkeypatch):
    monkeypatch.delattr(plyfile.PlyData, "_parse_header")
    with pytest.raises(
        RuntimeError, match=rf"^plyfile {PLYFILE_VERSION} has no PlyData\._parse_header, .*plyfile>=1\.0,<2$"
    ):
        _compat.parse_ply_header(io.BytesIO(HEADER))


def test_plyfile_internal_returning_something_else_fails_clearly(monkeypatch):
    monkeypatch.setattr(plyfile.PlyData, "_parse_header", staticmethod(lambda stream: ("vertex", 7)))
    with pytest.raises(RuntimeError, match=rf"^plyfile {PLYFILE_VERSION}: PlyData\._parse_header returned tuple, "):
        _compat.parse_ply_header(io.BytesIO(HEADER))
