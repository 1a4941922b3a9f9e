"""Per-frame action channels idle / walk / carry / push / pull with soft transitions.

Hard labels first: a frame is an interaction (carry, push or pull, by the
object's action class) while a hand touches the object and the object moves
(or, for carried objects, is lifted off its resting height); push versus pull
comes from the motion (the object moving away from the body along the
horizontal line from pelvis to object is a push, towards it a pull); other
frames are walk when the pelvis moves faster than ``walk_speed`` and idle
otherwise. The one-hot labels are then blurred with a Gaussian of
``transition_s`` (standard deviation) and renormalised, which gives channels
in [0, 1] that sum to 1 and ramp over transitions, like the FORCE paper's
trajectory action channels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.config import option
from processing.kinematics import butterworth_derivatives, horizontal
from schemas.processed import ACTION_NAMES

IDLE, WALK, CARRY, PUSH, PULL = range(5)


@dataclass
class ActionConfig:
    """Action labelling thresholds."""

    walk_speed: float = option(0.25, "pelvis speed above which a frame is walking (m/s)")
    moving_speed: float = option(0.05, "object speed above which it moves (m/s)")
    lift_m: float = option(0.03, "carried object counts as lifted this far above its rest (m)")
    transition_s: float = option(0.15, "standard deviation of the soft transition (s)")
    cutoff_hz: float = option(3.0, "Butterworth cut-off for speeds and accelerations (Hz)")


@dataclass
class Interaction:
    """What the object does on each frame (T,): moving, lifted, active interaction."""

    moving: np.ndarray
    lifted: np.ndarray
    active: np.ndarray
    push: np.ndarray


def object_interaction(obj_trans: np.ndarray, pelvis: np.ndarray, contacts: np.ndarray,
                       action_class: str, fps: float, cfg: ActionConfig) -> Interaction:
    """obj_trans, pelvis : (T, 3) metres, world; contacts : (T, 2) bool."""
    _, vel, _ = butterworth_derivatives(obj_trans, fps, cfg.cutoff_hz)
    speed = np.linalg.norm(vel, axis=1)
    moving = speed > cfg.moving_speed
    rest = float(np.percentile(obj_trans[:, 1], 5))
    lifted = obj_trans[:, 1] > rest + cfg.lift_m
    touching = contacts.any(axis=1)
    if action_class == "carry":
        active = touching & (moving | lifted)
    else:
        active = touching & moving
    away = horizontal(obj_trans - pelvis)
    push = np.einsum("ti,ti->t", horizontal(vel), away) > 0
    return Interaction(moving, lifted, active, push)


def hard_labels(inter: Interaction, pelvis: np.ndarray, action_class: str, fps: float,
                cfg: ActionConfig) -> np.ndarray:
    """(T,) int labels (index into ACTION_NAMES)."""
    _, vel, _ = butterworth_derivatives(pelvis, fps, cfg.cutoff_hz)
    walking = np.linalg.norm(horizontal(vel), axis=1) > cfg.walk_speed
    labels = np.where(walking, WALK, IDLE)
    if action_class == "carry":
        labels[inter.active] = CARRY
    else:
        labels[inter.active & inter.push] = PUSH
        labels[inter.active & ~inter.push] = PULL
    return labels


def soft_channels(labels: np.ndarray, fps: float, transition_s: float) -> np.ndarray:
    """(T,) labels -> (T, 5) float32 soft one-hot (each row sums to 1)."""
    from scipy.ndimage import gaussian_filter1d

    onehot = np.eye(len(ACTION_NAMES))[labels]
    sigma = transition_s * fps
    soft = gaussian_filter1d(onehot, sigma, axis=0, mode="nearest") if sigma > 0 else onehot
    soft = np.clip(soft, 0.0, None)
    return (soft / soft.sum(axis=1, keepdims=True)).astype(np.float32)
