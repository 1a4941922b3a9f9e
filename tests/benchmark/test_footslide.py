"""Foot slide on hand-made motions whose answer is known."""

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from benchmark.footslide import foot_slide_steps

FPS = 60.0


def walk(seconds=6.0, fps=FPS, glide_m=0.0, seed=None):
    """Two feet stepping in turn: 0.6 s stance, 0.4 s swing (10 cm high, 0.5 m ahead);
    the left foot glides ``glide_m`` forward during its second stance (after 0.1 s
    planted, over 0.4 s)."""
    t = np.arange(int(seconds * fps)) / fps
    j = np.zeros((t.size, 22, 3))
    j[:, :, 1] = 1.0
    for k, (foot, phase) in enumerate(((10, 0.0), (11, 0.5))):
        x = np.zeros(t.size)
        y = np.full(t.size, 0.04)
        u = ((t + phase) % 1.0)           # 0..0.6 stance, 0.6..1 swing
        cycle = np.floor(t + phase)
        swing = u > 0.6
        s = (u - 0.6) / 0.4
        x = 0.5 * cycle + np.where(swing, 0.5 * (1 - np.cos(np.pi * s)) / 2, 0.0)
        y = y + np.where(swing, 0.10 * np.sin(np.pi * s), 0.0)
        j[:, foot, 0] = 0.2 * k
        j[:, foot, 2] = x
        j[:, foot, 1] = y
    if glide_m:
        st = (np.floor(t) == 1) & (t % 1.0 >= 0.1) & (t % 1.0 <= 0.5)
        idx = np.flatnonzero(st)
        ramp = np.zeros(t.size)
        ramp[idx] = np.linspace(0.0, glide_m, idx.size)
        ramp[idx[-1] + 1:] = glide_m
        j[:, 10, 2] += ramp
    return j


def test_planted_feet_score_zero():
    fs = foot_slide_steps(walk(), FPS)
    assert fs.steps >= 10
    assert fs.cm_per_step == pytest.approx(0.0, abs=1e-9) and fs.cm_per_s == 0.0


def test_a_glide_during_one_stance_counts_for_that_step():
    plain, glided = foot_slide_steps(walk(), FPS), foot_slide_steps(walk(glide_m=0.10), FPS)
    assert glided.steps == plain.steps
    assert 100 * glided.travel_m.max() == pytest.approx(10.0, abs=0.3)
    assert np.sum(glided.travel_m > 0.01) == 1   # only that step moved
    assert glided.cm_per_step == pytest.approx(10.0 / glided.steps, abs=0.05)


def test_standing_counts_one_step_per_second():
    fps, seconds = FPS, 5.0
    t = np.arange(int(seconds * fps)) / fps
    j = np.zeros((t.size, 22, 3))
    j[:, :, 1] = 1.0
    j[:, [10, 11], 1] = 0.04
    j[:, 11, 0] = 0.2
    j[:, 10, 2] = 0.01 * t               # the left foot drifts 1 cm/s while standing
    fs = foot_slide_steps(j, fps)
    assert fs.steps == 10                # two feet x five 1 s pieces
    left = fs.travel_m[:5]
    assert 100 * left == pytest.approx(np.ones(5), abs=0.05)
    assert 100 * fs.travel_m[:5].sum() == pytest.approx(100 * j[-1, 10, 2], abs=1e-6)
    assert fs.stance_s == pytest.approx(2 * seconds, abs=0.05)
    assert fs.cm_per_s == pytest.approx(0.5, rel=0.02)   # 5 cm over 10 s of stance


def test_jitter_scores_worse_than_the_same_motion_smoothed():
    rng = np.random.default_rng(0)
    j = walk(glide_m=0.05)
    noisy = j + rng.normal(scale=0.01, size=j.shape) * [1, 0.3, 1]
    smooth = gaussian_filter1d(noisy, 3, axis=0, mode="nearest")
    a, b = foot_slide_steps(noisy, FPS), foot_slide_steps(smooth, FPS)
    assert a.cm_per_step > 1.5 * b.cm_per_step
    assert a.cm_per_s > 1.5 * b.cm_per_s


def test_frame_rate_and_light_smoothing_change_little():
    j = walk(glide_m=0.10)
    base = foot_slide_steps(j, FPS)
    half = foot_slide_steps(j[::2], FPS / 2)
    blur = foot_slide_steps(gaussian_filter1d(j, 2, axis=0, mode="nearest"), FPS)
    assert half.steps == base.steps == blur.steps
    # a smoothed swing bleeds a little into the stance's first and last frames
    assert half.cm_per_step == pytest.approx(base.cm_per_step, abs=0.3)
    assert blur.cm_per_step == pytest.approx(base.cm_per_step, abs=0.3)


def test_no_ground_contact_no_steps():
    j = walk()
    j[:, [10, 11], 1] += 0.5              # feet never near the floor
    fs = foot_slide_steps(j, FPS)
    assert fs.steps == 0 and fs.cm_per_step is None and fs.cm_per_s is None
