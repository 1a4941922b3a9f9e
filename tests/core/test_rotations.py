import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from core import rotations as R

RNG = np.random.default_rng(1)


def _axis_angles(n=200):
    axes = RNG.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([RNG.uniform(0, np.pi - 1e-3, n - 6),
                             [0.0, 1e-9, 1e-5, 1e-3, np.pi - 1e-6, np.pi - 1e-4]])
    return axes * angles[:, None]


def test_axis_angle_to_matrix_agrees_with_scipy():
    aa = _axis_angles()
    np.testing.assert_allclose(R.axis_angle_to_matrix(aa), Rotation.from_rotvec(aa).as_matrix(),
                               atol=1e-12)


def test_matrix_to_quat_agrees_with_scipy_wxyz():
    mats = Rotation.random(300, random_state=2).as_matrix()
    q = R.matrix_to_quat(mats)
    ref = Rotation.from_matrix(mats).as_quat(scalar_first=True)
    ref *= np.where(ref[:, :1] < 0, -1, 1)
    np.testing.assert_allclose(q, ref, atol=1e-12)
    assert (q[:, 0] >= 0).all()


def test_quat_to_matrix_agrees_with_scipy():
    q = Rotation.random(100, random_state=3).as_quat(scalar_first=True)
    np.testing.assert_allclose(R.quat_to_matrix(q),
                               Rotation.from_quat(q, scalar_first=True).as_matrix(), atol=1e-12)


@pytest.mark.parametrize("fwd,back", [
    (R.axis_angle_to_matrix, R.matrix_to_axis_angle),
    (R.axis_angle_to_quat, R.quat_to_axis_angle),
])
def test_axis_angle_round_trips(fwd, back):
    aa = _axis_angles()
    np.testing.assert_allclose(back(fwd(aa)), aa, atol=1e-7)


def test_quat_and_6d_round_trips():
    mats = Rotation.random(200, random_state=4).as_matrix()
    np.testing.assert_allclose(R.quat_to_matrix(R.matrix_to_quat(mats)), mats, atol=1e-12)
    np.testing.assert_allclose(R.rot6d_to_matrix(R.matrix_to_rot6d(mats)), mats, atol=1e-12)


def test_6d_is_forward_then_up_and_orthonormalises():
    m = Rotation.random(50, random_state=5).as_matrix()
    six = R.matrix_to_rot6d(m)
    np.testing.assert_allclose(six[:, :3], m[:, :, 2])  # forward = rotated +z
    np.testing.assert_allclose(six[:, 3:], m[:, :, 1])  # up = rotated +y
    noisy = six + RNG.normal(scale=0.05, size=six.shape)
    out = R.rot6d_to_matrix(noisy)
    np.testing.assert_allclose(out @ np.swapaxes(out, -1, -2), np.broadcast_to(np.eye(3),
                               out.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(out), 1.0, atol=1e-12)


def test_quat_multiply_composes_like_matrices():
    a = Rotation.random(20, random_state=6).as_quat(scalar_first=True)
    b = Rotation.random(20, random_state=7).as_quat(scalar_first=True)
    np.testing.assert_allclose(R.quat_to_matrix(R.quat_multiply(a, b)),
                               R.quat_to_matrix(a) @ R.quat_to_matrix(b), atol=1e-12)


def test_torch_matches_numpy_and_has_finite_gradients_at_zero():
    aa = _axis_angles(50)
    t = torch.tensor(aa, requires_grad=True)
    m = R.axis_angle_to_matrix(t)
    np.testing.assert_allclose(m.detach().numpy(), R.axis_angle_to_matrix(aa), atol=1e-12)
    back = R.matrix_to_axis_angle(m)
    np.testing.assert_allclose(back.detach().numpy(), aa, atol=1e-7)
    (m.sum() + R.axis_angle_to_quat(t).sum() + R.rot6d_to_matrix(
        R.matrix_to_rot6d(m)).sum()).backward()
    assert torch.isfinite(t.grad).all()
    z = torch.zeros(4, 3, dtype=torch.float64, requires_grad=True)
    torch.autograd.gradcheck(R.axis_angle_to_matrix, (z,))
    torch.autograd.gradcheck(R.axis_angle_to_matrix, (torch.tensor(aa[:5], requires_grad=True),))


def test_batch_shapes_are_kept():
    aa = RNG.normal(size=(2, 3, 4, 3))
    assert R.axis_angle_to_matrix(aa).shape == (2, 3, 4, 3, 3)
    assert R.axis_angle_to_quat(aa).shape == (2, 3, 4, 4)
    assert R.matrix_to_rot6d(R.axis_angle_to_matrix(aa)).shape == (2, 3, 4, 6)
