"""The Xsens suit's motion on the SMPL skeleton.

MVN's 23 segments map onto the 22 SMPL body joints (the pelvis and spine
segments onto SMPL's spine joints, shoulders onto the collars, upper arms onto
the shoulders, and so on; L3 has no SMPL joint of its own and is not used). A
segment's frame and its SMPL joint's frame differ by a fixed rotation, the
per-segment alignment, which the calibration pose measures: MVN records the
suit in a T-pose (the MVNX ``tpose`` frame), where every SMPL joint frame is
the world frame, so the alignment is the inverse of the segment's T-pose
orientation. What is left is a rotation about the vertical between the suit's
world (its heading at calibration) and the rig's, estimated by body fitting.
"""

from __future__ import annotations

import numpy as np

from capture.readers.mvnx import WORLD_FROM_MVN
from core.array_ns import as_array, namespace
from core.errors import CaptureError
from core.rotations import axis_angle_to_matrix, quat_to_matrix

SMPL_SEGMENTS = (
    "Pelvis", "LeftUpperLeg", "RightUpperLeg", "L5", "LeftLowerLeg", "RightLowerLeg", "T12",
    "LeftFoot", "RightFoot", "T8", "LeftToe", "RightToe", "Neck", "LeftShoulder",
    "RightShoulder", "Head", "LeftUpperArm", "RightUpperArm", "LeftForeArm", "RightForeArm",
    "LeftHand", "RightHand",
)
"""The MVN segment whose orientation each of the 22 SMPL body joints takes."""


def segment_indices(segments: list[str] | np.ndarray, file=None) -> list[int]:
    """Indices into the suit's segment list of :data:`SMPL_SEGMENTS`."""
    names = [str(s) for s in segments]
    missing = [s for s in SMPL_SEGMENTS if s not in names]
    if missing:
        raise CaptureError("IMU body", f"the suit has no segment(s) {missing}; a full-body "
                           "MVN configuration is needed", file=file)
    return [names.index(s) for s in SMPL_SEGMENTS]


def suit_world_rotations(orientation_wxyz: np.ndarray, index: list[int]) -> np.ndarray:
    """(T, 23, 4) MVN segment orientations (w x y z, MVN frame, z up) -> (T, 22, 3, 3)
    segment-to-world rotations of the SMPL joints' segments in the suit's world with
    forcekit axes (y up)."""
    r = quat_to_matrix(np.asarray(orientation_wxyz, np.float64)[..., index, :])
    return WORLD_FROM_MVN @ r @ WORLD_FROM_MVN.T


def segment_alignment(tpose_wxyz: np.ndarray, index: list[int]) -> np.ndarray:
    """(23, 4) segment orientations of the calibration T-pose -> (22, 3, 3) alignment
    ``A_j`` with ``joint_to_world = segment_to_world @ A_j`` (SMPL's T-pose: identity)."""
    r = suit_world_rotations(np.asarray(tpose_wxyz)[None], index)[0]
    return np.swapaxes(r, -1, -2)


def joint_rotations(orientation_wxyz: np.ndarray, index: list[int],
                    alignment: np.ndarray) -> np.ndarray:
    """(T, 22, 3, 3) global SMPL joint rotations in the suit's world (y up)."""
    return suit_world_rotations(orientation_wxyz, index) @ alignment


def local_rotations(global_rot: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(T, 22, 3, 3) global joint rotations -> local (parent-relative) rotations."""
    out = global_rot.copy()
    for j in range(1, global_rot.shape[1]):
        out[:, j] = np.swapaxes(global_rot[:, parents[j]], -1, -2) @ global_rot[:, j]
    return out


def rot_y(angle):
    """(...,) radians (numpy or torch) -> (..., 3, 3) rotations about +y."""
    a = as_array(angle)
    xp = namespace(a)
    z = xp.zeros_like(a)
    return axis_angle_to_matrix(xp.stack([z, a, z], axis=-1))
