"""``quatbatch.io`` on its own: what the command line relies on but cannot easily provoke."""

from __future__ import annotations

import os
import stat

import pytest

from quatbatch import io as qio


def test_atomic_output_refuses_a_target_swapped_for_a_fifo_while_writing(tmp_path):
    """OUT is checked before writing (output_target), and again just before the rename: a FIFO
    put there meanwhile is left as it is, and the temporary file is removed."""
    out = tmp_path / "out.ply"
    with pytest.raises(
        qio.OutputError, match=r"^cannot write .*out\.ply: Is a FIFO \(named pipe\), not a regular file$"
    ):
        with qio.atomic_output(qio.output_target(out)) as f:
            f.write(b"rotated")
            os.mkfifo(out)
    assert stat.S_ISFIFO(os.lstat(out).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.ply"]


def test_open_input_gives_a_plain_blocking_reader(tmp_path):
    path = tmp_path / "in.npy"
    path.write_bytes(b"0123456789")
    with qio.open_input(path) as f:
        assert os.get_blocking(f.fileno())
        assert f.read(4) == b"0123" and f.seek(8) == 8 and f.read() == b"89"
