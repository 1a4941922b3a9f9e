import numpy as np

from core.resample import resample_linear


def test_linear_resampling_of_a_ramp_keeps_shape_and_clamps():
    t = np.arange(5) / 10.0
    x = np.stack([t, 2 * t], axis=1)[:, None, :] * np.ones((1, 3, 1))  # (5, 3, 2)
    q = resample_linear(x, t, np.array([0.05, 0.35, 1.0]))
    assert q.shape == (3, 3, 2)
    np.testing.assert_allclose(q[:, 0, 0], [0.05, 0.35, 0.4])   # past the end: the last value
    np.testing.assert_allclose(q[:, 2, 1], [0.1, 0.7, 0.8])
