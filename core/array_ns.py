"""One code path for numpy and torch arrays (the Python array API standard).

Geometry and body-model functions call :func:`namespace` on their inputs and
use only array-API operations, so the same function evaluates in numpy
(float64 by default) or in torch with autograd, and both give the same
numbers. Lists and tuples become float64 numpy arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from array_api_compat import array_namespace, device, is_torch_array


def namespace(*arrays: Any):
    """The array-API namespace shared by ``arrays`` (numpy or torch)."""
    return array_namespace(*[np.asarray(a) if isinstance(a, (list, tuple)) else a for a in arrays])


def as_array(x: Any, like: Any = None, dtype: Any = None):
    """``x`` as an array of ``like``'s library, dtype and device (float64 numpy by default)."""
    if like is not None and is_torch_array(like):
        import torch

        return torch.as_tensor(np.asarray(x) if not is_torch_array(x) else x,
                               dtype=dtype or like.dtype, device=like.device)
    if is_torch_array(x):
        return x if dtype is None else x.to(dtype)
    arr = np.asarray(x)
    if dtype is not None:
        return arr.astype(dtype, copy=False)
    if like is not None:
        return arr.astype(np.asarray(like).dtype, copy=False)
    if not np.issubdtype(arr.dtype, np.floating):
        arr = arr.astype(np.float64)
    return arr


def eye(n: int, like: Any):
    """Identity of size ``n`` in ``like``'s library, dtype and device."""
    return namespace(like).eye(n, dtype=like.dtype, device=device(like))


def to_numpy(x: Any) -> np.ndarray:
    """A numpy copy of a numpy or torch array (detached, on the CPU)."""
    if is_torch_array(x):
        return x.detach().cpu().numpy()
    return np.asarray(x)
