"""Human force (N) and resistance (N), as the FORCE paper derives them.

The object's acceleration ``a`` comes from its trajectory, low-passed by a
zero-phase Butterworth filter (order 4, ``filtfilt``). With the total mass
``m`` (object's own mass + added mass), ``g`` (10 N/kg) and the friction
coefficient ``eta`` (1):

- push / pull: ``F = m g eta a/|a| + m a`` (horizontal; where ``|a|`` is
  tiny the direction of motion replaces ``a/|a|``), resistance ``m g eta``;
- carry: ``F = m (a + g y)``, the force that lifts and accelerates the mass
  against gravity, resistance ``m g``.

Only frames in contact carry force. Contact frames where the object is
static (resting before a lift or a push, after a put-down) interpolate
linearly between zero at the edge of the contact run and the force of the
nearest moving frame (or between the two neighbouring moving frames). When
the interaction fails (the object never moves), the contact frames carry the
largest force observed for the action class over the dataset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.config import option
from core.runs import true_runs
from processing.kinematics import butterworth_derivatives, horizontal


@dataclass
class ForceConfig:
    """Force derivation constants."""

    g: float = option(10.0, "gravitational acceleration (N/kg)")
    eta: float = option(1.0, "friction coefficient for push / pull")
    cutoff_hz: float = option(3.0, "Butterworth cut-off for the object's acceleration (Hz)")
    order: int = option(4, "Butterworth order")


def resistance_of(action_class: str, mass_kg: float, cfg: ForceConfig) -> float:
    """Resistance in newtons: m g (carry) or m g eta (push / pull)."""
    return mass_kg * cfg.g * (1.0 if action_class == "carry" else cfg.eta)


def moving_force(obj_trans: np.ndarray, action_class: str, mass_kg: float, fps: float,
                 cfg: ForceConfig) -> np.ndarray:
    """(T, 3) newtons, world: the force on every frame as if the object moved."""
    _, vel, acc = butterworth_derivatives(obj_trans, fps, cfg.cutoff_hz, cfg.order)
    if action_class == "carry":
        return mass_kg * (acc + np.array([0.0, cfg.g, 0.0]))
    a = horizontal(acc)
    v = horizontal(vel)
    na = np.linalg.norm(a, axis=1, keepdims=True)
    nv = np.linalg.norm(v, axis=1, keepdims=True)
    direction = np.where(na > 1e-3, a / np.maximum(na, 1e-12), v / np.maximum(nv, 1e-12))
    direction[(na[:, 0] <= 1e-3) & (nv[:, 0] <= 1e-12)] = 0.0
    return mass_kg * cfg.g * cfg.eta * direction + mass_kg * a


def fill_static(force: np.ndarray, contact: np.ndarray, moving: np.ndarray) -> np.ndarray:
    """Apply the contact / static rule: zero without contact; static contact frames
    interpolate linearly (per component) from zero at the contact run's edges to
    the neighbouring moving frames' force.

    force : (T, 3); contact, moving : (T,) bool  ->  (T, 3)
    """
    out = np.zeros_like(force)
    for s, e in true_runs(contact):
        idx = np.arange(s, e)
        mov = idx[moving[s:e]]
        if mov.size == 0:
            continue
        xs = np.concatenate([[s - 1], mov, [e]])
        for c in range(force.shape[1]):
            ys = np.concatenate([[0.0], force[mov, c], [0.0]])
            out[s:e, c] = np.interp(idx, xs, ys)
    return out


def failed_force(contact: np.ndarray, direction: np.ndarray, magnitude: float) -> np.ndarray:
    """(T, 3): ``magnitude`` along ``direction`` (T, 3 unit vectors) on contact frames."""
    out = np.zeros_like(direction, dtype=np.float64)
    out[contact] = magnitude * direction[contact]
    return out
