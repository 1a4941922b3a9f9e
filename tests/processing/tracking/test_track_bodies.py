"""Body fitting, IMU fusion and labels on the simulated 3-take session against its
ground truth (issue 7 targets), the processed sequences they write, and resuming."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from capture.evaluate import evaluate_capture
from core.body.hand_pose import relaxed_hand_pose
from core.config import RunOptions
from processing.session_pipeline import process_session
from processing.tracking.body_stage import FitBodiesConfig, FuseConfig, LabelConfig
from processing.tracking.pipeline import (
    run_fit_bodies,
    run_fuse,
    run_label,
)
from schemas.processed import ProcessedSequence


@pytest.fixture(scope="module")
def tracked(calibrated_session):
    res = process_session(calibrated_session)      # calibrated already: that step skips
    assert res["calibrate"]["run"].skipped == ["session"]
    sync = res["sync"]["run"]                      # synced already when test_sync ran first
    assert sync.ran + sync.skipped == ["session"]
    return calibrated_session, res["track"]


def test_a_second_process_session_skips_every_step(tracked):
    session, _ = tracked
    again = process_session(session, run=RunOptions(progress=False))
    assert again["calibrate"]["run"].skipped == again["sync"]["run"].skipped == ["session"]
    for step in ("track-objects", "fit-bodies", "fuse-imu", "label"):
        report = again["track"][step]["report"]
        assert not report.ran and len(report.skipped) == 3, step
    # the rewritten tracking report keeps every take's figures
    rep = json.loads((session / "processed" / "reports" / "tracking.json").read_text())
    assert all(rep["takes"][t]["frames"] > 0 for t in ("take_000", "take_001", "take_002"))


def test_tracking_meets_its_targets(tracked):
    session, _ = tracked
    ev = evaluate_capture(session)
    assert ev["body_mpjpe_cm"] < 3.0
    assert ev["object_translation_error_cm"] < 1.5
    assert ev["object_rotation_error_deg"] < 3.0
    # per action (the worst take of each) as well as overall
    assert set(ev["per_action"]) == {"carry (both hands)", "carry (one hand)", "push"}
    for action, row in ev["per_action"].items():
        assert row["body_mpjpe_cm"] < 3.0 and row["contact_f1"] > 0.9, action
        assert row["body_mpjpe_cm"] <= row["body_mpjpe_fit_only_cm"] + 0.5, action
    worst = ev["worst_take"]["body_mpjpe_cm"]
    assert worst["value"] == ev["body_mpjpe_cm"]
    assert ev["per_take"][worst["take"]]["action"] == worst["action"]
    assert ev["contact_f1"] > 0.9
    assert ev["force_error_pct"] < 15.0
    for tid, b in ev["bodies"].items():  # fusion beats fitting alone, take by take
        assert b["fused_mpjpe_cm"] < b["fit_mpjpe_cm"], tid
        assert b["fused_jitter_m_s2"] < b["fit_jitter_m_s2"], tid


def test_processed_sequences_validate_with_a_quality_record(tracked):
    session, res = tracked
    rep = json.loads((session / "processed" / "reports" / "tracking.json").read_text())
    assert (session / "processed" / "reports" / "tracking.png").stat().st_size > 10_000
    assert (session / "processed" / "manifest.json").is_file()
    for tid in ("take_000", "take_001", "take_002"):
        seq = ProcessedSequence.load(session / "processed" / "sequences" / f"{tid}.npz")
        q = {k: seq[f"extra/quality/{k}"] for k in ("fit_residual_m", "object_fitness",
                                                   "imu_orientation_error_deg",
                                                   "sync_residual_ms", "valid")}
        assert all(len(v) == seq.frames for v in q.values())
        assert q["valid"].mean() > 0.95
        assert np.nanmedian(q["fit_residual_m"]) < 0.025
        assert np.nanmean(q["imu_orientation_error_deg"]) < 3.0
        assert str(seq["outcome"]) == "success"
        # SMPL-H poses: the fused body, then the resting hand the rig cannot see
        fused = np.load(session / "tracked" / tid / "fused.npz")
        assert seq["poses"].shape[1] == 156
        np.testing.assert_allclose(seq["poses"][:, :66], fused["poses"], atol=1e-6)
        np.testing.assert_allclose(seq["poses"][:, 66:],
                                   np.tile(relaxed_hand_pose().ravel(), (seq.frames, 1)))
        assert rep["takes"][tid]["frames"] == seq.frames
    push = json.loads((session / "takes" / "take_001" / "take.json").read_text())
    prov = json.loads(str(ProcessedSequence.load(
        session / "processed" / "sequences" / "take_001.npz")["provenance"]))
    assert prov["config"]["force"]["eta"] == pytest.approx(push["friction"])  # measured


def _fk(*args):
    return [sys.executable, "-m", "forcekit", *args]


def test_fit_bodies_resumes_after_sigkill(tracked, tmp_path):
    session, _ = tracked
    out = tmp_path / "tracked"
    for tid in ("take_000", "take_001", "take_002"):
        (out / tid).mkdir(parents=True)
        for name in ("object_track.npz", "clouds.npz"):
            shutil.copy(session / "tracked" / tid / name, out / tid)
    first = out / "take_000" / ".forcekit" / "fit-bodies" / "take_000.json"  # its stamp
    proc = subprocess.Popen(_fk("fit-bodies", "--session", str(session), "--out", str(out)),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.time() + 300
        while not first.exists() and time.time() < deadline and proc.poll() is None:
            time.sleep(0.2)
        assert first.exists(), "the first take was never finished"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    for p in out.glob("*/body_fit.npz"):  # what was written is whole (atomic writes)
        assert len(np.load(p)["frames"]) > 100
    res = run_fit_bodies(FitBodiesConfig(session=session, out=out))
    assert res["summary"]["take_000"]["skipped"] == "up to date"
    for tid in ("take_000", "take_001", "take_002"):
        a = np.load(session / "tracked" / tid / "body_fit.npz")
        b = np.load(out / tid / "body_fit.npz")
        np.testing.assert_array_equal(a["frames"], b["frames"])
        np.testing.assert_allclose(a["joints"], b["joints"], atol=1e-5)


def test_fuse_and_label_resume_where_they_stopped(tracked, tmp_path):
    session, _ = tracked
    kept = tmp_path / "kept"
    kept.mkdir()
    fused = session / "tracked" / "take_001" / "fused.npz"
    shutil.copy(fused, kept / "fused.npz")
    fused.unlink()  # as if killed while fusing take_001
    res = run_fuse(FuseConfig(session=session))
    assert res["summary"]["take_000"]["skipped"] == "up to date"
    assert "frames" in res["summary"]["take_001"]
    a, b = np.load(kept / "fused.npz"), np.load(fused)
    np.testing.assert_allclose(a["poses"], b["poses"], atol=1e-9)
    seq = session / "processed" / "sequences" / "take_002.npz"
    shutil.copy(seq, kept / "take_002.npz")
    seq.unlink()
    res = run_label(LabelConfig(session=session))
    assert res["summary"]["take_000"]["skipped"] == "up to date"
    a, b = np.load(kept / "take_002.npz"), np.load(seq)
    for key in ("joints", "contacts", "human_force", "obj_trans"):
        np.testing.assert_allclose(a[key], b[key], atol=1e-5)


def test_an_object_that_never_moves_is_a_failed_attempt_with_the_class_maximum(tracked,
                                                                                 tmp_path):
    session, _ = tracked
    out = tmp_path / "tracked"
    shutil.copytree(session / "tracked", out)
    path = out / "take_002" / "object_track.npz"  # the bag, carried: freeze it where found
    z = dict(np.load(path))
    z["world_from_object"] = np.repeat(z["world_from_object"][:1], len(z["valid"]), axis=0)
    np.savez(path, **z)
    res = run_label(LabelConfig(session=session, tracked=out, out=tmp_path / "processed"))
    assert res["summary"]["take_002"]["outcome"] == "failed"
    carried = np.load(tmp_path / "processed" / "sequences" / "take_000.npz")
    failed = np.load(tmp_path / "processed" / "sequences" / "take_002.npz")
    peak = np.linalg.norm(carried["human_force"], axis=1).max()
    touching = failed["contacts"].any(axis=1)
    assert touching.any()
    np.testing.assert_allclose(np.linalg.norm(failed["human_force"][touching], axis=1), peak,
                               rtol=1e-5)
    np.testing.assert_allclose(failed["human_force"][~touching], 0.0)


@pytest.mark.parametrize("flexion", [-0.1, 2.0])
def test_a_finger_flexion_out_of_range_is_refused_before_anything_runs(tracked, tmp_path,
                                                                        flexion):
    from core.errors import ConfigError

    session, _ = tracked
    out = tmp_path / "processed"
    with pytest.raises(ConfigError, match=r"--finger-flexion-rad .*: expected 0 \(flat hands\)"):
        run_label(LabelConfig(session=session, out=out, finger_flexion_rad=flexion))
    assert not out.exists()


def test_the_start_refines_once_between_neighbouring_headings_and_twice_front_and_back():
    """start_headings: the coarse scores of 12 headings. Two best neighbours give one
    start at the parabola's vertex (exact for a parabolic score); two best apart (front
    and back) give both; an upturned curve gives the best itself."""
    from processing.tracking.body_fit import start_headings

    heads = np.radians(np.arange(0, 360, 30))
    shifts = {h: np.full((2, 3), i, float) for i, h in enumerate(heads)}

    def wrapped(a, b):
        return np.angle(np.exp(1j * (a - b)))

    true = np.radians(316.0)
    scores = [(0.2 + wrapped(h, true) ** 2, h) for h in heads]
    (yaw, shift), = start_headings(scores, shifts)
    assert abs(np.degrees(wrapped(yaw, true))) < 1e-6
    np.testing.assert_array_equal(shift, shifts[heads[11]])  # 330 deg, the best
    # front and back: the two best are 180 deg apart
    scores = [(min(abs(wrapped(h, true)), abs(wrapped(h, true + np.pi))) + 0.01 * (
        abs(wrapped(h, true)) > 1), h) for h in heads]
    starts = [np.degrees(y) % 360 for y, _ in start_headings(scores, shifts)]
    assert sorted(round(s) for s in starts) == [150, 330]
    # across 0 deg: 0 and 330 are neighbours
    scores = [(0.2 + wrapped(h, np.radians(350.0)) ** 2, h) for h in heads]
    (yaw, _), = start_headings(scores, shifts)
    assert abs(np.degrees(wrapped(yaw, np.radians(350.0)))) < 1e-6


def test_human_points_drop_the_objects_points_as_the_whole_query_does():
    """human_points asks the mesh only about the points in its box grown by the margin;
    it keeps exactly the points that the distance to every point keeps (a box turned
    and moved, points on it, near it, beyond the margin and on a person beside it)."""
    from core.mesh import ObjectMesh
    from core.rotations import axis_angle_to_matrix
    from processing.tracking.body_fit import human_points

    v = np.array([[x, y, z] for x in (-0.2, 0.2) for y in (-0.15, 0.15) for z in (-0.1, 0.1)])
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    mesh = ObjectMesh(v + 0.05, faces)  # off its centre: the box comes from the vertices
    rng = np.random.default_rng(0)
    wfo = np.eye(4)
    wfo[:3, :3] = axis_angle_to_matrix(np.array([0.3, 1.1, -0.2]))
    wfo[:3, 3] = (0.4, 0.6, 1.0)
    half = np.array([0.2, 0.15, 0.1])
    on = rng.uniform(-1, 1, (3000, 3)) * half  # near the faces, either side
    axis = rng.integers(0, 3, 3000)
    on[np.arange(3000), axis] = rng.choice([-1, 1], 3000) * half[axis] + rng.normal(
        0, 0.04, 3000)
    on += 0.05
    scene = np.concatenate([on @ wfo[:3, :3].T + wfo[:3, 3],
                            rng.normal([0.0, 1.0, 1.2], 0.3, (3000, 3))])
    margin = 0.03
    kept = human_points(scene, wfo, mesh, margin, floor_m=0.03, radius_m=1.0)
    ref = scene[scene[:, 1] > 0.03]
    ref = ref[mesh.closest((ref - wfo[:3, 3]) @ wfo[:3, :3])[0] > margin]
    high = ref[ref[:, 1] > 0.3]
    c = np.median(high[:, [0, 2]], axis=0)
    ref = ref[np.linalg.norm(ref[:, [0, 2]] - c, axis=1) < 1.0]
    assert 1000 < len(kept) < len(scene) - 1000
    np.testing.assert_array_equal(kept, ref)
