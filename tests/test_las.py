"""``quatbatch rotate`` on LAS and LAZ files: world coordinates, every other byte kept, the grid.

The files are written here with laspy's chunked writer (point formats 0, 3, 6, 7 and a waveform
format; extra bytes, VLRs, an EVLR; LAS and LAZ). Expected points come from SciPy's ``Rotation``
in float64 on the input's world coordinates; the output's are within half a grid step of them.
Everything else is compared as raw bytes read here from the files, by offsets the LAS
specification gives, so laspy's own parsing is not what is checked.
"""

from __future__ import annotations

import os
import re
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quatbatch import cli
from quatbatch.io import las as qlas

laspy = pytest.importorskip("laspy")

ROT_ARGS = ["--quat", "0.3,-0.5,0.7,0.2"]
ROT = Rotation.from_quat([0.3, -0.5, 0.7, 0.2], scalar_first=True)
LAZ = laspy.LazBackend.Lazrs.is_available() or laspy.LazBackend.LazrsParallel.is_available()
needs_laz = pytest.mark.skipif(not LAZ, reason="lazrs is not installed")


def run_cli(*args) -> int:
    return cli.main([str(a) for a in args])


def write_las(
    path: Path,
    rng,
    point_format: int,
    version: str,
    n: int = 3000,
    *,
    scale=0.01,
    offsets=(500_000.0, 4_000_000.0, 0.0),
    low=(500_000.0, 4_000_000.0, 0.0),
    high=(501_000.0, 4_001_000.0, 120.0),
    extra: bool = False,
    compress: bool = False,
) -> Path:
    """A LAS/LAZ file as laspy writes it (chunk by chunk), every field random, with VLRs (and an
    EVLR from LAS 1.4 on); ``extra`` adds extra-bytes dimensions."""
    header = laspy.LasHeader(point_format=point_format, version=version)
    header.scales = np.full(3, scale) if np.isscalar(scale) else np.asarray(scale)
    header.offsets = np.asarray(offsets, np.float64)
    if extra:
        header.add_extra_dim(laspy.ExtraBytesParams(name="temperature", type=np.float32, description="deg C"))
        header.add_extra_dim(laspy.ExtraBytesParams(name="tag", type=np.uint16))
        header.add_extra_dim(laspy.ExtraBytesParams(name="triple", type="3f8"))
    header.vlrs.append(laspy.VLR(user_id="quatbatch", record_id=7, description="a test VLR", record_data=b"hello"))
    header.vlrs.append(laspy.vlrs.known.WktCoordinateSystemVlr('PROJCS["WGS 84 / UTM zone 32N"]'))
    points = laspy.ScaleAwarePointRecord.zeros(n, header=header)
    for name in points.array.dtype.names:  # the raw fields (bit fields are inside bytes of them)
        a = points.array[name]
        if a.dtype.kind == "f":
            a[...] = rng.normal(size=a.shape)
        elif a.dtype.kind in "iu":
            info = np.iinfo(a.dtype)
            a[...] = rng.integers(info.min, info.max, size=a.shape, endpoint=True, dtype=a.dtype)
    points.x = rng.uniform(low[0], high[0], n)
    points.y = rng.uniform(low[1], high[1], n)
    points.z = rng.uniform(low[2], high[2], n)
    with laspy.open(path, mode="w", header=header, do_compress=compress) as writer:
        for start in range(0, n, 1100):
            writer.write_points(points[start : start + 1100])
        if header.version.minor >= 4:
            evlrs = laspy.vlrs.vlrlist.VLRList()
            evlrs.append(laspy.VLR(user_id="quatbatch", record_id=9, description="an EVLR", record_data=b"e" * 300))
            writer.write_evlrs(evlrs)
    return path


# -------------------------------------------------------------------------------------------
# Reading the files' bytes by the specification
# -------------------------------------------------------------------------------------------


def header_bytes(path: Path) -> bytes:
    data = path.read_bytes()
    return data[: int.from_bytes(data[94:96], "little")]


def scales_offsets(path: Path) -> tuple[np.ndarray, np.ndarray]:
    values = struct.unpack("<6d", path.read_bytes()[131:179])
    return np.array(values[:3]), np.array(values[3:])


def bounds(path: Path) -> tuple[np.ndarray, np.ndarray]:
    values = struct.unpack("<6d", path.read_bytes()[179:227])  # max x, min x, max y, ...
    return np.array(values[1::2]), np.array(values[0::2])


def vlrs(path: Path) -> list[bytes]:
    """Every VLR, its 54-byte header and data, but a LAZ file's compressor VLR."""
    data = path.read_bytes()
    pos, out = int.from_bytes(data[94:96], "little"), []
    for _ in range(int.from_bytes(data[100:104], "little")):
        length = int.from_bytes(data[pos + 20 : pos + 22], "little")
        record = data[pos : pos + 54 + length]
        if record[2:18].rstrip(b"\0") != b"laszip encoded":
            out.append(record)
        pos += 54 + length
    return out


def evlrs(path: Path) -> bytes:
    data = path.read_bytes()
    if data[25] < 4:  # the minor version: EVLRs came with LAS 1.4
        return b""
    start = int.from_bytes(data[235:243], "little")
    return data[start:] if start else b""


def world(path: Path) -> np.ndarray:
    las = laspy.read(path)
    return np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], axis=-1)


def records(path: Path) -> np.ndarray:
    return laspy.read(path).points.array


def other_fields_equal(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype
    others = [n for n in a.dtype.names if n not in ("X", "Y", "Z")]
    assert others
    for name in others:
        assert a[name].tobytes() == b[name].tobytes(), name


#: header bytes quatbatch may change: the scales and offsets, and the bounds
SCALES_OFFSETS, BOUNDS = slice(131, 179), slice(179, 227)
#: in a LAZ file of LAS 1.4, where its EVLRs start (after the compressed points)
EVLR_START = slice(235, 243)


def assert_header_kept(a: bytes, b: bytes, *, grid_kept: bool, compressed: bool) -> None:
    changing = [BOUNDS] + ([] if grid_kept else [SCALES_OFFSETS]) + ([EVLR_START] if compressed else [])
    assert len(a) == len(b)
    keep = np.ones(len(a), dtype=bool)
    for part in changing:
        keep[part] = False
    different = [i for i in np.flatnonzero(keep) if a[i] != b[i]]
    assert not different, f"header bytes {different} changed"


CASES = [
    pytest.param(0, "1.2", False, False, id="pf0-1.2"),
    pytest.param(3, "1.2", False, False, id="pf3-1.2"),
    pytest.param(6, "1.4", True, False, id="pf6-1.4-extra-bytes"),
    pytest.param(7, "1.4", False, False, id="pf7-1.4"),
    pytest.param(1, "1.1", False, False, id="pf1-1.1"),
    pytest.param(3, "1.2", False, True, id="pf3-1.2-laz", marks=needs_laz),
    pytest.param(7, "1.4", True, True, id="pf7-1.4-laz-extra-bytes", marks=needs_laz),
]


@pytest.mark.parametrize(("fmt", "version", "extra", "compress"), CASES)
def test_las_rotates_world_coordinates_and_keeps_every_other_byte(tmp_path, rng, fmt, version, extra, compress):
    suffix = ".laz" if compress else ".las"
    src = write_las(tmp_path / f"in{suffix}", rng, fmt, version, extra=extra, compress=compress)
    out = tmp_path / f"out{suffix}"
    before = src.read_bytes()
    assert run_cli("rotate", src, out, *ROT_ARGS, "--chunk-size", 700, "-q") == 0
    assert src.read_bytes() == before

    expected = ROT.apply(world(src))
    got = world(out)
    scales, offsets = scales_offsets(out)
    assert (scales == scales_offsets(src)[0]).all()
    assert (np.abs(got - expected) <= scales / 2 * (1 + 1e-6)).all()  # the nearest grid point
    other_fields_equal(records(src), records(out))
    assert vlrs(out) == vlrs(src) and len(vlrs(src)) >= 2 + extra
    assert evlrs(out) == evlrs(src)
    assert (evlrs(src) != b"") == (version == "1.4")
    grid_kept = bool((offsets == scales_offsets(src)[1]).all())
    assert grid_kept  # scale 0.01: the rotated tile fits the input's int32 grid
    assert_header_kept(header_bytes(src), header_bytes(out), grid_kept=grid_kept, compressed=compress)
    low, high = bounds(out)
    np.testing.assert_array_equal(low, got.min(axis=0))
    np.testing.assert_array_equal(high, got.max(axis=0))
    assert laspy.read(out).header.are_points_compressed == compress


@pytest.mark.parametrize(
    ("fmt", "version", "scale", "compress"),
    [
        pytest.param(3, "1.2", 0.01, False, id="las-grid-kept"),
        pytest.param(6, "1.4", 0.001, False, id="las-offsets-rechosen"),
        pytest.param(7, "1.4", 0.001, True, id="laz-offsets-rechosen", marks=needs_laz),
    ],
)
def test_las_round_trip_with_frame_gives_the_points_back_within_the_scale(tmp_path, rng, fmt, version, scale, compress):
    suffix = ".laz" if compress else ".las"
    src = write_las(tmp_path / f"in{suffix}", rng, fmt, version, scale=scale, extra=True, compress=compress)
    turned, back = tmp_path / f"turned{suffix}", tmp_path / f"back{suffix}"
    assert run_cli("rotate", src, turned, *ROT_ARGS, "--chunk-size", 1000, "-q") == 0
    assert run_cli("rotate", turned, back, *ROT_ARGS, "--frame", "-q") == 0
    s = scales_offsets(src)[0]
    assert (np.abs(world(back) - world(src)) <= s * (1 + 1e-6)).all()
    other_fields_equal(records(src), records(back))
    assert vlrs(back) == vlrs(src) and evlrs(back) == evlrs(src)
    # on the input's grid still: offsets moved by whole steps
    steps = (scales_offsets(back)[1] - scales_offsets(src)[1]) / s
    np.testing.assert_allclose(steps, np.round(steps), rtol=0, atol=1e-6)


def test_offsets_are_rechosen_only_where_the_rotated_points_need_them(tmp_path, rng):
    """Scale 0.001 on UTM coordinates: a quarter turn about z sends x to -y (4e6 m: outside the
    int32 grid around the offset 500 km) and y to x; z stays. x and y get new offsets on the
    input's grid, near the rotated tile's centre; z keeps its offset; the scales stay."""
    src = write_las(tmp_path / "in.las", rng, 3, "1.2", scale=0.001)
    out = tmp_path / "out.las"
    assert run_cli("rotate", src, out, "--axis-angle", "0,0,1,90", "--degrees", "-q") == 0
    (s0, o0), (s1, o1) = scales_offsets(src), scales_offsets(out)
    assert (s1 == s0).all()
    assert o1[2] == o0[2] and o1[0] != o0[0] and o1[1] != o0[1]
    steps = (o1 - o0) / s0
    np.testing.assert_allclose(steps, np.round(steps), rtol=0, atol=1e-6)
    centre = (bounds(out)[0] + bounds(out)[1]) / 2
    assert (np.abs(o1[:2] - centre[:2]) < 1.0).all()
    expected = Rotation.from_rotvec([0, 0, np.pi / 2]).apply(world(src))
    assert (np.abs(world(out) - expected) <= s0 / 2 * (1 + 1e-6)).all()

    same = tmp_path / "same.las"  # the identity fits the grid it came from: nothing re-chosen
    assert run_cli("rotate", src, same, "--quat", "1,0,0,0", "-q") == 0
    assert header_bytes(same) == header_bytes(src)
    assert same.read_bytes() == src.read_bytes()


def test_scale_grows_only_when_the_rotated_extent_exceeds_the_int32_range(tmp_path, rng):
    """A tile 4,000 km wide at scale 0.001 (nearly the whole int32 range): turned 45 degrees
    about z, its x and y extents are sqrt(2) times that, wider than the grid can span, so their
    scale grows to 0.002; z's stays."""
    src = write_las(
        tmp_path / "in.las",
        rng,
        0,
        "1.2",
        scale=0.001,
        offsets=(0.0, 0.0, 0.0),
        low=(-2.0e6, -2.0e6, 0.0),
        high=(2.0e6, 2.0e6, 10.0),
    )
    out = tmp_path / "out.las"
    assert run_cli("rotate", src, out, "--axis-angle", "0,0,1,45", "--degrees", "-q") == 0
    scales, _ = scales_offsets(out)
    np.testing.assert_array_equal(scales, [0.002, 0.002, 0.001])
    expected = Rotation.from_rotvec([0, 0, np.pi / 4]).apply(world(src))
    assert (np.abs(world(out) - expected) <= scales / 2 * (1 + 1e-6)).all()
    other_fields_equal(records(src), records(out))


def test_output_grid_steps_and_rule():
    assert [qlas._next_step(s) for s in (1, 2, 5, 10, 20, 50)] == [2, 5, 10, 20, 50, 100]
    mins, maxs = np.array([0.0, 0.0, 0.0]), np.array([10.0, 10.0, 10.0])
    scales, offsets = np.array([0.01] * 3), np.array([0.0] * 3)

    def shift(v):  # a transform that moves everything by 1e9 m along x
        return v + np.array([1e9, 0.0, 0.0])

    s, o = qlas.output_grid(mins, maxs, scales, offsets, shift)
    np.testing.assert_array_equal(s, scales)
    assert o[1] == 0 and o[2] == 0 and abs(o[0] - (1e9 + 5)) < 0.01


def _forge_bounds(path: Path, low, high) -> None:
    data = bytearray(path.read_bytes())
    data[179:227] = struct.pack("<6d", high[0], low[0], high[1], low[1], high[2], low[2])
    path.write_bytes(bytes(data))


def test_a_point_outside_the_headers_bounds_that_does_not_fit_is_an_error(tmp_path, rng, capfd):
    """The grid is chosen from the header's bounds; a file whose points lie outside them, and
    whose rotated points then do not fit that grid, fails with a message and leaves no output."""
    src = write_las(
        tmp_path / "in.las",
        rng,
        0,
        "1.2",
        scale=0.001,
        offsets=(0, 0, 0),
        low=(2e6, 2e6, 0),
        high=(2.001e6, 2.001e6, 10),
    )
    _forge_bounds(src, (0, 0, 0), (1, 1, 1))
    capfd.readouterr()
    assert run_cli("rotate", src, tmp_path / "out.las", "--axis-angle", "0,0,1,45", "--degrees", "-q") == 1
    err = capfd.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "in.las: point 1 lies outside the bounds in its header" in err
    assert err.rstrip().endswith("out.las left unchanged")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.las"]


def test_waveform_direction_rotates_with_the_points(tmp_path, rng):
    """Point format 4 (LAS 1.3): x_t, y_t, z_t, the direction of the return's waveform, rotate
    (they are a vector: never translated); the waveform's offsets and sizes are copied."""
    src = write_las(tmp_path / "in.las", rng, 4, "1.3")
    out = tmp_path / "out.las"
    assert run_cli("rotate", src, out, *ROT_ARGS, "-q") == 0
    a, b = records(src), records(out)
    d = np.stack([a[n] for n in ("x_t", "y_t", "z_t")], axis=-1).astype(np.float64)
    got = np.stack([b[n] for n in ("x_t", "y_t", "z_t")], axis=-1)
    # float64 compute, rounded once to float32: within an ulp of SciPy's float64 result rounded
    np.testing.assert_allclose(got, ROT.apply(d), rtol=0, atol=2e-7 * np.abs(d).max())
    for name in a.dtype.names:
        if name not in ("X", "Y", "Z", "x_t", "y_t", "z_t"):
            assert a[name].tobytes() == b[name].tobytes(), name


# -------------------------------------------------------------------------------------------
# Errors, in the command's style: one line, status 1, no output
# -------------------------------------------------------------------------------------------


def _copc(path: Path, rng) -> Path:
    src = write_las(path.with_suffix(".tmp.las"), rng, 6, "1.4")
    with laspy.open(src) as reader:
        header = reader.header
        header.vlrs.insert(0, laspy.VLR(user_id="copc", record_id=1, description="copc info", record_data=bytes(160)))
        data = reader.read()
    data.header = header
    data.write(path)
    src.unlink()
    return path


@pytest.mark.parametrize(
    ("name", "make", "message"),
    [
        (
            "not_las.las",
            lambda p, rng: p.write_bytes(b"ply\nformat ascii 1.0\n"),
            r"not a LAS file: it does not start with 'LASF'$",
        ),
        (
            "truncated.las",
            lambda p, rng: p.write_bytes(write_las(p, rng, 3, "1.2").read_bytes()[:5000]),
            r"truncated: the header declares 3000 points of 34 bytes \(\d+ bytes with the header\) but the file has 5000 bytes$",
        ),
        (
            "bad_header.las",
            lambda p, rng: p.write_bytes(b"LASF" + bytes(100)),
            r"malformed LAS header: ",
        ),
        ("copc.laz", _copc, r"a COPC file \(its points ordered in an octree that the rotation would break\)"),
    ],
    ids=["not-las", "truncated", "bad-header", "copc"],
)
def test_las_errors(tmp_path, rng, capfd, name, make, message):
    src = tmp_path / name
    make(src, rng)
    listing = sorted(p.name for p in tmp_path.iterdir())
    capfd.readouterr()
    assert run_cli("rotate", src, tmp_path / f"out{src.suffix}", *ROT_ARGS) == 1
    err = capfd.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"quatbatch: error: {src}: "), err

    assert re.search(message, err.strip()), err
    assert sorted(p.name for p in tmp_path.iterdir()) == listing


@needs_laz
def test_corrupt_laz_fails_mid_way_and_leaves_the_old_output(tmp_path, rng, capfd):
    src = write_las(tmp_path / "in.laz", rng, 7, "1.4", n=20_000, compress=True)
    data = bytearray(src.read_bytes())
    data[len(data) // 2 :] = bytes(len(data) - len(data) // 2)  # the second half of the chunks zeroed
    src.write_bytes(bytes(data))
    out = tmp_path / "out.laz"
    out.write_bytes(b"previous contents")
    capfd.readouterr()
    assert run_cli("rotate", src, out, *ROT_ARGS, "--chunk-size", 1000, "-q") == 1
    err = capfd.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "in.laz: its point data is unreadable from point " in err and err.rstrip().endswith("out.laz left unchanged")
    assert out.read_bytes() == b"previous contents"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.laz", "out.laz"]


def test_out_must_keep_the_format(tmp_path, rng, capfd):
    src = write_las(tmp_path / "in.las", rng, 0, "1.2", n=10)
    capfd.readouterr()
    assert run_cli("rotate", src, tmp_path / "out.ply", *ROT_ARGS) == 2
    assert "must be a .las file like IN; quatbatch does not convert formats" in capfd.readouterr().err


PROBE = """
import sys
from quatbatch import cli
status = cli.main(sys.argv[1:])
print(sorted(m for m in ("torch", "laspy") if m in sys.modules))
sys.exit(status)
"""


def test_las_runs_without_torch_and_ply_runs_without_laspy(tmp_path, rng):
    src = write_las(tmp_path / "in.las", rng, 6, "1.4", n=100)
    result = subprocess.run(
        [sys.executable, "-c", PROBE, "rotate", str(src), str(tmp_path / "out.las"), *ROT_ARGS],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout == "['laspy']\n"
    np.save(tmp_path / "in.npy", np.ones((4, 3)))
    result = subprocess.run(
        [sys.executable, "-c", PROBE, "rotate", str(tmp_path / "in.npy"), str(tmp_path / "o.npy"), *ROT_ARGS],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ},
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout == "[]\n"
