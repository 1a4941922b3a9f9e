"""The character's root frame: the pelvis projected on the floor, turned to the facing.

World frame: metres, y up, floor y = 0. The facing is a yaw angle about +y (0 facing
+z, positive turning +z towards +x): that of the pelvis' forward axis when the body
model's root orientation is known (training data, the offline protocol), else the
horizontal direction ``cross(left - right, up)`` of the hips and shoulders.
Either is smoothed over ``FACING_SMOOTH_S`` (a Gaussian on the unit forward vector):
the raw pelvis turns with every stride (59 deg/s on average in the FORCE sample
against 32 deg/s for the smoothed hips and shoulders), and a root frame that
wobbles with the gait puts that wobble into every feature.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

LEFT_HIP, RIGHT_HIP, LEFT_SHOULDER, RIGHT_SHOULDER = 1, 2, 16, 17
FACING_SMOOTH_S = 0.35
"""Gaussian sigma (s) of the facing's smoothing: a stride lasts about a second"""


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angles (any shape, radians) wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def facing_yaw(joints: np.ndarray, smooth_frames: float = 2.0) -> np.ndarray:
    """joints : (T, 22, 3) metres, world  ->  (T,) yaw radians of the facing, smoothed
    over ``smooth_frames`` (Gaussian sigma, on the unit vector) and unwrapped."""
    j = np.asarray(joints, dtype=np.float64)
    across = (j[:, LEFT_HIP] - j[:, RIGHT_HIP]) + (j[:, LEFT_SHOULDER] - j[:, RIGHT_SHOULDER])
    fwd = np.stack([-across[:, 2], across[:, 0]], axis=-1)  # cross(across, up) on (x, z)
    if smooth_frames > 0 and len(fwd) > 1:
        fwd = gaussian_filter1d(fwd, smooth_frames, axis=0, mode="nearest")
    return np.unwrap(np.arctan2(fwd[:, 0], fwd[:, 1]))


def orient_yaw(root_orient: np.ndarray, fps: float | None = None,
               smooth_s: float = FACING_SMOOTH_S) -> np.ndarray:
    """root_orient : (T, 3) axis-angle, the body model's global (pelvis) orientation,
    world  ->  (T,) unwrapped yaw of the pelvis' forward (+z) axis on the floor,
    smoothed over ``smooth_s`` seconds when ``fps`` is given (0: raw)."""
    from core.rotations import axis_angle_to_matrix

    fwd = axis_angle_to_matrix(np.asarray(root_orient, dtype=np.float64))[:, :, 2][:, [0, 2]]
    fwd = fwd / np.maximum(np.linalg.norm(fwd, axis=1, keepdims=True), 1e-9)
    if fps and smooth_s > 0 and len(fwd) > 1:
        fwd = gaussian_filter1d(fwd, smooth_s * fps, axis=0, mode="nearest")
    return np.unwrap(np.arctan2(fwd[:, 0], fwd[:, 1]))


def turn_rate(yaw: np.ndarray, fps: float) -> float:
    """Mean absolute turning speed (deg/s) of a facing (T,) radians."""
    return float(np.degrees(np.abs(np.diff(np.unwrap(yaw))).mean() * fps)) if len(yaw) > 1 \
        else 0.0


def root_origin(joints: np.ndarray) -> np.ndarray:
    """joints : (..., 22, 3)  ->  (..., 3) the pelvis on the floor (y = 0)."""
    o = np.array(joints[..., 0, :], dtype=np.float64)
    o[..., 1] = 0.0
    return o


def yaw_matrix(yaw: np.ndarray) -> np.ndarray:
    """(...,) radians -> (..., 3, 3) rotation about +y (root frame to world)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    m = np.zeros(yaw.shape + (3, 3))
    m[..., 0, 0], m[..., 0, 2], m[..., 1, 1], m[..., 2, 0], m[..., 2, 2] = c, s, 1.0, -s, c
    return m


def to_root(points: np.ndarray, origin: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """World points (B, ..., 3) into root frames (origin (B, 3), yaw (B,))."""
    r = yaw_matrix(yaw)
    shape = (len(r),) + (1,) * (points.ndim - 2) + (3, 3)
    d = points - origin.reshape((len(r),) + (1,) * (points.ndim - 2) + (3,))
    return np.einsum("...ji,...j->...i", r.reshape(shape), d)


def from_root(points: np.ndarray, origin: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Root-frame points (B, ..., 3) back to world (origin (B, 3), yaw (B,))."""
    r = yaw_matrix(yaw)
    shape = (len(r),) + (1,) * (points.ndim - 2) + (3, 3)
    return (np.einsum("...ij,...j->...i", r.reshape(shape), points)
            + origin.reshape((len(r),) + (1,) * (points.ndim - 2) + (3,)))


def direction(yaw: np.ndarray, ref_yaw: np.ndarray) -> np.ndarray:
    """Facing ``yaw`` (B, ...) seen from a root frame of yaw ``ref_yaw`` (B,):
    (B, ..., 2) as (sin, cos) of the relative angle."""
    rel = yaw - ref_yaw.reshape((len(ref_yaw),) + (1,) * (np.ndim(yaw) - 1))
    return np.stack([np.sin(rel), np.cos(rel)], axis=-1)
