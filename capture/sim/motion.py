"""What a simulated take shows: body and object motion with their labels.

A :class:`Motion` holds one take's ground truth in the simulated world
(metres, +y up, floor y = 0) as processed-sequence arrays at its own frame
rate, and samples it at any time (the cameras' 30 fps frames, the suit's
60 Hz ticks). It comes from a replayed processed sequence (:func:`replay`,
e.g. a FORCE import; read from its file, never through ``processing/``) or
from the procedural generator (:mod:`capture.sim.procedural`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.body import BodyModel
from core.body.loaders import load_body_model_by_id
from core.errors import SchemaError
from core.mesh import ObjectMesh
from core.rotations import axis_angle_to_quat, quat_to_axis_angle
from schemas.processed import ACTION_NAMES

LINEAR = ("trans", "joints", "obj_trans", "human_force", "resistance")
ROTATIONS = ("poses", "obj_rot")
NEAREST = ("contacts", "contact_points", "actions")
SCALARS = ("obj_id", "added_mass_kg", "outcome", "hand_mode", "gender", "body_model")


@dataclass
class Motion:
    """One take's ground truth.

    arrays : processed-sequence arrays at ``fps`` (``poses`` (T, P) axis-angle,
        ``trans`` (T, 3) m, ``joints`` (T, 22, 3) m world, ``obj_rot`` (T, 3) axis-angle
        object to world, ``obj_trans`` (T, 3) m, ``contacts`` (T, 2) bool [left, right],
        ``contact_points`` (T, 2, 3) m object frame, ``actions`` (T, 5), ``human_force``
        (T, 3) N world, ``resistance`` (T,) N)
    meta : ``obj_id``, ``added_mass_kg``, ``outcome``, ``hand_mode``, ``gender``, ``body_model``
    """

    fps: float
    model: BodyModel
    mesh: ObjectMesh
    betas: np.ndarray
    arrays: dict[str, np.ndarray]
    meta: dict
    source: str
    extra: dict = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return int(self.arrays["poses"].shape[0])

    @property
    def duration_s(self) -> float:
        return (self.frames - 1) / self.fps

    def sample(self, t_s: np.ndarray) -> dict[str, np.ndarray]:
        """The motion at times ``t_s`` ((N,) seconds from the take's start, clamped to
        it): translations and forces interpolated linearly, rotations (per joint and the
        object's) by normalised quaternion interpolation, labels from the nearest frame."""
        u = np.clip(np.asarray(t_s, np.float64) * self.fps, 0.0, self.frames - 1)
        i0 = np.minimum(np.floor(u).astype(int), self.frames - 2) if self.frames > 1 \
            else np.zeros(u.shape, int)
        i1 = np.minimum(i0 + 1, self.frames - 1)
        w = (u - i0) if self.frames > 1 else np.zeros(u.shape)
        near = np.rint(u).astype(int)
        out = {}
        for k in LINEAR:
            a = self.arrays[k]
            ww = w.reshape((-1,) + (1,) * (a.ndim - 1))
            out[k] = (1 - ww) * a[i0] + ww * a[i1]
        for k in ROTATIONS:
            a = self.arrays[k]
            shape = a.shape[1:]
            q0 = axis_angle_to_quat(a[i0].reshape(len(i0), -1, 3))
            q1 = axis_angle_to_quat(a[i1].reshape(len(i1), -1, 3))
            q1 = q1 * np.where(np.sum(q0 * q1, axis=-1, keepdims=True) < 0, -1.0, 1.0)
            q = (1 - w)[:, None, None] * q0 + w[:, None, None] * q1
            q /= np.linalg.norm(q, axis=-1, keepdims=True)
            out[k] = quat_to_axis_angle(q).reshape((len(u),) + shape)
        for k in NEAREST:
            out[k] = self.arrays[k][near]
        return out


def _shift(joints: np.ndarray, obj_trans: np.ndarray) -> np.ndarray:
    """(3,) horizontal shift that centres a take on the capture area: the mean of its
    pelvis and object positions moves to the origin."""
    shift = -np.concatenate([joints[:, 0], obj_trans]).mean(axis=0)
    shift[1] = 0.0
    return shift


REPLAY_FROM = ("start", "contact")


def replay(source: Path, seconds: float, start: str = "start") -> Motion:
    """``seconds`` of a processed sequence file, centred on the capture area: from its
    first frame (``start="start"``) or from 1 s before the first hand contact
    (``"contact"``: the object still at rest, the interaction inside the window).

    The object mesh is read from ``<dataset>/objects/<obj_id>.ply`` beside the
    sequence's ``sequences/`` folder, the body model from the sequence's ``body_model``.
    """
    source = Path(source)
    with np.load(source, allow_pickle=False) as z:
        seq = {k: z[k] for k in z.files}
    for key in ("poses", "trans", "joints", "obj_trans", "obj_rot", "fps", "obj_id"):
        if key not in seq:
            raise SchemaError(source, key, "a processed sequence key", "missing")
    fps = float(seq["fps"])
    if start not in REPLAY_FROM:
        raise SchemaError(source, "replay start", " or ".join(REPLAY_FROM), start)
    k0 = 0
    if start == "contact" and "contacts" in seq and np.asarray(seq["contacts"]).any():
        k0 = max(0, int(np.argmax(np.asarray(seq["contacts"]).any(axis=1))) - int(fps))
    n = min(seq["poses"].shape[0] - k0, int(np.ceil(seconds * fps)) + 1)
    arrays = {k: np.asarray(seq[k])[k0:k0 + n] for k in LINEAR + ROTATIONS + NEAREST}
    for k in LINEAR + ROTATIONS:
        arrays[k] = arrays[k].astype(np.float64)
    shift = _shift(arrays["joints"], arrays["obj_trans"])
    for k in ("trans", "obj_trans"):
        arrays[k] = arrays[k] + shift
    arrays["joints"] = arrays["joints"] + shift
    model = load_body_model_by_id(str(seq["body_model"]), str(seq["gender"]), source)
    mesh = ObjectMesh.load(source.parent.parent / "objects" / f"{seq['obj_id']}.ply")
    betas = np.asarray(seq["betas"], np.float64)
    meta = {k: seq[k].item() if seq[k].ndim == 0 else seq[k] for k in SCALARS}
    return Motion(fps, model, mesh, betas, arrays, meta, f"replay of {source.name}",
                  {"source_file": source.name, "world_shift_m": shift.tolist(),
                   "source_frames": n, "source_start_frame": k0, **_interaction(seq)})


def _interaction(seq: dict) -> dict:
    """What a replayed sequence shows, for per-action evaluation: ``action`` (the most
    labelled of carry / push / pull over the whole sequence) and ``hands`` (``both`` or
    ``one``, from its ``hand_mode``)."""
    out = {}
    actions = np.asarray(seq.get("actions", np.zeros((0, 5))))
    if actions.ndim == 2 and actions.shape[1] == len(ACTION_NAMES) and len(actions):
        out["action"] = ACTION_NAMES[2 + int(np.argmax(actions[:, 2:].sum(axis=0)))]
    if "hand_mode" in seq:
        out["hands"] = "both" if str(seq["hand_mode"]) == "both" else "one"
    return out
