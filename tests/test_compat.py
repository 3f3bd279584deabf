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


# ---------------------------------------------------------------------------------------------
# Every internal, Warp's and torch's included
# ---------------------------------------------------------------------------------------------


def _version(library: str) -> str:
    name = {"warp": "warp-lang"}.get(library, library)
    return importlib.metadata.version(name)


@pytest.mark.parametrize("item", _compat.INTERNALS, ids=lambda item: f"{item.library}:{item.name}")
def test_each_internal_is_where_quatbatch_expects_it(item):
    assert item.check(), (
        f"{item.library} {_version(item.library)}: {item.name} is gone or changed ({item.purpose}); "
        "quatbatch falls back to the public path, slower: update quatbatch/_compat.py"
    )


def test_the_public_launch_path_gives_the_same_results(monkeypatch):
    """With Warp's launch internals missing, every call takes wp.launch: same numbers."""
    import torch

    import quatbatch as qb
    from quatbatch import _runtime

    q, v = qb.random(1000, dtype=torch.float64), torch.randn(1000, 3, dtype=torch.float64)
    fast = qb.rotate(q[:1], v), qb.multiply(q, q), qb.to_axis_angle(q)
    saved = dict(_runtime._recorded.cache)
    _runtime._recorded.cache.clear()
    monkeypatch.setattr(_compat, "_has_ctype", lambda: False)
    try:
        slow = qb.rotate(q[:1], v), qb.multiply(q, q), qb.to_axis_angle(q)
        assert all(launch.cmd is None for launch in _runtime._recorded.cache.values())
    finally:
        _runtime._recorded.cache.clear()
        _runtime._recorded.cache.update(saved)
    torch.testing.assert_close(slow[0], fast[0], rtol=0, atol=0)
    torch.testing.assert_close(slow[1], fast[1], rtol=0, atol=0)
    torch.testing.assert_close(slow[2], fast[2], rtol=0, atol=0)


def test_importing_and_calling_quatbatch_leaves_warps_settings_alone():
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(
        """
        import warp as wp
        wp.config.log_level = wp.LOG_INFO
        wp.config.verbose = True
        import quatbatch as qb
        import quatbatch.numpy as qbn
        import numpy as np
        qbn.rotate(np.array([1.0, 0, 0, 0]), np.ones(3))
        print(wp.config.log_level == wp.LOG_INFO, wp.config.verbose)
        """
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.split()[-2:] == ["True", "True"], result.stdout + result.stderr


def test_kernels_append_their_flags_to_the_users_cpu_flags(monkeypatch):
    # the interleave-group flag (every kernel) and 512-bit vectors (wide kernels) are asked for per
    # kernel module, on top of whatever the user set globally (never by changing wp.config), on
    # x86-64 only; the byte-moving conjugate opts out of the wide vectors
    import warp as wp

    from quatbatch._algebra import CONJUGATE
    from quatbatch._conversion import TO_MATRIX
    from quatbatch._rotation import ROTATE
    from quatbatch.kernels import engine

    both, interleave = f"{engine.INTERLEAVE_FLAG} {engine.WIDE_FLAG}", engine.INTERLEAVE_FLAG
    monkeypatch.setattr(engine.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(wp.config, "cpu_compiler_flags", "-march=native -mllvm=-some-option=1")
    assert engine.cpu_flags(True) == f"-march=native -mllvm=-some-option=1 {both}"
    assert engine.cpu_flags(False) == f"-march=native -mllvm=-some-option=1 {interleave}"
    monkeypatch.setattr(wp.config, "cpu_compiler_flags", None)  # Warp's default
    assert engine.cpu_flags(True) == f"-march=native {both}"
    monkeypatch.setattr(wp.config, "cpu_compiler_flags", "")  # a generic target stays generic
    assert engine.cpu_flags(True) == both and engine.cpu_flags(False) == interleave
    monkeypatch.setattr(engine.platform, "machine", lambda: "aarch64")
    assert engine.cpu_flags(True) is None and engine.cpu_flags(False) is None
    assert ROTATE["rodrigues", False, False].wide and TO_MATRIX.wide and not CONJUGATE.wide
    assert ROTATE["rodrigues", False, False].backward_op.wide and not CONJUGATE.backward_op.wide


def test_a_kernels_module_carries_the_flags():
    import platform

    import warp as wp

    from quatbatch._algebra import CONJUGATE
    from quatbatch._rotation import ROTATE
    from quatbatch.kernels.engine import CONTIGUOUS, INTERLEAVE_FLAG, WIDE_FLAG, elementwise_kernel

    wide = elementwise_kernel(ROTATE["rodrigues", False, False].spec((CONTIGUOUS, CONTIGUOUS), wp.float32))
    narrow = elementwise_kernel(CONJUGATE.spec((CONTIGUOUS,), wp.float32))
    flags, narrow_flags = wide.module.options["cpu_compiler_flags"], narrow.module.options["cpu_compiler_flags"]
    if platform.machine().lower() in ("x86_64", "amd64"):
        base = "-march=native" if wp.config.cpu_compiler_flags is None else wp.config.cpu_compiler_flags
        assert flags.split() == [*base.split(), *INTERLEAVE_FLAG.split(), WIDE_FLAG]
        assert narrow_flags.split() == [*base.split(), *INTERLEAVE_FLAG.split()]
    else:
        assert flags is None and narrow_flags is None
