"""Time series resampled by linear interpolation (positions at new instants)."""

from __future__ import annotations

import numpy as np


def resample_linear(x: np.ndarray, t: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Values of a time series at new instants.

    x : (T, ...) float, any units; t : (T,) increasing seconds (or any time unit);
    tq : (Q,) query instants in the same unit, clamped to [t[0], t[-1]]  ->  (Q, ...).
    """
    x = np.asarray(x, dtype=np.float64)
    flat = x.reshape(len(x), -1)
    out = np.stack([np.interp(tq, t, flat[:, c]) for c in range(flat.shape[1])], axis=1)
    return out.reshape((len(tq),) + x.shape[1:])
