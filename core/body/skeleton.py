"""Joint names and kinematic trees of SMPL (24 joints) and SMPL-H (52 joints).

Joint order is SMPL's: 22 body joints, then for SMPL joints 22/23 are the
hands, for SMPL-H 15 left-hand joints then 15 right-hand joints (index,
middle, pinky, ring, thumb; 3 each, proximal first). Left is the body's left,
which is +x in SMPL's rest pose (y up, facing +z).
"""

from __future__ import annotations

import numpy as np

BODY_JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee",
    "spine2", "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot",
    "neck", "left_collar", "right_collar", "head", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)
BODY_PARENTS: tuple[int, ...] = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19,
)
NUM_BODY_JOINTS = 22

SMPL_JOINT_NAMES = BODY_JOINT_NAMES + ("left_hand", "right_hand")
SMPL_PARENTS = np.array(BODY_PARENTS + (20, 21), dtype=np.int64)

FINGERS: tuple[str, ...] = ("index", "middle", "pinky", "ring", "thumb")


def _hand(side: str, wrist: int, first: int) -> tuple[list[str], list[int]]:
    names, parents = [], []
    for f, finger in enumerate(FINGERS):
        for k in range(3):
            names.append(f"{side}_{finger}{k + 1}")
            parents.append(wrist if k == 0 else first + 3 * f + k - 1)
    return names, parents


_LN, _LP = _hand("left", 20, 22)
_RN, _RP = _hand("right", 21, 37)
SMPLH_JOINT_NAMES: tuple[str, ...] = BODY_JOINT_NAMES + tuple(_LN) + tuple(_RN)
SMPLH_PARENTS = np.array(BODY_PARENTS + tuple(_LP) + tuple(_RP), dtype=np.int64)


def joint_names_for(num_joints: int) -> tuple[str, ...]:
    """Names for a model with 24 (SMPL) or 52 (SMPL-H) joints."""
    if num_joints == len(SMPL_JOINT_NAMES):
        return SMPL_JOINT_NAMES
    if num_joints == len(SMPLH_JOINT_NAMES):
        return SMPLH_JOINT_NAMES
    return tuple(f"joint{j}" for j in range(num_joints))


def mirror_index(names: tuple[str, ...]) -> np.ndarray:
    """For each joint the index of its left/right mirror (itself on the midline)."""
    lookup = {n: i for i, n in enumerate(names)}
    out = []
    for n in names:
        if n.startswith("left_"):
            out.append(lookup["right_" + n[5:]])
        elif n.startswith("right_"):
            out.append(lookup["left_" + n[6:]])
        else:
            out.append(lookup[n])
    return np.array(out, dtype=np.int64)
