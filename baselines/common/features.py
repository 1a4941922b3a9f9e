"""Network inputs and outputs, built the same way from ground truth (training) and
from a rollout's state (run time).

Every vector is in the character's root frame at its frame (:mod:`.frames`):
metres, y up; velocities in m/s; forces in newtons. A 13-sample window covers
frames ``t-30 .. t+30`` in steps of 5 (as the FORCE paper).

Inputs at frame t (``input_layout``)
    pose        joints (22 x 3) and joint velocities (22 x 3)
    rotations   the 22 joints' 6D rotations (the pelvis in the root frame, every
                other joint relative to its parent, as the body model's pose)
    trajectory  13 samples x (position x/z, direction sin/cos, 5 action channels)
    goal        the task to do with the object: carry / push / pull (one-hot)
    object      the object's position (3) and rotation (6D forward/up) at the 13
                samples (as the FORCE paper's object window): the goal and where
                it is to go
    geometry    8x8x8 voxels over the object's box: occupancy (512) and
                root-to-voxel vectors (512 x 3) — 2048 values; object position
                and voxel vectors are capped at ``SENSOR_M`` (an interaction
                sensor's range, as NSM's)
    phase       4 phase channels x (A sin, A cos)
    physics     human force at the 13 samples (13 x 4: x, y, z and the horizontal
                part's length, :func:`force_features`), resistance (1), binary
                hand contacts at the 13 samples (13 x 2); which of these a method
                sees is its ``physics`` mode. A method given the resistance and the
                force (FORCE) sees and predicts the force in units of the episode's
                resistance (:func:`force_unit`), so a 10 N box's lift is as precise as
                a 300 N one's
Outputs for frame t+1 (``output_layout``)
    pose, rotations (as the inputs), root update (x/z in frame t, yaw change), future
    trajectory (6 samples x position/direction in frame t+1), joints and the future
    trajectory's positions in the object frame, object pose, phase; with physics also the force and
    contacts at t+1 and 6 future samples (the force in the inputs' units).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from baselines.common.frames import direction, to_root, wrap, yaw_matrix
from core.rotations import matrix_to_rot6d, rot6d_to_matrix

OFFSETS = np.arange(-30, 31, 5)
FUTURE = OFFSETS[OFFSETS > 0]
NOW = int(np.flatnonzero(OFFSETS == 0)[0])
VOXELS = 8
J = 22
PHASE_DIM = 8
SENSOR_M = 2.0
"""object position and root-to-voxel vectors are capped at this length (m)"""
GOALS = ("carry", "push", "pull")
"""the goal channels (the task of an episode)"""
FORCE_CHANNELS = 4
"""per force sample: x, y, z (root frame) and the length of the horizontal part"""
FORCE_UNIT_FLOOR_N = 5.0
"""the smallest force unit (N): an episode whose resistance is below it (or 0, no
contact at all) has its force in units of this many newtons"""
PHYSICS_MODES = ("none", "full", "no-resistance", "resistance-contacts")
"""none: no physics; full: force + resistance + contacts (FORCE); no-resistance: force +
contacts; resistance-contacts: resistance + contacts without force (NSM+, SAMP+)."""


class Layout:
    """Named consecutive slices of a feature vector."""

    def __init__(self, parts: list[tuple[str, int]]):
        self.parts = parts
        self.slices: dict[str, slice] = {}
        start = 0
        for name, size in parts:
            self.slices[name] = slice(start, start + size)
            start += size
        self.size = start

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]

    def __contains__(self, name: str) -> bool:
        return name in self.slices

    def assemble(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """values : name -> (B, size) arrays  ->  (B, self.size) float32."""
        return np.concatenate([np.asarray(values[n], np.float32).reshape(len(values[n]), -1)
                               for n, _ in self.parts], axis=1)


def has_force(physics: str) -> bool:
    return physics in ("full", "no-resistance")


def has_resistance(physics: str) -> bool:
    return physics in ("full", "resistance-contacts")


def has_contacts(physics: str) -> bool:
    return physics != "none"


def relative_force(physics: str) -> bool:
    """Whether the network's force is in units of the episode's resistance (a method
    given both: FORCE); else it is in newtons."""
    return has_force(physics) and has_resistance(physics)


def resistance_unit(resistance: np.ndarray) -> np.ndarray:
    """resistance : (..., T) N, per frame (0 off contact)  ->  (...,) N: the episode's
    resistance (it is constant over its contact frames in the FORCE release), at least
    ``FORCE_UNIT_FLOOR_N``."""
    return np.maximum(task_resistance(resistance), FORCE_UNIT_FLOOR_N)


def task_resistance(resistance: np.ndarray) -> np.ndarray:
    """resistance : (..., T) N, per frame (0 off contact; padding 0)  ->  (...,) N: the
    resistance the episode's task sets (constant over its contact frames in the FORCE
    release), 0 where no frame has one."""
    r = np.asarray(resistance, dtype=np.float64)
    return r.max(axis=-1) if r.shape[-1] else np.zeros(r.shape[:-1])


def with_known_resistance(tr: Tracks, known: bool) -> Tracks:
    """``tr`` with :attr:`Tracks.task_resistance` from its resistance track where
    ``known`` (``MethodSpec.resistance_known``), else ``tr`` itself; the arrays are shared,
    not copied."""
    from dataclasses import replace

    if not known:
        return tr
    return replace(tr, task_resistance=task_resistance(tr.resistance))


def force_features(force: np.ndarray) -> np.ndarray:
    """force : (..., 3) in the root frame (units of :func:`force_unit`)  ->  (..., 4):
    x, y, z and the length of the horizontal part (x, z).

    The data's push / pull force points along the object's acceleration (the paper's
    ``m g eta a/|a| + m a``), so its horizontal direction in the root frame is spread
    over every angle: a network fitting the vector alone predicts a mean of vectors
    that cancel, about half the resistance, while the object-motion test reads the
    horizontal length. Its own channel is predicted unshrunk (:func:`force_vectors`)."""
    f = np.asarray(force, dtype=np.float64)
    return np.concatenate([f, np.linalg.norm(f[..., [0, 2]], axis=-1, keepdims=True)], -1)


def force_vectors(features: np.ndarray) -> np.ndarray:
    """The inverse of :func:`force_features` for predicted features (..., 4) ->
    (..., 3): the horizontal part scaled to the predicted length (at least 0), its
    direction the predicted x, z (+z, the facing, where those are 0)."""
    f = np.asarray(features, dtype=np.float64)
    h = f[..., [0, 2]]
    n = np.linalg.norm(h, axis=-1, keepdims=True)
    direction = np.where(n > 1e-12, h / np.maximum(n, 1e-12), np.array([0.0, 1.0]))
    h = direction * np.maximum(f[..., 3:4], 0.0)
    return np.stack([h[..., 0], f[..., 1], h[..., 1]], axis=-1)


def encode_force(force: np.ndarray, yaw: np.ndarray, unit: np.ndarray) -> np.ndarray:
    """force : (N, K, 3) N, world; yaw : (N,) the root frames' facing; unit : (N,) N
    (:func:`force_unit`)  ->  (N, K, 4) the network's force features."""
    return force_features(_rotate(force, yaw) / np.asarray(unit)[:, None, None])


def decode_force(features: np.ndarray, yaw: np.ndarray, unit: np.ndarray) -> np.ndarray:
    """The inverse of :func:`encode_force` for predicted features (N, K, 4) -> (N, K, 3)
    N, world (:func:`force_vectors`)."""
    f = force_vectors(features) * np.asarray(unit)[:, None, None]
    return np.einsum("nij,nkj->nki", yaw_matrix(yaw), f)


def force_unit(tr: Tracks, ep: np.ndarray, physics: str) -> np.ndarray:
    """(N,) newtons per unit of the network's force for episodes ``ep`` (N,): the
    episode's resistance (``tr.force_scale``, else :func:`resistance_unit` of its
    resistance track) for a method with :func:`relative_force`, else 1."""
    ep = np.asarray(ep)
    if not relative_force(physics):
        return np.ones(len(ep))
    if tr.force_scale is not None:
        return np.asarray(tr.force_scale, np.float64)[ep]
    return resistance_unit(tr.resistance[ep])


def input_layout(physics: str) -> Layout:
    parts = [("pose", 2 * J * 3), ("rotations", J * 6), ("trajectory", len(OFFSETS) * 9),
             ("goal", len(GOALS)), ("object", len(OFFSETS) * 9),
             ("geometry", VOXELS ** 3 * 4), ("phase", PHASE_DIM)]
    if has_force(physics):
        parts.append(("force", len(OFFSETS) * FORCE_CHANNELS))
    if has_resistance(physics):
        parts.append(("resistance", 1))
    if has_contacts(physics):
        parts.append(("contacts", len(OFFSETS) * 2))
    return Layout(parts)


def output_layout(physics: str) -> Layout:
    parts = [("pose", 2 * J * 3), ("rotations", J * 6), ("root", 3),
             ("future", len(FUTURE) * 4),
             ("object_joints", J * 3), ("object_trajectory", len(FUTURE) * 3),
             ("object", 9), ("phase", PHASE_DIM)]
    if has_force(physics):
        parts.append(("force", (1 + len(FUTURE)) * FORCE_CHANNELS))
    if has_contacts(physics):
        parts.append(("contacts", (1 + len(FUTURE)) * 2))
    return Layout(parts)


@dataclass
class Geometry:
    """An object's voxel sensor. centres : (512, 3) metres, object frame (the box's
    8x8x8 cell centres, 10 % margin); occupancy : (512,) 1 inside the object."""

    centres: np.ndarray
    occupancy: np.ndarray


def object_geometry(extent: np.ndarray, sdf) -> Geometry:
    """extent : (3,) the mesh's box size (m); sdf : a callable (N, 3) -> (N,) signed
    distance (m, negative inside) in the object frame (``DistanceField.query``)."""
    half = 0.55 * np.asarray(extent, dtype=np.float64)
    axes = [(np.arange(VOXELS) + 0.5) / VOXELS * 2 * h - h for h in half]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return Geometry(centres, (np.asarray(sdf(centres)) < 0).astype(np.float32))


@dataclass
class Tracks:
    """Per-episode time series the features read, batched: B episodes, T frames
    (padded to the longest; ``length`` (B,) the real frame counts).

    origin (B, T, 3) root on the floor, world; yaw (B, T) facing, radians;
    joints (B, T, 22, 3) world; actions (B, T, 5); force (B, T, 3) N world;
    contacts (B, T, 2) 0/1; resistance (B, T) N; phase (B, T, 8);
    obj_trans (B, T, 3) world; obj_rot (B, T, 3, 3) object to world;
    geometry: one per episode; rotations (B, T, 22, 6) 6D joint rotations (the
    pelvis in the world, the others parent-relative); goal (B, 3) the task.
    """

    origin: np.ndarray
    yaw: np.ndarray
    joints: np.ndarray
    actions: np.ndarray
    force: np.ndarray
    contacts: np.ndarray
    resistance: np.ndarray
    phase: np.ndarray
    obj_trans: np.ndarray
    obj_rot: np.ndarray
    length: np.ndarray
    fps: np.ndarray
    geometry: list[Geometry]
    rotations: np.ndarray | None = None
    goal: np.ndarray | None = None
    velocity: np.ndarray | None = None
    """(B, T, 22, 3) m/s world joint velocities, where known (a rollout's own predicted
    velocities); None: finite differences of ``joints``"""
    task_resistance: np.ndarray | None = None
    """(B,) N, each episode's resistance as its task sets it, known from its first frame
    (:func:`task_resistance`); where given, the network's resistance input is this at
    every frame (``MethodSpec.resistance_known``); None: the per-frame ``resistance``,
    felt on contact frames only"""
    force_scale: np.ndarray | None = None
    """(B,) N, each episode's force unit (:func:`force_unit`) where it is known ahead
    (an online trial's resistance, before any hand feels it); None: from ``resistance``"""


def sensed(vectors: np.ndarray) -> np.ndarray:
    """Root-to-object vectors (..., 3) as the character senses them: length capped at
    SENSOR_M (direction kept), so a far object looks like one at the sensor's edge
    rather than like nothing in the training data."""
    n = np.linalg.norm(vectors, axis=-1, keepdims=True)
    return vectors * np.minimum(1.0, SENSOR_M / np.maximum(n, 1e-9))


def _rotate(vectors: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """World vectors (B, ..., 3) into root frames of yaw (B,) (rotation only)."""
    r = yaw_matrix(yaw).reshape((len(yaw),) + (1,) * (vectors.ndim - 2) + (3, 3))
    return np.einsum("...ji,...j->...i", r, vectors)


def root_rotations(rot6d: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """rot6d : (N, 22, 6) with the pelvis in the world; yaw : (N,) the root frame's
    facing  ->  (N, 22 * 6) with the pelvis in the root frame."""
    out = np.array(rot6d, dtype=np.float64)
    pelvis = rot6d_to_matrix(out[:, 0])
    out[:, 0] = matrix_to_rot6d(np.einsum("nji,njk->nik", yaw_matrix(yaw), pelvis))
    return out.reshape(len(out), -1)


def _object_window(tr: Tracks, e2: np.ndarray, s: np.ndarray, o: np.ndarray,
                   yw: np.ndarray) -> np.ndarray:
    """The object's pose at samples s (N, K) in root frames (o, yw): (N, K, 9)."""
    ot, orot = tr.obj_trans[e2, s], tr.obj_rot[e2, s]
    rel = np.einsum("nji,nkjl->nkil", yaw_matrix(yw), orot)
    return np.concatenate([sensed(to_root(ot, o, yw)), matrix_to_rot6d(rel)], axis=-1)


def _samples(t: np.ndarray, length: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    return np.clip(t[:, None] + offsets[None], 0, length[:, None] - 1)


def build_inputs(tr: Tracks, ep: np.ndarray, t: np.ndarray, physics: str,
                 layout: Layout | None = None) -> np.ndarray:
    """Inputs at frames ``t`` (N,) of episodes ``ep`` (N,) -> (N, Din) float32."""
    layout = layout or input_layout(physics)
    o, yw = tr.origin[ep, t], tr.yaw[ep, t]
    jt = tr.joints[ep, t]
    if tr.velocity is None:
        vel = (jt - tr.joints[ep, np.maximum(t - 1, 0)]) * tr.fps[ep][:, None, None]
    else:
        vel = tr.velocity[ep, t]
    vals = {"pose": np.concatenate([to_root(jt, o, yw).reshape(len(t), -1),
                                    _rotate(vel, yw).reshape(len(t), -1)], axis=1),
            "rotations": root_rotations(tr.rotations[ep, t], yw), "goal": tr.goal[ep]}
    s = _samples(t, tr.length[ep], OFFSETS)
    e2 = ep[:, None]
    pos = to_root(tr.origin[e2, s], o, yw)[..., [0, 2]]
    vals["trajectory"] = np.concatenate([pos, direction(tr.yaw[e2, s], yw),
                                         tr.actions[e2, s]], axis=-1)
    vals["object"] = _object_window(tr, e2, s, o, yw)
    ot, orot = tr.obj_trans[ep, t], tr.obj_rot[ep, t]
    centres = np.stack([tr.geometry[e].centres for e in ep])
    occ = np.stack([tr.geometry[e].occupancy for e in ep])
    world = np.einsum("nij,nvj->nvi", orot, centres) + ot[:, None]
    vals["geometry"] = np.concatenate([occ, sensed(to_root(world, o, yw)).reshape(len(t), -1)],
                                      1)
    vals["phase"] = tr.phase[ep, t]
    if "force" in layout:
        vals["force"] = encode_force(tr.force[e2, s], yw, force_unit(tr, ep, physics))
    if "resistance" in layout:
        vals["resistance"] = (tr.resistance[ep, t] if tr.task_resistance is None
                              else np.asarray(tr.task_resistance, np.float64)[ep])[:, None]
    if "contacts" in layout:
        vals["contacts"] = tr.contacts[e2, s]
    return layout.assemble(vals)


def build_outputs(tr: Tracks, ep: np.ndarray, t: np.ndarray, physics: str,
                  layout: Layout | None = None) -> np.ndarray:
    """Targets for frame t+1 given frame t (``t`` < length - 1) -> (N, Dout) float32."""
    layout = layout or output_layout(physics)
    n = len(t)
    t1 = t + 1
    o0, y0 = tr.origin[ep, t], tr.yaw[ep, t]
    o1, y1 = tr.origin[ep, t1], tr.yaw[ep, t1]
    j1, j0 = tr.joints[ep, t1], tr.joints[ep, t]
    fps = tr.fps[ep]
    vals = {"pose": np.concatenate([to_root(j1, o1, y1).reshape(n, -1),
                                    (_rotate(j1 - j0, y1) * fps[:, None, None]).reshape(n, -1)],
                                   axis=1),
            "rotations": root_rotations(tr.rotations[ep, t1], y1)}
    step = to_root(o1[:, None], o0, y0)[:, 0, [0, 2]]
    vals["root"] = np.concatenate([step * fps[:, None], wrap(y1 - y0)[:, None] * fps[:, None]],
                                  axis=1)
    s = _samples(t1, tr.length[ep], FUTURE)
    e2 = ep[:, None]
    vals["future"] = np.concatenate([to_root(tr.origin[e2, s], o1, y1)[..., [0, 2]],
                                     direction(tr.yaw[e2, s], y1)], axis=-1)
    ot, orot = tr.obj_trans[ep, t1], tr.obj_rot[ep, t1]
    vals["object_joints"] = np.einsum("nji,nkj->nki", orot, j1 - ot[:, None]).reshape(n, -1)
    vals["object_trajectory"] = np.einsum("nji,nkj->nki", orot, tr.origin[e2, s] - ot[:, None])
    rel_rot = np.einsum("nji,njk->nik", yaw_matrix(y1), orot)
    vals["object"] = np.concatenate([to_root(ot[:, None], o1, y1)[:, 0],
                                     matrix_to_rot6d(rel_rot)], axis=1)
    vals["phase"] = tr.phase[ep, t1]
    s1 = np.concatenate([t1[:, None], s], axis=1)
    if "force" in layout:
        vals["force"] = encode_force(tr.force[e2, s1], y1, force_unit(tr, ep, physics))
    if "contacts" in layout:
        vals["contacts"] = tr.contacts[e2, s1]
    return layout.assemble(vals)
