"""Object tracking on the simulated 3-take session against its ground truth (issue 7:
translation under 1.5 cm, rotation under 3 degrees), deterministic and resumable."""

import numpy as np
import pytest

from capture.evaluate import evaluate_capture
from core.config import RunOptions
from processing.tracking.pipeline import run_track_objects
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
    assert all(t["skipped"] == "up to date" and len(t) > 1 for t in again["summary"].values())
    first = np.load(session / "tracked" / "take_002" / "object_track.npz")
    redo = run_track_objects(TrackObjectsConfig(session=session, out=tmp_path / "t",
                                                run=RunOptions(rerun=True)))
    assert redo["summary"]["take_002"]["valid"] == int(first["valid"].sum())
    second = np.load(tmp_path / "t" / "take_002" / "object_track.npz")
    # open3d's parallel reductions sum in any order: equal to rounding, not bit for bit
    np.testing.assert_allclose(first["world_from_object"], second["world_from_object"],
                               atol=1e-9)
    np.testing.assert_array_equal(first["valid"], second["valid"])


def _l_shape():
    """Three boxes in an L with a foot (no symmetry), centred on its bounding box."""
    import trimesh

    from core.mesh import ObjectMesh

    a = trimesh.creation.box((0.4, 0.1, 0.1))
    b = trimesh.creation.box((0.1, 0.3, 0.1))
    b.apply_translation((-0.15, 0.2, 0.0))
    c = trimesh.creation.box((0.1, 0.1, 0.2))
    c.apply_translation((0.15, 0.0, 0.15))
    m = trimesh.util.concatenate([a, b, c])
    m.apply_translation(-m.bounds.mean(axis=0))
    return ObjectMesh(np.asarray(m.vertices), np.asarray(m.faces), "l-shape")


def _tilted_scene(mesh, rng):
    """Points on the object turned 40 degrees off upright and moved, with 2 mm noise,
    beside a blob of clutter; the true world_from_object."""
    from core.rotations import axis_angle_to_matrix

    pose = np.eye(4)
    pose[:3, :3] = axis_angle_to_matrix(np.array([0.5, 0.3, -0.4]) / np.linalg.norm(
        [0.5, 0.3, -0.4]) * np.radians(40))
    pose[:3, 3] = (0.6, 0.7, -0.3)
    import trimesh

    surf = trimesh.Trimesh(mesh.vertices, mesh.faces).sample(4000, seed=1)
    pts = surf @ pose[:3, :3].T + pose[:3, 3] + rng.normal(scale=0.002, size=surf.shape)
    clutter = rng.normal(scale=0.15, size=(1500, 3)) + (1.8, 1.0, 0.8)
    return np.concatenate([pts, clutter]), pose, surf


def _errors(pose, truth):
    from processing.tracking.object_track import _angle_deg

    return (100 * np.linalg.norm(pose[:3, 3] - truth[:3, 3]),
            _angle_deg(pose[:3, :3] @ truth[:3, :3].T))


def test_global_registration_finds_a_tilted_object():
    from processing.tracking.object_track import (
        ObjectTrackConfig,
        feature_init,
        template_cloud,
        track_object,
    )

    mesh, rng = _l_shape(), np.random.default_rng(0)
    scene, truth, _ = _tilted_scene(mesh, rng)
    cfg = ObjectTrackConfig()
    pose, fit, _ = feature_init(scene, template_cloud(mesh, cfg.samples), cfg)
    cm, deg = _errors(pose, truth)
    assert cm < 1.0 and deg < 3.0 and fit > 0.5
    tr = track_object([scene, scene], mesh, cfg)  # no upright placement fits: features do
    assert tr.valid.all() and tr.reinitialised == [0]
    assert max(_errors(tr.poses[1], truth)) < 3.0


def test_annotated_keypoints_start_the_track():
    from processing.tracking.object_track import ObjectTrackConfig, track_object

    mesh, rng = _l_shape(), np.random.default_rng(1)
    scene, truth, surf = _tilted_scene(mesh, rng)
    obj = surf[[0, 500, 1000, 3000]]
    world = obj @ truth[:3, :3].T + truth[:3, 3] + rng.normal(scale=0.005, size=obj.shape)
    tr = track_object([scene], mesh, ObjectTrackConfig(), keypoints=(obj, world))
    cm, deg = _errors(tr.poses[0], truth)
    assert tr.valid[0] and cm < 1.0 and deg < 3.0
