"""L-BFGS over torch tensors with scipy's L-BFGS-B: what body fitting and IMU fusion
minimise with.

torch computes the loss and its gradient; scipy's compiled L-BFGS-B (no bounds) takes
the steps. Against ``torch.optim.LBFGS`` with its strong-Wolfe line search, this costs
a small part of the optimiser's own time per iteration (the fits run hundreds of short
rounds), and it does not import ``torch._dynamo``, which every ``torch.optim``
optimiser loads on first use (1.2 s per process).

scipy's L-BFGS-B calls BLAS for its small vector products. With more than one BLAS
thread, those threads spin after each call and take the cores from torch's threads:
the fits of a 5 s take ran 1.9 times slower. So the minimiser runs with one BLAS thread.
"""

from __future__ import annotations

import functools

import numpy as np

from core.optional import require


@functools.cache
def _blas():
    """The BLAS thread pools (numpy's and scipy's OpenBLAS), found once per process."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def minimize(params: list, loss_fn, iterations: int, evaluations: int | None = None) -> float:
    """Minimise ``loss_fn()`` over the leaf tensors ``params`` (changed in place).

    params : torch tensors with ``requires_grad`` (any shapes; float32 or float64)
    loss_fn : () -> scalar tensor computed from ``params`` (differentiable)
    iterations : most L-BFGS iterations; evaluations : most loss evaluations (default
        1.25 times the iterations, as torch's L-BFGS)
    Returns the loss at the parameters it leaves (its last accepted step).
    """
    torch = require("torch", "L-BFGS fitting")
    from scipy.optimize import minimize as scipy_minimize

    sizes = [p.numel() for p in params]
    splits = np.cumsum(sizes)[:-1]

    def put(x: np.ndarray) -> None:
        with torch.no_grad():
            for p, part in zip(params, np.split(x, splits), strict=True):
                p.copy_(torch.from_numpy(part).reshape(p.shape))

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        put(x)
        for p in params:
            p.grad = None
        loss = loss_fn()
        loss.backward()
        grad = torch.cat([(torch.zeros_like(p) if p.grad is None else p.grad).reshape(-1)
                          for p in params])
        return float(loss.detach()), grad.detach().to(torch.float64).numpy()

    x0 = torch.cat([p.detach().reshape(-1) for p in params]).to(torch.float64).numpy()
    evals = evaluations or int(iterations * 1.25)
    with _blas().limit(limits=1, user_api="blas"):
        res = scipy_minimize(fun, x0, jac=True, method="L-BFGS-B",
                             options={"maxiter": iterations, "maxfun": evals})
    put(np.asarray(res.x, dtype=np.float64))
    return float(res.fun)
