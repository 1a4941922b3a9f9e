"""The benchmark's definitions checked on real data: the FORCE sample's ground truth
must score as recorded motion does, and stay stable under resampling and light
smoothing; the success detector and the object-motion force test must agree with
the release."""

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from benchmark.footslide import foot_slide_steps
from benchmark.physics import can_move
from benchmark.scoring import detect_success
from processing.kinematics import butterworth_derivatives


def test_ground_truth_foot_slide_is_small_and_stable(sample_sequences):
    _, seqs = sample_sequences
    assert len(seqs) == 24
    travel = steps = 0.0
    for s in seqs:
        j = np.asarray(s["joints"], np.float64)
        base = foot_slide_steps(j, s.fps)
        half = foot_slide_steps(j[::2], s.fps / 2)
        blur = foot_slide_steps(gaussian_filter1d(j, 2, axis=0, mode="nearest"), s.fps)
        assert base.steps >= 5, s.name
        # a few cm per step (the paper's best method: 4.46 cm); measured 3.0-7.8 cm
        assert 1.0 < base.cm_per_step < 10.0, (s.name, base.cm_per_step)
        assert half.cm_per_step == pytest.approx(base.cm_per_step, rel=0.2), s.name
        assert blur.cm_per_step == pytest.approx(base.cm_per_step, rel=0.2), s.name
        travel += base.travel_m.sum()
        steps += base.steps
    assert 100 * travel / steps < 6.0     # measured: 4.1 cm per step, pooled


def test_success_detector_agrees_with_the_release(sample_sequences):
    ds, seqs = sample_sequences
    found = {}
    for s in seqs:
        found.setdefault(str(s["outcome"]), []).append(detect_success(ds, s) is not None)
    print({k: f"{sum(v)}/{len(v)} detected as success" for k, v in found.items()})
    assert np.mean(found["success"]) >= 0.95
    assert np.mean(found["failed"]) <= 0.05
    assert "dropped" in found   # reported apart: the release does not say what it means


def test_ground_truth_force_passes_the_object_motion_test(sample_sequences):
    ds, seqs = sample_sequences
    table = {o["name"]: o["action"] for o in ds.object_table()["objects"]}
    passed: dict[str, list] = {}
    for s in seqs:
        if str(s["outcome"]) == "failed":
            continue
        _, vel, _ = butterworth_derivatives(np.asarray(s["obj_trans"], np.float64), s.fps, 3.0)
        moving = (np.linalg.norm(vel, axis=1) > 0.05) & s["contacts"].any(axis=1)
        action = "carry" if table[str(s["obj_id"])] == "carry" else s.action
        ok = can_move(s["human_force"], s["resistance"], action, s.fps)
        passed.setdefault(s.action, []).append(ok[moving])
    rates = {a: float(np.concatenate(v).mean()) for a, v in passed.items()}
    print(rates)
    assert set(rates) == {"carry", "push", "pull"}
    assert min(rates.values()) >= 0.95
    # the frame-by-frame test it replaces lets under 60 % of the carries move
    carry = [s for s in seqs if s.action == "carry" and str(s["outcome"]) == "success"]
    f = np.concatenate([s["human_force"][:, 1] for s in carry])
    r = np.concatenate([s["resistance"] for s in carry])
    assert np.mean(f[r > 0] >= r[r > 0]) < 0.6


def test_ground_truth_hand_contacts_match_their_labels(sample_sequences):
    from benchmark import metrics
    from benchmark.scoring import CONTACT_THRESHOLD_M

    ds, seqs = sample_sequences
    tp = fp = fn = 0
    for s in seqs:
        j = np.asarray(s["joints"], np.float64)
        wd = metrics.wrist_distances(j, ds.object_mesh(str(s["obj_id"])), s.obj_rot_matrices,
                                     np.asarray(s["obj_trans"], np.float64))
        a, b, c = metrics.hand_contact_counts(wd, s["contacts"], CONTACT_THRESHOLD_M)
        tp, fp, fn = tp + a, fp + b, fn + c
    f1 = 2 * tp / (2 * tp + fp + fn)
    print(f"ground truth contact F1 {100 * f1:.1f} %")
    assert f1 > 0.8


def test_ground_truth_replay_succeeds_online(sample_sequences, tmp_path):
    """Replayed recordings pass the online success test unless the recording itself
    succeeds after the 10 s limit or shows another object (measured: 79 %)."""
    from benchmark.controller import GroundTruthReplay, online_episode, run_protocol
    from benchmark.scoring import online_trials, score
    from core.atomic_io import atomic_save_npz

    ds, _ = sample_sequences
    eps = [online_episode(t) for t in online_trials(ds).trials]
    path = atomic_save_npz(tmp_path / "gt_online.npz",
                           run_protocol(GroundTruthReplay(ds), eps, "online"))
    res = score(path, ds.root)
    lo, hi = res["success_rate_pct_ci95"]
    assert res["success_rate_pct"] >= 70.0 and lo <= res["success_rate_pct"] <= hi
    assert res["diversity"] is not None and res["dataset"]["diversity"] > 0
