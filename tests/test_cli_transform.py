"""``--translate X,Y,Z`` and ``--matrix FILE``: rigid transforms ``R x + t`` through the same
streaming path, normals (and LAS waveform directions) rotated but never translated, ``--frame``
the inverse ``R^-1 (x - t)``. Expected points: SciPy's ``Rotation`` in float64, plus ``t``.
"""

from __future__ import annotations

import numpy as np
import plyfile
import pytest
from scipy.spatial.transform import Rotation
from test_cli import ROT, ROT_ARGS, assert_points, make_vertices, one_error_line, run_cli, sha, write_ply, xyz
from test_las import bounds, evlrs, other_fields_equal, records, scales_offsets, vlrs, world, write_las

T = np.array([1000.5, -2000.25, 30.0])
T_ARGS = ["--translate", "1000.5,-2000.25,30"]


def rigid(rotation: Rotation, t) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rotation.as_matrix()
    m[:3, 3] = t
    return m


def test_translate_moves_points_and_only_rotates_normals(tmp_path, rng):
    vertices = make_vertices(rng, 500)
    src = write_ply(tmp_path / "in.ply", vertices)
    out = tmp_path / "out.ply"
    assert run_cli("rotate", src, out, *ROT_ARGS, *T_ARGS, "--chunk-size", 64, "-q") == 0
    v = plyfile.PlyData.read(str(out))["vertex"]
    assert_points(xyz(v), (ROT.apply(xyz(vertices).astype(np.float64)) + T).astype(np.float32))
    normals = ("nx", "ny", "nz")
    assert_points(xyz(v, normals), ROT.apply(xyz(vertices, normals).astype(np.float64)).astype(np.float32))
    for name in ("red", "green", "blue", "quality", "label"):
        assert np.array_equal(v[name], vertices[name])


def test_frame_is_the_inverse_transform(tmp_path, rng):
    vertices = make_vertices(rng, 300)
    src = write_ply(tmp_path / "in.ply", vertices)
    out, back = tmp_path / "out.ply", tmp_path / "back.ply"
    assert run_cli("rotate", src, out, *ROT_ARGS, *T_ARGS, "--frame", "-q") == 0
    v = plyfile.PlyData.read(str(out))["vertex"]
    assert_points(xyz(v), ROT.inv().apply(xyz(vertices).astype(np.float64) - T).astype(np.float32))
    assert run_cli("rotate", out, back, *ROT_ARGS, *T_ARGS, "-q") == 0
    w = plyfile.PlyData.read(str(back))["vertex"]
    # two float32 roundings of points ~1e3 away from the origin
    np.testing.assert_allclose(xyz(w), xyz(vertices), rtol=0, atol=4e-4)


def test_a_zero_translation_is_the_plain_rotation_bit_for_bit(tmp_path, rng):
    src = write_ply(tmp_path / "in.ply", make_vertices(rng, 200))
    a, b = tmp_path / "a.ply", tmp_path / "b.ply"
    assert run_cli("rotate", src, a, *ROT_ARGS, "-q") == 0
    assert run_cli("rotate", src, b, *ROT_ARGS, "--translate", "0,0,0", "-q") == 0
    assert sha(a) == sha(b)


@pytest.mark.parametrize("kind", ["text", "commas", "npy"])
def test_matrix_file_is_the_same_rigid_transform(tmp_path, rng, kind):
    vertices = make_vertices(rng, 400)
    src = write_ply(tmp_path / "in.ply", vertices)
    m = rigid(ROT, T)
    if kind == "npy":
        path = tmp_path / "pose.npy"
        np.save(path, m)
    else:
        path = tmp_path / "pose.txt"
        np.savetxt(path, m, delimiter=" " if kind == "text" else ",", header="camera to world")
    out = tmp_path / "out.ply"
    assert run_cli("rotate", src, out, "--matrix", path, "-q") == 0
    v = plyfile.PlyData.read(str(out))["vertex"]
    assert_points(xyz(v), (ROT.apply(xyz(vertices).astype(np.float64)) + T).astype(np.float32))
    assert_points(
        xyz(v, ("nx", "ny", "nz")), ROT.apply(xyz(vertices, ("nx", "ny", "nz")).astype(np.float64)).astype(np.float32)
    )


def test_npy_points_are_translated(tmp_path, rng):
    points = rng.normal(size=(40, 3))
    np.save(tmp_path / "in.npy", points)
    assert run_cli("rotate", tmp_path / "in.npy", tmp_path / "out.npy", *ROT_ARGS, *T_ARGS, "-q") == 0
    np.testing.assert_allclose(np.load(tmp_path / "out.npy"), ROT.apply(points) + T, rtol=0, atol=1e-11)


def test_las_translated_and_back(tmp_path, rng):
    """A LAS file moved by 1 km and turned: the points are R x + t on the output's grid (its
    offsets re-chosen if need be), every other byte kept; --frame brings them back within the
    file's scale."""
    src = write_las(tmp_path / "in.las", rng, 6, "1.4", extra=True, scale=0.001)
    moved, back = tmp_path / "moved.las", tmp_path / "back.las"
    assert run_cli("rotate", src, moved, *ROT_ARGS, *T_ARGS, "--chunk-size", 1000, "-q") == 0
    s = scales_offsets(src)[0]
    assert (np.abs(world(moved) - (ROT.apply(world(src)) + T)) <= s / 2 * (1 + 1e-6)).all()
    other_fields_equal(records(src), records(moved))
    assert vlrs(moved) == vlrs(src) and evlrs(moved) == evlrs(src)
    low, high = bounds(moved)
    np.testing.assert_array_equal(low, world(moved).min(axis=0))
    np.testing.assert_array_equal(high, world(moved).max(axis=0))
    assert run_cli("rotate", moved, back, *ROT_ARGS, *T_ARGS, "--frame", "-q") == 0
    assert (np.abs(world(back) - world(src)) <= s * (1 + 1e-6)).all()
    other_fields_equal(records(src), records(back))


def test_las_waveform_direction_is_rotated_not_translated(tmp_path, rng):
    src = write_las(tmp_path / "in.las", rng, 4, "1.3")
    out = tmp_path / "out.las"
    m = tmp_path / "pose.txt"
    np.savetxt(m, rigid(ROT, T))
    assert run_cli("rotate", src, out, "--matrix", m, "-q") == 0
    a, b = records(src), records(out)
    d = np.stack([a[n] for n in ("x_t", "y_t", "z_t")], axis=-1).astype(np.float64)
    got = np.stack([b[n] for n in ("x_t", "y_t", "z_t")], axis=-1)
    np.testing.assert_allclose(got, ROT.apply(d), rtol=0, atol=2e-7 * np.abs(d).max())


def _save(tmp_path, text: str, name="m.txt"):
    path = tmp_path / name
    path.write_text(text)
    return path


#: (id, how the matrix file is made, the stderr line)
MATRIX_ERRORS = [
    (
        "not-4x4",
        lambda d: _save(d, "1 0 0\n0 1 0\n0 0 1\n"),
        r"^quatbatch rotate: error: argument --matrix: .*m\.txt: expected a 4x4 matrix, got shape \(3, 3\)$",
    ),
    (
        "ragged",
        lambda d: _save(d, "1 0 0 0\n0 1 0\n0 0 1 0\n0 0 0 1\n"),
        r"^quatbatch rotate: error: argument --matrix: .*m\.txt: its rows have different lengths$",
    ),
    (
        "word",
        lambda d: _save(d, "1 0 0 0\n0 one 0 0\n0 0 1 0\n0 0 0 1\n"),
        r"^quatbatch rotate: error: argument --matrix: .*m\.txt: not a matrix of numbers \(could not convert string to float: 'one'\)$",
    ),
    (
        "nan",
        lambda d: _save(d, "1 0 0 nan\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"),
        r"^quatbatch rotate: error: argument --matrix: .*m\.txt: expected finite real numbers, got float64 ",
    ),
    (
        "last-row",
        lambda d: _save(d, "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0.5 1\n"),
        r"^quatbatch rotate: error: argument --matrix: .*m\.txt: its last row is 0 0 0.5 1, not 0 0 0 1$",
    ),
    (
        "not-orthonormal",
        lambda d: _save(d, "1.00001 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"),
        r"^quatbatch rotate: error: argument --matrix: .*m\.txt: its rotation block is not orthonormal "
        r"\(max \|R\^T R - I\| = 2e-05, more than 1e-06\)$",
    ),
    (
        "reflection",
        lambda d: _save(d, "1 0 0 0\n0 1 0 0\n0 0 -1 0\n0 0 0 1\n"),
        r"^quatbatch rotate: error: argument --matrix: .*m\.txt: its rotation block is a reflection \(determinant -1\), not a rotation$",
    ),
    (
        "missing",
        lambda d: d / "nowhere.txt",
        r"^quatbatch rotate: error: argument --matrix: cannot read .*nowhere\.txt: No such file or directory$",
    ),
]


@pytest.mark.parametrize(("make", "message"), [e[1:] for e in MATRIX_ERRORS], ids=[e[0] for e in MATRIX_ERRORS])
def test_matrix_errors(tmp_path, rng, capfd, make, message):
    src = write_ply(tmp_path / "in.ply", make_vertices(rng, 5))
    path = make(tmp_path)
    listing = sorted(p.name for p in tmp_path.iterdir())
    capfd.readouterr()
    assert run_cli("rotate", src, tmp_path / "out.ply", "--matrix", path) == 2
    one_error_line(capfd.readouterr().err, message)
    assert sorted(p.name for p in tmp_path.iterdir()) == listing


def test_within_the_tolerance_is_a_rotation(tmp_path, rng):
    """R off orthonormal by 1e-7 (a matrix printed with 8 digits) is taken as its nearest rotation."""
    vertices = make_vertices(rng, 100)
    src = write_ply(tmp_path / "in.ply", vertices)
    path = tmp_path / "m.txt"
    np.savetxt(path, rigid(ROT, T), fmt="%.8f")
    assert run_cli("rotate", src, tmp_path / "out.ply", "--matrix", path, "-q") == 0
    v = plyfile.PlyData.read(str(tmp_path / "out.ply"))["vertex"]
    np.testing.assert_allclose(xyz(v), ROT.apply(xyz(vertices).astype(np.float64)) + T, rtol=0, atol=1e-5 * 2000)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--translate", "1,2,3"], r"argument --translate: not allowed with argument --matrix"),
        (["--degrees"], r"argument --degrees: applies to --axis-angle and --euler-zxz, not to --matrix$"),
        (["--quat", "1,0,0,0"], r"argument --quat: not allowed with argument --matrix$"),
    ],
    ids=["with-translate", "with-degrees", "with-quat"],
)
def test_matrix_with_other_options(tmp_path, rng, capfd, argv, message):
    src = write_ply(tmp_path / "in.ply", make_vertices(rng, 5))
    path = tmp_path / "m.txt"
    np.savetxt(path, np.eye(4))
    capfd.readouterr()
    assert run_cli("rotate", src, tmp_path / "out.ply", "--matrix", path, *argv) == 2
    one_error_line(capfd.readouterr().err, message)


def test_translate_values(tmp_path, rng, capfd):
    src = write_ply(tmp_path / "in.ply", make_vertices(rng, 5))
    capfd.readouterr()
    assert run_cli("rotate", src, tmp_path / "out.ply", *ROT_ARGS, "--translate", "1,2") == 2
    one_error_line(
        capfd.readouterr().err,
        r"^quatbatch rotate: error: argument --translate: expected 3 finite numbers X,Y,Z, got '1,2'$",
    )
    # a value that starts with a minus sign, as for --quat
    assert run_cli("rotate", src, tmp_path / "out.ply", *ROT_ARGS, "--translate", "-1,2,3", "-q") == 0
