"""Training data for the baselines: a dataset split resampled to the model rate,
as :class:`~baselines.common.features.Tracks`, and the hash that identifies it."""

from __future__ import annotations

import numpy as np

from baselines.common.features import GOALS, Geometry, Tracks, object_geometry
from baselines.common.frames import facing_yaw, orient_yaw, root_origin
from benchmark.data import Dataset, TestSequence
from core.rotations import axis_angle_to_matrix, matrix_to_rot6d, rot6d_to_matrix

MODEL_FPS = 30.0
"""Rate the networks run at (the online protocol's); sequences are resampled to it."""


def resample_times(frames: int, fps: float, rate: float = MODEL_FPS) -> np.ndarray:
    """Times (s) of the model-rate frames covering a ``frames``-long sequence at ``fps``."""
    return np.arange(0.0, (frames - 1) / fps + 1e-9, 1.0 / rate)


def interp(values: np.ndarray, fps: float, times: np.ndarray) -> np.ndarray:
    """Linear interpolation of (T, ...) ``values`` sampled at ``fps`` to ``times`` (s)."""
    v = np.asarray(values, dtype=np.float64)
    pos = np.clip(np.asarray(times) * fps, 0, len(v) - 1)
    i0 = np.floor(pos).astype(int)
    i1 = np.minimum(i0 + 1, len(v) - 1)
    w = (pos - i0).reshape((-1,) + (1,) * (v.ndim - 1))
    return (1 - w) * v[i0] + w * v[i1]


def nearest(values: np.ndarray, fps: float, times: np.ndarray) -> np.ndarray:
    idx = np.clip(np.round(np.asarray(times) * fps).astype(int), 0, len(values) - 1)
    return np.asarray(values)[idx]


def joint_rotations(poses: np.ndarray) -> np.ndarray:
    """poses : (T, P >= 66) SMPL(-H) axis-angle  ->  (T, 22, 6) float64 6D rotations of the
    22 body joints: the pelvis' orientation in the world, every other joint relative
    to its parent (the body model's local rotations)."""
    aa = np.asarray(poses, dtype=np.float64)[:, :66].reshape(-1, 22, 3)
    return matrix_to_rot6d(axis_angle_to_matrix(aa))


def interp_rotations(rot6d: np.ndarray, fps: float, times: np.ndarray) -> np.ndarray:
    """6D rotations (T, ..., 6) at ``fps`` to ``times`` (s): linear in 6D, then made
    orthonormal again (Gram-Schmidt), which is exact at the samples and close to a
    slerp between frames a thirtieth of a second apart."""
    return matrix_to_rot6d(rot6d_to_matrix(interp(rot6d, fps, times)))


def goal_of(actions: np.ndarray) -> np.ndarray:
    """actions : (T, 5) idle, walk, carry, push, pull  ->  (3,) one-hot of the
    sequence's task (carry, push or pull: the most frequent interaction channel)."""
    g = np.zeros(len(GOALS))
    g[int(np.argmax(np.asarray(actions)[:, 2:].sum(axis=0)))] = 1.0
    return g


def resample_sequence(seq: TestSequence, rate: float = MODEL_FPS) -> dict[str, np.ndarray]:
    """A sequence's arrays at ``rate``: joints (T', 22, 3), trans, obj_trans (T', 3) m world,
    obj_rot (T', 3, 3), actions (T', 5), human_force (T', 3) N, contacts (T', 2) float,
    resistance (T',) N, yaw (T',) radians (the root orientation's smoothed facing),
    rotations (T', 22, 6) (:func:`joint_rotations`), goal (3,) the task."""
    times = resample_times(seq.frames, seq.fps, rate)
    out = {k: interp(seq[k], seq.fps, times)
           for k in ("joints", "trans", "obj_trans", "actions", "human_force", "resistance")}
    out["obj_rot"] = nearest(seq.obj_rot_matrices, seq.fps, times)
    poses = np.asarray(seq["poses"])
    out["yaw"] = interp(orient_yaw(poses[:, :3], seq.fps), seq.fps, times)
    out["rotations"] = interp_rotations(joint_rotations(poses), seq.fps, times)
    out["contacts"] = nearest(np.asarray(seq["contacts"], np.float64), seq.fps, times)
    out["goal"] = goal_of(seq["actions"])
    return out


def geometry_for(dataset: Dataset, obj: str) -> Geometry:
    return object_geometry(dataset.object_mesh(obj).extent, dataset.distance_field(obj).query)


def tracks_from(arrays: list[dict[str, np.ndarray]], geometry: list[Geometry],
                rate: float = MODEL_FPS) -> Tracks:
    """Stack resampled sequences (ground truth) into padded Tracks (phase zero)."""
    b = len(arrays)
    t = max(len(a["joints"]) for a in arrays)

    def stack(key, shape, fill=0.0):
        out = np.full((b, t) + shape, fill)
        for i, a in enumerate(arrays):
            v = a[key]
            out[i, :len(v)] = v
            out[i, len(v):] = v[-1]
        return out

    joints = stack("joints", (22, 3))
    rotations = stack("rotations", (22, 6))
    origin = np.stack([root_origin(j) for j in joints])
    yaw = np.zeros((b, t))
    for i, a in enumerate(arrays):
        y = a["yaw"] if "yaw" in a else facing_yaw(a["joints"])
        yaw[i, :len(y)] = y
        yaw[i, len(y):] = y[-1]
    return Tracks(origin=origin, yaw=yaw, joints=joints, actions=stack("actions", (5,)),
                  force=stack("human_force", (3,)), contacts=stack("contacts", (2,)),
                  resistance=stack("resistance", ()), phase=np.zeros((b, t, 8)),
                  obj_trans=stack("obj_trans", (3,)),
                  obj_rot=stack("obj_rot", (3, 3)),
                  length=np.array([len(a["joints"]) for a in arrays]),
                  fps=np.full(b, rate), geometry=geometry, rotations=rotations,
                  goal=np.stack([a["goal"] for a in arrays]))
