"""The gravity-aligned world frame: +y up, floor at y = 0, metres.

The up axis is detected from the body (the signed coordinate axis closest to
the mean pelvis-to-head direction) and the floor from the feet: the median of
the body's lowest skin point along up over the frames where the person
stands still (pelvis slower than 0.1 m/s horizontally, both feet planted),
or over all frames when fewer than 30 are still. The rigid transform that
reaches the world frame is recorded with every output.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AXES = {"+x": (0, 1.0), "-x": (0, -1.0), "+y": (1, 1.0), "-y": (1, -1.0),
        "+z": (2, 1.0), "-z": (2, -1.0)}


@dataclass(frozen=True)
class WorldAlignment:
    """world_from_source: p_world = rotation @ p_source + translation (metres)."""

    up_axis: str
    floor_height: float
    rotation: np.ndarray
    translation: np.ndarray

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) world_from_source."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m

    def points(self, p: np.ndarray) -> np.ndarray:
        """(..., 3) source-frame points -> world."""
        return p @ self.rotation.T + self.translation

    def rotations(self, r: np.ndarray) -> np.ndarray:
        """(..., 3, 3) source-frame rotations (object or root to source) -> world."""
        return self.rotation @ r


def detect_up_axis(head: np.ndarray, pelvis: np.ndarray) -> str:
    """Signed axis ('+y', '-z', ...) nearest to the mean pelvis-to-head direction.

    head, pelvis : (T, 3) metres, source frame.
    """
    d = (head - pelvis).mean(axis=0)
    i = int(np.argmax(np.abs(d)))
    return ("+" if d[i] > 0 else "-") + "xyz"[i]


def rotation_to_y_up(up_axis: str) -> np.ndarray:
    """A proper rotation taking the source ``up_axis`` to +y (identity for '+y')."""
    i, sign = AXES[up_axis]
    src = np.zeros(3)
    src[i] = sign
    dst = np.array([0.0, 1.0, 0.0])
    c = float(src @ dst)
    if c > 0.999:
        return np.eye(3)
    if c < -0.999:  # -y: half turn about x
        return np.diag([1.0, -1.0, -1.0])
    axis = np.cross(src, dst)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


STILL_SPEED = 0.1
MIN_STILL_FRAMES = 30


def still_frames(pelvis: np.ndarray, up_axis: str, fps: float) -> np.ndarray:
    """(T,) bool: frames whose pelvis moves slower than 0.1 m/s across the up axis.

    pelvis : (T, 3) metres, source frame.
    """
    from processing.kinematics import butterworth_derivatives

    _, vel, _ = butterworth_derivatives(pelvis, fps, 3.0)
    i, _ = AXES[up_axis]
    vel[:, i] = 0.0
    return np.linalg.norm(vel, axis=1) < STILL_SPEED


def align_to_floor(up_axis: str, lowest_along_up: np.ndarray,
                   still: np.ndarray | None = None) -> WorldAlignment:
    """The alignment for a detected up axis and per-frame lowest heights.

    lowest_along_up : (T,) metres, the lowest skin point's coordinate along the
    source up axis on each frame; still : (T,) bool frames standing still.
    """
    rot = rotation_to_y_up(up_axis)
    use = lowest_along_up
    if still is not None and still.sum() >= MIN_STILL_FRAMES:
        use = lowest_along_up[still]
    floor = float(np.median(use))
    return WorldAlignment(up_axis, floor, rot, np.array([0.0, -floor, 0.0]))
