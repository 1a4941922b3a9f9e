import numpy as np
import torch
from scipy.spatial.transform import Rotation

from core.transforms import apply_transform, invert_transform, make_transform


def test_transform_inverse_and_apply():
    rng = np.random.default_rng(0)
    r = Rotation.random(5, random_state=1).as_matrix()
    t = rng.normal(size=(5, 3))
    m = make_transform(r, t)
    assert m.shape == (5, 4, 4)
    np.testing.assert_allclose(m[:, 3], np.tile([0, 0, 0, 1.0], (5, 1)))
    np.testing.assert_allclose(invert_transform(m) @ m, np.broadcast_to(np.eye(4), m.shape),
                               atol=1e-12)
    p = rng.normal(size=(5, 7, 3))
    np.testing.assert_allclose(apply_transform(m, p), p @ np.swapaxes(r, -1, -2) + t[:, None])
    np.testing.assert_allclose(apply_transform(invert_transform(m), apply_transform(m, p)), p,
                               atol=1e-12)


def test_transform_torch():
    r = torch.tensor(Rotation.random(3, random_state=2).as_matrix())
    t = torch.randn(3, 3, dtype=torch.float64)
    m = make_transform(r, t)
    np.testing.assert_allclose(invert_transform(m).numpy(),
                               np.linalg.inv(m.numpy()), atol=1e-12)
