"""The controller interface methods implement to run a protocol locally, the
protocol runner that turns a controller into a submission, and two reference
methods that need no training.

A controller is reset on an :class:`Episode` (a test sequence or an online
trial) and then asked for one :class:`Step` per frame, in order, so it can
synthesise autoregressively. Offline episodes carry the ground-truth control
signals; online episodes carry the trial only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from benchmark.data import Dataset, TestSequence
from benchmark.protocols import Trial
from core.errors import ConfigError
from core.rotations import matrix_to_axis_angle
from schemas import submission

CONTROL_KEYS = ("trans", "root_orient", "actions", "obj_rot", "obj_trans", "contacts",
                "resistance", "human_force")
"""The offline protocol's ground-truth control signals (T frames at the sequence's rate;
world frame: metres, +y up, floor y = 0):

- ``trans`` (T, 3) float, m: the root trajectory's translation (SMPL ``trans``);
- ``root_orient`` (T, 3) float, rad: its orientation, axis-angle (SMPL global orient);
- ``actions`` (T, 5) float32 in [0, 1], rows sum to 1: idle, walk, carry, push, pull;
- ``obj_rot`` (T, 3) float, rad, axis-angle object-to-world; ``obj_trans`` (T, 3) m;
- ``contacts`` (T, 2) bool: [left, right] hand touches the object;
- ``resistance`` (T,) float, N: what the person works against (m g for a carry, m g eta
  for a push or pull) on contact frames, 0 elsewhere;
- ``human_force`` (T, 3) float, N, world: the force the person applies to the object
  (FORCE's physics encoding; :mod:`processing.forces`)."""


@dataclass
class Episode:
    """What a controller may know about one episode.

    init_joints : (22, 3) metres, the first frame's joints (offline) or None
    control : offline ground-truth control signals, (T, ...) arrays keyed by
        ``CONTROL_KEYS`` (shapes, units and frames listed there); empty online
    trial : the online trial, or None
    """

    name: str
    protocol: str
    fps: float
    frames: int
    object: str
    init_joints: np.ndarray | None = None
    init_poses: np.ndarray | None = None
    control: dict[str, np.ndarray] = field(default_factory=dict)
    trial: Trial | None = None


@dataclass
class Step:
    """One synthesised frame: joints (22, 3) metres, world; optional SMPL pose (P,),
    translation (3,) and the object's position (3,) / rotation (3,) if the method moves it."""

    joints: np.ndarray
    poses: np.ndarray | None = None
    trans: np.ndarray | None = None
    obj_trans: np.ndarray | None = None
    obj_rot: np.ndarray | None = None


class Controller(Protocol):
    """What a method implements to run the benchmark's protocols."""

    name: str

    def reset(self, episode: Episode) -> None:
        """Start an episode."""

    def step(self, t: int) -> Step:
        """Frame ``t`` (0, 1, 2, ... in order)."""


def offline_episode(seq: TestSequence) -> Episode:
    return Episode(seq.name, "offline", seq.fps, seq.frames, str(seq["obj_id"]),
                   np.asarray(seq["joints"][0], dtype=np.float64),
                   np.asarray(seq["poses"][0], dtype=np.float64),
                   {**{k: np.asarray(seq[k]) for k in CONTROL_KEYS if k != "root_orient"},
                    "root_orient": np.asarray(seq["poses"][:, :3])})


def online_episode(trial: Trial) -> Episode:
    return Episode(trial.trial_id, "online", trial.fps, trial.frames, trial.object, trial=trial)


def run_protocol(controller: Controller, episodes: list[Episode], protocol: str,
                 meta: dict[str, str] | None = None) -> dict[str, np.ndarray]:
    """Run ``controller`` on every episode; returns the submission's arrays."""
    out: dict[str, np.ndarray] = {"schema_version": np.array(submission.VERSION),
                                  "meta/method": np.array(controller.name),
                                  "meta/protocol": np.array(protocol)}
    for k, v in (meta or {}).items():
        out[f"meta/{k}"] = np.array(str(v))
    for ep in episodes:
        controller.reset(ep)
        steps = [controller.step(t) for t in range(ep.frames)]
        out[f"{ep.name}/joints"] = np.stack([s.joints for s in steps]).astype(np.float32)
        for key in ("poses", "trans", "obj_trans", "obj_rot"):
            if all(getattr(s, key) is not None for s in steps):
                out[f"{ep.name}/{key}"] = np.stack([getattr(s, key) for s in steps]).astype(
                    np.float32)
    return out


# ------------------------------------------------------------ reference methods
def _yaw(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


class GroundTruthReplay:
    """Upper reference. Offline: replays the ground truth. Online: replays a
    dataset sequence of the trial's action (and hand mode where possible),
    resampled to the trial's rate and moved rigidly (yaw + translation on the
    floor) so that its object starts where the trial puts it; the object's
    orientation is the recorded one turned by the same yaw (submitted as
    ``obj_rot``), not the trial's, so that the hands meet it as they did."""

    name = "ground-truth replay"

    def __init__(self, dataset: Dataset, library_split: str = "train"):
        self.dataset = dataset
        self.library_split = library_split
        self._library: list[TestSequence] | None = None
        self._ep: Episode | None = None
        self._frames: dict[str, np.ndarray] = {}

    def _pick(self, trial: Trial) -> TestSequence:
        if self._library is None:
            self._library = [s for s in self.dataset.sequences(self.library_split)
                             if str(s["outcome"]) != "failed"]
        if not self._library:
            raise ConfigError(f"{self.dataset.root}: the ground-truth replay needs a "
                              f"successful attempt in split {self.library_split!r} to replay "
                              "online; it has none")
        hands = "both" if trial.hands == "both" else trial.hands
        ranked = sorted(self._library, key=lambda s: (
            s.action != trial.action, str(s["hand_mode"]) != hands,
            str(s["obj_id"]) != trial.object, s.name))
        return ranked[0]

    def reset(self, episode: Episode) -> None:
        self._ep = episode
        if episode.protocol == "offline":
            seq = self.dataset.sequence(episode.name)
            self._frames = {"joints": seq["joints"], "poses": seq["poses"],
                            "trans": seq["trans"], "obj_trans": seq["obj_trans"],
                            "obj_rot": seq["obj_rot"]}
            return
        trial = episode.trial
        seq = self._pick(trial)
        src_t = np.arange(seq.frames) / seq.fps
        idx = np.minimum(np.searchsorted(src_t, np.arange(episode.frames) / episode.fps),
                         seq.frames - 1)
        obj0 = np.asarray(seq["obj_trans"][0], dtype=np.float64)
        root0 = np.asarray(seq["joints"][0, 0], dtype=np.float64)
        # yaw that turns the source's start->object direction onto the trial's
        d_src = (obj0 - root0)[[0, 2]]
        d_dst = (np.array(trial.object_position) - np.array(trial.start_root))[[0, 2]]
        theta = np.arctan2(d_dst[0], d_dst[1]) - np.arctan2(d_src[0], d_src[1])
        r = _yaw(theta)
        shift = np.array(trial.object_position) - r @ obj0
        shift[1] = 0.0
        j = np.asarray(seq["joints"], dtype=np.float64)[idx] @ r.T + shift
        o = np.asarray(seq["obj_trans"], dtype=np.float64)[idx] @ r.T + shift
        # the object turns with the motion, so hands and object stay as recorded
        rot = matrix_to_axis_angle(r[None] @ seq.obj_rot_matrices[idx])
        self._frames = {"joints": j, "obj_trans": o, "obj_rot": rot}

    def step(self, t: int) -> Step:
        f = self._frames
        return Step(np.asarray(f["joints"][t], np.float64),
                    None if "poses" not in f else np.asarray(f["poses"][t], np.float64),
                    None if "trans" not in f else np.asarray(f["trans"][t], np.float64),
                    np.asarray(f["obj_trans"][t], np.float64),
                    None if "obj_rot" not in f else np.asarray(f["obj_rot"][t], np.float64))


class ConstantVelocity:
    """Lower reference. The first pose is held rigid and carried along at a constant
    velocity: offline, the ground-truth root's mean velocity over the first 0.5 s;
    online, 1 m/s straight towards the object, stopping 0.7 m from its centre.
    It never moves the object."""

    name = "constant velocity"
    STOP_M = 0.7

    def __init__(self, stand_joints: np.ndarray | None = None):
        self.stand = stand_joints
        self._ep: Episode | None = None

    def reset(self, episode: Episode) -> None:
        self._ep = episode
        if episode.protocol == "offline":
            root = episode.control["trans"].astype(np.float64)
            k = max(1, min(len(root) - 1, int(0.5 * episode.fps)))
            self._vel = (root[k] - root[0]) / (k / episode.fps)
            self._vel[1] = 0.0
            self._pose = episode.init_joints
        else:
            trial = episode.trial
            start = np.array(trial.start_root)
            pose = self.stand if self.stand is not None else _default_stand()
            self._pose = pose - pose[0] + start
            d = (np.array(trial.object_position) - start)
            d[1] = 0.0
            self._dist = max(0.0, np.linalg.norm(d) - self.STOP_M)
            self._vel = d / max(np.linalg.norm(d), 1e-9)

    def step(self, t: int) -> Step:
        time = t / self._ep.fps
        if self._ep.protocol == "offline":
            return Step(self._pose + self._vel * time)
        return Step(self._pose + self._vel * min(time * 1.0, self._dist))


def _default_stand() -> np.ndarray:
    """(22, 3) a standing rest skeleton (the stand-in's rest joints), feet on the floor."""
    from core.body import load_body_model

    model = load_body_model("standin")
    j = (model.J_regressor @ model.v_template)[:22]
    low = model.v_template[:, 1].min()
    return j - np.array([0.0, low, 0.0])
