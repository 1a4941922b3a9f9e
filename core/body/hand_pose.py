"""A resting hand for bodies whose fingers nobody measured.

Tracking fits the 22 body joints: the depth at the rig's resolution does not see
fingers, and the suit has no gloves. Posing such a body with flat hands (every
finger joint at zero: fingers straight, as in the model's rest pose) puts the
finger tips centimetres from where a real hand's are: people's hands rest with
the fingers flexed. SMPL-X makes the same choice for the same reason (its
``flat_hand_mean=False`` default, the MANO mean hand).

:func:`relaxed_hand_pose` flexes every joint of the four fingers by one angle
about the joint's z axis (the flexion axis in SMPL-H's rest pose, palms down,
left fingers along +x: flexion is a negative z rotation on the left and a
positive one on the right) and leaves the thumbs straight. 0.3 rad is the FORCE
release's own mean over the four fingers' joints (-0.30 left, +0.29 right on a
pushed box). Measured with the release's own bodies on the FORCE sample (24
sequences): hand contacts (:mod:`processing.contacts`) from the bodies with flat
hands agree with those from their real fingers at F1 0.978 pooled, 0.841-0.964 on
the pushed and pulled chairs and huge boxes; with the resting hand at 0.991 and
0.954-0.992 (one carry drops from 0.990 to 0.962). On the standard tracking
session's pushed huge box, tracking reached contact F1 0.81, as the truth's own
body does with flat hands (0.82): the fingers, not the tracking, set that figure.
"""

from __future__ import annotations

import numpy as np

from core.body.skeleton import FINGERS, NUM_BODY_JOINTS

RELAXED_FLEXION_RAD = 0.3
"""Flexion of each of the four fingers' joints in the resting hand (rad)."""
MAX_FLEXION_RAD = 1.6
"""About a right angle per joint: a closed fist; more bends fingers through the palm."""
HAND_JOINTS = 30
"""SMPL-H's finger joints: 15 per hand (index, middle, pinky, ring, thumb; 3 each)."""


def relaxed_hand_pose(flexion_rad: float = RELAXED_FLEXION_RAD) -> np.ndarray:
    """(30, 3) float64 axis-angle radians, SMPL-H joints 22-51 (left hand then right):
    the four fingers' joints flexed by ``flexion_rad``, the thumbs straight."""
    out = np.zeros((HAND_JOINTS, 3))
    for j in range(HAND_JOINTS):
        finger = FINGERS[(j % 15) // 3]
        if finger != "thumb":
            out[j, 2] = -flexion_rad if j < 15 else flexion_rad
    return out


def with_hands(poses: np.ndarray, hand: np.ndarray) -> np.ndarray:
    """Body poses with a hand pose appended: poses (T, 66) axis-angle radians, 22 body
    joints; hand (30, 3) as :func:`relaxed_hand_pose` -> (T, 156), SMPL-H order."""
    poses = np.asarray(poses)
    if poses.ndim != 2 or poses.shape[1] != 3 * NUM_BODY_JOINTS:
        raise ValueError(f"poses: expected (T, {3 * NUM_BODY_JOINTS}), got {poses.shape}")
    t = poses.shape[0]
    tail = np.broadcast_to(np.asarray(hand, poses.dtype).reshape(1, -1), (t, 3 * HAND_JOINTS))
    return np.concatenate([poses, tail], axis=1)
