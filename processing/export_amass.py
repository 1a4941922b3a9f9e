"""AMASS-style NPZ export: ``poses`` (T, 156), ``trans`` (T, 3), ``betas`` (16,),
``gender``, ``mocap_framerate`` — exactly the keys common SMPL-H viewers and
loaders read. AMASS is z up: the world (y up) is turned by +90 degrees about
x (y -> z, z -> -y) on the way out; the root orientation and translation are
converted about the pelvis so the body lands where it was. The conversion is
recorded in a ``<name>.amass.json`` sidecar (the NPZ keeps AMASS's keys only).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.atomic_io import atomic_save_npz, atomic_write_json
from core.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from processing.sequence import body_model_for, load_sequence

Z_UP_FROM_Y_UP = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
AMASS_KEYS = ("poses", "trans", "betas", "gender", "mocap_framerate")
NUM_BETAS = 16


def amass_arrays(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """The AMASS arrays of a processed sequence and the sidecar record."""
    seq = load_sequence(path)
    model = body_model_for(seq)
    poses = np.asarray(seq["poses"], dtype=np.float64)
    if poses.shape[1] < 156:  # body-only or SMPL poses: hands at rest
        full = np.zeros((poses.shape[0], 156))
        full[:, :66] = poses[:, :66]
        poses = full
    betas = np.asarray(seq["betas"], dtype=np.float64)
    _, rest_j = model.shaped(betas[None] if betas.size else np.zeros((1, 0)))
    j0 = rest_j[0, 0]
    r = Z_UP_FROM_Y_UP
    poses = poses.copy()
    poses[:, :3] = matrix_to_axis_angle(r @ axis_angle_to_matrix(poses[:, :3]))
    trans = (np.asarray(seq["trans"], dtype=np.float64) + j0) @ r.T - j0
    out_betas = np.zeros(NUM_BETAS)
    out_betas[: min(NUM_BETAS, betas.size)] = betas[:NUM_BETAS]
    arrays = {"poses": poses.astype(np.float32), "trans": trans.astype(np.float32),
              "betas": out_betas.astype(np.float32), "gender": str(seq["gender"]),
              "mocap_framerate": np.float64(seq.fps)}
    record = {"source": str(seq.path), "body_model": model.id, "up_axis": "+z",
              "z_up_from_y_up": r.tolist(), "keys": list(AMASS_KEYS)}
    return arrays, record


def export_amass(path: str | Path, out: str | Path) -> Path:
    """Write ``out`` (.npz) and its ``.json`` sidecar."""
    arrays, record = amass_arrays(path)
    out = Path(out)
    atomic_save_npz(out, arrays)
    atomic_write_json(out.with_suffix(".json"), record)
    return out
