"""Benchmark protocols.

Offline
    The test split's sequences with their ground-truth control signals (root
    trajectory: translation and orientation; action channels, object pose, contacts,
    resistance); the method
    synthesises the poses frame by frame. Scored against the ground truth.
Online
    120 trials with fixed seeds: 10 object configurations (the dataset's
    objects with added masses) placed at random positions 1-6 m from the start
    and random orientations; 30 each of push, pull, one-handed carry and
    two-handed carry. Exported as trial specs (JSON) so that a method can run
    them anywhere and submit the motions; scored by success, execution time,
    collisions, foot slide and force feasibility.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from core.atomic_io import atomic_write_json
from core.errors import ConfigError, SchemaError

ONLINE_SEED = 0
ONLINE_FPS = 30.0
TIME_LIMIT_S = 10.0
ONLINE_KINDS = (("push", "both"), ("pull", "both"), ("carry", "one"), ("carry", "both"))
TRIALS_PER_KIND = 30
OBJECT_CONFIGS = 10
ADDED_MASSES = (0.0, 10.0, 20.0, 30.0)
G = 10.0


@dataclass(frozen=True)
class Trial:
    """One online trial. Positions in metres, world (+y up); yaw about +y, radians.
    The person starts at ``start_root`` (pelvis) facing +z."""

    trial_id: str
    seed: int
    action: str            # push | pull | carry
    hands: str             # left | right | both
    object: str
    added_mass_kg: float
    resistance_N: float
    feasible: bool
    object_position: tuple[float, float, float]
    object_yaw: float
    start_root: tuple[float, float, float] = (0.0, 0.95, 0.0)
    fps: float = ONLINE_FPS
    time_limit_s: float = TIME_LIMIT_S

    @property
    def frames(self) -> int:
        return int(round(self.fps * self.time_limit_s)) + 1


@dataclass
class TrialSet:
    """The online protocol's trials and how they were made."""

    seed: int
    capacity_N: dict[str, float]
    objects: list[dict]
    trials: list[Trial] = field(default_factory=list)

    def to_json(self) -> dict:
        return {"protocol": "online", "seed": self.seed, "fps": ONLINE_FPS,
                "time_limit_s": TIME_LIMIT_S, "capacity_N": self.capacity_N,
                "objects": self.objects, "trials": [asdict(t) for t in self.trials]}


def object_configs(table: dict, seed: int = ONLINE_SEED) -> list[dict]:
    """Ten object configurations (object, action class, added mass, mass), seeded."""
    rng = np.random.default_rng(seed)
    objs = [o for o in table["objects"] if o.get("centred_mesh")]
    if not objs:
        raise ConfigError("the dataset's object table has no object with a mesh: the online "
                          "protocol needs at least one (objects/objects.json)")
    configs = []
    for i in range(OBJECT_CONFIGS):
        o = objs[i % len(objs)]
        mass = float(ADDED_MASSES[int(rng.integers(len(ADDED_MASSES)))]) if i >= len(objs) \
            else 0.0
        configs.append({"object": o["name"], "action": o["action"],
                        "added_mass_kg": mass, "mass_kg": o["own_mass_kg"] + mass})
    return configs


def make_trials(table: dict, capacity_N: dict[str, float], seed: int = ONLINE_SEED) -> TrialSet:
    """The 120 online trials (deterministic for ``seed``).

    capacity_N : largest human force observed per action class (carry,
    push_pull); a trial is feasible when its resistance does not exceed it.
    """
    configs = object_configs(table, seed)
    out = TrialSet(seed, capacity_N, configs)
    for kind, (action, hands) in enumerate(ONLINE_KINDS):
        cls = "carry" if action == "carry" else "push_pull"
        pool = [c for c in configs if c["action"] == cls] or configs
        for k in range(TRIALS_PER_KIND):
            tseed = seed * 100_000 + kind * 1000 + k
            rng = np.random.default_rng(tseed)
            c = pool[int(rng.integers(len(pool)))]
            radius, angle = rng.uniform(1.0, 6.0), rng.uniform(0, 2 * np.pi)
            side = ("left", "right")[int(rng.integers(2))] if hands == "one" else "both"
            resistance = c["mass_kg"] * G
            name = {"push": "push", "pull": "pull"}.get(action) or (
                "carry_one" if hands == "one" else "carry_two")
            out.trials.append(Trial(
                trial_id=f"{name}_{k:02d}",
                seed=tseed, action=action, hands=side, object=c["object"],
                added_mass_kg=c["added_mass_kg"], resistance_N=resistance,
                feasible=bool(resistance <= capacity_N.get(cls, np.inf)),
                object_position=(float(radius * np.sin(angle)), 0.0,
                                 float(radius * np.cos(angle))),
                object_yaw=float(rng.uniform(-np.pi, np.pi))))
    return out


def write_trials(trials: TrialSet, path: str | Path) -> Path:
    return atomic_write_json(path, trials.to_json())


def read_trials(path: str | Path) -> TrialSet:
    """Trial specs written by :func:`write_trials`; a missing, unreadable or incomplete
    file raises a SchemaError naming it and the key."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise SchemaError(path, None, "online trial specs (forcekit benchmark trials)",
                          "no such file") from None
    except (OSError, ValueError) as exc:
        raise SchemaError(path, None, "a JSON file of trial specs", f"unreadable: {exc}"
                          ) from exc
    key = None
    try:
        for key in ("seed", "capacity_N", "objects", "trials"):
            doc[key]
        return TrialSet(doc["seed"], doc["capacity_N"], doc["objects"],
                        [Trial(**{**t, "object_position": tuple(t["object_position"]),
                                  "start_root": tuple(t["start_root"])})
                         for t in doc["trials"]])
    except (KeyError, TypeError) as exc:
        raise SchemaError(path, key, "the trial-spec fields of forcekit.benchmark trials",
                          f"{type(exc).__name__}: {exc}") from exc
