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
    small = np.linalg.norm(pole, axis=-1) < 1e-6
    if small.any():  # an arm straight along the reach: bend in the plane of u x up
        us = u[small]
        pole[small] = np.stack([-us[:, 2], np.zeros(len(us)), us[:, 0]], axis=1)
    v = _unit(pole)
    x = (a ** 2 - b ** 2 + d ** 2) / (2 * d)
    h = np.sqrt(np.maximum(a ** 2 - x ** 2, 0.0))
    out[:, ei] = s + x[:, None] * u + h[:, None] * v
    out[:, wi] = s + d[:, None] * u
    return out


SPINE = 3
"""the joint the upper body bends at (SMPL spine1)"""
UPPER = (6, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21)
"""the joints above it (spine2 and 3, neck, collars, head, arms)"""


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` rad about the unit ``axis`` (3,) (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def bend_axis(joints: np.ndarray, targets: np.ndarray) -> np.ndarray | None:
    """(3,) the horizontal axis about which a forward bend at the spine moves the
    shoulders towards ``targets`` (H, 3) (right-handed: a positive angle bends towards
    them); None when they are straight above or below the spine. joints : (22, 3) m,
    world (y up)."""
    fwd = targets.mean(axis=0) - joints[SPINE]
    fwd[1] = 0.0
    n = np.linalg.norm(fwd)
    if n < 1e-6:
        return None
    f = fwd / n
    return np.array([f[2], 0.0, -f[0]])  # up x f


def bend_for_reach(joints: np.ndarray, hands: list[int], targets: np.ndarray,
                   max_angle: float, step: float = np.radians(2.0)) -> float:
    """The smallest forward bend at the spine (rad, in ``step`` steps up to
    ``max_angle``) that brings every hand's target within its arm's reach, or the one
    that comes closest; 0 where the arms reach already.

    joints : (22, 3) m, world (y up); hands : hand indices (0 left, 1 right);
    targets : (2, 3) m, world, the wrists' targets (rows by hand index).
    """
    axis = bend_axis(joints, targets[hands])
    if axis is None:
        return 0.0
    piv = joints[SPINE]
    angles = np.arange(0.0, max_angle + 1e-9, step)
    # every candidate bend at once: (A, 3, 3) rotations, each hand's shoulder turned by
    # them, and per angle the worst hand's shortfall of reach
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    rots = (np.eye(3) + np.sin(angles)[:, None, None] * k
            + (1.0 - np.cos(angles))[:, None, None] * (k @ k))
    short = np.full(len(angles), -np.inf)
    for h in hands:
        s, e, w = ARMS[h]
        arm = np.linalg.norm(joints[s] - joints[e]) + np.linalg.norm(joints[e] - joints[w])
        shoulder = piv + rots @ (joints[s] - piv)
        short = np.maximum(short, np.linalg.norm(targets[h] - shoulder, axis=1)
                           - (arm - 0.02))
    reached = np.flatnonzero(short <= 0.0)
    if len(reached):
        return float(angles[reached[0]])
    best, best_short = 0.0, np.inf
    for angle, sh in zip(angles, short, strict=True):
        if sh < best_short - 1e-4:
            best, best_short = float(angle), sh
    return best


def bend(joints: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """joints (22, 3) with the upper body (``UPPER``) turned by ``angle`` rad about
    ``axis`` (3,) through the spine joint: a copy."""
    out = np.array(joints, dtype=np.float64)
    r = axis_rotation(axis, angle)
    piv = out[SPINE]
    out[list(UPPER)] = piv + (out[list(UPPER)] - piv) @ r.T
    return out
