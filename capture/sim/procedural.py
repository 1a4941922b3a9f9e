"""Procedural interaction motion: the stand-in body walks to an object and carries,
pushes or pulls it.

A take follows a :class:`Scenario`: the person stands, walks to the object,
grasps it (two-handed, or one-handed left or right), then carries it (lift,
walk, put down) or pushes / pulls it across the floor, lets go and stands.
The body is posed from a few smooth channels (gait phase and amplitude, squat
depth, trunk lean, arm pose) and grounded on the floor; the object's size is
fitted to the hands at the grasp and it follows the hands rigidly while held,
so contacts hold by construction.

Resistance drives the posture: with ``ratio = resistance / capacity`` the
trunk leans further forward (backward when pulling), steps get slower and
shorter, and a one-handed carry leans away from the load. When the resistance
exceeds the person's capacity (:class:`Capacity`, fractions of body weight)
the person grasps, strains with full force, the object does not move, and the
person lets go and gives up (outcome ``failed``).

Ground truth comes out in the processed-sequence layout: poses, contacts and
contact points, actions, the force the person applies (``m (a - g)`` on a
carried object; friction plus ``m a`` when pushing / pulling) and resistance
(weight when lifting, Coulomb friction ``mu m g`` when sliding).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from capture.sim.motion import Motion
from core.body import BodyModel
from core.errors import ConfigError
from core.mesh import ObjectMesh
from core.rotations import matrix_to_axis_angle

G = 9.81
FPS = 60.0
HELD_SMOOTH_S = 0.03
"""A held object follows the hands low-passed by a Gaussian of this standard deviation (s):
where the lowest skin point passes from heel to toe or foot to foot the body's height has
a kink, which the object's inertia and a compliant grip smooth out."""
TOUCH_M = 0.01
"""Hand skin this close to the object's surface touches it (ground-truth contact)."""
HAND_VERTICES = 160
"""Hand skin vertices per hand tested for touching."""
ACTIONS = ("idle", "walk", "carry", "push", "pull")
L_HAND, R_HAND = 25, 40  # SMPL-H middle-finger knuckles: where the palm meets the object
PALM_M = 0.02            # knuckle joint to the palm's surface
MIN_SECONDS = 5.0


@dataclass(frozen=True)
class Capacity:
    """The largest force the simulated person can apply, as fractions of body weight."""

    lift_both: float = 0.55   # two-handed lift
    lift_one: float = 0.30    # one-handed lift
    push_pull: float = 0.40   # horizontal push or pull


@dataclass(frozen=True)
class Scenario:
    """One procedural take.

    action : ``carry``, ``push`` or ``pull``; hands : ``both``, ``left`` or ``right``
    (push and pull are two-handed); masses in kg; heading : walking direction in
    degrees about +y (0 = +z); friction : floor friction coefficient for sliding.
    """

    action: str = "carry"
    hands: str = "both"
    added_mass_kg: float = 0.0
    own_mass_kg: float = 2.0
    heading_deg: float = 0.0
    friction: float = 0.4
    depth_m: float = 0.32       # object depth along the walking direction
    squat: float = 1.0          # how deep the person squats to grasp from the floor

    def __post_init__(self):
        if self.action not in ("carry", "push", "pull"):
            raise ConfigError(f"scenario action must be carry, push or pull, got {self.action!r}")
        if self.hands not in ("both", "left", "right"):
            raise ConfigError(f"scenario hands must be both, left or right, got {self.hands!r}")
        if self.action != "carry" and self.hands != "both":
            raise ConfigError(f"{self.action} is two-handed; got hands={self.hands!r}")

    @property
    def category(self) -> str:
        if self.action != "carry":
            return "crate"
        return "box" if self.hands == "both" else "bag"

    @property
    def mass_kg(self) -> float:
        return self.own_mass_kg + self.added_mass_kg

    def resistance_n(self) -> float:
        """Weight (carry) or sliding friction (push, pull), newtons."""
        w = self.mass_kg * G
        return w if self.action == "carry" else self.friction * w

    def capacity_n(self, body_mass_kg: float, cap: Capacity) -> float:
        frac = (cap.push_pull if self.action != "carry"
                else cap.lift_both if self.hands == "both" else cap.lift_one)
        return frac * body_mass_kg * G


def sample_scenarios(n: int, rng: np.random.Generator, fail_rate: float = 0.15
                     ) -> list[Scenario]:
    """``n`` varied scenarios: the kinds cycle (two-handed carry, push, one-handed carry,
    pull); masses, headings and sizes are drawn from ``rng``; about ``fail_rate`` of
    them carry more than the person can move."""
    kinds = [("carry", "both"), ("push", "both"), ("carry", None), ("pull", "both")]
    out = []
    for i in range(n):
        action, hands = kinds[i % len(kinds)]
        hands = hands or ("left", "right")[int(rng.integers(2))]
        fail = rng.random() < fail_rate
        if action == "carry":
            top = 25.0 if hands == "both" else 12.0
            added = float(rng.uniform(top * 1.6, top * 2.2) if fail else rng.uniform(0, top))
            own = float(rng.uniform(1.0, 3.0))
        else:
            added = float(rng.uniform(80, 110) if fail else rng.uniform(0, 40))
            own = float(rng.uniform(4.0, 8.0))
        out.append(Scenario(action, hands, round(added, 1), round(own, 2),
                            float(rng.uniform(0, 360)), float(rng.uniform(0.3, 0.5)),
                            float(rng.uniform(0.28, 0.4) if action == "carry"
                                  else rng.uniform(0.45, 0.6)),
                            float(rng.uniform(0.9, 1.05))))
    return out


# --- smooth channels over a phase timeline -----------------------------------------

def _smooth(t: np.ndarray, knots: list[tuple[float, float]], ramp: float) -> np.ndarray:
    """Piecewise-constant values switched with cosine ramps of ``ramp`` s ending at each
    knot time: knots = [(time, value from that time on), ...] (first value from t = -inf)."""
    out = np.full(t.shape, knots[0][1], np.float64)
    for (_, v0), (t1, v1) in zip(knots, knots[1:], strict=False):
        s = np.clip((t - (t1 - ramp)) / ramp, 0.0, 1.0)
        out = np.where(t >= t1 - ramp, v0 + (v1 - v0) * (0.5 - 0.5 * np.cos(np.pi * s)), out)
    return out


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1),
                     np.stack([-s, z, c], -1)], -2)


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


def _arm(side: float, abduct, flex, elbow):
    """Local rotations of the shoulder and elbow: the arm first hangs at the side
    (from the T-pose), is abducted outwards by ``abduct``, flexed forwards by
    ``flex``; the elbow flexes the forearm forwards by ``elbow`` (radians).
    side = +1 for the left arm (along +x at rest), -1 for the right."""
    shoulder = _rx(-flex) @ _rz(side * (abduct - np.pi / 2))
    elbow_r = _ry(-side * elbow)
    return shoulder, elbow_r


@dataclass
class _Timeline:
    phases: list[tuple[str, float, float]]   # (name, start, end)

    def start(self, name: str) -> float:
        return next(s for n, s, _ in self.phases if n == name)

    def end(self, name: str) -> float:
        return next(e for n, _, e in self.phases if n == name)

    def has(self, name: str) -> bool:
        return any(n == name for n, _, _ in self.phases)


def _timeline(sc: Scenario, fail: bool, seconds: float, v0: float, v1: float) -> _Timeline:
    if sc.action == "carry":
        pre = [("idle", 0.3), ("approach", None), ("reach", 0.8), ("grip", 0.25)]
        post = ([("strain", 1.2), ("release", 0.25), ("stand", 0.8)] if fail else
                [("lift", 0.8), ("move", None), ("lower", 0.8), ("release", 0.25),
                 ("stand", 0.8)])
    else:
        pre = [("idle", 0.3), ("approach", None), ("raise", 0.6), ("grip", 0.25)]
        post = ([("strain", 1.2), ("release", 0.25), ("stand", 0.6)] if fail else
                [("move", None), ("release", 0.25), ("stand", 0.6)])
    spec = pre + post
    fixed = sum(d for _, d in spec if d is not None)
    rem = seconds - fixed
    if rem < 1.0:
        raise ConfigError(f"a procedural {sc.action} take needs at least {fixed + 1.0:.1f} s, "
                          f"got --seconds {seconds}")
    walks = [n for n, d in spec if d is None]
    share = {"approach": 1.0} if len(walks) == 1 else {"approach": 0.45, "move": 0.55}
    cap = {"approach": 1.8 / v0, "move": 1.8 / max(v1, 1e-3)}  # stay inside the 4 x 4 m area
    phases, t = [], 0.0
    for name, d in spec:
        if d is None:
            d = min(rem * share[name], cap[name])
        phases.append((name, t, t + d))
        t += d
    phases.append(("end", t, max(seconds, t)))
    return _Timeline(phases)


def _smooth_path(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    """(N, 3) path low-passed by a Gaussian, with its two end points kept exactly."""
    out = gaussian_filter1d(x, sigma_frames, axis=0, mode="nearest")
    u = np.linspace(0.0, 1.0, len(x))[:, None]
    return out + (x[0] - out[0]) * (1 - u) + (x[-1] - out[-1]) * u


def generate(sc: Scenario, seconds: float, model: BodyModel, rng: np.random.Generator,
             capacity: Capacity = Capacity()) -> Motion:
    """The take of scenario ``sc``: ``seconds`` long, at 60 fps, stand-in (or any SMPL-H)
    ``model`` with shape drawn from ``rng``. Everything is in the simulated world
    (metres, +y up, floor y = 0), centred on the capture area."""
    if model.num_joints != 52:
        raise ConfigError("procedural motion needs an SMPL-H body model (52 joints, hands), "
                          f"got {model.num_joints} joints")
    if seconds < MIN_SECONDS:
        raise ConfigError(f"procedural takes need --seconds of at least {MIN_SECONDS}, "
                          f"got {seconds}")
    betas = np.round(rng.normal(0.0, 0.5, model.num_betas), 4)
    body_kg = model.mass_kg(betas)
    resist, cap_n = sc.resistance_n(), sc.capacity_n(body_kg, capacity)
    fail = resist > cap_n
    ratio = 1.0 if fail else resist / cap_n
    v0, f0 = 1.15, 0.95                                      # m/s, strides/s
    v1 = v0 * (1.0 - 0.5 * ratio) * (0.85 if sc.action == "pull" else 1.0)
    f1 = f0 * (1.0 - 0.25 * ratio)
    tl = _timeline(sc, fail, seconds, v0, v1)
    n = int(round(seconds * FPS)) + 1
    t = np.arange(n) / FPS
    ph = {name: (s, e) for name, s, e in tl.phases}
    contact_t = (tl.start("grip"), tl.end("release") - 0.05)
    held_t = (None if fail else
              (tl.start("lift"), tl.end("lower")) if sc.action == "carry" else
              (tl.start("move"), tl.end("move")))
    ramp = 0.3

    # gait: amplitude, speed (signed: pulling walks backwards), stride frequency
    walking = [("approach", v0, f0)] + ([("move", v1, f1)] if "move" in ph else [])
    amp = np.zeros(n)
    speed = np.zeros(n)
    freq = np.zeros(n)
    for name, v, f in walking:
        s, e = ph[name]
        a = _smooth(t, [(-1, 0.0), (s + ramp, 1.0), (e, 0.0)], ramp)
        a = np.where((t >= s) & (t <= e), a, 0.0)
        sign = -1.0 if (name == "move" and sc.action == "pull") else 1.0
        amp += a
        speed += sign * v * a
        freq += sign * f * a
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) / FPS)])
    phase = 2 * np.pi * np.concatenate([[0.0], np.cumsum(0.5 * (freq[1:] + freq[:-1]) / FPS)])

    # posture channels
    lean_load = {"carry": np.radians(6 + 22 * ratio), "push": np.radians(10 + 25 * ratio),
                 "pull": -np.radians(6 + 16 * ratio)}[sc.action]
    task_on = tl.start("reach") if sc.action == "carry" else tl.start("raise")
    task_off = tl.end("stand")
    task = _smooth(t, [(-1, 0.0), (task_on + 0.6, 1.0), (task_off, 0.0)], 0.6)
    lean = task * lean_load
    if fail:  # strain: the person throws more of the body into it
        s, e = ph["strain"]
        lean = lean + _smooth(t, [(-1, 0.0), (s + 0.4, 1.0), (e, 0.0)], 0.4) * np.radians(6) \
            * np.sign(lean_load)
    side = 0.0
    if sc.action == "carry" and sc.hands != "both":
        side = (1.0 if sc.hands == "left" else -1.0) * np.radians(3 + 12 * ratio)
    held_side = task * side
    if sc.action == "carry":
        knots = [(-1, 0.0), (tl.end("reach"), sc.squat)]
        if not fail:
            knots += [(tl.end("lift"), 0.0), (tl.end("lower"), sc.squat)]
        squat = _smooth(t, knots + [(tl.end("release") + 0.8, 0.0)], 0.8)
    else:
        squat = 0.15 * task  # a slight knee bend when pushing or pulling
    rot = np.tile(np.eye(3), (n, 52, 1, 1))
    heading = np.radians(sc.heading_deg)
    rot[:, 0] = _ry(np.full(n, heading))
    # legs: gait plus squat (hips flex, knees bend, ankles keep the feet flat)
    a_hip, a_knee = np.radians(85) * squat, np.radians(115) * squat
    hip_amp = np.arcsin(np.clip(np.where(freq != 0, np.abs(speed) / (2 * np.maximum(
        np.abs(freq), 1e-6)) / 1.7, 0.0), 0, 0.6))
    for j_hip, j_knee, j_ank, off in ((1, 4, 7, 0.0), (2, 5, 8, np.pi)):
        p = phase + off
        hip = hip_amp * np.sin(p) + a_hip
        knee = amp * np.radians(8 + 50 * np.maximum(0.0, np.cos(p))) + a_knee
        ank = amp * np.radians(8) * np.sin(p - 0.6)
        rot[:, j_hip] = _rx(-hip)
        rot[:, j_knee] = _rx(knee)
        rot[:, j_ank] = _rx(a_hip - a_knee - ank)
    # trunk: squat flexion plus load lean, split over the three spine joints
    trunk = np.radians(38) * squat + lean
    for j in (3, 6, 9):
        rot[:, j] = _rz(held_side / 3) @ _rx(trunk / 3)
    rot[:, 12] = _rx(-0.35 * trunk)
    # arms: free swing blended into the task pose
    swing = amp * np.radians(18) * np.sin(phase)
    free = {1.0: (np.radians(8), -swing, np.radians(12) + 0 * swing),
            -1.0: (np.radians(8), swing, np.radians(12) + 0 * swing)}
    if sc.action == "carry" and sc.hands == "both":
        held = {1.0: (np.radians(4), np.radians(28), np.radians(55)),
                -1.0: (np.radians(4), np.radians(28), np.radians(55))}
    elif sc.action == "carry":
        s = 1.0 if sc.hands == "left" else -1.0
        held = {s: (np.radians(6), np.radians(0), np.radians(3)),
                -s: (np.radians(8 + 14 * ratio), -swing, np.radians(15))}
    else:
        f = np.radians(50 if sc.action == "push" else 44)
        held = {1.0: (np.radians(2), f, np.radians(22)),
                -1.0: (np.radians(2), f, np.radians(22))}
    for s, (j_sh, j_el) in ((1.0, (16, 18)), (-1.0, (17, 19))):
        ab, fl, el = ((1 - task) * np.asarray(x) + task * np.asarray(y)
                      for x, y in zip(free[s], held[s], strict=True))
        sh_r, el_r = _arm(s, ab * np.ones(n), fl * np.ones(n), el * np.ones(n))
        rot[:, j_sh], rot[:, j_el] = sh_r, el_r
    poses = matrix_to_axis_angle(rot).reshape(n, -1)

    # place on the floor along the path, centred on the capture area
    fwd = np.array([np.sin(heading), 0.0, np.cos(heading)])
    trans = dist[:, None] * fwd
    out = model.forward(poses, betas, trans)
    lift = -out.vertices[..., 1].min(axis=1)
    trans[:, 1] = lift
    centre = 0.5 * (dist.min() + dist.max()) * fwd
    trans -= centre
    out = model.forward(poses, betas, trans)
    joints = out.joints

    hands = {"both": (L_HAND, R_HAND), "left": (L_HAND,), "right": (R_HAND,)}[sc.hands]
    grip = (joints[:, hands].mean(axis=1))
    g = int(np.searchsorted(t, contact_t[0]))
    mesh, obj_pos = _fit_object(sc, joints[g], grip[g], fwd, heading)
    obj_rot_m = _ry(np.full(n, heading))
    obj_trans = np.tile(obj_pos, (n, 1))
    if held_t is not None:
        a0, a1 = (int(np.searchsorted(t, x)) for x in held_t)
        offset = obj_pos - grip[a0]
        obj_trans[a0:a1 + 1] = _smooth_path(grip[a0:a1 + 1] + offset, HELD_SMOOTH_S * FPS)
        if sc.action != "carry":
            obj_trans[a0:a1 + 1, 1] = obj_pos[1]
        obj_trans[a1 + 1:] = obj_trans[a1]
    # contact is physical: a gripping hand, or hand skin touching the surface
    contacts = np.zeros((n, 2), bool)
    in_contact = (t >= contact_t[0]) & (t <= contact_t[1])
    for h in hands:
        contacts[:, 0 if h == L_HAND else 1] = in_contact
    skin = model.hand_vertex_ids(HAND_VERTICES)
    for k, side in enumerate(("left", "right")):
        local = np.einsum("tji,tnj->tni", obj_rot_m, out.vertices[:, skin[side]]
                          - obj_trans[:, None])
        contacts[:, k] |= mesh.closest(local)[0].min(axis=1) < TOUCH_M
    contact_points = np.full((n, 2, 3), np.nan)
    for k, h in enumerate((L_HAND, R_HAND)):
        rows = np.flatnonzero(contacts[:, k])
        if rows.size:
            local = np.einsum("tji,tj->ti", obj_rot_m[rows], joints[rows, h] - obj_trans[rows])
            contact_points[rows, k] = mesh.closest(local)[1]

    # forces: what the person applies to the object; what resists it
    m = sc.mass_kg
    acc = np.gradient(np.gradient(obj_trans, 1 / FPS, axis=0), 1 / FPS, axis=0)
    force = np.zeros((n, 3))
    resistance = np.where(contacts.any(axis=1), resist, 0.0)
    grip_ramp = _smooth(t, [(-1, 0.0), (contact_t[0] + 0.25, 1.0), (contact_t[1], 0.0)], 0.25)
    grip_ramp = np.where(in_contact, grip_ramp, 0.0)
    if sc.action == "carry":
        if fail:
            force[:, 1] = cap_n * grip_ramp
        else:
            held = np.zeros(n, bool)
            held[a0:a1 + 1] = True
            force[held] = m * (acc[held] + np.array([0.0, G, 0.0]))
            force[~held, 1] = np.minimum(resist, cap_n) * grip_ramp[~held] * 0.5
    else:
        direction = fwd if sc.action == "push" else -fwd
        if fail:
            force = np.outer(cap_n * grip_ramp, direction)
        else:
            held = np.zeros(n, bool)
            held[a0:a1 + 1] = True
            moving = np.linalg.norm(np.gradient(obj_trans, 1 / FPS, axis=0), axis=1) > 1e-3
            force = np.outer(resist * grip_ramp * (moving | held), direction)
            force[held] += m * acc[held] * np.array([1.0, 0.0, 1.0])
    actions = np.zeros((n, 5))
    actions[:, 0] = 1.0 - np.clip(amp, 0, 1)
    actions[:, 1] = np.clip(amp, 0, 1)
    touching = contacts.any(axis=1)
    actions[touching] = 0.0
    actions[touching, ACTIONS.index(sc.action)] = 1.0

    arrays = {"poses": poses, "trans": trans, "joints": joints[:, :22],
              "obj_rot": matrix_to_axis_angle(obj_rot_m), "obj_trans": obj_trans,
              "contacts": contacts, "contact_points": contact_points, "actions": actions,
              "human_force": force, "resistance": resistance}
    obj_id = f"sim_{sc.category}"
    meta = {"obj_id": obj_id, "added_mass_kg": sc.added_mass_kg,
            "outcome": "failed" if fail else "success", "hand_mode": sc.hands,
            "gender": "neutral", "body_model": model.id}
    extra = {"scenario": asdict(sc), "capacity": asdict(capacity),
             "body_mass_kg": round(float(body_kg), 4),
             "capacity_n": round(float(cap_n), 4), "resistance_n": round(float(resist), 4),
             "phases": [[name, round(s, 4), round(e, 4)] for name, s, e in tl.phases],
             "object_extent_m": [round(float(x), 5) for x in mesh.extent],
             "object_category": sc.category, "object_mass_kg": round(m, 4)}
    return Motion(FPS, model, mesh, betas, arrays, meta, f"procedural {sc.action} "
                  f"({sc.hands}, +{sc.added_mass_kg:g} kg)", extra)


def _box(extent, centre=(0.0, 0.0, 0.0)):
    """(8, 3) vertices and (12, 3) outward triangles of an axis-aligned box."""
    e = np.asarray(extent, np.float64) / 2
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v * e + np.asarray(centre), f


def _merge(parts):
    vs, fs, off = [], [], 0
    for v, f in parts:
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    return np.concatenate(vs), np.concatenate(fs)


def _fit_object(sc: Scenario, joints: np.ndarray, grip: np.ndarray, fwd: np.ndarray,
                heading: float) -> tuple[ObjectMesh, np.ndarray]:
    """The object's mesh (object frame: x across the walking direction, y up, z along
    it; centred on its bounding box) and world position, sized so that it stands on
    the floor with its grasp where the hands are at the grasp frame."""
    lateral = np.array([np.cos(heading), 0.0, -np.sin(heading)])
    hand_y = float(grip[1])
    if sc.category == "box":
        width = abs(float((joints[L_HAND] - joints[R_HAND]) @ lateral)) - 2 * PALM_M
        height = hand_y / 0.7
        v, f = _box((width, height, sc.depth_m))
        along = 0.1 * sc.depth_m        # hands grip the sides 40 % of the depth from the back
        pos = grip + along * fwd
        pos[1] = height / 2
    elif sc.category == "bag":
        handle_h, bar = 0.12, 0.025
        body_h = hand_y - PALM_M - handle_h
        body = _box((0.15, body_h, sc.depth_m), (0, body_h / 2, 0))
        posts = [_box((0.03, handle_h - bar, 0.03), (0, body_h + (handle_h - bar) / 2, z))
                 for z in (-0.07, 0.07)]
        top = _box((0.03, bar, 0.17), (0, body_h + handle_h - bar / 2, 0))
        v, f = _merge([body, *posts, top])
        total = body_h + handle_h
        v[:, 1] -= total / 2
        pos = grip.copy()
        pos[1] = total / 2
    else:
        width = float(np.clip(abs((joints[L_HAND] - joints[R_HAND]) @ lateral) + 0.2, 0.5, 0.8))
        height = hand_y + 0.12
        v, f = _box((width, height, sc.depth_m))
        pos = grip + (PALM_M + sc.depth_m / 2) * fwd
        pos[1] = height / 2
    return ObjectMesh(v, f, name=f"sim_{sc.category}", source="procedural"), pos
