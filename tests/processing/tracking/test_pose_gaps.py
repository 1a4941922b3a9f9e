"""Object poses across lost frames, against a known swing: the filled gap follows the
truth, the force derived from it keeps the truth's size (holding the nearest pose
makes a spike), tracked frames stay as they are and the edges hold."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from processing.forces import ForceConfig, moving_force
from processing.tracking.pose_gaps import fill_lost_poses

FPS = 30.0


def _swing(frames: int = 120) -> np.ndarray:
    """(T, 4, 4): a bag swung on a 0.5 m arc below the hand (1.5 rad in 2 s, smoothly
    started and stopped), turning with the arc."""
    t = np.arange(frames) / FPS
    s = t / t[-1]
    theta = 1.5 * (3 * s ** 2 - 2 * s ** 3) - 0.75
    wfo = np.tile(np.eye(4), (frames, 1, 1))
    wfo[:, :3, 3] = np.stack([0.5 * np.sin(theta), 1.0 - 0.5 * np.cos(theta),
                              0.2 * t], axis=1)
    wfo[:, :3, :3] = Rotation.from_rotvec(theta[:, None] * np.array([0.0, 0.0, 1.0])
                                          ).as_matrix()
    return wfo


def _nearest(wfo, tracked):
    idx = np.flatnonzero(tracked)
    return wfo[idx[np.abs(np.arange(len(wfo))[:, None] - idx[None]).argmin(axis=1)]]


def test_a_gap_in_a_fast_swing_follows_the_truth_and_keeps_the_force():
    truth = _swing()
    tracked = np.ones(len(truth), bool)
    tracked[52:69] = False  # 17 frames lost mid-swing, the fastest part
    seen = truth.copy()
    seen[~tracked] = np.nan
    filled = fill_lost_poses(seen, tracked)

    np.testing.assert_array_equal(filled[tracked], truth[tracked])
    err_cm = 100 * np.linalg.norm(filled[~tracked, :3, 3] - truth[~tracked, :3, 3], axis=1)
    rel = np.einsum("nji,njk->nik", filled[~tracked, :3, :3], truth[~tracked, :3, :3])
    err_deg = np.degrees(Rotation.from_matrix(rel).magnitude())
    held = _nearest(seen, tracked)
    held_cm = 100 * np.linalg.norm(held[~tracked, :3, 3] - truth[~tracked, :3, 3], axis=1)
    assert err_cm.max() < 1.5 and err_deg.max() < 0.5  # the swing covers 18 cm in the gap
    assert held_cm.max() > 8 * err_cm.max()

    # the force a 3 kg carry derives from each (the label stage's filter): the filled
    # gap stays within 10 % of the truth's largest force, the held one spikes
    cfg = ForceConfig()
    f_true = np.linalg.norm(moving_force(truth[:, :3, 3], "carry", 3.0, FPS, cfg), axis=1)
    f_fill = np.linalg.norm(moving_force(filled[:, :3, 3], "carry", 3.0, FPS, cfg), axis=1)
    f_held = np.linalg.norm(moving_force(held[:, :3, 3], "carry", 3.0, FPS, cfg), axis=1)
    assert np.abs(f_fill - f_true).max() < 0.1 * f_true.max()
    assert np.abs(f_held - f_true).max() > 3 * np.abs(f_fill - f_true).max()


def test_frames_before_the_first_and_after_the_last_tracked_hold_the_nearest_pose():
    truth = _swing(40)
    tracked = np.zeros(40, bool)
    tracked[10:30] = True
    tracked[18:21] = False
    filled = fill_lost_poses(np.where(tracked[:, None, None], truth, np.nan), tracked)
    np.testing.assert_array_equal(filled[:10], np.repeat(truth[10:11], 10, axis=0))
    np.testing.assert_array_equal(filled[30:], np.repeat(truth[29:30], 10, axis=0))
    assert np.isfinite(filled).all()
    # one tracked frame: held everywhere
    one = np.zeros(40, bool)
    one[7] = True
    np.testing.assert_array_equal(fill_lost_poses(truth, one), np.repeat(truth[7:8], 40, 0))


def test_no_tracked_frame_or_mismatched_flags_are_clear_errors():
    truth = _swing(10)
    with pytest.raises(ValueError, match="no tracked frame"):
        fill_lost_poses(truth, np.zeros(10, bool))
    with pytest.raises(ValueError, match="expected 10"):
        fill_lost_poses(truth, np.ones(9, bool))


def test_the_label_stage_fills_the_frames_the_tracker_marked_invalid():
    """The tracker keeps a pose on its invalid frames (its prediction): the label stage
    must not take it for the object's."""
    from processing.tracking.body_stage import tracked_object_poses

    truth = _swing()
    stored = truth.copy()
    valid = np.ones(len(truth), bool)
    valid[52:69] = False
    stored[52:69, :3, 3] += np.array([0.0, -0.4, 0.3])  # a prediction run away
    frames = np.arange(10, 110)  # the fused frames: a window of the track
    wfo, ok = tracked_object_poses({"world_from_object": stored, "valid": valid}, frames)
    np.testing.assert_array_equal(ok, valid[frames])
    np.testing.assert_array_equal(wfo[ok], truth[frames][ok])
    err_cm = 100 * np.linalg.norm(wfo[~ok, :3, 3] - truth[frames][~ok, :3, 3], axis=1)
    assert err_cm.max() < 1.5


def test_an_object_track_whose_flags_are_not_one_per_pose_names_the_file_and_key(tmp_path):
    from core.errors import SchemaError
    from processing.tracking.body_stage import tracked_object_poses

    truth = _swing(20)
    with pytest.raises(SchemaError, match=r"object_track.npz: key 'valid': expected 20"):
        tracked_object_poses({"world_from_object": truth, "valid": np.ones(18, bool)},
                             np.arange(20), tmp_path / "object_track.npz")
