"""``quatbatch rotate IN... --out-dir DIR``: several files in one run.

Each output must equal what a one-file run writes (compared byte for byte); a file that fails is
reported on its own line and leaves no output, the others finish, the status says one failed.
"""

from __future__ import annotations

import re
import signal
from pathlib import Path

import numpy as np
import pytest
from test_cli import ROT_ARGS, make_faces, make_vertices, one_error_line, run_cli, write_ply
from test_las import write_las


def inputs(tmp_path: Path, rng) -> list[Path]:
    """A binary PLY with faces, an ASCII PLY, a .npy and a LAS file, in a folder of their own."""
    d = tmp_path / "in"
    d.mkdir()
    a = write_ply(d / "mesh.ply", make_vertices(rng, 400), faces=make_faces(rng, 30, 400))
    b = write_ply(d / "text.ply", make_vertices(rng, 50), fmt="ascii")
    c = d / "cloud.npy"
    np.save(c, rng.normal(size=(300, 3)).astype(np.float32))
    e = write_las(d / "scan.las", rng, 6, "1.4", n=500, extra=True)
    return [a, b, c, e]


def single(tmp_path: Path, src: Path, *extra) -> bytes:
    """What a one-file run writes for ``src``."""
    out = tmp_path / "single" / src.name
    out.parent.mkdir(exist_ok=True)
    assert run_cli("rotate", src, out, *ROT_ARGS, "-q", *extra) == 0
    return out.read_bytes()


def test_every_file_into_the_directory_under_its_own_name_and_format(tmp_path, rng, capfd):
    files = inputs(tmp_path, rng)
    out = tmp_path / "out"  # made by the command: its parent exists
    capfd.readouterr()
    assert run_cli("rotate", *files, "--out-dir", out, *ROT_ARGS, "--chunk-size", 64) == 0
    captured = capfd.readouterr()
    assert captured.out == ""
    total = 400 + 50 + 300 + 500
    assert re.fullmatch(
        rf"quatbatch: rotated {total:,} points in 4 files into {re.escape(str(out))} in \d+\.\d\d s\n", captured.err
    ), captured.err
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in files)
    for src in files:
        assert (out / src.name).read_bytes() == single(tmp_path, src, "--chunk-size", 64), src.name


@pytest.mark.parametrize("where", ["header", "data"], ids=["bad-header", "bad-data-mid-way"])
def test_one_corrupt_input_of_three_leaves_no_output_and_the_others_finish(tmp_path, rng, capfd, where):
    """The issue's case: three inputs, the middle one corrupt, found either when its header is
    read (before any file is written) or mid-way through its points (after the first file is
    done): it is reported, no output (nor temporary) of it is left, the other two are written,
    and the status is 1."""
    files = inputs(tmp_path, rng)
    good1, good2 = files[0], files[3]
    bad = tmp_path / "in" / "broken.ply"
    if where == "header":
        bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty flaot x\nend_header\n")
    else:  # an ASCII file that ends after 30 of its 50 vertices: found in its second chunk
        text = files[1].read_bytes()
        head = text[: text.index(b"end_header\n") + len(b"end_header\n")]
        bad.write_bytes(head + b"\n".join(text[len(head) :].split(b"\n")[:30]))
    out = tmp_path / "out"
    out.mkdir()
    capfd.readouterr()
    status = run_cli("rotate", good1, bad, good2, "--out-dir", out, *ROT_ARGS, "--chunk-size", 16)
    assert status == 1
    lines = capfd.readouterr().err.strip().splitlines()
    assert len(lines) == 2, lines
    if where == "header":
        assert re.fullmatch(
            r"quatbatch: error: .*broken\.ply: malformed PLY header: line 4: field type 'flaot' not in .*", lines[0]
        )
    else:
        assert re.fullmatch(
            r"quatbatch: error: .*broken\.ply: unexpected end of file at line \d+ \(vertex 30\); .*out/broken\.ply left unchanged",
            lines[0],
        ), lines[0]
    assert re.fullmatch(
        rf"quatbatch: rotated 900 points in 2 of 3 files into {re.escape(str(out))} in \d+\.\d\d s; 1 failed", lines[1]
    )
    assert sorted(p.name for p in out.iterdir()) == sorted([good1.name, good2.name])  # no temporary either
    assert (out / good1.name).read_bytes() == single(tmp_path, good1, "--chunk-size", 16)
    assert (out / good2.name).read_bytes() == single(tmp_path, good2, "--chunk-size", 16)


def test_a_failing_file_leaves_its_old_output_and_quiet_keeps_errors(tmp_path, rng, capfd):
    files = inputs(tmp_path, rng)
    missing = tmp_path / "in" / "missing.npy"
    out = tmp_path / "out"
    out.mkdir()
    (out / "missing.npy").write_bytes(b"previous contents")
    capfd.readouterr()
    assert run_cli("rotate", files[2], missing, "--out-dir", out, *ROT_ARGS, "-q") == 1
    one_error_line(capfd.readouterr().err, r"^quatbatch: error: cannot read .*missing\.npy: No such file or directory$")
    assert (out / "missing.npy").read_bytes() == b"previous contents"
    assert (out / files[2].name).read_bytes() == single(tmp_path, files[2])


def test_one_progress_bar_over_all_the_files(tmp_path, rng, monkeypatch):
    from quatbatch import cli

    files = inputs(tmp_path, rng)
    made = []
    real = cli._bar

    def recording(args, total, desc):
        bar = real(args, total, desc)
        counted = []
        made.append((total, counted))
        update = bar.update
        bar.update = lambda n: (counted.append(n), update(n))
        return bar

    monkeypatch.setattr(cli, "_bar", recording)
    assert run_cli("rotate", *files, "--out-dir", tmp_path / "out", *ROT_ARGS, "--chunk-size", 100, "-q") == 0
    assert len(made) == 1
    total, counted = made[0]
    assert total == sum(counted) == 400 + 50 + 300 + 500
    assert max(counted) <= 100 and len(counted) > 4


#: (name, argv after "rotate" with {d} the inputs' folder and {out} a new folder, the stderr line)
USAGE = [
    (
        "same-name",
        ["{d}/mesh.ply", "{d}/other/mesh.ply", "--out-dir", "{out}"],
        r"^quatbatch rotate: error: argument --out-dir: .*in/mesh\.ply and .*other/mesh\.ply would both be written to .*out/mesh\.ply$",
    ),
    (
        "would-replace-an-input",
        ["{d}/mesh.ply", "{d}/cloud.npy", "--out-dir", "{d}"],
        r"^quatbatch rotate: error: argument --out-dir: .*in/mesh\.ply would replace IN .*in/mesh\.ply; choose another directory$",
    ),
    (
        "three-paths-no-dir",
        ["{d}/mesh.ply", "{d}/text.ply", "{d}/cloud.npy"],
        r"^quatbatch rotate: error: 3 paths: IN OUT for one file; several inputs need --out-dir DIR$",
    ),
    (
        "with-in-place",
        ["{d}/mesh.ply", "--out-dir", "{out}", "--in-place"],
        r"^quatbatch rotate: error: argument --in-place: not allowed with argument --out-dir$",
    ),
]


@pytest.mark.parametrize(("argv", "message"), [u[1:] for u in USAGE], ids=[u[0] for u in USAGE])
def test_usage_errors_before_any_work(tmp_path, rng, capfd, argv, message):
    inputs(tmp_path, rng)
    (tmp_path / "in" / "other").mkdir()
    write_ply(tmp_path / "in" / "other" / "mesh.ply", make_vertices(rng, 5))
    listing = sorted(str(p) for p in tmp_path.rglob("*"))
    capfd.readouterr()
    args = [a.format(d=tmp_path / "in", out=tmp_path / "out") for a in argv]
    assert run_cli("rotate", *args, *ROT_ARGS) == 2
    one_error_line(capfd.readouterr().err, message)
    assert sorted(str(p) for p in tmp_path.rglob("*")) == listing  # nothing made, not even DIR


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda d: d / "no" / "out", r"^quatbatch: error: cannot create .*no/out: No such file or directory$"),
        (
            lambda d: (d / "file").write_bytes(b"x") and d / "file",
            r"^quatbatch: error: cannot write to .*file: it exists and is not a directory$",
        ),
    ],
    ids=["parent-missing", "a-file"],
)
def test_an_out_dir_that_cannot_be_one(tmp_path, rng, capfd, make, message):
    files = inputs(tmp_path, rng)
    target = make(tmp_path)
    capfd.readouterr()
    assert run_cli("rotate", *files, "--out-dir", target, *ROT_ARGS) == 1
    one_error_line(capfd.readouterr().err, message)


def test_a_signal_in_the_second_file_keeps_the_first_and_writes_nothing_else(tmp_path, rng, capfd, monkeypatch):
    from quatbatch import cli

    files = inputs(tmp_path, rng)[:3]
    made = cli._transform

    def signalling(*args):
        transform, calls = made(*args), []

        def rotate(v):
            calls.append(len(v))
            if sum(calls) > 2 * 400 + 20:  # in the second file (the first: 400 points and 400 normals)
                signal.raise_signal(signal.SIGTERM)
            return transform(v)

        return rotate

    monkeypatch.setattr(cli, "_transform", signalling)
    out = tmp_path / "out"
    capfd.readouterr()
    assert run_cli("rotate", *files, "--out-dir", out, *ROT_ARGS, "--chunk-size", 10, "-q") == 128 + signal.SIGTERM
    one_error_line(
        capfd.readouterr().err,
        rf"^quatbatch: stopped by SIGTERM; the 1 of 3 files finished before it are in {re.escape(str(out))}, "
        r"nothing else was written$",
    )
    assert sorted(p.name for p in out.iterdir()) == [files[0].name]
    monkeypatch.setattr(cli, "_transform", made)
    assert (out / files[0].name).read_bytes() == single(tmp_path, files[0], "--chunk-size", 10)
