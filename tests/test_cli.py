"""The ``quatbatch rotate`` command: formats, the rotation options, atomic output, every error.

Expected points come from SciPy's ``Rotation`` in float64 (and ``qb.rotate`` in float64 for the
main case), rounded to the file's type; files are written and read back with plyfile's own
reader and writer, which share no code with the command's data path. Most cases call
``cli.main`` in this process (a subprocess costs half a second of imports); the ones that need a
real process (exit status, no traceback, signals, peak memory, the console script, no torch) run one.
LAS/LAZ, several files and rigid transforms have files of their own (test_las.py,
test_cli_files.py, test_cli_transform.py).
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import re
import shutil
import signal
import socket
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import plyfile
import pytest
import torch
from scipy.spatial.transform import Rotation

import quatbatch as qb
from quatbatch import cli
from quatbatch.io import ply

HAS_CUDA = torch.cuda.is_available()
# The worktree or clone sits next to shared/ (…/work/<checkout>/tests/test_cli.py).
BUNNY = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "bunny.ply"

#: rotation options and the same rotation built by SciPy, independently of quatbatch
ROTATIONS = {
    "quat": (["--quat", "0.3,-0.5,0.7,0.2"], Rotation.from_quat([0.3, -0.5, 0.7, 0.2], scalar_first=True)),
    "quat_negative_first": (
        ["--quat", "-0.5,0.5,0.5,0.5"],
        Rotation.from_quat([-0.5, 0.5, 0.5, 0.5], scalar_first=True),
    ),
    "axis_angle_degrees": (
        ["--axis-angle", "1,2,-0.5,40", "--degrees"],
        Rotation.from_rotvec(np.array([1, 2, -0.5]) / np.linalg.norm([1, 2, -0.5]) * math.radians(40)),
    ),
    "axis_angle_radians": (["--axis-angle", "0,0,1,1.2"], Rotation.from_rotvec([0, 0, 1.2])),
    # the note's Euler angles are SciPy's extrinsic (lower-case) "zxz"
    "euler_zxz": (["--euler-zxz", "0.3,1.1,-2.0"], Rotation.from_euler("zxz", [0.3, 1.1, -2.0])),
    "euler_zxz_degrees": (
        ["--euler-zxz", "10,-80,200", "--degrees"],
        Rotation.from_euler("zxz", [10, -80, 200], degrees=True),
    ),
}
ROT_ARGS, ROT = ROTATIONS["quat"]


def run_cli(*args) -> int:
    return cli.main([str(a) for a in args])


def run_subprocess(*args, env=None, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "quatbatch.cli", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        **kwargs,
    )


def expected(points, rotation: Rotation, dtype, frame=False) -> np.ndarray:
    """The rotated points in float64 by SciPy, rounded to the stored type."""
    r = rotation.inv() if frame else rotation
    return r.apply(np.asarray(points, dtype=np.float64)).astype(dtype)


def assert_points(actual, expected_points, computed_in=np.float64):
    """Elementwise, relative to the points' magnitude: a few ulps of the compute type (the
    command's default, float64, leaves one rounding to the stored float32)."""
    actual, expected_points = np.asarray(actual, np.float64), np.asarray(expected_points, np.float64)
    scale = float(np.abs(expected_points).max()) if expected_points.size else 1.0
    tol = (4e-7 if computed_in == np.float32 else 2e-7) * scale  # f64 compute: one f32 rounding
    np.testing.assert_allclose(actual, expected_points, rtol=0, atol=tol)


def xyz(element, names=("x", "y", "z")) -> np.ndarray:
    return np.stack([np.asarray(element[n]) for n in names], axis=-1)


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def one_error_line(stderr: str, pattern: str) -> None:
    assert "Traceback" not in stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert re.search(pattern, lines[0]), lines[0]


# -------------------------------------------------------------------------------------------
# Test files
# -------------------------------------------------------------------------------------------

VERTEX_DTYPE = [
    ("x", "f4"),
    ("y", "f4"),
    ("z", "f4"),
    ("nx", "f4"),
    ("ny", "f4"),
    ("nz", "f4"),
    ("red", "u1"),
    ("green", "u1"),
    ("blue", "u1"),
    ("quality", "f8"),
    ("label", "i4"),
]


def make_vertices(rng, n, dtype=VERTEX_DTYPE) -> np.ndarray:
    v = np.empty(n, dtype=dtype)
    for name, t in dtype:
        if np.dtype(t).kind == "f":
            v[name] = rng.normal(scale=5.0, size=n)
        else:
            v[name] = rng.integers(0, 200, size=n)
    return v


def make_faces(rng, n_faces, n_vertices) -> np.ndarray:
    faces = np.empty(n_faces, dtype=[("vertex_indices", "O")])
    faces["vertex_indices"] = [
        rng.integers(0, n_vertices, size=rng.integers(3, 5)).astype(np.int32) for _ in range(n_faces)
    ]
    return faces


def write_ply(path: Path, vertices, *, fmt="binary_little_endian", faces=None) -> Path:
    elements = [plyfile.PlyElement.describe(vertices, "vertex")]
    if faces is not None:
        elements.append(
            plyfile.PlyElement.describe(
                faces, "face", len_types={"vertex_indices": "u1"}, val_types={"vertex_indices": "i4"}
            )
        )
    byte_order = {"binary_little_endian": "<", "binary_big_endian": ">", "ascii": "="}[fmt]
    plyfile.PlyData(
        elements,
        text=fmt == "ascii",
        byte_order=byte_order,
        comments=["made by test_cli", "second comment"],
        obj_info=["test object"],
    ).write(str(path))
    return path


def header_of(path: Path) -> bytes:
    data = path.read_bytes()
    return data[: data.index(b"end_header") + len(b"end_header\n")]


# -------------------------------------------------------------------------------------------
# PLY
# -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian", "ascii"])
def test_ply_rotates_points_and_normals_and_copies_everything_else(tmp_path, rng, fmt):
    vertices = make_vertices(rng, 53)
    src = write_ply(tmp_path / "in.ply", vertices, fmt=fmt, faces=make_faces(rng, 20, 53))
    before = sha(src)
    out = tmp_path / "out.ply"

    assert run_cli("rotate", src, out, *ROT_ARGS, "--chunk-size", 7, "--quiet") == 0  # 53 = 7 * 7 + 4

    assert sha(src) == before
    assert header_of(out) == header_of(src)  # comments, obj_info, element and property lines
    a, b = plyfile.PlyData.read(str(src)), plyfile.PlyData.read(str(out))
    assert [e.name for e in b.elements] == ["vertex", "face"]
    assert b.text == a.text and b.byte_order == a.byte_order
    assert b.comments == a.comments and b.obj_info == a.obj_info
    assert_points(xyz(b["vertex"]), expected(xyz(a["vertex"]), ROT, np.float32))
    assert_points(xyz(b["vertex"], ("nx", "ny", "nz")), expected(xyz(a["vertex"], ("nx", "ny", "nz")), ROT, np.float32))
    # the same against quatbatch itself in float64
    q64 = torch.tensor(ROT.as_quat(scalar_first=True), dtype=torch.float64)
    ref = qb.rotate(q64, torch.from_numpy(xyz(a["vertex"]).astype(np.float64))).numpy().astype(np.float32)
    assert_points(xyz(b["vertex"]), ref)
    for name in ("red", "green", "blue", "quality", "label"):
        assert b["vertex"][name].dtype == a["vertex"][name].dtype
        assert b["vertex"][name].tobytes() == a["vertex"][name].tobytes()
    for fa, fb in zip(a["face"]["vertex_indices"], b["face"]["vertex_indices"]):
        np.testing.assert_array_equal(fa, fb)


@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian"])
def test_binary_ply_other_bytes_are_identical(tmp_path, rng, fmt):
    """Byte for byte: the file's vertex records differ only in the rotated fields, the rest of the
    file (faces) not at all."""
    vertices = make_vertices(rng, 40)
    src = write_ply(tmp_path / "in.ply", vertices, fmt=fmt, faces=make_faces(rng, 15, 40))
    out = tmp_path / "out.ply"
    assert run_cli("rotate", src, out, "--euler-zxz", "1,2,3", "-q", "--chunk-size", 16) == 0

    raw_in, raw_out = src.read_bytes(), out.read_bytes()
    start = len(header_of(src))
    record = np.dtype([(n, ("<" if fmt.endswith("little_endian") else ">") + t) for n, t in VERTEX_DTYPE])
    end = start + 40 * record.itemsize
    assert len(raw_out) == len(raw_in)
    assert raw_out[:start] == raw_in[:start] and raw_out[end:] == raw_in[end:]
    rec_in = np.frombuffer(raw_in[start:end], record)
    rec_out = np.frombuffer(raw_out[start:end], record)
    for name in ("red", "green", "blue", "quality", "label"):
        assert rec_out[name].tobytes() == rec_in[name].tobytes()
    assert not np.array_equal(rec_out["x"], rec_in["x"])  # and the coordinates did move


def test_ascii_ply_keeps_other_tokens_and_line_endings(tmp_path, rng):
    vertices = make_vertices(rng, 12)
    src = write_ply(tmp_path / "in.ply", vertices, fmt="ascii", faces=make_faces(rng, 5, 12))
    # Windows line endings in the vertex rows, to check they survive
    text = src.read_bytes()
    head = header_of(src)
    body = text[len(head) :].split(b"\n")
    body[:12] = [line + b"\r" for line in body[:12]]
    src.write_bytes(head + b"\n".join(body))
    out = tmp_path / "out.ply"
    assert run_cli("rotate", src, out, *ROT_ARGS, "-q", "--chunk-size", 5) == 0

    lines_in = src.read_bytes()[len(head) :].split(b"\n")
    lines_out = out.read_bytes()[len(head) :].split(b"\n")
    assert len(lines_in) == len(lines_out)
    names = [n for n, _ in VERTEX_DTYPE]
    for li, lo in zip(lines_in[:12], lines_out[:12]):
        assert lo.endswith(b"\r")
        ti, to = li.split(), lo.split()
        for i, n in enumerate(names):
            if n not in ("x", "y", "z", "nx", "ny", "nz"):
                assert to[i] == ti[i]
    assert lines_out[12:] == lines_in[12:]  # the faces, as written
    b = plyfile.PlyData.read(str(out))
    assert_points(xyz(b["vertex"]), expected(xyz(vertices), ROT, np.float32))


@pytest.mark.parametrize("newline", [b"\r", b"\r\n"], ids=["CR", "CRLF"])
def test_ascii_ply_with_cr_line_endings_round_trip(tmp_path, rng, newline):
    """Old Mac (CR only) and Windows (CRLF) files, header and rows: plyfile reads them, so does the
    command; the output keeps the endings, plyfile reads it back, and the inverse rotation gives
    the points back."""
    vertices = make_vertices(rng, 12)
    lf = write_ply(tmp_path / "lf.ply", vertices, fmt="ascii", faces=make_faces(rng, 5, 12))
    src = tmp_path / "in.ply"
    src.write_bytes(lf.read_bytes().replace(b"\n", newline))
    assert plyfile.PlyData.read(str(src))["vertex"].count == 12  # plyfile accepts it
    turned, back = tmp_path / "turned.ply", tmp_path / "back.ply"
    assert run_cli("rotate", src, turned, *ROT_ARGS, "-q", "--chunk-size", 5) == 0
    assert run_cli("rotate", turned, back, *ROT_ARGS, "--frame", "-q") == 0

    data = turned.read_bytes()
    assert data.count(newline) == src.read_bytes().count(newline)  # one line for one line
    if newline == b"\r":
        assert b"\n" not in data
    head = header_of_bytes(lf.read_bytes()).replace(b"\n", newline)
    assert data.startswith(head)
    faces = lambda path: path.read_bytes().split(newline)[-6:]  # noqa: E731 - the five face rows and ""
    assert faces(turned) == faces(back) == faces(src)
    t, b = plyfile.PlyData.read(str(turned)), plyfile.PlyData.read(str(back))
    assert_points(xyz(t["vertex"]), expected(xyz(vertices), ROT, np.float32))
    assert_points(xyz(b["vertex"]), xyz(vertices), computed_in=np.float32)  # two roundings
    for fa, fb in zip(t["face"]["vertex_indices"], plyfile.PlyData.read(str(src))["face"]["vertex_indices"]):
        np.testing.assert_array_equal(fa, fb)


def test_ascii_ply_with_cr_line_endings_names_the_line_of_a_bad_row(tmp_path, capfd):
    src = tmp_path / "in.ply"
    src.write_bytes(BAD_FILES["short_row.ply"].replace(b"\n", b"\r"))
    capfd.readouterr()
    assert run_cli("rotate", src, tmp_path / "out.ply", *ROT_ARGS, "-q") == 1
    one_error_line(
        capfd.readouterr().err, r"in\.ply: line 9: expected 3 vertex values, got 2; .*out\.ply left unchanged$"
    )


def test_ply_without_normals_and_double_coordinates(tmp_path, rng):
    vertices = make_vertices(rng, 30, [("x", "f8"), ("y", "f8"), ("z", "f8"), ("alpha", "u1")])
    src = write_ply(tmp_path / "in.ply", vertices)
    out = tmp_path / "out.ply"
    assert run_cli("rotate", src, out, *ROT_ARGS, "-q") == 0
    b = plyfile.PlyData.read(str(out))
    assert b["vertex"]["x"].dtype == np.float64  # stored back as double
    np.testing.assert_allclose(xyz(b["vertex"]), ROT.apply(xyz(vertices)), rtol=0, atol=1e-13)
    assert b["vertex"]["alpha"].tobytes() == vertices["alpha"].tobytes()


@pytest.mark.parametrize("stored", ["f4", "f8"])
def test_ply_of_bare_xyz_records_with_faces(tmp_path, rng, stored):
    """Records of only x, y, z (most point clouds), which the reader rotates in its buffer."""
    vertices = make_vertices(rng, 45, [("x", stored), ("y", stored), ("z", stored)])
    src = write_ply(tmp_path / "in.ply", vertices, faces=make_faces(rng, 9, 45))
    out = tmp_path / "out.ply"
    assert run_cli("rotate", src, out, *ROT_ARGS, "--chunk-size", 8, "-q") == 0
    start = len(header_of(src)) + 45 * 3 * np.dtype(stored).itemsize
    assert out.read_bytes()[start:] == src.read_bytes()[start:]  # the faces
    b = plyfile.PlyData.read(str(out))
    assert b["vertex"]["x"].dtype == np.dtype(stored)
    if stored == "f4":
        assert_points(xyz(b["vertex"]), expected(xyz(vertices), ROT, np.float32))
    else:
        np.testing.assert_allclose(xyz(b["vertex"]), ROT.apply(xyz(vertices)), rtol=0, atol=1e-13)


def test_default_float64_compute_rounds_once(tmp_path, rng):
    """A quarter turn about z in float32 storage: z keeps its bits, x and y swap exactly."""
    vertices = make_vertices(rng, 200, [("x", "f4"), ("y", "f4"), ("z", "f4")])
    src = write_ply(tmp_path / "in.ply", vertices)
    out = tmp_path / "out.ply"
    assert run_cli("rotate", src, out, "--axis-angle", "0,0,1,90", "--degrees", "-q") == 0
    b = plyfile.PlyData.read(str(out))["vertex"]
    assert b["z"].tobytes() == vertices["z"].tobytes()
    np.testing.assert_array_equal(b["x"], -vertices["y"])
    np.testing.assert_array_equal(b["y"], vertices["x"])


@pytest.mark.parametrize("method", ["sandwich", "rodrigues", "matrix"])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_the_numbers_are_the_torch_apis_bit_for_bit(tmp_path, rng, method, dtype):
    """The command computes on quatbatch.numpy, in place and in blocks: its points are still
    exactly what the torch API gives (what the command computed before), rounded once."""
    vertices = make_vertices(rng, 5_000, [("x", "f4"), ("y", "f4"), ("z", "f4")])
    src = write_ply(tmp_path / "in.ply", vertices)
    out = tmp_path / "out.ply"
    argv = ["--axis-angle", "1,2,-0.5,40", "--degrees", "--method", method, "--dtype", dtype]
    assert run_cli("rotate", src, out, *argv, "--chunk-size", 3000, "-q") == 0
    axis = torch.tensor([1.0, 2.0, -0.5], dtype=torch.float64)
    q = qb.normalize(qb.from_axis_angle(axis / axis.abs().max(), math.radians(40)))
    t = getattr(torch, dtype)
    ref = qb.rotate(q.to(t), torch.from_numpy(xyz(vertices)).to(t), method=method).numpy().astype(np.float32)
    got = xyz(plyfile.PlyData.read(str(out))["vertex"])
    assert got.tobytes() == ref.tobytes()


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_dtype_option_sets_compute_precision_and_output_keeps_file_type(tmp_path, rng, dtype):
    vertices = make_vertices(rng, 25)
    src = write_ply(tmp_path / "in.ply", vertices)
    out = tmp_path / "out.ply"
    assert run_cli("rotate", src, out, *ROT_ARGS, "--dtype", dtype, "-q") == 0
    b = plyfile.PlyData.read(str(out))
    assert b["vertex"]["x"].dtype == np.float32
    assert_points(xyz(b["vertex"]), expected(xyz(vertices), ROT, np.float32), computed_in=np.dtype(dtype).type)


def _with_vertex_count(data: bytes, old: int, new: int) -> bytes:
    return data.replace(f"element vertex {old}\n".encode(), f"element vertex {new}\n".encode(), 1)


def _signed_length_faces(tmp_path: Path, lengths) -> bytes:
    """Three float vertices, then faces whose list lengths are signed chars (the last may be -1)."""
    head = _ply_text(
        "ply",
        "format binary_little_endian 1.0",
        "element vertex 3",
        *(f"property float {c}" for c in "xyz"),
        f"element face {len(lengths)}",
        "property list char int vertex_indices",
        "end_header",
    )
    rows = b"".join(np.int8(k).tobytes() + np.arange(max(k, 0), dtype="<i4").tobytes() for k in lengths)
    return head + np.zeros(9, "<f4").tobytes() + rows


#: (name, the bytes of a binary PLY made from an honest one with 80 vertices and 20 faces,
#: whether plyfile's reader rejects it too, the end of the one-line error)
MISMATCHED_PLY = [
    (
        "more_vertices_than_held",  # the issue: face bytes would be rotated as vertices
        lambda good, tmp: _with_vertex_count(good, 80, 90),
        True,
        r"in\.ply: (truncated: the file \(\d+ bytes\) ends in row \d+ of the 20 the header declares for element 'face'"
        r"|the header's elements end at byte \d+ but the file has \d+ bytes, \d+ more than they hold)$",
    ),
    (
        "fewer_vertices_than_held",
        lambda good, tmp: _with_vertex_count(good, 80, 70),
        True,
        r"in\.ply: (truncated: the file \(\d+ bytes\) ends in row \d+ of the 20 the header declares for element 'face'"
        r"|the header's elements end at byte \d+ but the file has \d+ bytes, \d+ more than they hold"
        r"|element 'face' row \d+: list 'vertex_indices' has a negative length \(-?\d+\))$",
    ),
    (
        "faces_cut_short",
        lambda good, tmp: good[:-3],
        True,
        r"in\.ply: truncated: the file \(\d+ bytes\) ends in row 20 of the 20 the header declares for element 'face'$",
    ),
    (
        "bytes_after_the_faces",
        lambda good, tmp: good + bytes(5),
        False,  # plyfile ignores what follows the last element
        r"in\.ply: the header's elements end at byte (\d+) but the file has \d+ bytes, 5 more than they hold$",
    ),
    (
        "bytes_after_the_vertices",
        lambda good, tmp: (
            good[: good.index(b"element face")]
            + b"end_header\n"
            + good[len(header_of_bytes(good)) :][: 80 * 12]
            + bytes(7)
        ),
        False,
        r"in\.ply: the header declares 80 vertices \(\d+ bytes with the header\) but the file has \d+ bytes, 7 more "
        r"than its elements hold$",
    ),
    (
        "fixed_element_cut_short",
        lambda good, tmp: (
            good[: good.index(b"element face")]
            + b"element edge 5\nproperty int vertex1\nproperty int vertex2\nend_header\n"
            + good[len(header_of_bytes(good)) :][: 80 * 12]
            + bytes(8 * 4)
        ),
        True,
        r"in\.ply: truncated: the header declares 80 vertices, 5 'edge' rows \(\d+ bytes with the header\) but the file "
        r"has \d+ bytes$",
    ),
    (
        "negative_list_length",
        lambda good, tmp: _signed_length_faces(tmp, [3, 4, -1]),
        True,
        r"in\.ply: element 'face' row 3: list 'vertex_indices' has a negative length \(-1\)$",
    ),
]


def header_of_bytes(data: bytes) -> bytes:
    return data[: data.index(b"end_header") + len(b"end_header\n")]


@pytest.mark.parametrize(
    ("make", "plyfile_rejects", "message"), [c[1:] for c in MISMATCHED_PLY], ids=[c[0] for c in MISMATCHED_PLY]
)
@pytest.mark.parametrize("block", [None, 16], ids=["default-block", "16-byte-blocks"])
def test_binary_ply_whose_header_does_not_match_its_bytes(
    tmp_path, rng, capfd, monkeypatch, make, plyfile_rejects, message, block
):
    """Every element's bytes, to the end of the file exactly: a header count that does not match
    the data is an error, never faces rotated as if they were points."""
    if block is not None:  # rows across blocks, and rows longer than a block
        monkeypatch.setattr(ply, "_WALK_BLOCK", block)
    vertices = make_vertices(rng, 80, [("x", "f4"), ("y", "f4"), ("z", "f4")])
    good = write_ply(tmp_path / "good.ply", vertices, faces=make_faces(rng, 20, 80)).read_bytes()
    src = tmp_path / "in.ply"
    src.write_bytes(make(good, tmp_path))
    if plyfile_rejects:  # the file is really inconsistent, not just unusual
        with pytest.raises((plyfile.PlyParseError, ValueError)):
            plyfile.PlyData.read(str(src))
    capfd.readouterr()
    assert run_cli("rotate", src, tmp_path / "out.ply", *ROT_ARGS, "-q") == 1
    one_error_line(capfd.readouterr().err, r"^quatbatch: error: .*" + message)
    assert not (tmp_path / "out.ply").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.ply", "in.ply"]


@pytest.mark.parametrize("block", [None, 64], ids=["default-block", "64-byte-blocks"])
def test_binary_ply_with_triangles_and_quads_in_runs(tmp_path, rng, monkeypatch, block):
    """The list walk over long runs of equal rows and the rows between them, with rows across
    block boundaries and rows longer than a block: the faces are copied whole, the vertices rotated."""
    if block is not None:
        monkeypatch.setattr(ply, "_WALK_BLOCK", block)
    vertices = make_vertices(rng, 500, [("x", "f4"), ("y", "f4"), ("z", "f4")])
    sizes = [3] * 3000 + [4, 3, 4, 4] * 50 + [3] * 10 + [5, 40, 3] + [4] * 2000 + [30]
    faces = np.empty(len(sizes), dtype=[("vertex_indices", "O")])
    faces["vertex_indices"] = [rng.integers(0, 500, size=k).astype(np.int32) for k in sizes]
    src = write_ply(tmp_path / "in.ply", vertices, faces=faces, fmt="binary_big_endian")
    out = tmp_path / "out.ply"
    assert run_cli("rotate", src, out, *ROT_ARGS, "-q") == 0
    start = len(header_of(src)) + 500 * 12
    assert out.read_bytes()[start:] == src.read_bytes()[start:]
    assert_points(xyz(plyfile.PlyData.read(str(out))["vertex"]), expected(xyz(vertices), ROT, np.float32))


def _bytes_read_by_this_process() -> int | None:
    """``rchar`` of /proc/self/io (Linux): every byte this process has read from files so far."""
    try:
        text = Path("/proc/self/io").read_text()
    except OSError:
        return None
    return int(re.search(r"^rchar: (\d+)$", text, re.M).group(1))


@pytest.mark.parametrize(
    ("header", "message"),
    [
        (b"ply\nformat ascii 1.0\ncomment " + b"a" * 20_000_000, r"line 3 is longer than 8192 bytes$"),
        (b"ply\r\nformat ascii 1.0\r\ncomment " + b"a" * 20_000_000 + b"\r\n", r"line 3 is longer than 8192 bytes$"),
        (
            b"ply\nformat binary_little_endian 1.0\n" + b"comment a line of a header that never ends\n" * 400_000,
            r"no end_header line in its first 65536 bytes$",
        ),
    ],
    ids=["20MB-line", "20MB-line-crlf", "400k-lines"],
)
def test_huge_ply_header_is_refused_after_a_bounded_read(tmp_path, capfd, header, message):
    """A header line of 20 MB without a newline took 14 s to refuse (plyfile reads a header one
    byte at a time); the command now reads at most its header limit of the file, whatever its size."""
    src = tmp_path / "in.ply"
    src.write_bytes(header)
    capfd.readouterr()
    before = _bytes_read_by_this_process()
    assert run_cli("rotate", src, tmp_path / "out.ply", *ROT_ARGS) == 1
    after = _bytes_read_by_this_process()
    one_error_line(capfd.readouterr().err, r"^quatbatch: error: .*in\.ply: malformed PLY header: " + message)
    if before is not None:
        assert after - before < 1_000_000, after - before  # the file is 17-20 MB
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.ply"]


def test_long_ply_header_within_the_limit_is_kept(tmp_path, rng):
    """Five hundred comments (50 kB of header) are a header like any other: copied as they are."""
    vertices = make_vertices(rng, 10, [("x", "f4"), ("y", "f4"), ("z", "f4")])
    plyfile.PlyData(
        [plyfile.PlyElement.describe(vertices, "vertex")], comments=[f"comment {i} " + "c" * 90 for i in range(500)]
    ).write(str(tmp_path / "in.ply"))
    src, out = tmp_path / "in.ply", tmp_path / "out.ply"
    assert len(header_of(src)) > 50_000
    assert run_cli("rotate", src, out, *ROT_ARGS, "-q") == 0
    assert header_of(out) == header_of(src)
    assert_points(xyz(plyfile.PlyData.read(str(out))["vertex"]), expected(xyz(vertices), ROT, np.float32))


def test_bunny_round_trip_keeps_faces(tmp_path):
    if not BUNNY.exists():
        pytest.skip(f"{BUNNY} is not here (shared test data)")
    turned, back = tmp_path / "turned.ply", tmp_path / "back.ply"
    rotation = ["--axis-angle", "0.2,1,0.3,75", "--degrees"]
    assert run_cli("rotate", BUNNY, turned, *rotation, "--chunk-size", 10_000, "-q") == 0
    assert run_cli("rotate", turned, back, *rotation, "--frame", "-q") == 0

    a, t, b = (plyfile.PlyData.read(str(p)) for p in (BUNNY, turned, back))
    assert a["vertex"].count == t["vertex"].count == 34_834
    r = Rotation.from_rotvec(np.array([0.2, 1, 0.3]) / np.linalg.norm([0.2, 1, 0.3]) * math.radians(75))
    assert_points(xyz(t["vertex"]), expected(xyz(a["vertex"]), r, np.float32))
    assert_points(xyz(b["vertex"]), xyz(a["vertex"]), computed_in=np.float32)  # two roundings
    # faces: the bytes after the vertex block, unchanged
    start = len(header_of(BUNNY)) + 34_834 * 12
    assert turned.read_bytes()[start:] == back.read_bytes()[start:] == BUNNY.read_bytes()[start:]
    assert len(t["face"]["vertex_indices"]) == 69_451


# -------------------------------------------------------------------------------------------
# Rotation options
# -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("rotation", list(ROTATIONS))
@pytest.mark.parametrize("frame", [False, True], ids=["active", "frame"])
def test_rotation_options_match_scipy(tmp_path, rng, rotation, frame):
    args, r = ROTATIONS[rotation]
    points = rng.normal(scale=2.0, size=(40, 3))
    np.save(tmp_path / "in.npy", points)
    out = tmp_path / "out.npy"
    assert run_cli("rotate", tmp_path / "in.npy", out, *args, *(["--frame"] if frame else []), "-q") == 0
    np.testing.assert_allclose(np.load(out), expected(points, r, np.float64, frame), rtol=0, atol=1e-13)


@pytest.mark.parametrize("method", ["sandwich", "rodrigues", "matrix"])
def test_methods_agree(tmp_path, rng, method):
    points = rng.normal(size=(33, 3))
    np.save(tmp_path / "in.npy", points)
    out = tmp_path / "out.npy"
    assert run_cli("rotate", tmp_path / "in.npy", out, *ROT_ARGS, "--method", method, "-q") == 0
    np.testing.assert_allclose(np.load(out), ROT.apply(points), rtol=0, atol=1e-13)


def test_non_unit_quaternion_is_its_rotation(tmp_path, rng):
    points = rng.normal(size=(10, 3))
    np.save(tmp_path / "in.npy", points)
    out = tmp_path / "out.npy"
    assert run_cli("rotate", tmp_path / "in.npy", out, "--quat", "3,-5,7,2", "-q") == 0
    np.testing.assert_allclose(
        np.load(out), Rotation.from_quat([3, -5, 7, 2], scalar_first=True).apply(points), rtol=0, atol=1e-13
    )


@pytest.mark.parametrize(
    "args",
    [
        ["--quat", "1e300,-2e300,3e299,0"],
        ["--quat", "1e-300,-2e-300,3e-301,0"],
        ["--axis-angle", "1e300,-2e300,3e299,0.7"],
    ],
    ids=["huge-quat", "tiny-quat", "huge-axis"],
)
def test_extreme_but_valid_rotations(tmp_path, rng, args):
    """|q|^2 of these overflows or underflows float64; they are still rotations."""
    points = rng.normal(size=(10, 3))
    np.save(tmp_path / "in.npy", points)
    assert run_cli("rotate", tmp_path / "in.npy", tmp_path / "out.npy", *args, "-q") == 0
    if args[0] == "--quat":
        r = Rotation.from_quat([1, -2, 0.3, 0], scalar_first=True)
    else:
        r = Rotation.from_rotvec(np.array([1, -2, 0.3]) / np.linalg.norm([1, -2, 0.3]) * 0.7)
    np.testing.assert_allclose(np.load(tmp_path / "out.npy"), r.apply(points), rtol=0, atol=1e-13)


def test_threads_option(tmp_path, rng):
    points = rng.normal(size=(100, 3))
    np.save(tmp_path / "in.npy", points)
    try:
        assert run_cli("rotate", tmp_path / "in.npy", tmp_path / "out.npy", *ROT_ARGS, "--threads", 1, "-q") == 0
        assert qb.get_num_threads() == 1
    finally:
        qb.set_num_threads(None)
    np.testing.assert_allclose(np.load(tmp_path / "out.npy"), ROT.apply(points), rtol=0, atol=1e-13)


# -------------------------------------------------------------------------------------------
# .npy
# -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("dtype", "shape", "order"),
    [
        ("<f4", (50, 3), "C"),
        ("<f8", (50, 3), "C"),
        (">f8", (50, 3), "C"),
        ("<f2", (50, 3), "C"),
        ("<f4", (50, 3), "F"),
        ("<f8", (4, 6, 3), "C"),
        ("<f4", (3,), "C"),
        ("<f4", (0, 3), "C"),
    ],
    ids=["f32", "f64", "f64-big-endian", "f16", "f32-fortran", "f64-3d", "one-point", "empty"],
)
def test_npy(tmp_path, rng, dtype, shape, order):
    points = np.asarray(rng.normal(scale=3.0, size=shape), dtype=dtype, order=order)
    np.save(tmp_path / "in.npy", points)
    out = tmp_path / "out.npy"
    assert run_cli("rotate", tmp_path / "in.npy", out, *ROT_ARGS, "--chunk-size", 8, "-q") == 0
    got = np.load(out)
    assert got.dtype == np.dtype(dtype) and got.shape == shape
    want = expected(points.reshape(-1, 3), ROT, got.dtype).reshape(shape)
    if np.dtype(dtype).itemsize == 8:
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)
    elif np.dtype(dtype).itemsize == 4:
        assert_points(got, want)
    else:  # float16: computed in float32, one float16 rounding
        np.testing.assert_allclose(got.astype(np.float64), want.astype(np.float64), rtol=1e-3, atol=1e-3)


@pytest.mark.parametrize("version", [1, 2])
def test_npy_header_longer_than_the_limit_is_refused_unread(tmp_path, capfd, version):
    """A header length field is read before the header: one beyond numpy's own limit (10,000
    bytes) is refused without reading the header (numpy reads it all first, up to 4 GB)."""
    length = 60_000 if version == 1 else 20_000_000
    src = tmp_path / "in.npy"
    src.write_bytes(
        b"\x93NUMPY" + bytes([version, 0]) + length.to_bytes(2 if version == 1 else 4, "little") + b" " * length
    )
    capfd.readouterr()
    before = _bytes_read_by_this_process()
    assert run_cli("rotate", src, tmp_path / "out.npy", *ROT_ARGS) == 1
    after = _bytes_read_by_this_process()
    one_error_line(
        capfd.readouterr().err,
        rf"^quatbatch: error: .*in\.npy: not a valid \.npy file: a header of {length} bytes, more than the 10000 "
        r"quatbatch reads$",
    )
    if before is not None:
        assert after - before < 100_000, after - before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.npy"]


# -------------------------------------------------------------------------------------------
# Output: atomic, in place, permissions
# -------------------------------------------------------------------------------------------


def test_in_place_replaces_in_and_keeps_its_mode(tmp_path, rng):
    points = rng.normal(size=(20, 3))
    path = tmp_path / "p.npy"
    np.save(path, points)
    path.chmod(0o640)
    assert run_cli("rotate", path, *ROT_ARGS, "--in-place", "-q") == 0
    np.testing.assert_allclose(np.load(path), ROT.apply(points), rtol=0, atol=1e-13)
    assert path.stat().st_mode & 0o777 == 0o640
    assert run_cli("rotate", path, path, *ROT_ARGS, "--in-place", "--frame", "-q") == 0  # OUT may name IN
    np.testing.assert_allclose(np.load(path), points, rtol=0, atol=1e-13)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.npy"]  # no temporary left


def test_new_output_gets_umask_mode(tmp_path, rng):
    np.save(tmp_path / "in.npy", rng.normal(size=(4, 3)))
    old = os.umask(0o027)
    try:
        assert run_cli("rotate", tmp_path / "in.npy", tmp_path / "out.npy", *ROT_ARGS, "-q") == 0
    finally:
        os.umask(old)
    assert (tmp_path / "out.npy").stat().st_mode & 0o777 == 0o640


def test_output_through_a_symlink_writes_its_target(tmp_path, rng):
    points = rng.normal(size=(6, 3))
    np.save(tmp_path / "in.npy", points)
    np.save(tmp_path / "target.npy", np.zeros((1, 3)))
    (tmp_path / "link.npy").symlink_to(tmp_path / "target.npy")
    assert run_cli("rotate", tmp_path / "in.npy", tmp_path / "link.npy", *ROT_ARGS, "-q") == 0
    assert (tmp_path / "link.npy").is_symlink()
    np.testing.assert_allclose(np.load(tmp_path / "target.npy"), ROT.apply(points), rtol=0, atol=1e-13)


def test_output_through_a_symlink_is_written_beside_its_target_and_keeps_the_link(tmp_path, rng, monkeypatch):
    """A relative link in another directory: the temporary file goes beside the target (the rename
    that replaces it must stay in one file system), the link stays a link, the target's mode stays."""
    (tmp_path / "data").mkdir()
    (tmp_path / "links").mkdir()
    points = rng.normal(size=(6, 3))
    np.save(tmp_path / "in.npy", points)
    target, link = tmp_path / "data" / "target.npy", tmp_path / "links" / "out.npy"
    np.save(target, np.zeros((1, 3)))
    target.chmod(0o640)
    link.symlink_to(Path("..") / "data" / "target.npy")
    listings = []
    made = cli._transform

    def transform_that_looks(*args):
        transform = made(*args)

        def rotate(v):
            listings.append({d: sorted(p.name for p in (tmp_path / d).iterdir()) for d in ("data", "links")})
            return transform(v)

        return rotate

    monkeypatch.setattr(cli, "_transform", transform_that_looks)
    assert run_cli("rotate", tmp_path / "in.npy", link, *ROT_ARGS, "-q") == 0
    (during,) = listings
    assert during["links"] == ["out.npy"]
    assert (
        [n for n in during["data"] if n != "target.npy"]
        == [n for n in during["data"] if n.startswith(".target.npy.") and n.endswith(".quatbatch-tmp")]
        != []
    )
    assert link.is_symlink() and os.readlink(link) == os.path.join("..", "data", "target.npy")
    np.testing.assert_allclose(np.load(target), ROT.apply(points), rtol=0, atol=1e-13)
    assert target.stat().st_mode & 0o777 == 0o640
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == ["target.npy"]


#: the kinds of file that are not regular files, as the messages name them
SPECIAL_KINDS = [("fifo", "FIFO \\(named pipe\\)"), ("socket", "socket"), ("chardev", "character device")]


def make_special_file(path: Path, kind: str) -> Path:
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "socket":
        with socket.socket(socket.AF_UNIX) as s:
            s.bind(str(path))  # the node stays after the socket is closed
    elif kind == "chardev":
        try:
            os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # the device /dev/null is
        except PermissionError:
            pytest.skip("creating a device node needs root")
    elif kind == "directory":
        path.mkdir()
    return path


@pytest.mark.parametrize("via_link", [False, True], ids=["itself", "through-a-symlink"])
@pytest.mark.parametrize(("kind", "name"), SPECIAL_KINDS, ids=[k for k, _ in SPECIAL_KINDS])
def test_input_that_is_not_a_regular_file_is_refused_unopened(tmp_path, capfd, kind, name, via_link):
    """A FIFO with no writer used to block open() forever: IN's kind is checked before it is
    opened (and the open itself cannot block), so the command answers at once."""
    special = make_special_file(tmp_path / ("special.ply" if via_link else "in.ply"), kind)
    src = tmp_path / "in.ply"
    if via_link:
        src.symlink_to(special)
    done, had_to_unblock = threading.Event(), []

    def unblock():  # should the command block opening the FIFO, give it a writer so that the test ends
        if not done.wait(10) and kind == "fifo":
            had_to_unblock.append(True)
            with contextlib.suppress(OSError):
                os.close(os.open(special, os.O_WRONLY | os.O_NONBLOCK))

    watchdog = threading.Thread(target=unblock, daemon=True)
    watchdog.start()
    capfd.readouterr()
    try:
        status = run_cli("rotate", src, tmp_path / "out.ply", *ROT_ARGS)
    finally:
        done.set()
        watchdog.join()
    assert not had_to_unblock, "the command blocked in open() on the FIFO"
    assert status == 1
    what = rf"it links to .*special\.ply, a {name}" if via_link else f"Is a {name}"
    one_error_line(capfd.readouterr().err, rf"^quatbatch: error: cannot read .*in\.ply: {what}, not a regular file$")
    assert not (tmp_path / "out.ply").exists()


@pytest.mark.parametrize("via_link", [False, True], ids=["itself", "through-a-symlink"])
@pytest.mark.parametrize(
    ("kind", "name"), SPECIAL_KINDS + [("directory", "directory")], ids=[k for k, _ in SPECIAL_KINDS] + ["directory"]
)
def test_output_that_is_not_a_regular_file_is_refused_before_writing(tmp_path, rng, capfd, kind, name, via_link):
    """OUT -> a device node was replaced by a regular file (as root, OUT -> /dev/null would replace
    /dev/null): OUT, links followed, must be a regular file or absent, checked before any output."""
    src = write_ply(tmp_path / "in.ply", make_vertices(rng, 5))
    special = make_special_file(tmp_path / ("special.ply" if via_link else "out.ply"), kind)
    out = tmp_path / "out.ply"
    if via_link:
        out.symlink_to(special)
    before = os.lstat(special)
    listing = sorted(p.name for p in tmp_path.iterdir())
    capfd.readouterr()
    assert run_cli("rotate", src, out, *ROT_ARGS) == 1
    if via_link:
        what = rf"it links to .*special\.ply, a {name}, not a regular file"
    else:
        what = "Is a directory" if kind == "directory" else f"Is a {name}, not a regular file"
    one_error_line(capfd.readouterr().err, rf"^quatbatch: error: cannot write .*out\.ply: {what}$")
    after = os.lstat(special)
    assert (after.st_ino, after.st_mode, after.st_rdev) == (before.st_ino, before.st_mode, before.st_rdev)
    assert out.is_symlink() == via_link
    assert sorted(p.name for p in tmp_path.iterdir()) == listing  # no temporary either


def test_failure_mid_file_leaves_out_and_in_unchanged(tmp_path, rng, capfd):
    """An ASCII file that ends early fails after chunks were written: OUT keeps its old bytes."""
    src = write_ply(tmp_path / "in.ply", make_vertices(rng, 30), fmt="ascii")
    head = header_of(src)
    lines = src.read_bytes()[len(head) :].split(b"\n")
    src.write_bytes(head + b"\n".join(lines[:25]))  # 25 of the 30 vertices
    out = tmp_path / "out.ply"
    out.write_bytes(b"previous contents")
    before = sha(src)
    capfd.readouterr()

    assert run_cli("rotate", src, out, *ROT_ARGS, "--chunk-size", 4, "-q") == 1

    one_error_line(
        capfd.readouterr().err,
        r"^quatbatch: error: .*in\.ply: unexpected end of file at line \d+ \(vertex 25\); .*out\.ply left unchanged$",
    )
    assert out.read_bytes() == b"previous contents"
    assert sha(src) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.ply", "out.ply"]


def signal_after_first_chunk(monkeypatch, signum) -> list[int]:
    """Make the command deliver ``signum`` to this process when it starts its second chunk, that
    is once the first chunk is in the temporary file. The list returned gets ``signum`` then."""
    made = cli._transform
    fired: list[int] = []

    def transform_that_signals(*args):
        transform = made(*args)
        calls = 0

        def rotate(v):
            nonlocal calls
            calls += 1
            if calls == 2:
                if signal.getsignal(signum) in (signal.SIG_DFL, None):  # it would end pytest itself
                    pytest.fail(f"signal {signum} is left to its default action")
                fired.append(signum)
                signal.raise_signal(signum)  # a real signal: its handler runs before the next bytecode
            return transform(v)

        return rotate

    monkeypatch.setattr(cli, "_transform", transform_that_signals)
    return fired


#: a real ``quatbatch rotate`` process that stops after its first chunk (once the temporary file
#: holds it), says so on stdout and waits for its stdin, so the test can signal it there.
PAUSING_DRIVER = """
import sys
import threading
from quatbatch import cli
from quatbatch.io import ply
made = cli._transform
def pausing(*args):
    transform, calls = made(*args), []
    def rotate(v):
        calls.append(1)
        if len(calls) == 2:
            print("first chunk written", flush=True)
            sys.stdin.read()
        return transform(v)
    return rotate
cli._transform = pausing
sys.exit(cli.main(sys.argv[1:]))
"""


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGQUIT, signal.SIGUSR1], ids=lambda s: s.name)
def test_signal_mid_way_leaves_out_absent_and_in_intact(tmp_path, rng, signum):
    """A real process, stopped by a signal from outside while it waits after its first chunk:
    SIGTERM, and two whose default action would end it without cleanup (SIGQUIT dumps core)."""
    src = write_ply(tmp_path / "in.ply", make_vertices(rng, 1000), faces=make_faces(rng, 10, 1000))
    before = sha(src)
    out = tmp_path / "out.ply"
    proc = subprocess.Popen(
        [sys.executable, "-c", PAUSING_DRIVER, "rotate", src, out, *ROT_ARGS, "--chunk-size", "100"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline() == "first chunk written\n", proc.stderr.read()
        # the temporary file exists now, with the first chunk in it
        assert any(p.name.endswith(".quatbatch-tmp") for p in tmp_path.iterdir())
        proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 128 + signum
    one_error_line(stderr, rf"^quatbatch: stopped by {signum.name}; nothing was written$")
    assert not out.exists()
    assert sha(src) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.ply"]


def test_ctrl_c_mid_way_leaves_the_old_out(tmp_path, rng, capfd, monkeypatch):
    """SIGINT (Ctrl-C) in this process, after the first chunk is in the temporary file."""
    src = write_ply(tmp_path / "in.ply", make_vertices(rng, 1000))
    before = sha(src)
    out = tmp_path / "out.ply"
    out.write_bytes(b"previous contents")
    fired = signal_after_first_chunk(monkeypatch, signal.SIGINT)
    capfd.readouterr()
    status = run_cli("rotate", src, out, *ROT_ARGS, "--chunk-size", 100, "-q")
    assert fired  # the signal came mid-way
    assert status == 128 + signal.SIGINT
    one_error_line(capfd.readouterr().err, r"^quatbatch: stopped by SIGINT; nothing was written$")
    assert out.read_bytes() == b"previous contents"
    assert sha(src) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.ply", "out.ply"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def _rt(offset: int) -> signal.Signals | int:
    return signal.SIGRTMIN + offset if hasattr(signal, "SIGRTMIN") else signal.SIGUSR2


CAUGHT = [
    ("SIGTERM", signal.SIGTERM),
    ("SIGHUP", signal.SIGHUP),
    ("SIGQUIT", signal.SIGQUIT),
    ("SIGUSR1", signal.SIGUSR1),
    ("SIGUSR2", signal.SIGUSR2),
    ("SIGALRM", signal.SIGALRM),
    ("SIGVTALRM", signal.SIGVTALRM),
    ("SIGXCPU", signal.SIGXCPU),
    ("SIGRTMIN+3", _rt(3)),
]


@pytest.fixture
def default_dispositions():
    """The caught signals at their default action for the test, as a shell starts a command: a
    test run under ``nohup`` inherits SIGHUP ignored, which the CLI rightly leaves alone (the
    ignored case is ``test_an_ignored_signal_stays_ignored``)."""
    previous = {s: signal.signal(s, signal.SIG_DFL) for _, s in CAUGHT if s != signal.SIGINT}
    yield
    for s, handler in previous.items():
        signal.signal(s, handler)


@pytest.mark.usefixtures("default_dispositions")
@pytest.mark.parametrize(("name", "signum"), CAUGHT, ids=[n for n, _ in CAUGHT])
def test_every_catchable_ending_signal_removes_the_temporary(tmp_path, rng, capfd, monkeypatch, name, signum):
    """One policy for every signal that would end the process and can be caught (the README
    promises that only uncatchable kills leave the temporary file): each stops the run with one
    line and 128 + N, OUT keeps its old contents, the handlers are given back afterwards."""
    src = write_ply(tmp_path / "in.ply", make_vertices(rng, 500))
    out = tmp_path / "out.ply"
    out.write_bytes(b"previous contents")
    fired = signal_after_first_chunk(monkeypatch, signum)
    capfd.readouterr()
    status = run_cli("rotate", src, out, *ROT_ARGS, "--chunk-size", 100, "-q")
    assert fired
    assert status == 128 + signum
    one_error_line(capfd.readouterr().err, rf"^quatbatch: stopped by {re.escape(name)}; nothing was written$")
    assert out.read_bytes() == b"previous contents"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.ply", "out.ply"]
    assert signal.getsignal(signum) is signal.SIG_DFL  # given back


@pytest.mark.usefixtures("default_dispositions")
def test_the_signal_policy_is_derived_from_the_platforms_signals():
    """Every catchable signal left at a default action that ends the process, and none other."""
    policy = set(cli._ending_signals())
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1, signal.SIGALRM):
        assert s in policy, s
    if hasattr(signal, "SIGRTMIN"):
        assert set(range(signal.SIGRTMIN, signal.SIGRTMAX + 1)) <= policy
    never = ["SIGKILL", "SIGSTOP", "SIGCHLD", "SIGCONT", "SIGWINCH", "SIGURG", "SIGTSTP", "SIGTTIN", "SIGTTOU"]
    never += ["SIGSEGV", "SIGBUS", "SIGFPE", "SIGILL", "SIGABRT"]  # faults: the default (and faulthandler) keep them
    assert not policy & {getattr(signal, n) for n in never if hasattr(signal, n)}
    assert signal.SIGPIPE not in policy  # Python ignores it: writes to a closed pipe raise instead


@pytest.mark.parametrize(
    "signum", [signal.SIGPIPE, signal.SIGHUP], ids=["SIGPIPE-as-Python-sets-it", "SIGHUP-under-nohup"]
)
def test_an_ignored_signal_stays_ignored(tmp_path, rng, monkeypatch, signum):
    """Python ignores SIGPIPE; nohup ignores SIGHUP for the command: such a signal mid-way leaves
    the run going to its complete output, as without quatbatch's handlers."""
    previous = signal.signal(signum, signal.SIG_IGN)
    try:
        src = write_ply(tmp_path / "in.ply", make_vertices(rng, 500))
        made = cli._transform
        sent = []

        def transform_that_signals(*args):
            transform = made(*args)

            def rotate(v):
                if not sent:
                    sent.append(signal.getsignal(signum))
                    signal.raise_signal(signum)
                return transform(v)

            return rotate

        monkeypatch.setattr(cli, "_transform", transform_that_signals)
        assert run_cli("rotate", src, tmp_path / "out.ply", *ROT_ARGS, "--chunk-size", 100, "-q") == 0
        assert sent == [signal.SIG_IGN]
        assert signal.getsignal(signum) is signal.SIG_IGN
    finally:
        signal.signal(signum, previous)
    assert plyfile.PlyData.read(str(tmp_path / "out.ply"))["vertex"].count == 500
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.ply", "out.ply"]


def test_quiet_prints_nothing_and_the_summary_otherwise(tmp_path, rng, capfd):
    np.save(tmp_path / "in.npy", rng.normal(size=(7, 3)))
    capfd.readouterr()
    assert run_cli("rotate", tmp_path / "in.npy", tmp_path / "a.npy", *ROT_ARGS, "--quiet") == 0
    assert capfd.readouterr() == ("", "")
    assert run_cli("rotate", tmp_path / "in.npy", tmp_path / "b.npy", *ROT_ARGS) == 0
    captured = capfd.readouterr()
    summary = re.escape(
        f"quatbatch: rotated 7 points (x, y, z) from {tmp_path / 'in.npy'} into {tmp_path / 'b.npy'} in "
    )
    assert captured.out == "" and re.fullmatch(summary + r"\d+\.\d\d s\n", captured.err), captured.err


# -------------------------------------------------------------------------------------------
# Errors: one line, a nonzero status, no traceback, no output file
# -------------------------------------------------------------------------------------------


def _ply_text(*lines) -> bytes:
    return ("\n".join(lines) + "\n").encode()


def _npy_bytes(header: str, data: bytes = b"") -> bytes:
    """A version 1.0 .npy file with this header dictionary, whatever it says."""
    text = header.encode() + b" " * (-(10 + len(header) + 1) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(text).to_bytes(2, "little") + text + data


BAD_FILES = {
    "xy_only.ply": _ply_text(
        "ply", "format ascii 1.0", "element vertex 1", "property float x", "property float y", "end_header", "1 2"
    ),
    "no_vertex.ply": _ply_text("ply", "format ascii 1.0", "element point 1", "property float x", "end_header", "1"),
    "bad_type.ply": _ply_text("ply", "format ascii 1.0", "element vertex 1", "property flaot x", "end_header"),
    "not_ply.ply": b"OFF\n3 1 0\n",
    "no_end_header.ply": _ply_text("ply", "format binary_little_endian 1.0", "element vertex 1", "property float x"),
    "int_coords.ply": _ply_text(
        "ply", "format ascii 1.0", "element vertex 1", *(f"property int {c}" for c in "xyz"), "end_header", "1 2 3"
    ),
    "half_normals.ply": _ply_text(
        "ply",
        "format ascii 1.0",
        "element vertex 1",
        *(f"property float {c}" for c in ("x", "y", "z", "nx", "ny")),
        "end_header",
        "1 2 3 0 1",
    ),
    "list_vertex.ply": _ply_text(
        "ply",
        "format ascii 1.0",
        "element vertex 1",
        *(f"property float {c}" for c in "xyz"),
        "property list uchar int extra",
        "end_header",
        "1 2 3 1 7",
    ),
    "short_row.ply": _ply_text(
        "ply",
        "format ascii 1.0",
        "element vertex 2",
        *(f"property float {c}" for c in "xyz"),
        "end_header",
        "1 2 3",
        "4 5",
    ),
    "word.ply": _ply_text(
        "ply", "format ascii 1.0", "element vertex 1", *(f"property float {c}" for c in "xyz"), "end_header", "1 two 3"
    ),
    "truncated.ply": _ply_text(
        "ply",
        "format binary_little_endian 1.0",
        "element vertex 100",
        *(f"property float {c}" for c in "xyz"),
        "end_header",
    )
    + bytes(12 * 99),
    "faces_first.ply": _ply_text(
        "ply",
        "format binary_little_endian 1.0",
        "element face 1",
        "property list uchar int vertex_indices",
        "element vertex 1",
        *(f"property float {c}" for c in "xyz"),
        "end_header",
    )
    + bytes(13 + 12),
    "points.xyz": b"1 2 3\n",
    "not_npy.npy": b"1 2 3\n",
    "negative_count.ply": _ply_text(
        "ply", "format ascii 1.0", "element vertex -5", *(f"property float {c}" for c in "xyz"), "end_header"
    ),
    "negative_faces.ply": _ply_text(
        "ply",
        "format binary_little_endian 1.0",
        "element vertex 1",
        *(f"property float {c}" for c in "xyz"),
        "element face -1",
        "property list uchar int vertex_indices",
        "end_header",
    )
    + bytes(12),
    "repeated_property.ply": _ply_text(
        "ply",
        "format ascii 1.0",
        "element vertex 1",
        "property float x",
        "property float x",
        "property float y",
        "property float z",
        "end_header",
        "1 2 3 4",
    ),
    "repeated_element.ply": _ply_text(
        "ply",
        "format ascii 1.0",
        "element vertex 1",
        *(f"property float {c}" for c in "xyz"),
        "element vertex 1",
        *(f"property float {c}" for c in "xyz"),
        "end_header",
        "1 2 3",
        "4 5 6",
    ),
    "negative_shape.npy": _npy_bytes("{'descr': '<f8', 'fortran_order': False, 'shape': (-5, 3), }"),
}
BAD_ARRAYS = {
    "four_columns.npy": np.zeros((10, 4)),
    "ints.npy": np.zeros((10, 3), dtype=np.int64),
    "scalar.npy": np.float64(1.0),
    "fortran_3d.npy": np.asfortranarray(np.zeros((2, 4, 3))),
}

#: (name, argv after "rotate" with IN/OUT placeholders, exit status, the whole stderr line)
ERRORS = [
    (
        "missing_file",
        ["{d}/missing.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"^quatbatch: error: cannot read .*missing\.ply: No such file or directory$",
    ),
    (
        "directory",
        ["{d}/dir.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"^quatbatch: error: cannot read .*dir\.ply: Is a directory$",
    ),
    (
        "no_z",
        ["{d}/xy_only.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"xy_only\.ply: vertex element has no z \(properties: x, y\)$",
    ),
    (
        "no_vertex",
        ["{d}/no_vertex.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"no_vertex\.ply: no 'vertex' element \(elements: point\)$",
    ),
    (
        "bad_type",
        ["{d}/bad_type.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"bad_type\.ply: malformed PLY header: line 4: field type 'flaot' not in",
    ),
    (
        "not_ply",
        ["{d}/not_ply.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"not_ply\.ply: malformed PLY header: line 1: expected 'ply'$",
    ),
    (
        "no_end_header",
        ["{d}/no_end_header.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"no_end_header\.ply: malformed PLY header: line 5: early end-of-file$",
    ),
    (
        "int_coords",
        ["{d}/int_coords.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"int_coords\.ply: vertex property 'x' is int32; quatbatch rotates float or double properties only$",
    ),
    (
        "half_normals",
        ["{d}/half_normals.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"half_normals\.ply: vertex element has nx, ny but no nz$",
    ),
    (
        "list_vertex",
        ["{d}/list_vertex.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"list_vertex\.ply: vertex property 'extra' is a list; quatbatch rotates scalar properties only$",
    ),
    (
        "short_row",
        ["{d}/short_row.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"short_row\.ply: line 9: expected 3 vertex values, got 2; .*out\.ply left unchanged$",
    ),
    (
        "word",
        ["{d}/word.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"word\.ply: line 8: y is 'two', not a number; .*out\.ply left unchanged$",
    ),
    (
        "truncated",
        ["{d}/truncated.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"truncated\.ply: truncated: the header declares 100 vertices \(\d+ bytes with the header\) but the file has \d+ bytes$",
    ),
    (
        "faces_first",
        ["{d}/faces_first.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"faces_first\.ply: element 'face', which has list properties, comes before 'vertex'",
    ),
    (
        "extension",
        ["{d}/points.xyz", "{out}.xyz", *ROT_ARGS],
        1,
        r"points\.xyz: unsupported file type '\.xyz'; expected one of \.ply, \.npy, \.las, \.laz$",
    ),
    ("not_npy", ["{d}/not_npy.npy", "{out}.npy", *ROT_ARGS], 1, r"not_npy\.npy: not a valid \.npy file: "),
    (
        "negative_count",
        ["{d}/negative_count.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"negative_count\.ply: malformed PLY header: line 3: element 'vertex' has a negative count \(-5\)$",
    ),
    (
        "negative_faces",
        ["{d}/negative_faces.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"negative_faces\.ply: malformed PLY header: line 7: element 'face' has a negative count \(-1\)$",
    ),
    (
        "repeated_property",
        ["{d}/repeated_property.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"repeated_property\.ply: malformed PLY header: line 5: element 'vertex' has two properties named 'x'$",
    ),
    (
        "repeated_element",
        ["{d}/repeated_element.ply", "{out}.ply", *ROT_ARGS],
        1,
        r"repeated_element\.ply: malformed PLY header: line 7: a second element named 'vertex'$",
    ),
    (
        "npy_negative_shape",
        ["{d}/negative_shape.npy", "{out}.npy", *ROT_ARGS],
        1,
        r"negative_shape\.npy: not a valid \.npy file: its shape \(-5, 3\) has a negative dimension$",
    ),
    (
        "npy_shape",
        ["{d}/four_columns.npy", "{out}.npy", *ROT_ARGS],
        1,
        r"four_columns\.npy: expected an array of shape \(\.\.\., 3\), got \(10, 4\)$",
    ),
    (
        "npy_scalar",
        ["{d}/scalar.npy", "{out}.npy", *ROT_ARGS],
        1,
        r"scalar\.npy: expected an array of shape \(\.\.\., 3\), got \(\)$",
    ),
    (
        "npy_dtype",
        ["{d}/ints.npy", "{out}.npy", *ROT_ARGS],
        1,
        r"ints\.npy: expected a float16, float32 or float64 array, got int64$",
    ),
    (
        "npy_fortran_3d",
        ["{d}/fortran_3d.npy", "{out}.npy", *ROT_ARGS],
        1,
        r"fortran_3d\.npy: a Fortran-ordered array of shape \(2, 4, 3\); quatbatch reads those only in 2-D$",
    ),
    (
        "zero_quat",
        ["{good}", "{out}.ply", "--quat", "0,0,0,0"],
        2,
        r"^quatbatch rotate: error: argument --quat: the zero quaternion 0,0,0,0 is not a rotation$",
    ),
    (
        "zero_axis",
        ["{good}", "{out}.ply", "--axis-angle", "0,0,0,1"],
        2,
        r"^quatbatch rotate: error: argument --axis-angle: the axis 0,0,0 has no direction$",
    ),
    (
        "two_rotations",
        ["{good}", "{out}.ply", *ROT_ARGS, "--euler-zxz", "1,2,3"],
        2,
        r"^quatbatch rotate: error: argument --euler-zxz: not allowed with argument --quat$",
    ),
    (
        "no_rotation",
        ["{good}", "{out}.ply"],
        2,
        r"^quatbatch rotate: error: one of the arguments --quat --axis-angle --euler-zxz --matrix is required$",
    ),
    (
        "quat_count",
        ["{good}", "{out}.ply", "--quat", "1,2,3"],
        2,
        r"^quatbatch rotate: error: argument --quat: expected 4 finite numbers W,X,Y,Z, got '1,2,3'$",
    ),
    (
        "quat_nan",
        ["{good}", "{out}.ply", "--quat", "1,nan,0,0"],
        2,
        r"argument --quat: expected 4 finite numbers W,X,Y,Z, got '1,nan,0,0'$",
    ),
    (
        "quat_word",
        ["{good}", "{out}.ply", "--quat", "one,0,0,0"],
        2,
        r"argument --quat: expected 4 finite numbers W,X,Y,Z, got 'one,0,0,0'$",
    ),
    (
        "euler_count",
        ["{good}", "{out}.ply", "--euler-zxz", "1,2"],
        2,
        r"argument --euler-zxz: expected 3 finite numbers PHI,THETA,PSI, got '1,2'$",
    ),
    (
        "quat_missing_value",
        ["{good}", "{out}.ply", "--quat"],
        2,
        r"^quatbatch rotate: error: argument --quat: expected one argument$",
    ),
    (
        "degrees_with_quat",
        ["{good}", "{out}.ply", *ROT_ARGS, "--degrees"],
        2,
        r"argument --degrees: applies to --axis-angle and --euler-zxz, not to --quat$",
    ),
    (
        "method",
        ["{good}", "{out}.ply", *ROT_ARGS, "--method", "slerp"],
        2,
        r"argument --method: invalid choice: 'slerp' \(choose from '?sandwich'?, '?rodrigues'?, '?matrix'?\)$",
    ),
    (
        "dtype",
        ["{good}", "{out}.ply", *ROT_ARGS, "--dtype", "float16"],
        2,
        r"argument --dtype: invalid choice: 'float16'",
    ),
    ("device", ["{good}", "{out}.ply", *ROT_ARGS, "--device", "tpu"], 2, r"argument --device: invalid choice: 'tpu'"),
    (
        "chunk_size",
        ["{good}", "{out}.ply", *ROT_ARGS, "--chunk-size", "0"],
        2,
        r"argument --chunk-size: expected a positive integer, got '0'$",
    ),
    (
        "threads",
        ["{good}", "{out}.ply", *ROT_ARGS, "--threads", "two"],
        2,
        r"argument --threads: expected a positive integer, got 'two'$",
    ),
    (
        "unknown_option",
        ["{good}", "{out}.ply", *ROT_ARGS, "--fast"],
        2,
        r"^quatbatch rotate: error: unrecognized arguments: --fast$",
    ),
    (
        "out_is_in",
        ["{good}", "{good}", *ROT_ARGS],
        2,
        r"^quatbatch rotate: error: OUT .*good\.ply is IN .*good\.ply; pass --in-place to rewrite it$",
    ),
    (
        "out_hard_link",
        ["{good}", "{d}/hardlink.ply", *ROT_ARGS],
        2,
        r"OUT .*hardlink\.ply is IN .*good\.ply; pass --in-place",
    ),
    (
        "out_missing",
        ["{good}", *ROT_ARGS],
        2,
        r"^quatbatch rotate: error: the following arguments are required: OUT \(or --in-place to rewrite IN\)$",
    ),
    (
        "in_place_other_out",
        ["{good}", "{out}.ply", *ROT_ARGS, "--in-place"],
        2,
        r"argument --in-place: rewrites IN itself, but OUT .*out\.ply is another file$",
    ),
    (
        "out_format",
        ["{good}", "{out}.npy", *ROT_ARGS],
        2,
        r"OUT .*out\.npy must be a \.ply file like IN; quatbatch does not convert formats$",
    ),
    (
        "out_dir",
        ["{good}", "{d}/nowhere/out.ply", *ROT_ARGS],
        1,
        r"^quatbatch: error: cannot write .*nowhere/out\.ply: directory .*nowhere does not exist$",
    ),
]
if not HAS_CUDA:
    ERRORS.append(
        (
            "no_cuda",
            ["{good}", "{out}.ply", *ROT_ARGS, "--device", "cuda"],
            1,
            r"^quatbatch: error: --device cuda: CUDA is not available \(",
        )
    )


@pytest.fixture
def bad_inputs(tmp_path, rng):
    for name, data in BAD_FILES.items():
        (tmp_path / name).write_bytes(data)
    for name, array in BAD_ARRAYS.items():
        np.save(tmp_path / name, array)
    (tmp_path / "dir.ply").mkdir()
    good = write_ply(tmp_path / "good.ply", make_vertices(rng, 5))
    os.link(good, tmp_path / "hardlink.ply")
    return tmp_path


def _argv(template, d: Path) -> list[str]:
    return [a.format(d=d, out=d / "out", good=d / "good.ply") for a in template]


@pytest.mark.parametrize(("argv", "status", "message"), [e[1:] for e in ERRORS], ids=[e[0] for e in ERRORS])
def test_error_message(bad_inputs, capfd, argv, status, message):
    listing = sorted(p.name for p in bad_inputs.iterdir())
    capfd.readouterr()
    assert run_cli("rotate", *_argv(argv, bad_inputs)) == status
    captured = capfd.readouterr()
    one_error_line(captured.err, message)
    assert captured.out == ""
    assert sorted(p.name for p in bad_inputs.iterdir()) == listing  # no OUT, no temporary


@pytest.mark.parametrize("case", ["missing_file", "zero_quat"])
def test_error_from_a_real_process(bad_inputs, case):
    """The same messages from the installed entry point: one line, the status, no traceback."""
    _, argv, status, message = next(e for e in ERRORS if e[0] == case)
    result = run_subprocess("rotate", *_argv(argv, bad_inputs))
    assert result.returncode == status
    one_error_line(result.stderr, message)


def test_top_level_usage_errors(capfd):
    assert run_cli() == 2
    one_error_line(capfd.readouterr().err, r"^quatbatch: error: the following arguments are required: COMMAND$")
    assert run_cli("spin") == 2
    one_error_line(capfd.readouterr().err, r"^quatbatch: error: argument COMMAND: invalid choice: 'spin'")
    assert run_cli("--version") == 0
    assert capfd.readouterr().out.strip() == f"quatbatch {qb.__version__}"


# -------------------------------------------------------------------------------------------
# Real processes: the module, the console script, peak memory
# -------------------------------------------------------------------------------------------


#: ``quatbatch rotate ...`` as the console script runs it, with the import of Warp (which the
#: command starts once its signal handling is in place) announced on stdout and slowed, so the
#: test can press Ctrl-C then.
SLOW_START_DRIVER = """
import sys, time
class SlowWarp:
    def find_spec(self, name, path=None, target=None):
        if name == "warp":
            print("importing warp", flush=True)
            time.sleep(60)
        return None
sys.meta_path.insert(0, SlowWarp())
from importlib.metadata import entry_points
(script,) = [e for e in entry_points(group="console_scripts") if e.name == "quatbatch"]
sys.exit(script.load()())
"""


def test_ctrl_c_while_starting_exits_quietly_with_status_130(tmp_path, rng):
    """Ctrl-C in the first half second, while numpy and Warp import, printed a 20-40 line
    traceback when the console script imported them before any of quatbatch's code could catch it."""
    src = write_ply(tmp_path / "in.ply", make_vertices(rng, 5))
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_START_DRIVER, "rotate", src, tmp_path / "out.ply", *ROT_ARGS],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline() == "importing warp\n", proc.stderr.read()
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait()
    one_error_line(stderr, r"^quatbatch: stopped by SIGINT while starting; nothing was written$")
    assert proc.returncode == 130
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.ply"]


def test_sigterm_while_starting_is_caught_too(tmp_path, rng):
    """The command's signal policy is in place before its imports: SIGTERM then is one line and 143."""
    src = write_ply(tmp_path / "in.ply", make_vertices(rng, 5))
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_START_DRIVER, "rotate", src, tmp_path / "out.ply", *ROT_ARGS],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline() == "importing warp\n", proc.stderr.read()
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait()
    one_error_line(stderr, r"^quatbatch: stopped by SIGTERM while starting; nothing was written$")
    assert proc.returncode == 128 + signal.SIGTERM
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.ply"]


def test_ctrl_c_while_starting_in_process(monkeypatch, capfd):
    """The same in this process: a real SIGINT while the command imports its libraries."""

    def interrupted():
        signal.raise_signal(signal.SIGINT)
        time.sleep(0)  # the handler runs here at the latest

    monkeypatch.setattr(cli, "_import_libraries", interrupted)
    capfd.readouterr()
    try:
        status = run_cli("rotate", "in.ply", "out.ply", *ROT_ARGS)
    except BaseException as e:  # uncaught, it would stop the whole test session
        pytest.fail(f"{type(e).__name__} went through cli.main")
    assert status == 130
    one_error_line(capfd.readouterr().err, r"^quatbatch: stopped by SIGINT while starting; nothing was written$")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_ctrl_c_while_starting_that_a_library_swallows(monkeypatch, capfd):
    """torch's C code imports numpy and clears whatever error that raises: a Ctrl-C at that
    moment was lost and the command ran on (exit 0). The command remembers it and stops."""

    def import_that_swallows():
        try:
            signal.raise_signal(signal.SIGINT)
            time.sleep(0)  # the handler runs here at the latest
        except BaseException:
            pass

    monkeypatch.setattr(cli, "_import_libraries", import_that_swallows)
    capfd.readouterr()
    assert run_cli("rotate", "in.ply", "out.ply", *ROT_ARGS) == 130
    one_error_line(capfd.readouterr().err, r"^quatbatch: stopped by SIGINT while starting; nothing was written$")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_ctrl_c_before_the_command_installs_its_handlers(monkeypatch, capfd):
    """A KeyboardInterrupt that reaches cli.main before its signal policy is in place (or in a
    thread, where there is none) is one line and 130 too, never a traceback."""

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    capfd.readouterr()
    try:
        status = run_cli("rotate", "in.ply", "out.ply", *ROT_ARGS)
    except KeyboardInterrupt:  # uncaught, it would stop the whole test session
        pytest.fail("the KeyboardInterrupt went through cli.main")
    assert status == 130
    one_error_line(capfd.readouterr().err, r"^quatbatch: stopped by SIGINT; nothing was written$")


def test_console_script_on_a_binary_ply(tmp_path, rng):
    """The installed ``quatbatch`` command, as a user runs it."""
    script = shutil.which("quatbatch", path=os.path.dirname(sys.executable))
    if script is None:
        pytest.skip("the quatbatch console script is not installed next to this Python")
    vertices = make_vertices(rng, 2_000)
    src = write_ply(tmp_path / "in.ply", vertices, faces=make_faces(rng, 50, 2_000))
    out = tmp_path / "out.ply"
    result = subprocess.run(
        [script, "rotate", src, out, "--axis-angle", "1,1,0,-30", "--degrees", "--chunk-size", "300"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    # the summary line alone: no progress bar, since stderr is not a terminal
    summary = re.escape(f"quatbatch: rotated 2,000 points (x, y, z; nx, ny, nz) from {src} into {out} in ")
    assert re.fullmatch(summary + r"\d+\.\d\d s\n", result.stderr), result.stderr
    assert result.stdout == ""
    r = Rotation.from_rotvec(np.array([1, 1, 0]) / math.sqrt(2) * math.radians(-30))
    b = plyfile.PlyData.read(str(out))
    assert_points(xyz(b["vertex"]), expected(xyz(vertices), r, np.float32))
    assert_points(xyz(b["vertex"], ("nx", "ny", "nz")), expected(xyz(vertices, ("nx", "ny", "nz")), r, np.float32))


#: a CPU run of the command in a fresh process, which then says whether torch was imported
TORCH_PROBE = """
import sys
from quatbatch import cli
status = cli.main(sys.argv[1:])
print("torch imported" if "torch" in sys.modules else "no torch")
sys.exit(status)
"""


def test_a_cpu_run_never_imports_torch(tmp_path, rng):
    """The command rotates on quatbatch.numpy: on the CPU, torch is never imported (it would cost
    1.5 s of a 1 s run), not for PLY, .npy, several files, nor for an error."""
    ply_in = write_ply(tmp_path / "in.ply", make_vertices(rng, 50), faces=make_faces(rng, 5, 50))
    np.save(tmp_path / "in.npy", rng.normal(size=(20, 3)).astype(np.float32))
    runs = [
        (["rotate", ply_in, tmp_path / "out.ply", *ROT_ARGS], 0),
        (["rotate", tmp_path / "in.npy", tmp_path / "out.npy", "--euler-zxz", "1,2,3", "--frame"], 0),
        (["rotate", ply_in, tmp_path / "in.npy", "--out-dir", tmp_path / "dir", "--axis-angle", "0,0,1,1"], 0),
        (["rotate", tmp_path / "missing.ply", tmp_path / "out2.ply", *ROT_ARGS], 1),
    ]
    for argv, status in runs:
        result = subprocess.run(
            [sys.executable, "-c", TORCH_PROBE, *map(str, argv)], capture_output=True, text=True, timeout=120
        )
        assert result.returncode == status, result.stderr
        assert result.stdout == "no torch\n", (argv, result.stdout)
    # the outputs are the rotation (against SciPy), so the probe ran the real command
    out = plyfile.PlyData.read(str(tmp_path / "out.ply"))["vertex"]
    vertices = plyfile.PlyData.read(str(ply_in))["vertex"]
    assert_points(xyz(out), expected(xyz(vertices), ROT, np.float32))


#: runs a command and prints its own peak resident set. A small process (python -S, ~10 MB) must
#: start it: Linux carries the parent's resident set into a forked child's ru_maxrss, so a child
#: of this test process (hundreds of MB, torch loaded) would report at least that much.
RSS_LAUNCHER = """
import os, subprocess, sys
proc = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
_, status, usage = os.wait4(proc.pid, 0)
err = proc.stderr.read().decode()
print(os.waitstatus_to_exitcode(status), usage.ru_maxrss * 1024)
sys.stderr.write(err)
"""


def _peak_rss_bytes(argv) -> int:
    """Run a command and return its own peak resident set, through ``RSS_LAUNCHER``."""
    result = subprocess.run(
        [sys.executable, "-S", "-c", RSS_LAUNCHER, *map(str, argv)], capture_output=True, text=True, timeout=300
    )
    status, peak = map(int, result.stdout.split())
    assert status == 0, result.stderr
    return peak


def test_the_launcher_reports_the_childs_own_peak_not_this_process():
    ballast = np.ones(40_000_000)  # 320 MB in this process
    assert _peak_rss_bytes([sys.executable, "-S", "-c", "pass"]) < 100e6
    del ballast


def test_peak_memory_stays_within_150_mb_of_a_process_with_warp_loaded(tmp_path):
    """The issue's bound, 150 MB over a bare start: a large run (2M points here; the chunk bounds
    memory, so 10M is the same) against ``import quatbatch.numpy`` plus ``warp.init()``. Warp's
    initialisation maps its shared libraries (warp.so, and warp-clang.so with LLVM): 100 to 215 MB
    of resident, file-backed pages on this VM depending on how much of them the page cache holds
    (a freshly installed venv has all of them cached, so CI saw 215 MB), which the run does not
    allocate and which no bound on the run's own memory can include. The kernels are built first:
    a machine's first run also compiles them in-process (Clang's peak, once per machine).
    benchmarks/endtoend.py reports the figure against the bare import itself."""
    rng = np.random.default_rng(3)
    warm = write_ply(tmp_path / "warm.ply", make_vertices(rng, 1_000, VERTEX_DTYPE[:3]))
    _peak_rss_bytes([sys.executable, "-m", "quatbatch", "rotate", warm, tmp_path / "warm-out.ply", *ROT_ARGS, "-q"])
    src = write_ply(tmp_path / "in.ply", make_vertices(rng, 2_000_000, VERTEX_DTYPE[:3]))
    loaded = _peak_rss_bytes(
        [sys.executable, "-c", "import quatbatch.numpy, warp; warp.config.quiet = True; warp.init()"]
    )
    run = _peak_rss_bytes([sys.executable, "-m", "quatbatch", "rotate", src, tmp_path / "out.ply", *ROT_ARGS, "-q"])
    assert run - loaded < 150e6, (loaded, run)


def test_peak_memory_is_bounded_by_the_chunk_not_the_file(tmp_path):
    """A 4M-vertex file (108 MB) in chunks of 100k: the run's peak RSS stays within half the
    file's size of a run on a 1,000-vertex file; the same run with one chunk for the whole file
    exceeds it, so the check would catch a reader that loads the file."""
    rng = np.random.default_rng(6)
    n, chunk = 4_000_000, 100_000
    dtype = VERTEX_DTYPE[:9]  # x y z nx ny nz red green blue: 27 bytes a vertex
    vertices = make_vertices(rng, n, dtype)
    big = write_ply(tmp_path / "big.ply", vertices)
    small = write_ply(tmp_path / "small.ply", vertices[:1000])
    size = big.stat().st_size
    assert size > 100e6

    def peak(src, out, chunk_size):
        argv = [sys.executable, "-m", "quatbatch.cli", "rotate", src, out, *ROT_ARGS, "--chunk-size", chunk_size, "-q"]
        return _peak_rss_bytes([str(a) for a in argv])

    baseline = peak(small, tmp_path / "small-out.ply", chunk)
    streamed = peak(big, tmp_path / "big-out.ply", chunk)
    assert streamed - baseline < size / 2, (baseline, streamed, size)

    out = plyfile.PlyData.read(str(tmp_path / "big-out.ply"), mmap="r")
    q64 = torch.tensor(ROT.as_quat(scalar_first=True), dtype=torch.float64)
    for names in (("x", "y", "z"), ("nx", "ny", "nz")):
        ref = qb.rotate(q64, torch.from_numpy(xyz(vertices, names).astype(np.float64))).numpy().astype(np.float32)
        assert_points(xyz(out["vertex"], names), ref)
    for name in ("red", "green", "blue"):
        assert np.array_equal(out["vertex"][name], vertices[name])
    del out

    whole = peak(big, tmp_path / "whole-out.ply", n)
    assert whole - baseline > size / 2, (baseline, whole, size)  # the check can fail
    for p in tmp_path.glob("*.ply"):
        p.unlink()
