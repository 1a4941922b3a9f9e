"""BVH export of the skeleton and its motion.

The hierarchy is the body model's (all joints, SMPL names), offsets are the
shaped rest skeleton in **centimetres** (the usual BVH unit), y up. The root
has 6 channels (``Xposition Yposition Zposition Zrotation Xrotation
Yrotation``), every other joint 3 (``Zrotation Xrotation Yrotation``):
intrinsic Z-X-Y Euler angles in degrees, ``R = Rz Rx Ry`` (the BVH
convention). Leaf joints end in an End Site 5 cm along their bone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.atomic_io import atomic_write_text
from core.rotations import axis_angle_to_matrix
from processing.sequence import body_model_for, load_sequence

CM = 100.0
ORDER = "ZXY"


def bvh_text(names: tuple[str, ...], parents: np.ndarray, rest_joints: np.ndarray,
             root_pos: np.ndarray, local_rot: np.ndarray, fps: float) -> str:
    """BVH text.

    rest_joints : (J, 3) metres; root_pos : (T, 3) metres, world root joint;
    local_rot : (T, J, 3, 3) local joint rotations.
    """
    from scipy.spatial.transform import Rotation

    children = {j: [c for c in range(len(names)) if parents[c] == j] for j in range(len(names))}
    lines: list[str] = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        off = (rest_joints[j] - (rest_joints[parents[j]] if parents[j] >= 0 else 0)) * CM
        if parents[j] < 0:  # the root's position channels carry its world position
            lines.append(f"{pad}ROOT {names[j]}")
            off = np.zeros(3)
        else:
            lines.append(f"{pad}JOINT {names[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        if parents[j] < 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition "
                         "Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            bone = rest_joints[j] - rest_joints[parents[j]] if parents[j] >= 0 else np.array(
                [0, 1.0, 0])
            end = 5.0 * bone / max(np.linalg.norm(bone), 1e-9)
            lines.extend([f"{pad}  End Site", f"{pad}  {{",
                          f"{pad}    OFFSET {end[0]:.6f} {end[1]:.6f} {end[2]:.6f}",
                          f"{pad}  }}"])
        lines.append(f"{pad}}}")

    emit(0, 0)
    t, j = local_rot.shape[:2]
    order = []

    def walk(k: int) -> None:
        order.append(k)
        for c in children[k]:
            walk(c)

    walk(0)
    euler = Rotation.from_matrix(local_rot.reshape(-1, 3, 3)).as_euler(ORDER, degrees=True)
    euler = euler.reshape(t, j, 3)[:, order]
    lines += ["MOTION", f"Frames: {t}", f"Frame Time: {1.0 / fps:.8f}"]
    for f in range(t):
        vals = np.concatenate([root_pos[f] * CM, euler[f].ravel()])
        lines.append(" ".join(f"{v:.6f}" for v in vals))
    return "\n".join(lines) + "\n"


def export_bvh(path: str | Path, out: str | Path) -> Path:
    """Export the processed sequence at ``path`` to ``out`` (.bvh)."""
    seq = load_sequence(path)
    model = body_model_for(seq)
    betas = np.asarray(seq["betas"], dtype=np.float64)
    _, rest_j = model.shaped(betas[None] if betas.size else np.zeros((1, 0)))
    rest_j = rest_j[0]
    poses = np.asarray(seq["poses"], dtype=np.float64)
    t = poses.shape[0]
    pj = poses.shape[1] // 3
    rot = np.tile(np.eye(3), (t, model.num_joints, 1, 1))
    k = min(pj, model.num_joints)
    rot[:, :k] = axis_angle_to_matrix(poses.reshape(t, pj, 3)[:, :k])
    root = rest_j[0] + np.asarray(seq["trans"], dtype=np.float64)
    text = bvh_text(model.joint_names, model.parents, rest_j, root, rot, seq.fps)
    return atomic_write_text(out, text)
