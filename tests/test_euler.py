"""Euler angles in all 24 sequences against SciPy's from_euler / as_euler: away from gimbal lock
(elementwise), at it (the rotation reproduced, the third angle 0), degrees, the note's ZXZ,
gradients, compile and the sequence's validation."""

import warnings

import numpy as np
import pytest
import torch
from helpers import DEVICES, DTYPES, TOL, assert_close, quaternions, scipy_rotation, t
from scipy.spatial.transform import Rotation

import quatbatch as qb
from quatbatch._euler import SEQUENCES


def proper(seq: str) -> bool:
    return seq[0].lower() == seq[2].lower()


def locks(seq: str) -> tuple[float, float]:
    """The middle angles of gimbal lock: 0 and pi (proper Euler), +-pi/2 (Tait-Bryan)."""
    return (0.0, np.pi) if proper(seq) else (-np.pi / 2, np.pi / 2)


def angles_away_from_lock(rng, seq, n, margin=0.2):
    a = rng.uniform(-np.pi, np.pi, size=(n, 3))
    lo, hi = locks(seq)
    a[:, 1] = rng.uniform(lo + margin, hi - margin, n)
    return a


def wrapped(a):
    """Angles folded into (-pi, pi]: differences of angles compared without the 2 pi wrap."""
    return np.angle(np.exp(1j * a))


def rotation_error(q, q_ref):
    """The angle of q_ref^-1 q per row (radians), both (n, 4) scalar first."""
    return (scipy_rotation(q_ref).inv() * scipy_rotation(q)).magnitude()


def test_the_sequences_are_scipys_24():
    assert len(SEQUENCES) == len(set(SEQUENCES)) == 24
    for seq in SEQUENCES:
        Rotation.from_euler(seq, [0.1, 0.2, 0.3])  # SciPy accepts each


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("seq", SEQUENCES)
def test_from_euler_matches_scipy(rng, device, dtype, seq):
    a = t(rng.uniform(-2 * np.pi, 2 * np.pi, size=(300, 3)), dtype, device)
    ref = Rotation.from_euler(seq, a.double().cpu().numpy()).as_quat(scalar_first=True)
    # elementwise, sign included: both compose the same elementary quaternions
    assert_close(qb.from_euler(a, seq), ref, scale=1.0, factor=2)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("seq", SEQUENCES)
def test_to_euler_matches_scipy_away_from_gimbal_lock(rng, device, dtype, seq):
    q_ref = Rotation.from_euler(seq, angles_away_from_lock(rng, seq, 300)).as_quat(scalar_first=True)
    q = t(q_ref * rng.choice([-1.0, 1.0], size=(300, 1)) * rng.uniform(0.5, 2, size=(300, 1)), dtype, device)
    got = qb.to_euler(q, seq).double().cpu().numpy()
    want = scipy_rotation(q.double().cpu().numpy()).as_euler(seq)
    # 1/sin(middle angle) amplifies the quaternion's rounding, at most 1/sin(0.2) = 5 here
    assert_close(torch.from_numpy(wrapped(got - want)), np.zeros_like(want), dtype=dtype, scale=np.pi, factor=5)
    lo, hi = locks(seq)
    assert (got[:, 1] >= lo).all() and (got[:, 1] <= hi).all()
    assert (np.abs(got[:, [0, 2]]) <= np.pi).all()


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("seq", SEQUENCES)
def test_to_euler_at_gimbal_lock_reproduces_the_rotation(rng, device, dtype, seq):
    n = 200
    a = rng.uniform(-np.pi, np.pi, size=(n, 3))
    a[:, 1] = rng.choice(locks(seq), n)
    q_ref = Rotation.from_euler(seq, a).as_quat(scalar_first=True)
    q = t(q_ref, dtype, device)
    got = qb.to_euler(q, seq)
    assert torch.isfinite(got).all()
    back = Rotation.from_euler(seq, got.double().cpu().numpy()).as_quat(scalar_first=True)
    assert rotation_error(back, q.double().cpu().numpy()).max() < 20 * TOL[dtype]
    if dtype == torch.float64:
        # exactly SciPy's answer there: the third angle 0, the first carrying the rotation
        assert (got[:, 2] == 0).all()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "Gimbal lock detected": SciPy warns, quatbatch does not
            want = scipy_rotation(q_ref).as_euler(seq)
        assert_close(torch.from_numpy(wrapped(got.cpu().numpy() - want)), np.zeros_like(want), scale=np.pi, factor=4)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("seq", ["xyz", "ZYX", "zxz", "YZY"])
@pytest.mark.parametrize("offset", [1e-9, 1e-6, 1e-4])
def test_to_euler_near_gimbal_lock_reproduces_the_rotation(rng, dtype, seq, offset):
    n = 200
    a = rng.uniform(-np.pi, np.pi, size=(n, 3))
    lo, hi = locks(seq)
    a[:, 1] = np.where(rng.random(n) < 0.5, lo + offset, hi - offset)
    q = t(Rotation.from_euler(seq, a).as_quat(scalar_first=True), dtype)
    got = qb.to_euler(q, seq).double().numpy()
    back = Rotation.from_euler(seq, got).as_quat(scalar_first=True)
    # exactly, where SciPy's 1e-7-wide lock would move the rotation by up to 1e-7 (at 1e-9 from it)
    assert rotation_error(back, q.double().numpy()).max() < 20 * TOL[dtype]
    if dtype == torch.float64 and offset > 1e-7:
        want = scipy_rotation(q.numpy()).as_euler(seq)
        assert_close(
            torch.from_numpy(wrapped(got - want)), np.zeros_like(want), scale=np.pi, factor=1e4 if offset < 1e-5 else 10
        )


@pytest.mark.parametrize("seq", SEQUENCES)
def test_round_trips_in_every_regime(rng, seq):
    for regime in ("uniform", "identity", "near_identity", "near_pi", "non_unit"):
        q = t(quaternions(rng, 200, regime), torch.float64)
        back = qb.from_euler(qb.to_euler(q, seq), seq)
        assert rotation_error(back.numpy(), q.numpy()).max() < 1e-12


@pytest.mark.parametrize("dtype", DTYPES)
def test_degrees(rng, dtype):
    deg = t(rng.uniform(-360, 360, size=(100, 3)), dtype)
    for seq in ("xyz", "ZXY", "zyz"):
        ref = Rotation.from_euler(seq, deg.double().numpy(), degrees=True).as_quat(scalar_first=True)
        assert_close(qb.from_euler(deg, seq, degrees=True), ref, scale=1.0, factor=4)
        q = qb.from_euler(deg, seq, degrees=True)
        got = qb.to_euler(q, seq, degrees=True).double().numpy()
        want = scipy_rotation(q.double().numpy()).as_euler(seq, degrees=True)
        assert_close(
            torch.from_numpy(np.angle(np.exp(1j * np.radians(got - want)))),
            np.zeros_like(want),
            dtype=dtype,
            scale=np.pi,
            factor=20,
        )


def test_hand_values():
    h = np.sqrt(0.5)
    q = qb.from_euler(torch.tensor([0.0, 0.0, np.pi / 2], dtype=torch.float64), "xyz")  # 90 degrees about z
    torch.testing.assert_close(q, torch.tensor([h, 0, 0, h], dtype=torch.float64))
    # extrinsic x then z: first 90 degrees about x, then 90 about the fixed z, so x -> y and y -> z
    q = qb.from_euler(torch.tensor([90.0, 0.0, 90.0], dtype=torch.float64), "xyz", degrees=True)
    torch.testing.assert_close(
        qb.rotate(q, torch.eye(3, dtype=torch.float64)),
        torch.tensor([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]], dtype=torch.float64),
    )
    # intrinsic X then Z: R = Rx Rz, so x -> Rx y = z
    q = qb.from_euler(torch.tensor([90.0, 0.0, 90.0], dtype=torch.float64), "XYZ", degrees=True)
    torch.testing.assert_close(
        qb.rotate(q, torch.tensor([1.0, 0, 0], dtype=torch.float64)), torch.tensor([0.0, 0, 1], dtype=torch.float64)
    )
    e = qb.to_euler(torch.tensor([h, 0, 0, h], dtype=torch.float64), "zyx", degrees=True)
    torch.testing.assert_close(e, torch.tensor([90.0, 0, 0], dtype=torch.float64))


@pytest.mark.parametrize("dtype", DTYPES)
def test_from_euler_zxz_is_the_notes_formula(rng, dtype):
    a = t(rng.uniform(-2 * np.pi, 2 * np.pi, size=(500, 3)), dtype)
    note = qb.from_euler_zxz(a[:, 0], a[:, 1], a[:, 2])
    torch.testing.assert_close(qb.from_euler(a, "zxz"), note, rtol=0, atol=4 * TOL[dtype])


@pytest.mark.parametrize("dtype", DTYPES)
def test_intrinsic_is_extrinsic_reversed(rng, dtype):
    a = t(rng.uniform(-np.pi, np.pi, size=(200, 3)), dtype)
    for seq in ("xyz", "zxz", "yzx"):
        torch.testing.assert_close(
            qb.from_euler(a, seq.upper()), qb.from_euler(a.flip(-1), seq[::-1]), rtol=0, atol=4 * TOL[dtype]
        )


def test_zero_quaternion_gives_a_nan_row():
    e = qb.to_euler(torch.tensor([[0.0, 0, 0, 0], [1, 0, 0, 0]]), "xyz")
    assert torch.isnan(e[0]).all() and torch.isfinite(e[1]).all()


# -------------------------------------------------------------------------------------------
# Gradients
# -------------------------------------------------------------------------------------------


def _gradcheck(f, *inputs):
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-7, rtol=1e-5)


@pytest.mark.parametrize("seq", ["xyz", "ZYX", "zxz", "XZX", "yxz", "YXY"])
def test_gradcheck(rng, seq):
    a = torch.tensor(angles_away_from_lock(rng, seq, 5), dtype=torch.float64, requires_grad=True)
    _gradcheck(lambda x: qb.from_euler(x, seq), a)
    _gradcheck(lambda x: qb.from_euler(x, seq, degrees=True), a)
    q = Rotation.from_euler(seq, angles_away_from_lock(rng, seq, 5)).as_quat(scalar_first=True)
    q = torch.tensor(q * rng.uniform(0.5, 2, size=(5, 1)), dtype=torch.float64, requires_grad=True)
    _gradcheck(lambda x: qb.to_euler(x, seq), q)
    assert torch.autograd.gradcheck(lambda x: qb.to_euler(x, seq), (q,), eps=1e-6, atol=1e-7, check_forward_ad=True)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("seq", SEQUENCES)
def test_no_nan_gradient_at_the_identity_and_at_gimbal_lock(rng, dtype, seq):
    a = np.array([[0.0, 0.0, 0.0], [0.3, locks(seq)[0], 0.5], [0.3, locks(seq)[1], 0.5]])
    q = t(Rotation.from_euler(seq, a).as_quat(scalar_first=True), dtype).requires_grad_()
    e = qb.to_euler(q, seq)
    (g,) = torch.autograd.grad(e, q, torch.ones_like(e))
    assert torch.isfinite(e).all() and torch.isfinite(g).all()
    angles = t(a, dtype).requires_grad_()
    out = qb.from_euler(angles, seq)
    (g,) = torch.autograd.grad(out, angles, torch.ones_like(out))
    assert torch.isfinite(g).all()


def test_compile_fullgraph(rng):
    torch._dynamo.reset()
    a = torch.tensor(angles_away_from_lock(rng, "xyz", 8), dtype=torch.float64, requires_grad=True)

    def f(a):
        return qb.to_euler(qb.from_euler(a, "xyz"), "ZXZ", degrees=True)

    out, ref = torch.compile(f, fullgraph=True, backend="aot_eager")(a), f(a)
    torch.testing.assert_close(out, ref)
    torch.testing.assert_close(torch.autograd.grad(out.sum(), a)[0], torch.autograd.grad(ref.sum(), a)[0])


@pytest.mark.parametrize(
    ("seq", "error", "match"),
    [
        (
            "xy",
            ValueError,
            r"Expected `seq` to be three axis letters, all from 'xyz' \(extrinsic\) or all from 'XYZ' \(intrinsic\), got 'xy'",
        ),
        ("xyzx", ValueError, r"got 'xyzx'"),
        ("xYz", ValueError, r"got 'xYz'"),
        ("abc", ValueError, r"got 'abc'"),
        ("xxy", ValueError, r"Expected `seq` to have no two consecutive axes equal, got 'xxy'"),
        ("ZYY", ValueError, r"no two consecutive axes equal, got 'ZYY'"),
        (3, TypeError, r"Expected `seq` to be a str, got int"),
    ],
)
def test_invalid_sequences(seq, error, match):
    with pytest.raises(error, match=match):
        qb.from_euler(torch.zeros(3), seq)
    with pytest.raises(error, match=match):
        qb.to_euler(torch.tensor([1.0, 0, 0, 0]), seq)


def test_other_errors():
    with pytest.raises(TypeError, match=r"Expected `degrees` to be a bool, got int"):
        qb.from_euler(torch.zeros(3), "xyz", degrees=1)
    with pytest.raises(ValueError, match=r"Expected `angles` to have shape \(\.\.\., 3\), got \(4,\)"):
        qb.from_euler(torch.zeros(4), "xyz")
    with pytest.raises(TypeError, match=r"Expected `angles` to be float32 or float64, got torch.int64"):
        qb.from_euler(torch.zeros(3, dtype=torch.int64), "xyz", degrees=True)
    with pytest.raises(TypeError, match=r"Expected `q` to be a torch.Tensor, got list"):
        qb.to_euler([1.0, 0, 0, 0], "xyz")
