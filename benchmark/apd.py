"""Diversity as the FORCE paper uses it: the average pairwise distance (APD) between
the motions of one action, for a method's motions and for the data's by the same
definition.

Each motion is brought to a common form first:

- root-relative: the pelvis (joint 0) is subtracted from every joint;
- facing +z: each frame is turned about +y by its heading (the direction
  perpendicular to the hip axis, joints 1 -> 2, on the floor), so that where a
  trial or a capture happened to face does not count as diversity;
- time-normalised: resampled to ``SAMPLES`` (32) instants evenly spread over the
  motion's duration (linear interpolation), so that a 10 s trial and a 25 s
  recording compare.

The APD of a set of motions is the mean over pairs of the mean per-joint distance
(metres) between their forms; the figure of a submission or of the data is the
mean of the per-action APDs (carry, push, pull), over actions with two or more
motions.
"""

from __future__ import annotations

import numpy as np

from core.resample import resample_linear
from core.rotations import axis_angle_to_matrix

SAMPLES = 32
LEFT_HIP, RIGHT_HIP = 1, 2


def canonical_motion(joints: np.ndarray, samples: int = SAMPLES) -> np.ndarray:
    """joints : (T, 22, 3) metres, world (+y up)  ->  (samples, 22, 3) float32, metres,
    root-relative, each frame turned to face +z, time-normalised."""
    j = np.asarray(joints, dtype=np.float64)
    t = np.linspace(0.0, 1.0, len(j)) if len(j) > 1 else np.zeros(1)
    q = resample_linear(j, t, np.linspace(0.0, 1.0, samples))
    rel = q - q[:, :1]
    hip = rel[:, RIGHT_HIP] - rel[:, LEFT_HIP]  # points to the person's right (-x at rest)
    # facing = (left - right) x up = (hip_z, 0, -hip_x); turn by minus its heading
    heading = np.arctan2(hip[:, 2], -hip[:, 0])
    rot = axis_angle_to_matrix(np.stack([np.zeros(samples), -heading, np.zeros(samples)], 1))
    return np.einsum("tij,tkj->tki", rot, rel).astype(np.float32)


def pair_distances(forms: np.ndarray) -> np.ndarray:
    """(N, samples, 22, 3) canonical motions  ->  (N, N) mean per-joint distance (m)."""
    f = np.asarray(forms, dtype=np.float64)
    n = len(f)
    out = np.zeros((n, n))
    for a in range(n):
        if a + 1 < n:
            d = np.linalg.norm(f[a + 1:] - f[a][None], axis=-1).mean(axis=(1, 2))
            out[a, a + 1:] = d
            out[a + 1:, a] = d
    return out


def apd(dist: np.ndarray, groups: np.ndarray, idx: np.ndarray | None = None) -> float | None:
    """Mean over groups of the mean pairwise distance within each group.

    dist : (N, N) from :func:`pair_distances`; groups : (N,) labels (the action);
    idx : motions to use (a bootstrap resample may repeat one; a motion paired with
    its own copy counts as distance 0), default all. None when no group has 2.
    """
    idx = np.arange(len(groups)) if idx is None else np.asarray(idx)
    g = np.asarray(groups)[idx]
    vals = []
    for label in np.unique(g):
        members = idx[g == label]
        m = len(members)
        if m < 2:
            continue
        sub = dist[np.ix_(members, members)]
        vals.append((sub.sum() - np.trace(sub)) / (m * (m - 1)))
    return float(np.mean(vals)) if vals else None
