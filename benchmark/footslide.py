"""Foot slide as the FORCE paper reports it: "the average travelled distance by the
pivotal foot per step" (after PFNN / NSM / SAMP).

A step is one stance phase of one foot (SMPL ``left_foot`` / ``right_foot``, the
ball of the foot). Stance is detected on the foot's trajectory smoothed with a
Gaussian of ``smooth_s`` (0.05 s, so that the detection does not depend on the
frame rate or on frame-to-frame jitter):

- a foot **plants** when it is near the floor (height over the floor y = 0 below
  ``plant_height_m``, 10 cm: the ball joint stands 2-9 cm above the floor in the
  FORCE release while planted and rises 10-30 cm in swing) and slow horizontally
  (below ``plant_speed_m_s``, 0.15 m/s);
- it **lifts** (hysteresis) when it rises above ``lift_height_m`` (13 cm) or moves
  faster than ``lift_speed_m_s`` (0.30 m/s: swing feet reach 1.3-3 m/s in the
  release, planted feet drift at a few cm/s);
- stances separated by at most ``merge_gap_s`` (0.1 s) are one stance; stances
  shorter than ``min_step_s`` (0.1 s) are touches in swing, not steps;
- a stance is one step when it lasts up to ``max_step_s`` (1 s: a walking stance
  lasts 0.5-0.8 s); a longer one is standing, and counts as as many steps as a
  walker would take in that time (it is cut into equal pieces of at most 1 s).
  Without this cut a person standing still for ten seconds makes one "step"
  carrying ten seconds of weight shifting and turning on the spot: on the FORCE
  sample 76 stances over 2 s carry 15-30 cm each, and they alone lift the ground
  truth from 4.1 to 7.5 cm per step, pooled (per sequence from 3.0-7.8 cm to
  4.8-14.7 cm; the paper's best method scores 4.46 cm).
  A foot gliding without ever lifting still shows: its glide per second is its
  figure.

The travelled distance of a step is the horizontal path of the unsmoothed foot,
sampled every ``travel_dt_s`` (0.1 s) over the step, so that per-frame jitter of
the ground truth's motion capture does not add up with the frame rate (at 60 Hz
vs 30 Hz and after a 2-frame Gaussian the ground truth's figure stays within 10
%), while a jittering or gliding foot still adds real path. Reported: cm per step
(the paper's figure) and cm/s of planted-foot motion (total travel over total
stance time, which stance chopping cannot lower).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.resample import resample_linear
from core.runs import true_runs

LEFT_FOOT, RIGHT_FOOT = 10, 11


@dataclass(frozen=True)
class FootSlideConfig:
    """Thresholds of the stance detector (see the module text for why these values)."""

    plant_height_m: float = 0.10
    lift_height_m: float = 0.13
    plant_speed_m_s: float = 0.15
    lift_speed_m_s: float = 0.30
    smooth_s: float = 0.05
    merge_gap_s: float = 0.1
    min_step_s: float = 0.1
    travel_dt_s: float = 0.1
    max_step_s: float = 1.0


DEFAULT = FootSlideConfig()


@dataclass
class FootSlide:
    """Per-step travel (metres, one entry per step), stance time (s) and the stance mask."""

    travel_m: np.ndarray
    stance_s: float
    planted: np.ndarray

    @property
    def steps(self) -> int:
        return int(self.travel_m.size)

    @property
    def cm_per_step(self) -> float | None:
        return float(100.0 * self.travel_m.mean()) if self.travel_m.size else None

    @property
    def cm_per_s(self) -> float | None:
        return float(100.0 * self.travel_m.sum() / self.stance_s) if self.stance_s > 0 else None


def _smooth(x: np.ndarray, fps: float, sigma_s: float) -> np.ndarray:
    from scipy.ndimage import gaussian_filter1d

    sigma = sigma_s * fps
    return gaussian_filter1d(x, sigma, axis=0, mode="nearest") if sigma > 0 and len(x) > 1 else x


def planted(feet: np.ndarray, fps: float, cfg: FootSlideConfig = DEFAULT) -> np.ndarray:
    """Stance mask of each foot.

    feet : (T, F, 3) metres, world (+y up, floor y = 0), F feet  ->  (T, F) bool.
    """
    feet = np.asarray(feet, dtype=np.float64)
    t_count, n_feet = feet.shape[:2]
    out = np.zeros((t_count, n_feet), bool)
    if t_count < 2:
        return out
    f = _smooth(feet, fps, cfg.smooth_s)
    height = f[..., 1]
    speed = np.linalg.norm(np.gradient(f[..., [0, 2]], 1.0 / fps, axis=0), axis=-1)
    can_plant = (height < cfg.plant_height_m) & (speed < cfg.plant_speed_m_s)
    lifts = (height > cfg.lift_height_m) | (speed > cfg.lift_speed_m_s)
    gap, shortest = cfg.merge_gap_s * fps, cfg.min_step_s * fps
    for k in range(n_feet):
        state = False
        col = out[:, k]
        for t in range(t_count):  # hysteresis: plant on one test, lift on the other
            state = not lifts[t, k] if state else bool(can_plant[t, k])
            col[t] = state
        runs = true_runs(col)
        for (_, e0), (s1, _) in zip(runs[:-1], runs[1:], strict=True):
            if s1 - e0 <= gap:
                col[e0:s1] = True
        for s, e in true_runs(col):
            if e - s < shortest:
                col[s:e] = False
    return out


def _travel(xz: np.ndarray, fps: float, dt: float) -> float:
    """Horizontal path (m) of (N, 2) positions, resampled every ``dt`` seconds."""
    if len(xz) < 2:
        return 0.0
    t = np.arange(len(xz)) / fps
    q = resample_linear(xz, t, np.append(np.arange(0.0, t[-1], dt), t[-1]))
    return float(np.linalg.norm(np.diff(q, axis=0), axis=1).sum())


def foot_slide_steps(joints: np.ndarray, fps: float, cfg: FootSlideConfig = DEFAULT
                     ) -> FootSlide:
    """Steps of both feet and their travel.

    joints : (T, 22, 3) metres, world (+y up, floor y = 0); fps : frames per second.
    """
    j = np.asarray(joints, dtype=np.float64)
    feet = j[:, [LEFT_FOOT, RIGHT_FOOT]]
    mask = planted(feet, fps, cfg)
    travel, stance = [], 0.0
    for k in range(2):
        for s, e in true_runs(mask[:, k]):
            stance += (e - s) / fps
            pieces = max(1, int(np.ceil((e - s) / (cfg.max_step_s * fps) - 1e-9)))
            edges = np.linspace(s, e, pieces + 1).round().astype(int)
            for a, b in zip(edges[:-1], edges[1:], strict=True):
                # pieces share their boundary frame: no motion between two pieces is lost
                xz = feet[a:min(b + 1, e), k][:, [0, 2]]
                travel.append(_travel(xz, fps, cfg.travel_dt_s))
    return FootSlide(np.asarray(travel, dtype=np.float64), stance, mask)
