"""Object tracking on the simulated 3-take session against its ground truth (issue 7:
translation under 1.5 cm, rotation under 3 degrees), deterministic and resumable."""

import numpy as np
import pytest

from capture.evaluate import evaluate_capture
from forcekit.commands.track import run_track_objects
from processing.tracking.stage import TrackObjectsConfig


@pytest.fixture(scope="module")
def tracked(calibrated_session):
    res = run_track_objects(TrackObjectsConfig(session=calibrated_session))
    return calibrated_session, res


def test_objects_are_tracked_within_tolerance(tracked):
    session, res = tracked
    ev = evaluate_capture(session)
    assert ev["object_translation_error_cm"] < 1.5
    assert ev["object_rotation_error_deg"] < 3.0
    for tid, o in ev["objects"].items():
        assert o["valid_frames_pct"] > 95, tid
        assert o["translation_cm_max"] < 3.0, tid
    assert all(t["reinitialised"][:1] == [0] for t in res["summary"].values())


def test_rerun_skips_and_forced_rerun_is_identical(tracked, tmp_path):
    session, _ = tracked
    again = run_track_objects(TrackObjectsConfig(session=session))
    assert all(t == {"skipped": "up to date"} for t in again["summary"].values())
    first = np.load(session / "tracked" / "take_002" / "object_track.npz")
    redo = run_track_objects(TrackObjectsConfig(session=session, out=tmp_path / "t", force=True))
    assert redo["summary"]["take_002"]["valid"] == int(first["valid"].sum())
    second = np.load(tmp_path / "t" / "take_002" / "object_track.npz")
    # open3d's parallel reductions sum in any order: equal to rounding, not bit for bit
    np.testing.assert_allclose(first["world_from_object"], second["world_from_object"],
                               atol=1e-9)
    np.testing.assert_array_equal(first["valid"], second["valid"])
