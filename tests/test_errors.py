"""Every validation error, pinned by type and message."""

import pytest
import torch

import quatbatch as qb

Q = torch.randn(5, 4)
V = torch.randn(5, 3)


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (
            lambda: qb.rotate(torch.randn(3, 5), V),
            ValueError,
            r"Expected `q` to have shape \(\.\.\., 4\), got \(3, 5\)",
        ),
        (
            lambda: qb.rotate(Q, torch.randn(5, 4)),
            ValueError,
            r"Expected `points` to have shape \(\.\.\., 3\), got \(5, 4\)",
        ),
        (
            lambda: qb.rotate(torch.randn(4, 4), V),
            ValueError,
            r"Batch shapes do not broadcast: `q` \(4,\), `points` \(5,\)",
        ),
        (
            lambda: qb.rotate(Q, V, method="quaternion"),
            ValueError,
            r"Expected `method` to be one of 'sandwich', 'rodrigues', 'matrix', got 'quaternion'",
        ),
        (lambda: qb.rotate(Q, V, assume_unit=1), TypeError, r"Expected `assume_unit` to be a bool, got int"),
        (
            lambda: qb.rotate(Q.int(), V),
            TypeError,
            r"Expected `q` to be float16, bfloat16, float32 or float64, got torch.int32",
        ),
        (
            lambda: qb.rotate(Q, V.half()),
            TypeError,
            r"Expected `q` and `points` to have the same dtype, got torch.float32 and torch.float16",
        ),
        (lambda: qb.to_matrix(Q.half()), TypeError, r"Expected `q` to be float32 or float64, got torch.float16"),
        (
            lambda: qb.rotate(Q.double(), V),
            TypeError,
            r"Expected `q` and `points` to have the same dtype, got torch.float64 and torch.float32",
        ),
        (
            lambda: qb.rotate(Q, V.to("meta")),
            TypeError,
            r"Expected `q` and `points` on the same device, got cpu and meta",
        ),
        (lambda: qb.rotate(Q.numpy(), V), TypeError, r"Expected `q` to be a torch.Tensor, got ndarray"),
        (
            lambda: qb.rotate_frame(torch.randn(4), torch.randn(2)),
            ValueError,
            r"Expected `points` to have shape \(\.\.\., 3\), got \(2,\)",
        ),
        (lambda: qb.rotate_frame(Q, V, method=None), ValueError, r"Expected `method` to be one of .*, got None"),
        (lambda: qb.multiply(Q, torch.randn(3)), ValueError, r"Expected `q` to have shape \(\.\.\., 4\), got \(3,\)"),
        (
            lambda: qb.multiply(Q, torch.randn(2, 4)),
            ValueError,
            r"Batch shapes do not broadcast: `p` \(5,\), `q` \(2,\)",
        ),
        (lambda: qb.multiply(Q, Q.double()), TypeError, r"Expected `p` and `q` to have the same dtype"),
        (lambda: qb.conjugate(torch.randn(3)), ValueError, r"Expected `q` to have shape \(\.\.\., 4\), got \(3,\)"),
        (
            lambda: qb.norm_squared(torch.zeros(4, dtype=torch.int64)),
            TypeError,
            r"Expected `q` to be float32 or float64, got torch.int64",
        ),
        (lambda: qb.norm(torch.randn(2, 3)), ValueError, r"`q` to have shape \(\.\.\., 4\), got \(2, 3\)"),
        (lambda: qb.inverse([1.0, 0, 0, 0]), TypeError, r"Expected `q` to be a torch.Tensor, got list"),
        (lambda: qb.normalize(torch.randn(4, 1)), ValueError, r"got \(4, 1\)"),
        (lambda: qb.to_matrix(torch.randn(3)), ValueError, r"`q` to have shape \(\.\.\., 4\), got \(3,\)"),
        (lambda: qb.to_matrix(Q, assume_unit="yes"), TypeError, r"`assume_unit` to be a bool, got str"),
        (
            lambda: qb.from_matrix(torch.randn(3, 4)),
            ValueError,
            r"Expected `matrix` to have shape \(\.\.\., 3, 3\), got \(3, 4\)",
        ),
        (
            lambda: qb.apply_matrix(torch.randn(2, 3, 3), torch.randn(3, 3)),
            ValueError,
            r"Batch shapes do not broadcast: `matrix` \(2,\), `points` \(3,\)",
        ),
        (
            lambda: qb.from_axis_angle(torch.randn(4), 1.0),
            ValueError,
            r"Expected `axis` to have shape \(\.\.\., 3\), got \(4,\)",
        ),
        (
            lambda: qb.from_axis_angle(torch.randn(5, 3), torch.randn(4)),
            ValueError,
            r"Batch shapes do not broadcast: `axis` \(5,\), `angle` \(4,\)",
        ),
        (
            lambda: qb.from_axis_angle(torch.randn(3), "pi"),
            TypeError,
            r"Expected `angle` to be a torch.Tensor or a real number, got str",
        ),
        (lambda: qb.to_axis_angle(torch.randn(3)), ValueError, r"`q` to have shape \(\.\.\., 4\)"),
        (
            lambda: qb.from_euler_zxz(0.1, 0.2, 0.3),
            TypeError,
            r"at least one of `phi`, `theta`, `psi` to be a torch.Tensor",
        ),
        (
            lambda: qb.from_euler_zxz(torch.zeros(2), torch.zeros(3), 0.0),
            ValueError,
            r"Batch shapes do not broadcast: `phi` \(2,\), `theta` \(3,\), `psi` \(\)",
        ),
        (
            lambda: qb.from_euler_zxz(torch.zeros(2), torch.zeros(2, dtype=torch.float64), 0.0),
            TypeError,
            r"`phi` and `theta` to have the same dtype",
        ),
        (lambda: qb.to_euler_zxz(torch.randn(2, 3)), ValueError, r"`q` to have shape \(\.\.\., 4\), got \(2, 3\)"),
        (
            lambda: qb.rotate_axis_angle(torch.randn(3), torch.zeros(2), torch.randn(3, 3)),
            ValueError,
            r"Batch shapes do not broadcast: `axis` \(\), `angle` \(2,\), `points` \(3,\)",
        ),
        (lambda: qb.wxyz_to_xyzw(torch.randn(3)), ValueError, r"`q` to have shape \(\.\.\., 4\)"),
        (lambda: qb.xyzw_to_wxyz(torch.randn(5)), ValueError, r"`q` to have shape \(\.\.\., 4\), got \(5,\)"),
        (
            lambda: qb.random(3, dtype=torch.int32),
            TypeError,
            r"Expected `dtype` to be float32 or float64, got torch.int32",
        ),
        (lambda: qb.random((2, -1)), ValueError, r"Expected `shape` to be non-negative ints, got \(2, -1\)"),
        (lambda: qb.set_num_threads(0), ValueError, r"Expected `n` to be a positive int or None, got 0"),
    ],
)
def test_validation_errors(call, error, match):
    with pytest.raises(error, match=match):
        call()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_mixed_devices_are_named():
    with pytest.raises(TypeError, match=r"Expected `q` and `points` on the same device, got cpu and cuda:0"):
        qb.rotate(Q, V.cuda())
