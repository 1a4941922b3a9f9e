"""A small synthetic FORCE-layout release for tests that must not need the real one:
the stand-in walks to a box, lifts it with both hands and carries it."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np

ANN = ("seqs", "objs", "hands", "dirs", "success", "weights")
BOX_SIZE = (0.62, 0.3, 0.3)
"""x (between the hands), y, z extents of the synthetic box, metres."""


def box_ply(path: Path, size=BOX_SIZE) -> Path:
    import trimesh

    trimesh.creation.box(extents=size).export(path)
    return path


def synthetic_sequence(frames: int = 240, fps: float = 60.0, lift_at: float = 1.5,
                       seed: int = 0) -> dict[str, np.ndarray]:
    """Arrays in the release layout (pelvis convention for smpl_trans): the
    stand-in glides forward at 0.5 m/s with both arms held forward; a box
    (BOX_SIZE) waits on the floor, rises into the hands over 0.5 s from
    ``lift_at`` and is then carried at the hands."""
    from core.body.standin import load_standin

    rng = np.random.default_rng(seed)
    model = load_standin()
    t = np.arange(frames) / fps
    pose = np.zeros((frames, 156))
    pose[:, 16 * 3 + 1] = -1.35  # left shoulder: arm from +x to forward (+z)
    pose[:, 17 * 3 + 1] = 1.35
    pose += rng.normal(scale=0.002, size=pose.shape)
    pelvis = np.stack([np.zeros(frames), np.full(frames, 0.98), 0.5 * t], axis=1)
    j0 = model.J_regressor[0] @ model.v_template
    out = model.forward(pose, trans=pelvis - j0)
    palms = 0.5 * (out.joints[:, [20, 21]] + out.joints[:, [25, 40]])  # (T, 2, 3)
    held = palms.mean(axis=1) - np.array([0.0, 0.0, 0.0])
    k = int(np.searchsorted(t, lift_at))
    floor_y = BOX_SIZE[1] / 2 + 0.0
    box = held.copy()
    box[:k] = [held[k, 0], floor_y, held[k, 2]]
    rise = (t >= lift_at) & (t < lift_at + 0.5)
    s_ = (t[rise] - lift_at) / 0.5
    s_ = 3 * s_**2 - 2 * s_**3  # smooth start and stop
    box[rise, 1] = floor_y + s_ * (held[rise, 1] - floor_y)
    box[rise, 0], box[rise, 2] = held[k, 0], held[k, 2] + (held[rise, 2] - held[k, 2])
    return {"smpl_pose": pose.astype(np.float32), "smpl_trans": pelvis.astype(np.float32),
            "obj_pose": np.zeros((frames, 3), np.float32),
            "obj_trans": box.astype(np.float32)}


def write_release(root: Path, sequences: dict[str, dict], annotations: list[tuple],
                  crlf: bool = True) -> Path:
    """sequences: name -> arrays; annotations: (seq, obj, hands, dirs, success, weight)."""
    (root / "force_npz").mkdir(parents=True, exist_ok=True)
    (root / "annotations_final").mkdir(exist_ok=True)
    (root / "assets").mkdir(exist_ok=True)
    for name, arrays in sequences.items():
        np.savez(root / "force_npz" / f"{name}.npz", **arrays)
    nl = "\r\n" if crlf else "\n"
    for k, col in enumerate(ANN):
        (root / "annotations_final" / f"{col}.txt").write_text(
            "".join(f"{row[k]}{nl}" for row in annotations))
    for mesh in ("backpack_closed_f1000.ply", "container_closed_f1000.ply",
                 "suitcase_flipped.ply", "laundrybasket.ply", "chairblack_pushpull.ply",
                 "box_huge.ply"):
        box_ply(root / "assets" / mesh)
    with open(root / "assets" / "betas.pkl", "wb") as fh:
        pickle.dump({"beta": np.linspace(-0.5, 0.5, 10), "gender": "male"}, fh, protocol=2)
    return root
