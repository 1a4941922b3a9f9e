"""Two-bone inverse kinematics of the arms on joint positions.

Joints are the 22 SMPL body joints, metres, world (y up). The shoulder stays; the
elbow and wrist move so that the wrist reaches the target (or as close as the arm's
length allows) with the upper and lower arm lengths kept and the elbow in the
plane it bent in before.
"""

from __future__ import annotations

import numpy as np

ARMS = {0: (16, 18, 20), 1: (17, 19, 21)}
"""hand index (0 left, 1 right) -> (shoulder, elbow, wrist) joints"""


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def reach(joints: np.ndarray, hand: int, target: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Move one arm of each pose towards its target.

    joints : (B, 22, 3); hand : 0 left / 1 right; target : (B, 3) wrist targets;
    weight : (B,) in [0, 1] (0 leaves the pose, 1 reaches the target)
    -> (B, 22, 3), a copy.
    """
    out = np.array(joints, dtype=np.float64)
    si, ei, wi = ARMS[hand]
    s, e, w = out[:, si], out[:, ei], out[:, wi]
    a = np.linalg.norm(e - s, axis=-1)
    b = np.linalg.norm(w - e, axis=-1)
    goal = w + np.asarray(weight)[:, None] * (np.asarray(target) - w)
    d_vec = goal - s
    d = np.clip(np.linalg.norm(d_vec, axis=-1), np.abs(a - b) + 1e-4, a + b - 1e-4)
    u = _unit(d_vec)
    pole = (e - s) - np.sum((e - s) * u, axis=-1, keepdims=True) * u
    fallback = np.cross(u, np.array([0.0, 1.0, 0.0]))
    small = np.linalg.norm(pole, axis=-1) < 1e-6
    pole[small] = fallback[small]
    v = _unit(pole)
    x = (a ** 2 - b ** 2 + d ** 2) / (2 * d)
    h = np.sqrt(np.maximum(a ** 2 - x ** 2, 0.0))
    out[:, ei] = s + x[:, None] * u + h[:, None] * v
    out[:, wi] = s + d[:, None] * u
    return out
