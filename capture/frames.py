"""Typed frames the readers return."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class RgbdFrame:
    """One capture of an RGB-D camera.

    device_time_us : device clock, microseconds
    color : (H, W, 3) uint8 RGB, or None when the capture has no colour image
    depth : (h, w) uint16 millimetres (0: invalid), or None
    ir : (h, w) uint16 active-IR amplitude, or None
    """

    index: int
    device_time_us: int
    color: np.ndarray | None = None
    depth: np.ndarray | None = None
    ir: np.ndarray | None = None
