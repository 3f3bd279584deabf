"""quatbatch.numpy: the torch API's functions on numpy arrays, without torch, bit for bit."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch
from helpers import quaternions, scipy_rotation

import quatbatch as qb
import quatbatch.numpy as qbn

#: names the two fronts share (random draws from each library's own generator)
SHARED = sorted(set(qb.__all__) - {"random"})


def _rotations(rng, n):
    return scipy_rotation(quaternions(rng, n)).as_matrix()


def _cases(rng, dtype):
    """Per public function, positional and keyword arguments (numpy arrays), with broadcasting."""
    q = quaternions(rng, 6).astype(dtype)
    p = quaternions(rng, 6).astype(dtype) * 1.7
    v = rng.normal(size=(6, 3)).astype(dtype)
    m = _rotations(rng, 6).astype(dtype)
    axis = rng.normal(size=(6, 3)).astype(dtype)
    angle = rng.uniform(-3, 3, size=6).astype(dtype)
    return {
        "multiply": [((p, q[0]), {}), ((p[:, None], q[None]), {})],
        "conjugate": [((q,), {})],
        "norm_squared": [((p,), {})],
        "norm": [((p,), {})],
        "inverse": [((p,), {})],
        "normalize": [((p,), {})],
        "rotate": [((q, v), {"method": m_}) for m_ in ("sandwich", "rodrigues", "matrix")]
        + [((q[0], v), {"assume_unit": True}), ((p[:3, None], v[None]), {})],
        "rotate_frame": [((q, v), {"method": m_}) for m_ in ("sandwich", "rodrigues", "matrix")],
        "apply_matrix": [((m, v), {}), ((m[0], v), {})],
        "rotate_axis_angle": [((axis, angle, v), {}), ((axis[0], 0.5, v), {})],
        "from_axis_angle": [((axis, angle), {}), ((axis, 1.25), {})],
        "to_axis_angle": [((p,), {})],
        "to_matrix": [((p,), {}), ((q,), {"assume_unit": True})],
        "from_matrix": [((m,), {}), ((m * 2.5,), {}), ((m,), {"assume_valid": True})],
        "from_euler_zxz": [((angle, angle[::-1].copy(), 0.3), {})],
        "to_euler_zxz": [((p,), {})],
        "wxyz_to_xyzw": [((q,), {})],
        "xyzw_to_wxyz": [((q,), {})],
        "transform": [((q, v[::-1].copy(), v), {"method": m_}) for m_ in ("sandwich", "rodrigues", "matrix")]
        + [((q[0], v[0], v), {})],
        "transform_inverse": [((p, v[::-1].copy(), v), {})],
        "compose_poses": [((p, v, q, v[::-1].copy()), {})],
        "invert_pose": [((p, v), {})],
        "pose_to_matrix": [((p, v), {})],
        "pose_from_matrix": [((_poses(m, v),), {})],
        "apply_homogeneous": [((_poses(m, v), v[::-1].copy()), {})],
        "to_dual_quaternion": [((p, v), {})],
        "from_dual_quaternion": [((_dual(q, v),), {})],
        "dual_quaternion_multiply": [((_dual(q, v), _dual(p / 1.7, v[::-1].copy())), {})],
        "dual_quaternion_transform": [((_dual(q, v), v), {})],
        "to_warp_transform": [((q, v), {})],
        "from_warp_transform": [((np.concatenate([v, q[:, 1:], q[:, :1]], -1),), {})],
        "slerp": [((q, p / 1.7, angle / 6 + 0.5), {}), ((q[0], q[1], angle / 6 + 0.5), {})],
        "nlerp": [((q, p / 1.7, angle / 6 + 0.5), {})],
        "interpolate_poses": [((q, v, p / 1.7, v[::-1].copy(), angle / 6 + 0.5), {})],
        "from_rotvec": [((axis,), {}), ((axis * 1e-9,), {})],
        "to_rotvec": [((p,), {})],
        "matrix_from_6d": [((m[:, :2].reshape(6, 6) * 1.3,), {})],
        "matrix_to_6d": [((m,), {})],
        "from_euler": [((v, seq), {}) for seq in ("xyz", "ZXZ", "yzy")] + [((v * 50, "XYZ"), {"degrees": True})],
        "to_euler": [((p, seq), {}) for seq in ("xyz", "ZXZ", "yzy")] + [((q, "zyx"), {"degrees": True})],
        "mean": [((p.reshape(2, 3, 4),), {}), ((p.reshape(2, 3, 4), np.abs(angle).reshape(2, 3)), {})],
        "align": [((v.reshape(2, 3, 3), v[::-1].copy().reshape(2, 3, 3)), {})],
    }


def _poses(m, t):
    """4x4 rigid transforms [[R, t], [0, 0, 0, 1]]."""
    out = np.zeros(m.shape[:-2] + (4, 4), dtype=m.dtype)
    out[..., :3, :3], out[..., :3, 3], out[..., 3, 3] = m, t, 1
    return out


def _dual(q, t):
    """Dual quaternions (q, 1/2 (0, t) q), from quatbatch's own tested conversion."""
    return qbn.to_dual_quaternion(q, t)


def _to_torch(x):
    return torch.from_numpy(x) if isinstance(x, np.ndarray) else x


def test_the_numpy_front_offers_the_torch_api():
    assert sorted(set(qbn.__all__) - {"random"}) == SHARED
    assert qbn.DEFAULT_METHOD == qb.DEFAULT_METHOD


@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["f32", "f64"])
@pytest.mark.parametrize("name", [n for n in SHARED if callable(getattr(qb, n)) and "threads" not in n])
def test_results_equal_the_torch_api_bit_for_bit(rng, name, dtype):
    cases = _cases(rng, dtype)
    assert name in cases, f"add a case for {name}"
    for args, kwargs in cases[name]:
        got = getattr(qbn, name)(*args, **kwargs)
        want = getattr(qb, name)(*[_to_torch(a) for a in args], **kwargs)
        got, want = (got, want) if isinstance(got, tuple) else ((got,), (want,))
        for g, w in zip(got, want):
            assert isinstance(g, np.ndarray) and g.dtype == dtype
            np.testing.assert_array_equal(g, w.numpy())


def test_import_and_a_call_leave_torch_unloaded():
    code = textwrap.dedent(
        """
        import sys
        import numpy as np
        import quatbatch
        import quatbatch.numpy as qbn
        out = qbn.rotate(qbn.random(10), np.ones((10, 3)))
        assert out.shape == (10, 3)
        print("torch" in sys.modules)
        """
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False", result.stderr


def test_views_negative_strides_byte_order_and_half(rng):
    q = quaternions(rng, 50)
    v = rng.normal(size=(50, 3))
    expected = scipy_rotation(q).apply(v)
    np.testing.assert_allclose(qbn.rotate(q[::-1], v[::-1]), expected[::-1], rtol=1e-12, atol=1e-12)
    wide = np.zeros((4, 50))  # a quaternion per column: its components are strided
    wide[:, 7] = q[7]
    np.testing.assert_allclose(qbn.rotate(wide[:, 7], v), scipy_rotation(q[7]).apply(v), rtol=1e-12, atol=1e-12)
    swapped = v.astype(">f8")  # big-endian, as a PLY file may hold it
    np.testing.assert_allclose(qbn.rotate(q, swapped), expected, rtol=1e-12, atol=1e-12)
    record = np.zeros(50, dtype=[("p", "f8", 3), ("tag", "u1")])  # strides not a multiple of 8
    record["p"] = v
    np.testing.assert_allclose(qbn.rotate(q, record["p"]), expected, rtol=1e-12, atol=1e-12)
    half = qbn.rotate(q.astype(np.float16), v.astype(np.float16))
    assert half.dtype == np.float16
    np.testing.assert_allclose(half, expected, rtol=0, atol=0.02)
    assert not np.isnan(half).any()


def test_out_in_place_and_nan_rows(rng):
    q = quaternions(rng, 8)
    q[3] = 0
    v = rng.normal(size=(8, 3))
    out = np.empty_like(v)
    assert qbn.rotate(q, v, out=out) is out
    assert np.isnan(out[3]).all() and not np.isnan(np.delete(out, 3, axis=0)).any()
    before = v.copy()
    qbn.rotate(q, v, out=v)
    np.testing.assert_array_equal(v, qbn.rotate(q, before))
    axis, angle = qbn.to_axis_angle(q, out=(np.empty((8, 3)), np.empty(8)))
    assert axis.shape == (8, 3) and angle.shape == (8,)


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (lambda: qbn.rotate([1.0, 0, 0, 0], np.ones(3)), TypeError, r"Expected `q` to be a numpy\.ndarray, got list"),
        (
            lambda: qbn.rotate(np.ones(4, np.int64), np.ones(3)),
            TypeError,
            r"Expected `q` to be float16, float32 or float64, got int64",
        ),
        (
            lambda: qbn.rotate(np.ones(4), np.ones(3, np.float32)),
            TypeError,
            r"Expected `q` and `points` to have the same dtype, got float64 and float32",
        ),
        (lambda: qbn.rotate(np.ones((3, 5)), np.ones(3)), ValueError, r"Expected `q` to have shape \(\.\.\., 4\)"),
        (
            lambda: qbn.rotate(np.ones((4, 4)), np.ones((5, 3))),
            ValueError,
            r"Batch shapes do not broadcast: `q` \(4,\), `points` \(5,\)",
        ),
        (lambda: qbn.rotate(np.ones(4), np.ones(3), method="x"), ValueError, r"Expected `method` to be one of"),
        (lambda: qbn.multiply(np.ones(4, np.float16), np.ones(4, np.float16)), TypeError, r"float32 or float64"),
        (
            lambda: qbn.rotate(np.ones(4), np.ones(3), out=np.ones(3)[::-1]),
            ValueError,
            r"Expected `out` to be contiguous",
        ),
        (
            lambda: qbn.rotate(np.ones(4), np.ones((2, 3)), out=np.ones(6)),
            ValueError,
            r"Expected `out` to have shape \(2, 3\), got \(6,\)",
        ),
        (lambda: qbn.from_euler_zxz(0.1, 0.2, 0.3), TypeError, r"at least one of `phi`, `theta`, `psi` to be a numpy"),
        (lambda: qbn.random(True), TypeError, r"Expected `shape` to be an int or a tuple of ints, got True"),
    ],
)
def test_errors_name_the_argument(call, error, match):
    with pytest.raises(error, match=match):
        call()


def test_read_only_out_is_refused():
    out = np.empty(3)
    out.flags.writeable = False
    with pytest.raises(ValueError, match=r"Expected `out` to be writeable"):
        qbn.rotate(np.array([1.0, 0, 0, 0]), np.ones(3), out=out)
