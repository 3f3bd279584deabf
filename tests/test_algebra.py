"""The note's algebra: Hamilton product, conjugate, norms, inverse, and its commuting theorem."""

import numpy as np
import pytest
import torch
from helpers import DEVICES, DTYPES, assert_close, np_hamilton, quaternions, t

import quatbatch as qb

ONE, I, J, K = np.eye(4)  # noqa: E741 (the quaternion units are named i, j, k)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_units_multiply_as_hamilton_wrote(device, dtype):
    # i^2 = j^2 = k^2 = ijk = -1, ij = k, jk = i, ki = j, ji = -k
    def mul(a, b):
        return qb.multiply(t(a, dtype, device), t(b, dtype, device)).cpu().numpy()

    for a in (I, J, K):
        np.testing.assert_array_equal(mul(a, a), -ONE)
    np.testing.assert_array_equal(mul(mul(I, J), K), -ONE)
    np.testing.assert_array_equal(mul(I, J), K)
    np.testing.assert_array_equal(mul(J, K), I)
    np.testing.assert_array_equal(mul(K, I), J)
    np.testing.assert_array_equal(mul(J, I), -K)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("regime", ["uniform", "non_unit", "near_pi"])
def test_multiply_matches_oracle(rng, device, dtype, regime):
    p = t(quaternions(rng, 500, regime), dtype, device)
    q = t(quaternions(rng, 500, "non_unit"), dtype, device)
    expected = np_hamilton(p.double().cpu().numpy(), q.double().cpu().numpy())
    assert_close(qb.multiply(p, q), expected)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_multiply_composes_rotations_right_to_left(rng, device, dtype):
    # rotating by p q rotates by q first, then by p (the DESIGN convention)
    p = t(quaternions(rng, 200), dtype, device)
    q = t(quaternions(rng, 200), dtype, device)
    v = t(rng.normal(size=(200, 3)), dtype, device)
    assert_close(qb.rotate(qb.multiply(p, q), v), qb.rotate(p, qb.rotate(q, v)).double().cpu().numpy())


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_conjugate_norms_inverse(rng, device, dtype):
    qn = quaternions(rng, 300, "non_unit")
    q = t(qn, dtype, device)
    q64 = q.double().cpu().numpy()
    assert_close(qb.conjugate(q), q64 * [1, -1, -1, -1])
    assert_close(qb.norm_squared(q), (q64**2).sum(-1))
    assert_close(qb.norm(q), np.sqrt((q64**2).sum(-1)))
    assert_close(qb.inverse(q), q64 * [1, -1, -1, -1] / (q64**2).sum(-1, keepdims=True))
    assert_close(qb.normalize(q), q64 / np.linalg.norm(q64, axis=-1, keepdims=True))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_q_times_inverse_is_one(rng, device, dtype):
    q = t(quaternions(rng, 300, "non_unit"), dtype, device)
    ones = np.tile(ONE, (300, 1))
    assert_close(qb.multiply(q, qb.inverse(q)), ones, factor=4)
    assert_close(qb.multiply(qb.inverse(q), q), ones, factor=4)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_theorem_parallel_vector_parts_commute(rng, device, dtype):
    # [Har91]: quaternions whose vector parts have the same or opposite directions commute
    n = 200
    axis = rng.normal(size=(n, 3))
    s1, s2 = rng.normal(size=(n, 1)), rng.normal(size=(n, 1))  # signs vary: same or opposite
    r1 = t(np.concatenate([rng.normal(size=(n, 1)), s1 * axis], -1), dtype, device)
    r2 = t(np.concatenate([rng.normal(size=(n, 1)), s2 * axis], -1), dtype, device)
    ab, ba = qb.multiply(r1, r2), qb.multiply(r2, r1)
    assert_close(ab, ba.double().cpu().numpy(), scale=float(ab.abs().max()))
    # and the theorem is not vacuous: generic quaternions do not commute
    r3 = t(quaternions(rng, n), dtype, device)
    assert (qb.multiply(r1, r3) - qb.multiply(r3, r1)).abs().max() > 1e-2


@pytest.mark.parametrize("device", DEVICES)
def test_zero_quaternion_rows_are_nan_only_there(device):
    q = torch.tensor([[1.0, 2, 3, 4], [0, 0, 0, 0], [0.5, 0, 0, 0]], device=device)
    for f in (qb.inverse, qb.normalize):
        r = f(q)
        assert torch.isnan(r[1]).all()
        assert torch.isfinite(r[[0, 2]]).all()
    assert qb.norm(q)[1] == 0
