"""The fits' L-BFGS (scipy's L-BFGS-B on torch's gradients) against known minima."""

import numpy as np
import pytest
import torch

from processing.tracking.lbfgs import minimize


def test_finds_the_minimum_over_tensors_of_several_shapes_and_dtypes():
    """A coupled quadratic over a (3, 2) float32 and a (4,) float64 tensor: the minimum
    solves a linear system; the tensors come back changed in place, in their dtypes."""
    rng = np.random.default_rng(0)
    m = rng.normal(size=(10, 10))
    a = torch.tensor(m @ m.T + 10 * np.eye(10))
    b = torch.tensor(rng.normal(size=10))
    x = torch.zeros((3, 2), dtype=torch.float32, requires_grad=True)
    y = torch.ones(4, dtype=torch.float64, requires_grad=True)

    def loss():
        v = torch.cat([x.reshape(-1).double(), y])
        return 0.5 * v @ a @ v - b @ v

    final = minimize([x, y], loss, iterations=100)
    want = np.linalg.solve(a.numpy(), b.numpy())
    np.testing.assert_allclose(x.detach().numpy().ravel(), want[:6], atol=1e-4)
    np.testing.assert_allclose(y.detach().numpy(), want[6:], atol=1e-4)
    assert x.dtype == torch.float32 and y.dtype == torch.float64 and x.shape == (3, 2)
    assert final == pytest.approx(float(loss().detach()), abs=1e-6)
    assert final == pytest.approx(-0.5 * float(b @ torch.tensor(want)), abs=1e-6)


def test_stops_after_the_iterations_given_and_never_ends_worse_than_it_began():
    """Rosenbrock from (-1.2, 1): two iterations leave it short of (1, 1) but lower than
    the start; enough iterations reach the minimum."""
    def run(iterations):
        p = torch.tensor([-1.2, 1.0], dtype=torch.float64, requires_grad=True)
        calls = []

        def loss():
            calls.append(1)
            return 100 * (p[1] - p[0] ** 2) ** 2 + (1 - p[0]) ** 2

        return minimize([p], loss, iterations), p.detach().numpy(), len(calls)

    start = 100 * (1 - 1.44) ** 2 + 2.2 ** 2
    short, p_short, calls = run(2)
    assert short < start and np.abs(p_short - 1).max() > 0.1
    assert calls <= int(2 * 1.25) + 1
    final, p, _ = run(200)
    np.testing.assert_allclose(p, [1.0, 1.0], atol=1e-4)
    assert final < 1e-8
