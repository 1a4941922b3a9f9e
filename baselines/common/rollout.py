"""Autoregressive rollout of a trained method over benchmark episodes, batched, and
the benchmark's controller interface on top of it.

Every step builds the inputs of frame t from the rollout's own history (pose,
facing, phase; online also the predicted force) and the episode's control signals, runs the
network, and writes frame t+1:

- offline: the root follows the ground-truth root trajectory (translation, and the
  facing of the root orientation); pose and phase are the method's. The object
  the method sees is the given one; the object trajectory it submits is its own
  prediction, moved only while the hands touch it (and, for methods with the
  physics encoding, while the force passes the benchmark's object-motion test,
  :mod:`benchmark.physics`: offline the given ground-truth force, online the
  predicted one capped at the strongest force in the training data; an object at rest
  is set moving by the current frame's force and kept moving by the mean since it
  started, at most the test's 0.5 s: :func:`gate_start`; online, a frame's force is
  the mean of the network's predictions for it, :func:`ensemble_force`);
- online: a task planner (approach the object at a brisk walk, then carry / push /
  pull it) gives the trajectory, action channels and the object window; the root
  moves by the predicted root update blended with the planned path (``CONTROL_BLEND``
  of the plan, as NSM blends the user's control), and by the plan alone near the
  stopping point and
  during the interaction, where the plan keeps the pelvis at its spot behind the
  object (the approach ends with the pelvis ``STOP_M`` from the object's surface, as the
  data's people stand at first touch) and moves on only while the object passed the
  object-motion test. The object moves by the same rule as above, else stays (or
  falls back to rest). The hand contacts the network sees for the current frame are
  the observed ones (wrist within ``TOUCH_M`` of the surface); its predicted future
  contacts stay ahead, and during the interaction the plan holds those of the trial's
  hands at 1 (the task is to take hold with them). The resistance it sees is the
  trial's while a hand touches the object and 0 before, as in the data (where
  resistance is set on contact frames only;
  a resistance felt from the first frame on by a network trained on the felt one kept
  FORCE's hands off the object: on 24 trials of the full release the object moved 20 cm
  in 29 % of trials, 46 % with both changes); a method trained on the task's resistance
  from the first frame (``MethodSpec.resistance_known``: FORCE, since stage 12) sees the
  trial's from the first frame (``Tracks.task_resistance``); the object-motion test
  always uses the trial's resistance. Likewise the
  force fed back is 0 while no hand touches the object (only contact frames carry force
  in the data), and for a method given the resistance (FORCE) the force window's future
  samples during the interaction are the plan's: the force that works against the
  trial's resistance (:func:`planned_force`). The network's own force for the current
  frame is what the object-motion test checks.

FORCE's contact network samples the hand contact points once the person nears the
object, and arm IK makes the wrists meet them (online, a point beyond the arm's reach
gives way to the object's surface point nearest the shoulder, and the upper body first
bends forward at the spine as far as the arms need, ``LEAN_MAX_DEG`` at most).
InterDiff's interaction correction pushes joints out of the object and puts hands that
nearly touch it onto it.
All sampling noise is per episode (seeded by the episode's name), so batching does
not change the result.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np
import torch

from baselines.common.checkpoint import Bundle
from baselines.common.data import (
    MODEL_FPS,
    geometry_for,
    goal_of,
    interp,
    interp_rotations,
    joint_rotations,
    nearest,
    resample_times,
)
from baselines.common.features import (
    FORCE_CHANNELS,
    FUTURE,
    GOALS,
    Tracks,
    build_inputs,
    decode_force,
    force_features,
    force_unit,
    force_vectors,
    has_contacts,
    has_force,
    has_resistance,
    input_layout,
    output_layout,
    resistance_unit,
    task_resistance,
)
from baselines.common.frames import from_root, orient_yaw, to_root, yaw_matrix
from baselines.common.ik import ARMS, SPINE, axis_rotation, bend, bend_axis, bend_for_reach, reach
from baselines.common.phase import windows_for
from baselines.common.sensor_fold import MAX_BATCH, SensorFold
from baselines.families import family
from benchmark.controller import Episode, Step
from benchmark.data import Dataset
from benchmark.physics import GATE, can_move_now, driving_force
from core.errors import ConfigError
from core.rotations import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_rot6d,
    rot6d_to_matrix,
)

TOUCH_M = 0.15
"""a wrist this close to the object's surface can move it (the palm lies ~8 cm on)"""
PALM_M = 0.07
"""wrist target: the contact point moved this far towards the shoulder"""
NEAR_M = 1.2
"""online: contacts are sampled and IK engages with the pelvis this close (m, horizontally)
to the object's surface"""
STOP_M = 0.35
"""online: the approach stops with the pelvis this far (m, horizontally) from the object's
surface. Measured on the full release's train split, the pelvis stands 0.34 (carry), 0.47
(push) and 0.37 m (pull) from the surface at first touch (medians over 276 sequences).
Until stage version 5 this was measured from the object's half-width (half its largest
horizontal extent), so a long box approached from its broad side was stopped at up to
0.6 m from its surface, beyond the arms' reach"""
FULL_REACH_M = 0.6
"""online: IK reaches the contact points fully with the pelvis this close (m) to the
surface (the approach stops at STOP_M)"""
LEAN_MAX_DEG = 80.0
"""online: the furthest the upper body bends forward at the spine (deg) to bring the
wrists' contact targets within the arms' reach (0: never); the networks do not bend to a
low object by themselves, and arm IK alone stops short of it"""
LEAN_RATE_DEG_S = 90.0
"""online: how fast (deg/s) that bend may change"""
MAX_OBJ_SPEED = 2.0
FALL_M_S = 2.0
INPUT_CLIP = 5.0
CONTROL_BLEND = 0.8
"""online: share of the planned path in each root update during the approach (NSM's
trajectory blending). Until stage version 7 this was 0.5: the networks walk at about
0.5 m/s by themselves, so the blend walked at 0.5-0.55 m/s and objects 5-6 m away were
not reached within the 10 s of a trial"""
ARRIVE_M = 0.6
"""online: within this distance of the stopping point the planned path takes over the
root entirely (blend 1), so the character stops where the planner says instead of
walking on with its own momentum"""
IDLE, WALK, CARRY, PUSH, PULL = range(5)
DEFAULT_SPEEDS = {WALK: 0.5, CARRY: 0.3, PUSH: 0.5, PULL: 0.5}
"""m/s, where a checkpoint does not record its data's median speed per action"""
APPROACH_SPEED_CAP = 1.4
"""m/s: the approach walks at the data's brisk (90th percentile) walking speed, at most
this (a normal adult walk)"""
ACTION_INDEX = {"carry": CARRY, "push": PUSH, "pull": PULL}


@dataclass
class _Episode:
    ep: Episode
    frames: int
    hands: tuple[int, ...]
    action: str
    rest_h: float
    field: object
    rng: np.random.Generator
    ctrl: dict | None = None
    goal: np.ndarray | None = None
    contact_points: np.ndarray | None = None
    lean: float = 0.0
    """online: the upper body's forward bend at the spine (rad) for the arms' reach"""
    mode: str = "approach"
    remaining: float = np.inf
    """online: distance (m) left to the approach's stopping point"""
    stand: float = 0.0
    """online: where the pelvis stands during the interaction, m from the object's centre
    (horizontally; fixed when the approach ends)"""
    held: bool = False
    """the object passed the object-motion test at the last step"""
    held_since: int = 0
    """the model frame the object's current run of passed tests began"""
    interact_yaw: float = 0.0
    interact_t: int = 0
    force_sum: np.ndarray | None = None
    """online, methods with a force: (H, T, 4) N, world, force features
    (:func:`features.force_features`) summed over every force predicted
    for each frame so far (its own step's current sample and earlier steps' future
    samples; :meth:`Rollout.run`), one sum per ensemble horizon"""
    force_n: np.ndarray | None = None
    """(H, T) how many predictions ``force_sum`` holds per horizon and frame"""
    trace: dict[str, np.ndarray] | None = None
    """online: per frame what the object-motion test saw (:meth:`Rollout.run`'s
    ``traces``)"""


def _seed(seed: int, name: str) -> int:
    return (seed * 1_000_003 + zlib.crc32(name.encode())) % (2 ** 32)


def ensembled(horizon_s: float) -> np.ndarray:
    """(1 + len(FUTURE),) bool: which of a step's force samples (current, then the future
    ones) land at most ``horizon_s`` seconds ahead."""
    return np.r_[0, FUTURE] <= round(horizon_s * MODEL_FPS)


ENSEMBLED = ensembled(GATE.window_s)
"""online: which of a step's force samples (current, then the future ones) count towards
the force of the frames they land on by default: those at most the object-motion test's
window (0.5 s) ahead. The network's farther samples fall back towards the data's mean (on
seed 1's online pushes a median 0.74 and 0.57 of the resistance at 0.83 and 1 s, against
0.99 now)"""

HORIZONS_S: tuple[float, ...] = (GATE.window_s, 1.0)
"""online: the horizons (s) the rollout ensembles a frame's force over by default
(:class:`Rollout`'s ``horizons_s``): the object-motion test's 0.5 s window and 1 s; a
frame's force is the one of the ensembles that drives the object hardest
(:func:`strongest`). With the 0.5 s window alone (stage 9's default) FORCE seeds 1-3
reached 81.7 / 66.7 / 90.0 % online success, with both 81.7 / 94.2 / 90.8 %
(baselines/experiments/README.md, "force horizons")"""


def check_horizons(horizons_s) -> None:
    """Refuse force ensemble horizons that are not one or more seconds >= 0
    (:class:`Rollout`'s ``horizons_s``), with what was given."""
    if not horizons_s or min(horizons_s) < 0:
        raise ConfigError(f"force ensemble horizons: expected one or more seconds >= 0, "
                          f"got {list(horizons_s)}")


def ensemble_force(force_sum: np.ndarray, force_n: np.ndarray, t1: int,
                   samples: np.ndarray, keep: np.ndarray = ENSEMBLED) -> np.ndarray:
    """Add one step's predicted force samples to the running sums and return the force
    at frame t1: the mean of every prediction for it so far (temporal ensembling).

    force_sum : (T, 4) force features (:func:`features.force_features`) summed per frame,
    force_n : (T,) counts, both updated in place; samples : (1 + len(FUTURE), 3) N, world,
    the force predicted at t1 (current, then at t1 + FUTURE); keep : (1 + len(FUTURE),)
    bool, the samples that count (:func:`ensembled`; by default ``ENSEMBLED``). Only those
    that land within the episode count; the mean is taken over the features (the
    vertical part and the horizontal length each), so horizontal directions that differ
    do not shorten the force. Returns (3,) N, world."""
    at = t1 + np.r_[0, FUTURE]
    keep = (at < len(force_n)) & keep
    np.add.at(force_sum, at[keep], force_features(samples[keep]))
    np.add.at(force_n, at[keep], 1.0)
    return force_vectors(force_sum[t1] / force_n[t1])


def strongest(forces: np.ndarray, action: str) -> np.ndarray:
    """The force of ``forces`` (H, 3) N, world, that drives the object hardest for
    ``action`` (:func:`benchmark.physics.driving_force`; the first of equals). Returns
    (3,) N, world: the force of a frame where the rollout ensembles over several
    horizons (:class:`Rollout`'s ``horizons_s``)."""
    return forces[int(np.argmax(driving_force(forces, action)))]


def gate_start(t: int, window: int, held: bool, held_since: int) -> int:
    """The first frame of the force history the object-motion test reads at frame t:
    the trailing ``window`` frames, but no further back than the frame the object last
    began to move (``held_since``, while it moved at the last step: ``held``), and only
    frame t itself for an object at rest. So the force that sets an object moving is the
    current frame's, and the mean over the frames since then keeps it moving.

    Why, measured on the full release's train split (:func:`replay_gate`): in the data
    the static contact frames' force ramps up from zero (processing.forces), so at the
    first moving frame the trailing 0.5 s mean passes the test in 45 % (carry), 42 %
    (pull) and 39 % (push) of sequences within 0.1 s, and a method that reproduces the
    data's force cannot set the object moving; with this rule 91 / 97 / 77 %, and the
    moving frames pass 99.1 / 99.0 / 98.2 % of the time (trailing mean: 97.3 / 94.9 /
    95.2 %)."""
    lo = max(0, t + 1 - window)
    return max(lo, held_since) if held else t


def replay_gate(drive: np.ndarray, resistance: np.ndarray, fps: float) -> np.ndarray:
    """(T,) bool: the rollout's object-motion test (:func:`gate_start`,
    :func:`benchmark.physics.can_move_now`) replayed over a whole motion.

    drive : (T,) N, the driving force (:func:`benchmark.physics.driving_force`);
    resistance : (T,) N; fps : frames per second of both."""
    w = max(1, int(round(GATE.window_s * fps)))
    out = np.zeros(len(drive), bool)
    held, since = False, 0
    for t in range(len(drive)):
        ok = can_move_now(drive[gate_start(t, w, held, since):t + 1], float(resistance[t]))
        since = t if ok and not held else since
        held = out[t] = ok
    return out


def surface_distance(field, points: np.ndarray) -> np.ndarray:
    """Unsigned distance (m) of object-frame points (N, 3) to the object's surface, from
    its distance field (beyond the field's box: box distance plus the edge value)."""
    lo, hi = field.bounds
    clamped = np.clip(points, lo, hi)
    return np.abs(field.query(clamped)) + np.linalg.norm(points - clamped, axis=-1)


class Rollout:
    """Runs a trained method on episodes in batches.

    horizons_s : online, methods with a force: the horizons (s) a frame's force is
    ensembled over (:func:`ensemble_force`, :func:`ensembled`); with several, the frame's
    force is the ensemble that drives the object hardest (:func:`strongest`). Default
    ``HORIZONS_S``: the object-motion test's 0.5 s window and 1 s."""

    def __init__(self, bundle: Bundle, dataset: Dataset, seed: int = 0, ik: bool = True,
                 device: str = "cpu", fold: bool = True,
                 horizons_s: tuple[float, ...] = HORIZONS_S):
        check_horizons(horizons_s)
        self.ensembles = [ensembled(h) for h in horizons_s]
        self.device = torch.device(device)
        if self.device.type != "cpu":
            bundle.net.to(self.device)
        self.b = bundle
        self.spec = bundle.spec
        self.family = family(bundle.spec.family)
        self.ds = dataset
        self.seed = seed
        self.ik = ik and bundle.cnet is not None
        self.lin, self.lout = input_layout(self.spec.physics), output_layout(self.spec.physics)
        self.table = {o["name"]: o["action"] for o in dataset.object_table()["objects"]}
        # the planner commands the root speeds the training data shows per action
        speeds = {int(k): v for k, v in bundle.info.get("speeds", {}).items()}
        self.speed = {a: speeds.get(a, d) for a, d in DEFAULT_SPEEDS.items()}
        brisk = bundle.info.get("speeds_p90", {}).get(str(WALK), self.speed[WALK])
        self.approach_speed = float(min(max(brisk, self.speed[WALK]), APPROACH_SPEED_CAP))
        # submitted body-model poses: the mean shape of the data's body model; its pelvis
        # rests at ``pelvis_rest`` (trans = pelvis - pelvis_rest)
        model_id = bundle.info.get("body_model") or _first_model(dataset)
        self.model = dataset.body_model(model_id, "neutral") if model_id else None
        if self.model is not None:
            _, rest_j = self.model.shaped(np.zeros((1, self.model.num_betas)))
            self.pelvis_rest = np.asarray(rest_j)[0, 0]
        self._windows: np.ndarray | None = None
        # at batch 1 the step reads the first layer's weights from memory every frame;
        # with the object's sensor folded into it (exact up to floating-point order) it
        # reads a fifth of them. On the CPU, at batches up to MAX_BATCH, for the
        # families whose network allows it.
        self.fold = SensorFold(bundle.net.layers[0], self.lin, bundle.x_stats.mean,
                               bundle.x_stats.divisor, INPUT_CLIP) if (
            fold and self.family.folds_sensor and self.device.type == "cpu") else None

    # ------------------------------------------------------------------ network
    @torch.no_grad()
    def predict(self, x: np.ndarray, eps: list[_Episode], sensor: tuple | None = None
                ) -> np.ndarray:
        """Outputs (N, Dout) float64 in data units for inputs x (N, Din) of the episodes
        ``eps``; ``sensor`` (rot (N, 3, 3), pos (N, 3), [(object name, Geometry)] * N),
        the objects in the root frames, lets the first layer fold the sensor in."""
        # a state far outside the training data (z-score beyond INPUT_CLIP) is clipped to
        # its edge, so that one odd frame cannot run the rollout away
        xn = torch.from_numpy(np.clip(self.b.x_stats.norm(x), -INPUT_CLIP, INPUT_CLIP
                                      ).astype(np.float32)).to(self.device)
        rngs = [getattr(e, "rng", None) for e in eps]  # sampling families draw from them
        first = None
        if self.fold is not None and sensor is not None and len(x) <= MAX_BATCH:
            rot, pos, objects = sensor
            delta, corrected = self.fold.corrections(rot, pos, [g for _, g in objects])
            ok = self.fold.foldable(corrected)
            if ok.any():
                layer = self.b.net.layers[0]
                first = torch.empty(len(xn), layer.experts * layer.n_out)
                k = np.flatnonzero(ok)
                first[k] = self.fold.product(xn[k], rot[k], pos[k], [objects[i] for i in k],
                                             delta[k], corrected[k])
                if not ok.all():
                    k = np.flatnonzero(~ok)
                    first[k] = layer.product(xn[k])
        if first is not None:
            yn = self.family.predict(self.spec, self.b.net, xn, rngs, first=first)
        else:
            yn = self.family.predict(self.spec, self.b.net, xn, rngs)
        return self.b.y_stats.denorm(yn.cpu().numpy()).astype(np.float64)

    def _sensor(self, tr: Tracks, act: np.ndarray, t: int, eps: list[_Episode]) -> tuple:
        """The objects of episodes ``act`` at frame t in their root frames, for
        :meth:`predict`'s fold: rot (N, 3, 3), pos (N, 3), [(name, Geometry)]."""
        o, yw = tr.origin[act, t], tr.yaw[act, t]
        rot = np.einsum("nji,njk->nik", yaw_matrix(yw), tr.obj_rot[act, t])
        pos = to_root(tr.obj_trans[act, t][:, None], o, yw)[:, 0]
        return rot, pos, [(eps[i].ep.object, tr.geometry[i]) for i in act]

    def _step_outputs(self, x: np.ndarray, act: np.ndarray, eps: list[_Episode], t: int,
                      n_eps: int, tr: Tracks | None = None) -> np.ndarray:
        """The network's outputs for step t of the episodes ``act`` (N, Dout). InterDiff
        denoises a window of future outputs every ``window_stride`` steps and plays it
        out in between (its interaction correction still runs every step)."""
        if not self.family.windowed:
            sensor = self._sensor(tr, act, t, eps) if (
                self.fold is not None and tr is not None) else None
            return self.predict(x, [eps[i] for i in act], sensor)
        stride = max(1, self.spec.window // 2)
        k = t % stride
        if k == 0 or self._windows is None:
            if self._windows is None:
                self._windows = np.zeros((n_eps, self.spec.window, self.lout.size))
            self._windows[act] = self.predict(x, [eps[i] for i in act])
        return self._windows[act, k]

    # ------------------------------------------------------------------ set-up
    def _episode(self, ep: Episode) -> _Episode:
        mesh = self.ds.object_mesh(ep.object)
        ext = mesh.extent
        rng = np.random.default_rng(_seed(self.seed, ep.name))
        if ep.protocol == "online":
            tr = ep.trial
            hands = {"both": (0, 1), "left": (0,), "right": (1,)}[tr.hands]
            goal = np.zeros(len(GOALS))
            goal[GOALS.index(tr.action)] = 1.0
            n = ep.frames
            trace = {"drive_n": np.full(n, np.nan), "resistance_n": np.zeros(n),
                     "touching": np.zeros((n, 2), bool), "held": np.zeros(n, bool)}
            h = len(self.ensembles)
            sums = (np.zeros((h, n, FORCE_CHANNELS)), np.zeros((h, n))) if has_force(
                self.spec.physics) else (None, None)
            return _Episode(ep, ep.frames, hands, tr.action, 0.5 * ext[1],
                            self.ds.distance_field(ep.object), rng, goal=goal, trace=trace,
                            force_sum=sums[0], force_n=sums[1])
        times = resample_times(ep.frames, ep.fps)
        c = ep.control
        ctrl = {k: interp(c[k], ep.fps, times) for k in ("trans", "actions", "obj_trans",
                                                          "resistance", "human_force")}
        ctrl["obj_rot"] = nearest(axis_angle_to_matrix(np.asarray(c["obj_rot"], np.float64)),
                                  ep.fps, times)
        ctrl["contacts"] = nearest(np.asarray(c["contacts"], np.float64), ep.fps, times)
        ctrl["yaw"] = interp(orient_yaw(c["root_orient"], ep.fps), ep.fps, times)
        goal = goal_of(c["actions"])
        action = GOALS[int(np.argmax(goal))]
        return _Episode(ep, len(times), (0, 1), action, 0.5 * ext[1],
                        self.ds.distance_field(ep.object), rng, ctrl, goal)

    def _tracks(self, eps: list[_Episode]) -> tuple[Tracks, np.ndarray, np.ndarray]:
        n = len(eps)
        t = max(e.frames for e in eps)
        res = [e.ctrl["resistance"] if e.ctrl is not None  # each episode's, in N
               else np.array([e.ep.trial.resistance_N]) for e in eps]
        tr = Tracks(origin=np.zeros((n, t, 3)), yaw=np.zeros((n, t)),
                    joints=np.zeros((n, t, 22, 3)), actions=np.zeros((n, t, 5)),
                    force=np.zeros((n, t, 3)), contacts=np.zeros((n, t, 2)),
                    resistance=np.zeros((n, t)), phase=np.zeros((n, t, 8)),
                    obj_trans=np.zeros((n, t, 3)), obj_rot=np.tile(np.eye(3), (n, t, 1, 1)),
                    length=np.array([e.frames for e in eps]), fps=np.full(n, MODEL_FPS),
                    geometry=[geometry_for(self.ds, e.ep.object) for e in eps],
                    rotations=np.zeros((n, t, 22, 6)), goal=np.stack([e.goal for e in eps]),
                    velocity=np.zeros((n, t, 22, 3)),
                    force_scale=np.array([resistance_unit(r) for r in res]),
                    # the task's resistance, known from the first frame where the method
                    # is given it so (MethodSpec.resistance_known)
                    task_resistance=np.array([task_resistance(r) for r in res])
                    if self.spec.resistance_known else None)
        self._windows = None
        sub_trans, sub_rot = np.zeros((n, t, 3)), np.tile(np.eye(3), (n, t, 1, 1))
        still = windows_for(np.repeat(self.b.rest_pose[None], 61, 0), np.zeros((61, 3)),
                            np.zeros(61), MODEL_FPS, np.array([30]))
        phase0 = self.b.pae.features(torch.from_numpy(still)).detach().numpy()[0]
        for i, e in enumerate(eps):
            tr.phase[i, 0] = phase0
            if e.ctrl is not None:
                c = e.ctrl
                j0 = np.asarray(e.ep.init_joints, np.float64)
                offset = j0[0] - c["trans"][0]
                org = c["trans"] + offset
                org[:, 1] = 0.0
                tr.origin[i, :e.frames] = org
                tr.joints[i, 0] = j0
                tr.rotations[i, 0] = joint_rotations(
                    np.asarray(e.ep.init_poses, np.float64)[None])[0]
                tr.yaw[i, :e.frames] = c["yaw"]
                for k in ("actions", "obj_trans", "obj_rot", "contacts", "resistance"):
                    getattr(tr, k)[i, :e.frames] = c[k]
                tr.force[i, :e.frames] = c["human_force"]  # offline: the given force
                sub_trans[i, :] = c["obj_trans"][0]
                sub_rot[i, :] = c["obj_rot"][0]
            else:
                trial = e.ep.trial
                start = np.array(trial.start_root, np.float64)
                start[1] = 0.0
                tr.origin[i, :] = start
                tr.joints[i, 0] = from_root(self.b.rest_pose[None], start[None], np.zeros(1))[0]
                tr.rotations[i, 0] = self.b.rest_rotations  # root frame of yaw 0 = world
                tr.actions[i, :, IDLE] = 1.0
                pos = np.array(trial.object_position, np.float64)
                pos[1] = e.rest_h
                tr.obj_trans[i, :] = pos
                tr.obj_rot[i, :] = yaw_matrix(np.array(trial.object_yaw))
                # tr.resistance stays 0 until a hand touches the object (_move_object),
                # as in the data (processing.forces: resistance on contact frames only)
                sub_trans[i], sub_rot[i] = tr.obj_trans[i], tr.obj_rot[i]
        return tr, sub_trans, sub_rot

    # ------------------------------------------------------------------ planner
    def _plan(self, tr: Tracks, i: int, e: _Episode, t: int) -> None:
        """Online task planner: trajectory and action channels at t and t+5k, and where
        the object is to go there (the object window: it stays put until the person
        has it, then goes with the planned root)."""
        o, yaw = tr.origin[i, t], tr.yaw[i, t]
        obj = tr.obj_trans[i, t]
        to_obj = (obj - o)[[0, 2]]
        dist = float(np.linalg.norm(to_obj))
        e.remaining = self._gap(tr, i, e, t) - STOP_M
        if e.mode == "approach" and e.remaining <= 0.1:
            e.mode, e.interact_yaw, e.interact_t = "interact", float(
                np.arctan2(to_obj[0], to_obj[1])), t
            e.stand = max(dist - max(e.remaining, 0.0), 0.0)
        # the samples at t and t + 5k at once (clamped to the last frame; where several
        # clamp to one frame, the latest sample's value is the one written)
        ks = np.r_[0, FUTURE]
        fs = np.minimum(t + ks, e.frames - 1)
        dts = ks / MODEL_FPS
        if e.mode == "approach":
            heading = np.arctan2(to_obj[0], to_obj[1])
            steps = np.minimum(self.approach_speed * dts, max(e.remaining, 0.0))
            d = np.array([np.sin(heading), 0.0, np.cos(heading)])
            origins = o + steps[:, None] * d
            act = WALK if e.remaining > 0.05 else IDLE
            objs = np.broadcast_to(obj, (len(ks), 3))
        else:
            # object-relative: the pelvis keeps its spot at the stopping distance
            # behind the object, and moves on with it only while the person has it
            # (the last step's object-motion test passed; a carry first lifts for 1 s)
            heading = e.interact_yaw
            fwd = np.array([np.sin(heading), 0.0, np.cos(heading)])
            lift = (t + ks - e.interact_t) / MODEL_FPS - 1.0
            goes = e.held & ((e.action != "carry") | (lift > 0))
            speed = np.where(goes, {"push": self.speed[PUSH], "pull": -self.speed[PULL]}.get(
                e.action, self.speed[CARRY]), 0.0)
            spot = obj - e.stand * fwd
            spot[1] = 0.0
            moved = (speed * dts)[:, None] * fwd
            origins = o + 1.0 * (spot + moved - o)
            act = ACTION_INDEX[e.action]
            objs = obj + moved
        ahead = np.flatnonzero(np.r_[fs[2:] != fs[1:-1], True]) + 1  # the last per frame
        tr.origin[i, fs[ahead]] = origins[ahead]
        tr.yaw[i, fs[ahead]] = yaw + np.angle(np.exp(1j * (heading - yaw)))
        tr.obj_trans[i, fs[ahead]] = objs[ahead]
        tr.obj_rot[i, fs[ahead]] = tr.obj_rot[i, t]
        tr.actions[i, fs] = 0.0
        tr.actions[i, fs, act] = 1.0

    @staticmethod
    def _gap(tr: Tracks, i: int, e: _Episode, t: int) -> float:
        """Online: the root's horizontal distance (m) at frame t to the object's surface
        (at the height of the object's centre)."""
        local = (tr.origin[i, t] - tr.obj_trans[i, t]) @ tr.obj_rot[i, t]
        local[1] = 0.0
        return float(surface_distance(e.field, local[None])[0])

    # ------------------------------------------------------------------ contacts
    def _contact_targets(self, tr: Tracks, i: int, e: _Episode, t1: int,
                         joints: np.ndarray) -> np.ndarray | None:
        """(2, 3) world wrist targets from CNet's contact points, sampled once."""
        rot, trans = tr.obj_rot[i, t1], tr.obj_trans[i, t1]
        if e.contact_points is None:
            local_j = (joints - trans) @ rot
            state = np.concatenate([[self._resistance(tr, i, e, t1) / 100.0],
                                    local_j.reshape(-1), tr.actions[i, t1]])
            st = self.b.cnet_stats["state"].norm(state[None]).astype(np.float32)
            occ = tr.geometry[i].occupancy[None].astype(np.float32)
            z = e.rng.standard_normal((1, self.b.cnet.latent)).astype(np.float32)
            pts = self.b.cnet.sample(torch.from_numpy(occ), torch.from_numpy(st),
                                     torch.from_numpy(z)).numpy()[0].reshape(2, 3)
            _, surf = self.ds.object_mesh(e.ep.object).closest(pts)
            e.contact_points = surf.astype(np.float64)
        world = e.contact_points @ rot.T + trans
        shoulders = joints[[ARMS[0][0], ARMS[1][0]]]
        if e.ctrl is None:  # online: a point out of the arm's reach gives way to the
            # object's surface point nearest the shoulder (the best the arm can do)
            arm = np.array([np.linalg.norm(joints[s] - joints[el]) + np.linalg.norm(
                joints[el] - joints[w]) for s, el, w in (ARMS[0], ARMS[1])])
            far = np.linalg.norm(world - shoulders, axis=1) > arm + PALM_M
            if far.any():
                _, near = self.ds.object_mesh(e.ep.object).closest((shoulders - trans) @ rot)
                world[far] = (near @ rot.T + trans)[far]
        toward = shoulders - world
        return world + PALM_M * toward / np.maximum(
            np.linalg.norm(toward, axis=1, keepdims=True), 1e-9)

    @staticmethod
    def _lean(tr: Tracks, i: int, e: _Episode, t1: int, joints: np.ndarray,
              targets: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Online: bend the upper body forward at the spine as far as the wrists'
        targets (2, 3) need to come within the arms' reach (at most LEAN_MAX_DEG,
        scaled by the IK weight ``w`` (2,), changing at most LEAN_RATE_DEG_S), before
        the arm IK; spine1's submitted rotation turns with it. joints : (22, 3) m, world.
        """
        hands = [h for h in (0, 1) if w[h] > 0]
        want = bend_for_reach(joints, hands, targets, np.radians(LEAN_MAX_DEG)) * float(
            w.max())
        rate = np.radians(LEAN_RATE_DEG_S) / MODEL_FPS
        e.lean = float(np.clip(want, e.lean - rate, e.lean + rate))
        axis = bend_axis(joints, targets[hands])
        if e.lean <= 0.0 or axis is None:
            return joints
        r = axis_rotation(axis, e.lean)
        rot = rot6d_to_matrix(tr.rotations[i, t1, [0, SPINE]])
        tr.rotations[i, t1, SPINE] = matrix_to_rot6d((rot[0].T @ r @ rot[0] @ rot[1])[None])[0]
        return bend(joints, axis, e.lean)

    def _ik_weights(self, tr: Tracks, i: int, e: _Episode, t1: int) -> np.ndarray:
        w = np.zeros(2)
        if e.ctrl is not None:
            c = tr.contacts[i, t1:min(t1 + 10, e.frames)]
            for h in (0, 1):
                w[h] = float(c[:, h].mean()) if len(c) else 0.0
            return w
        gap = self._gap(tr, i, e, t1)
        ramp = float(np.clip((NEAR_M - gap) / (NEAR_M - FULL_REACH_M), 0.0, 1.0))
        for h in e.hands:
            w[h] = ramp
        return w

    def _correct(self, tr: Tracks, i: int, e: _Episode, t1: int, joints: np.ndarray):
        """InterDiff's interaction correction: joints inside the object are pushed out to
        its surface; wrists within TOUCH_M of it are put onto the contact band."""
        rot, trans = tr.obj_rot[i, t1], tr.obj_trans[i, t1]
        mesh = self.ds.object_mesh(e.ep.object)
        local = (joints - trans) @ rot
        sd = e.field.query(local)
        dist, closest = mesh.closest(local)
        out = local.copy()
        inside = sd < 0
        out[inside] = closest[inside] + 0.01 * (closest[inside] - local[inside]) / np.maximum(
            dist[inside, None], 1e-9)
        for h in e.hands:
            j = ARMS[h][2]
            if dist[j] < TOUCH_M and not inside[j]:
                out[j] = closest[j] + PALM_M * (local[j] - closest[j]) / max(dist[j], 1e-9)
        return out @ rot.T + trans

    # ------------------------------------------------------------------ run
    def run(self, episodes: list[Episode]) -> list[dict[str, np.ndarray]]:
        """Roll out every episode; per episode joints (T, 22, 3), obj_trans (T, 3) and
        obj_rot (T, 3) axis-angle at the episode's own frame times.

        Afterwards ``self.traces`` holds per episode (None offline) what the object-motion
        test saw at each model frame (T at MODEL_FPS): ``drive_n`` (T,) N, the mean driving
        force of its window, capped as the test caps it (NaN where the test did not run:
        no required hand on the object, or a method without the physics encoding);
        ``resistance_n`` (T,) N; ``touching`` (T, 2) bool, left and right wrist within
        TOUCH_M of the surface; ``held`` (T,) bool, whether the object moved with the
        hands."""
        eps = [self._episode(ep) for ep in episodes]
        self.traces = [e.trace for e in eps]
        tr, sub_trans, sub_rot = self._tracks(eps)
        lo = self.lout
        online = [e.ctrl is None for e in eps]
        tmax = max(e.frames for e in eps)
        tr.joints[:, 1:] = tr.joints[:, :1]
        for t in range(tmax - 1):
            act = np.array([i for i, e in enumerate(eps) if t < e.frames - 1])
            for i in act:
                if online[i]:
                    self._plan(tr, i, eps[i], t)
            x = build_inputs(tr, act, np.full(len(act), t), self.spec.physics, self.lin)
            y = self._step_outputs(x, act, eps, t, len(eps), tr)
            t1 = t + 1
            y0 = tr.yaw[act, t]
            root = y[:, lo["root"]] / MODEL_FPS
            y1 = y0 + root[:, 2]
            r0 = yaw_matrix(y0)
            step = np.einsum("nij,nj->ni", r0, np.stack([root[:, 0], np.zeros(len(act)),
                                                          root[:, 1]], 1))
            for n, i in enumerate(act):
                if not online[i]:  # the given trajectory's facing
                    y1[n] = tr.yaw[i, t1]
                if online[i]:  # blend the predicted root update with the planned path
                    ahead = min(t + 5, eps[i].frames - 1)
                    k = max(ahead - t, 1)
                    plan_step = (tr.origin[i, ahead] - tr.origin[i, t]) / k
                    plan_turn = (tr.yaw[i, ahead] - y0[n]) / k
                    e = eps[i]
                    blend = 1.0 if e.mode == "interact" or e.remaining < ARRIVE_M \
                        else CONTROL_BLEND
                    step[n] = (1 - blend) * step[n] + blend * plan_step
                    y1[n] = y0[n] + (1 - blend) * root[n, 2] + blend * plan_turn
                    tr.origin[i, t1] = tr.origin[i, t] + step[n]
                tr.yaw[i, t1] = y1[n]
            o1 = tr.origin[act, t1]
            pose = y[:, lo["pose"]]
            local = pose[:, :66].reshape(-1, 22, 3)
            vel = pose[:, 66:].reshape(-1, 22, 3)
            r1 = yaw_matrix(y1)
            by_pos = from_root(local, o1, y1)
            vel_world = np.einsum("nij,nkj->nki", r1, vel)
            by_vel = tr.joints[act, t] + vel_world / MODEL_FPS
            tr.velocity[act, t1] = vel_world  # the next input's velocity (as NSM feeds back)
            joints = 0.5 * (by_pos + by_vel)
            rot = rot6d_to_matrix(y[:, lo["rotations"]].reshape(-1, 22, 6))
            rot[:, 0] = np.einsum("nij,njk->nik", r1, rot[:, 0])  # pelvis: root frame -> world
            tr.rotations[act, t1] = matrix_to_rot6d(rot)
            tr.phase[act, t1] = y[:, lo["phase"]]
            if has_force(self.spec.physics):
                fw = decode_force(y[:, lo["force"]].reshape(-1, 1 + len(FUTURE),
                                                            FORCE_CHANNELS),
                                  y1, force_unit(tr, act, self.spec.physics))  # N, world
            if has_contacts(self.spec.physics):
                cp = y[:, lo["contacts"]].reshape(-1, 1 + len(FUTURE), 2)
            obj_local = y[:, lo["object"]]
            obj_pred = from_root(obj_local[:, None, :3], o1, y1)[:, 0]
            for n, i in enumerate(act):
                e = eps[i]
                last = e.frames - 1
                future_f = np.minimum(t1 + FUTURE, last)
                if has_force(self.spec.physics) and online[i]:
                    # the force at t1: the mean of the network's predictions for it (this
                    # step's current sample, earlier steps' future samples landing on it)
                    # (over each horizon; the one that drives the object hardest)
                    tr.force[i, t1] = strongest(np.stack([
                        ensemble_force(e.force_sum[k], e.force_n[k], t1, fw[n], keep)
                        for k, keep in enumerate(self.ensembles)]), e.action)
                    # during the interaction the plan's intent, as its trajectory: the
                    # force that moves the object against the resistance the method is given
                    # (only at frames after t1: near the end the samples clamp to it)
                    later = future_f > t1
                    tr.force[i, future_f[later]] = planned_force(
                        e.action, e.ep.trial.resistance_N, e.interact_yaw) if (
                        e.mode == "interact" and has_resistance(self.spec.physics)
                    ) else fw[n, 1:][later]
                if has_contacts(self.spec.physics) and online[i]:
                    tr.contacts[i, t1] = cp[n, 0] > 0.5
                    tr.contacts[i, future_f] = cp[n, 1:] > 0.5
                    if e.mode == "interact":  # the plan: the trial's hands take hold
                        tr.contacts[i][np.ix_(future_f, list(e.hands))] = 1.0
                j = joints[n]
                if self.ik:
                    w = self._ik_weights(tr, i, e, t1)
                    if w.max() > 0:
                        targets = self._contact_targets(tr, i, e, t1, j)
                        if online[i]:
                            j = self._lean(tr, i, e, t1, j, targets, w)
                        for h in (0, 1):
                            if w[h] > 0:
                                j = reach(j[None], h, targets[h][None], w[h:h + 1])[0]
                if self.family.corrects_interaction:
                    j = self._correct(tr, i, e, t1, j)
                tr.joints[i, t1] = j
                self._move_object(tr, sub_trans, sub_rot, i, e, t, online[i], obj_pred[n],
                                  has_force(self.spec.physics),
                                  cp[n, 0] if has_contacts(self.spec.physics) else None)
        return [self._output(tr, sub_trans, sub_rot, i, e) for i, e in enumerate(eps)]

    def _move_object(self, tr, sub_trans, sub_rot, i, e, t, online, pred, physics, contact):
        t1 = t + 1
        cur_t, cur_r = sub_trans[i, t], sub_rot[i, t]
        wrists = tr.joints[i, t1, [ARMS[0][2], ARMS[1][2]]]
        dist = surface_distance(e.field, (wrists - cur_t) @ cur_r)
        hands = e.hands if online else tuple(h for h in (0, 1) if tr.contacts[i, t1, h] > 0.5)
        touching = dist < TOUCH_M
        gate = bool(hands) and all(touching[h] for h in hands)
        if online and contact is not None:
            # the character knows whether its hands touch: the current contacts it sees
            # next are the observed ones (its predicted future contacts stay ahead)
            tr.contacts[i, t1] = touching.astype(float)
        if online:  # and feels the object's resistance only while it touches it
            tr.resistance[i, t1] = e.ep.trial.resistance_N if touching.any() else 0.0
            if physics and not touching.any():
                # no hand on the object, no force on it (as in the data: only contact
                # frames carry force), now and at the future samples without a contact
                fut = np.minimum(t1 + FUTURE, e.frames - 1)
                tr.force[i, t1] = 0.0
                tr.force[i, fut[tr.contacts[i, fut].max(axis=1) < 0.5]] = 0.0
        resistance = self._resistance(tr, i, e, t1)
        if gate and physics:
            cls = self.table.get(e.ep.object, "carry")
            cap = self.b.capacity.get(cls, max(self.b.capacity.values(), default=0.0))
            w = max(1, int(round(GATE.window_s * MODEL_FPS)))
            f = tr.force[i, gate_start(t1, w, e.held, e.held_since):t1 + 1]
            mag = np.linalg.norm(f, axis=1, keepdims=True)
            f = f * (np.minimum(mag, cap) / np.maximum(mag, 1e-9))
            drive = driving_force(f, e.action)
            gate = can_move_now(drive, resistance)
            if e.trace is not None:
                e.trace["drive_n"][t1] = float(drive.mean())
        new = cur_t.copy()
        if gate and not e.held:
            e.held_since = t1
        e.held = gate
        if e.trace is not None:
            e.trace["resistance_n"][t1] = resistance
            e.trace["touching"][t1] = touching
            e.trace["held"][t1] = gate
        if gate:
            d = pred - cur_t
            if e.action != "carry":
                d[1] = 0.0
            lim = MAX_OBJ_SPEED / MODEL_FPS
            n = np.linalg.norm(d)
            new = cur_t + (d * lim / n if n > lim else d)
        else:
            new[1] = cur_t[1] - FALL_M_S / MODEL_FPS  # let go: back down to rest
        new[1] = max(new[1], e.rest_h)
        sub_trans[i, t1], sub_rot[i, t1] = new, cur_r
        if online:
            tr.obj_trans[i, t1], tr.obj_rot[i, t1] = new, cur_r

    @staticmethod
    def _resistance(tr, i: int, e: _Episode, t: int) -> float:
        """N: the object's resistance at frame t (online: the trial's, whether or not
        the hands touch yet; offline: the given control signal)."""
        return float(e.ep.trial.resistance_N) if e.ctrl is None else float(tr.resistance[i, t])

    def _output(self, tr, sub_trans, sub_rot, i, e: _Episode) -> dict[str, np.ndarray]:
        """Per episode: joints (T, 22, 3) m world; poses (T, 66) axis-angle (the 22 body
        joints' predicted rotations) with trans (T, 3) m and betas (the model's mean
        shape) so the benchmark can pose the body mesh; obj_trans (T, 3), obj_rot (T, 3)."""
        n = e.frames
        joints, obj_t = tr.joints[i, :n], sub_trans[i, :n]
        obj_r = matrix_to_axis_angle(sub_rot[i, :n])
        rot6d = tr.rotations[i, :n]
        if e.ctrl is not None:  # back to the sequence's own frame times
            times = np.arange(e.ep.frames) / e.ep.fps
            joints = interp(joints, MODEL_FPS, times)
            obj_t = interp(obj_t, MODEL_FPS, times)
            obj_r = nearest(obj_r, MODEL_FPS, times)
            rot6d = interp_rotations(rot6d, MODEL_FPS, times)
        out = {"joints": joints, "obj_trans": obj_t, "obj_rot": obj_r}
        if self.model is not None:
            out["poses"] = matrix_to_axis_angle(rot6d_to_matrix(rot6d)).reshape(len(rot6d), -1)
            out["trans"] = joints[:, 0] - self.pelvis_rest
            if self.model.num_betas:
                out["betas"] = np.zeros(self.model.num_betas)
        return out


def planned_force(action: str, resistance_n: float, facing: float) -> np.ndarray:
    """(3,) N, world (+y up): the force the online planner intends during an
    interaction: the resistance lifted (carry), or pushed along / pulled against the
    facing ``facing`` (rad about +y; 0 faces +z). The object still moves only where the
    method's own predicted force passes the object-motion test."""
    r = float(resistance_n)
    if action == "carry":
        return np.array([0.0, r, 0.0])
    sign = 1.0 if action == "push" else -1.0
    return sign * r * np.array([np.sin(facing), 0.0, np.cos(facing)])


def _first_model(dataset: Dataset) -> str | None:
    """The body model id of the dataset's first sequence (of any split), or None."""
    for split in ("test", "train"):
        try:
            names = dataset.split(split)
        except Exception:  # noqa: BLE001 (no splits: no model to pose)
            names = []
        if names:
            return str(dataset.sequence(names[0])["body_model"])
    return None


def rollout_arrays(bundle: Bundle, dataset: Dataset, episodes: list[Episode], protocol: str,
                   seed: int = 0, batch: int = 120, meta: dict[str, str] | None = None,
                   progress: bool = False, device: str = "cpu",
                   horizons_s: tuple[float, ...] = HORIZONS_S) -> dict[str, np.ndarray]:
    """Roll out ``episodes`` in batches; returns a benchmark submission's arrays
    (``horizons_s``: :class:`Rollout`'s)."""
    from core.progress import bar as progress_bar
    from schemas import submission

    out: dict[str, np.ndarray] = {"schema_version": np.array(submission.VERSION),
                                  "meta/method": np.array(bundle.spec.name),
                                  "meta/protocol": np.array(protocol)}
    for k, v in (meta or {}).items():
        out[f"meta/{k}"] = np.array(str(v))
    roll = Rollout(bundle, dataset, seed, device=device, horizons_s=tuple(horizons_s))
    for s in progress_bar(range(0, len(episodes), batch), desc=f"{bundle.spec.name} {protocol}",
                  disable=not progress, leave=False):
        chunk = episodes[s:s + batch]
        for ep, res in zip(chunk, roll.run(chunk), strict=True):
            for k, v in res.items():
                out[f"{ep.name}/{k}"] = v.astype(np.float32)
    return out


class BaselineController:
    """A trained method behind the benchmark's controller interface: ``reset`` rolls the
    episode out (autoregressively, alone), ``step`` hands the frames over in order."""

    def __init__(self, bundle: Bundle, dataset: Dataset, seed: int = 0):
        self.bundle = bundle
        self.name = bundle.spec.name
        self._roll = Rollout(bundle, dataset, seed)
        self._res: dict[str, np.ndarray] = {}

    def reset(self, episode: Episode) -> None:
        self._res = self._roll.run([episode])[0]

    def step(self, t: int) -> Step:
        r = self._res
        return Step(r["joints"][t], obj_trans=r["obj_trans"][t], obj_rot=r["obj_rot"][t])


