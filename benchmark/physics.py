"""The force test that lets an object move, chosen from the FORCE release.

The data's human force is the force that moves the object: carry ``m (a + g y)``,
push / pull ``m g eta a/|a| + m a`` (see :mod:`processing.forces`). It oscillates
around the resistance (``m g`` or ``m g eta``) with the object's acceleration, so
a frame-by-frame test "force >= resistance" lets the ground truth's own carries
move on only 42-58 % of their moving frames. The rule used instead compares the
force's **driving component** (vertical for a carry, horizontal magnitude for a
push or pull) averaged over the trailing ``window_s`` (0.5 s, causal, so an
online controller can apply it as it goes) with the resistance less a
``margin`` (10 %, which also covers that the objects' own masses are estimates):

    mean_{[t - window_s, t]} drive  >=  (1 - margin) * resistance(t)

Measured on the 24 sequences of the FORCE sample (stand-in body), on the moving
interaction frames (object speed > 0.05 m/s, a hand in contact) of every sequence
that did not fail: carry 97.4 % of 10,155 frames, pull 97.5 % of 1,917, push 99.5
% of 385 (``tests/benchmark/test_fidelity.py`` holds it at >= 95 % per action).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MotionGate:
    """Trailing window (s) and margin (share of the resistance) of the force test."""

    window_s: float = 0.5
    margin: float = 0.10


GATE = MotionGate()


def driving_force(force: np.ndarray, action: str) -> np.ndarray:
    """The part of the human force that works against the resistance.

    force : (..., 3) newtons, world (+y up); action : carry | push | pull  ->  (...,) N.
    """
    f = np.asarray(force, dtype=np.float64)
    return f[..., 1] if action.startswith("carry") else np.linalg.norm(f[..., [0, 2]], axis=-1)


def trailing_mean(x: np.ndarray, fps: float, window_s: float) -> np.ndarray:
    """(T,) -> (T,) mean of the last ``window_s`` seconds at each frame (shorter at the start)."""
    x = np.asarray(x, dtype=np.float64)
    w = max(1, int(round(window_s * fps)))
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(x.size)
    lo = np.maximum(0, i + 1 - w)
    return (c[i + 1] - c[lo]) / (i + 1 - lo)


def can_move(force: np.ndarray, resistance: np.ndarray, action: str, fps: float,
             gate: MotionGate = GATE) -> np.ndarray:
    """Per frame: whether the force lets the object move.

    force : (T, 3) newtons, world; resistance : (T,) or scalar newtons  ->  (T,) bool.
    """
    drive = trailing_mean(driving_force(force, action), fps, gate.window_s)
    return drive >= (1.0 - gate.margin) * np.asarray(resistance, dtype=np.float64)


def can_move_now(drive_history: np.ndarray, resistance: float, gate: MotionGate = GATE
                 ) -> bool:
    """The same test at the newest frame, from the driving force of the last
    ``window_s`` seconds (oldest first, newest last; N): for controllers that step."""
    h = np.asarray(drive_history, dtype=np.float64)
    return bool(h.size and h.mean() >= (1.0 - gate.margin) * float(resistance))
