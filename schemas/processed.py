"""Processed sequence NPZ (one per take): what every stage after tracking reads.

Written by the FORCE import, the tracking pipeline and augmentation alike,
so real, simulated, imported and augmented data look the same.

World frame everywhere: metres, right-handed, y up, floor at y = 0.
"""

from __future__ import annotations

import json

import numpy as np

from core.errors import SchemaError
from schemas.npz_contract import Field, NpzContract

VERSION = "forcekit.processed/1"
ACTION_NAMES = ("idle", "walk", "carry", "push", "pull")
OUTCOMES = ("success", "dropped", "failed")
HANDS = ("left", "right")
WORLD = "world (y up, floor y=0)"
WORLD_FRAME = "forcekit world: metres, right-handed, +y up, floor at y = 0"
HAND_MODES = ("left", "right", "both", "none")


def _actions_sum_to_one(data, file):
    a = np.asarray(data["actions"], dtype=np.float64)
    s = a.sum(axis=1)
    bad = np.abs(s - 1.0) > 1e-3
    if bad.any():
        t = int(np.argmax(bad))
        return [SchemaError(file, "actions", "channels that sum to 1 (soft one-hot)",
                            f"sum {s[t]:.4f}", frame=t)]
    return []


def _transform_rigid(data, file):
    m = np.asarray(data["world_from_source"], dtype=np.float64)
    r = m[:3, :3]
    err = np.abs(r.T @ r - np.eye(3)).max()
    if err > 1e-5 or abs(np.linalg.det(r) - 1) > 1e-5 or np.abs(m[3] - (0, 0, 0, 1)).max() > 0:
        return [SchemaError(file, "world_from_source", "a rigid 4x4 transform "
                            "(R^T R = I, det R = +1, last row 0 0 0 1)",
                            f"|R^T R - I| = {err:.2e}, det {np.linalg.det(r):.4f}")]
    return []


def _provenance_json(data, file):
    try:
        obj = json.loads(str(data["provenance"]))
    except json.JSONDecodeError as exc:
        return [SchemaError(file, "provenance", "a JSON object", f"invalid JSON ({exc})")]
    if not isinstance(obj, dict):
        return [SchemaError(file, "provenance", "a JSON object", type(obj).__name__)]
    return []


CONTRACT = NpzContract(
    name="processed sequence",
    version=VERSION,
    symbols={"P": (66, 72, 156)},
    fields=[
        Field("schema_version", (), "str", "contract version", choices=(VERSION,)),
        Field("sequence_id", (), "str", "take / sequence name, unique in a dataset"),
        Field("fps", (), "float", "frame rate", units="Hz", value_range=(1.0, 1000.0)),
        Field("body_model", (), "str", "body model id (name@hash) that gives joints from poses"),
        Field("gender", (), "str", "body model gender", choices=("neutral", "male", "female")),
        Field("betas", ("S",), "float", "shape coefficients of the body model"),
        Field("poses", ("T", "P"), "float",
              "axis-angle per joint in SMPL order: 22 body (P=66), SMPL 24 (72) or SMPL-H 52 "
              "(156) joints; the first 3 values are the global orientation", units="rad",
              frame=WORLD),
        Field("trans", ("T", 3), "float", "root translation of the body model", units="m",
              frame=WORLD),
        Field("joints", ("T", 22, 3), "float", "the 22 SMPL body joints", units="m",
              frame=WORLD),
        Field("obj_id", (), "str", "object name (key of the object table)"),
        Field("obj_rot", ("T", 3), "float", "object rotation, object frame to world, "
              "axis-angle", units="rad", frame=WORLD),
        Field("obj_trans", ("T", 3), "float", "object frame origin (its mesh's bounding-box "
              "centre)", units="m", frame=WORLD),
        Field("contacts", ("T", 2), "bool", "hand-object contact, [left, right]"),
        Field("contact_points", ("T", 2, 3), "float", "contact point on the object surface "
              "per hand; NaN where that hand has no contact", units="m", frame="object",
              nan_unless="contacts"),
        Field("actions", ("T", 5), "float", "soft action channels " + "/".join(ACTION_NAMES)
              + "; each row sums to 1", value_range=(0.0, 1.0)),
        Field("human_force", ("T", 3), "float", "force the person applies to the object",
              units="N", frame=WORLD),
        Field("resistance", ("T",), "float", "force resisting the interaction (weight for "
              "carry, friction for push/pull); 0 without interaction", units="N",
              value_range=(0.0, 1e5)),
        Field("added_mass_kg", (), "float", "removable mass added to the object", units="kg",
              value_range=(0.0, 1000.0)),
        Field("outcome", (), "str", "how the attempt ended", choices=OUTCOMES),
        Field("hand_mode", (), "str", "hands the interaction uses", choices=HAND_MODES),
        Field("world_frame", (), "str", "description of the world frame"),
        Field("world_from_source", (4, 4), "float", "rigid transform applied to the source "
              "data to reach this world frame", units="m"),
        Field("provenance", (), "str", "JSON: source files and hashes, config, code version"),
    ],
    checks=[_actions_sum_to_one, _transform_rigid, _provenance_json],
)


class ProcessedSequence:
    """A processed sequence read back: its path and arrays (keys as in CONTRACT)."""

    def __init__(self, path, data: dict):
        from pathlib import Path

        self.path = Path(path)
        self.data = data

    @classmethod
    def load(cls, path):
        """Read ``path`` without pickle and check it (raises the first SchemaError)."""
        data, errors = CONTRACT.load(path)
        errors = errors or CONTRACT.validate(data, str(path))
        if errors:
            raise errors[0]
        return cls(path, data)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key]

    @property
    def name(self) -> str:
        return str(self.data["sequence_id"])

    @property
    def frames(self) -> int:
        return int(self.data["joints"].shape[0])

    @property
    def fps(self) -> float:
        return float(self.data["fps"])
