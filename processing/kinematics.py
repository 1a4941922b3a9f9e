"""Filtered positions, velocities and accelerations of trajectories."""

from __future__ import annotations

import numpy as np


def butterworth_derivatives(pos: np.ndarray, fps: float, cutoff_hz: float, order: int = 4
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero-phase Butterworth low-pass, then central differences.

    pos : (T, D) metres  ->  filtered positions (T, D) m, velocities (T, D) m/s,
    accelerations (T, D) m/s^2. ``filtfilt`` runs the filter forwards and
    backwards (zero phase, effective order 2 x ``order``); sequences too short
    for its padding are filtered with shorter padding.
    """
    from scipy.signal import butter, filtfilt

    pos = np.asarray(pos, dtype=np.float64)
    nyq = 0.5 * fps
    wn = min(cutoff_hz / nyq, 0.99)
    b, a = butter(order, wn)
    pad = min(3 * max(len(a), len(b)), pos.shape[0] - 1)
    smooth = filtfilt(b, a, pos, axis=0, padlen=pad) if pos.shape[0] > 1 else pos.copy()
    dt = 1.0 / fps
    vel = np.gradient(smooth, dt, axis=0) if pos.shape[0] > 1 else np.zeros_like(pos)
    acc = np.gradient(vel, dt, axis=0) if pos.shape[0] > 1 else np.zeros_like(pos)
    return smooth, vel, acc


def horizontal(v: np.ndarray) -> np.ndarray:
    """(..., 3) with the vertical (y) component set to zero."""
    out = np.array(v, dtype=np.float64, copy=True)
    out[..., 1] = 0.0
    return out
