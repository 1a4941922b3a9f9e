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
        # the person is unlike the fitting model (clothing, closed hands): while a hand
        # grips the box at rest its points pull ICP by 5.5-6.5 cm for a few frames (3 cm
        # with the model's own body); where in that range is chaotic: rendering the same
        # session with 1 mm rounding differences on 0.01 % of the depth pixels moved it
        # from 5.5 to 6.4 cm. No frame goes further.
        assert o["translation_cm_max"] < 7.0, tid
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
    # bit for bit: open3d runs on one thread (ObjectTrackConfig.threads), whose sums come in
    # one order; the fused clouds as well
    for key in ("world_from_object", "fitness", "valid"):
        np.testing.assert_array_equal(first[key], second[key], err_msg=key)
    for take in ("take_000", "take_002"):
        with np.load(session / "tracked" / take / "clouds.npz") as a, \
                np.load(tmp_path / "t" / take / "clouds.npz") as b:
            np.testing.assert_array_equal(a["points"], b["points"])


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
    found = feature_init(scene, template_cloud(mesh, cfg.samples), cfg)
    cm, deg = _errors(found.pose, truth)
    assert cm < 1.0 and deg < 3.0 and found.fitness > 0.9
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


def _box_scene(mesh, pose, rng, n=3000, noise=0.004):
    """Points on the top and sides of ``mesh`` placed at ``pose`` (what cameras above
    the floor see: no bottom face), with ``noise`` metres of Gaussian noise."""
    import trimesh

    surf, face = trimesh.sample.sample_surface(trimesh.Trimesh(mesh.vertices, mesh.faces),
                                               4 * n, seed=2)
    normals = trimesh.Trimesh(mesh.vertices, mesh.faces).face_normals[face] @ pose[:3, :3].T
    keep = normals[:, 1] > -0.5
    pts = surf[keep][:n] @ pose[:3, :3].T + pose[:3, 3]
    return pts + rng.normal(scale=noise, size=pts.shape)


def _person(rng, centre, n=6000):
    """A standing body's worth of depth points: the sides of a 0.34 x 1.7 x 0.24 m slab at
    ``centre`` (x, z), with 4 mm of noise."""
    import trimesh

    slab = trimesh.creation.box((0.34, 1.7, 0.24))
    p = trimesh.sample.sample_surface(slab, n, seed=int(rng.integers(1 << 30)))[0]
    p = p + rng.normal(scale=0.004, size=p.shape)
    return p + (centre[0], 0.85, centre[1])


def test_an_object_lying_on_a_table_is_found():
    """FORCE takes begin with the object at rest anywhere: here the L-shape lies on its
    side on a table 0.8 m up (its object z axis vertical), a person beside it."""
    from processing.tracking.object_track import ObjectTrackConfig, track_object

    mesh, rng = _l_shape(), np.random.default_rng(3)
    truth = np.eye(4)
    truth[:3, :3] = np.array([[np.cos(0.7), 0, np.sin(0.7)], [0, 1, 0],
                              [-np.sin(0.7), 0, np.cos(0.7)]]) @ \
        np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # object z up, then a yaw
    half_up = 0.5 * float(np.abs(truth[1, :3]) @ mesh.extent)
    truth[:3, 3] = (0.9, 0.8 + half_up, 0.4)
    scene = np.concatenate([_box_scene(mesh, truth, rng), _person(rng, (0.1, 0.9))])
    tr = track_object([scene, scene], mesh, ObjectTrackConfig())
    assert tr.valid.all() and tr.reinitialised == [0]
    cm, deg = _errors(tr.poses[0], truth)
    assert cm < 1.0 and deg < 3.0, (cm, deg)


def test_a_held_object_keeps_its_fitness_beside_the_body():
    """The fitness counts only the points in the object's box: a body pressed against
    a carried object (inside the bounding sphere, outside the box) does not lose it."""
    from processing.tracking.object_track import ObjectTrackConfig, track_object

    mesh, rng = _l_shape(), np.random.default_rng(4)
    frames, truths = [], []
    for k in range(6):
        pose = np.eye(4)
        pose[:3, 3] = (0.5 + 0.03 * k, 1.0, 0.0)  # carried at 0.9 m/s, 30 Hz
        truths.append(pose)
        body = _person(rng, (pose[0, 3] - 0.42, 0.0), 20000)  # torso 17 cm behind it
        frames.append(np.concatenate([_box_scene(mesh, pose, rng, 1500), body]))
    cfg = ObjectTrackConfig()
    tr = track_object(frames, mesh, cfg, keypoints=(mesh.vertices[:4],
                                                    mesh.vertices[:4] + truths[0][:3, 3]))
    assert tr.valid.all() and tr.reinitialised == [0]
    assert tr.fitness.min() > 0.9
    assert max(max(_errors(p, t)) for p, t in zip(tr.poses, truths, strict=True)) < 1.5


def test_a_lost_object_is_looked_for_again_but_not_every_frame():
    """Frames without the object are invalid (the search does not put it on the person
    1 m away); the full search runs once per ``retry_frames`` of them, and the object is
    found again when it comes back."""
    from processing.tracking import object_track as ot

    mesh, rng = _l_shape(), np.random.default_rng(5)
    pose = np.eye(4)
    pose[:3, 3] = (0.5, 0.2, 0.0)  # resting upright on the floor
    seen = np.concatenate([_box_scene(mesh, pose, rng), _person(rng, (1.5, 0.0))])
    hidden = _person(rng, (1.5, 0.0))
    frames = [seen] + [hidden] * 10 + [seen, seen]
    calls = []
    real = ot._initialise
    ot._initialise = lambda *a, **k: calls.append(1) or real(*a, **k)
    try:
        tr = ot.track_object(frames, mesh, ot.ObjectTrackConfig(retry_frames=5))
    finally:
        ot._initialise = real
    assert tr.valid.tolist() == [True] + [False] * 10 + [True, True]
    # frame 0, then frames 1 and 6 (lost), not 2-5 or 7-10; and frame 12 afresh for the
    # backward pass (it tracks back to frame 11 and stops where the object is hidden)
    assert len(calls) == 4
    assert tr.reinitialised == [0]  # frame 11: the wide ICP from the last pose finds it
    assert max(_errors(tr.poses[12], pose)) < 1.0


def test_a_long_loss_is_searched_less_and_less_often():
    """Each further failed search doubles the wait before the next (5, 10, 20 frames, at
    most ``retry_max_frames``): over 30 frames without the object the search runs at frames
    1, 6 and 16 only, and the object is still found again when it comes back."""
    from processing.tracking import object_track as ot

    mesh, rng = _l_shape(), np.random.default_rng(5)
    pose = np.eye(4)
    pose[:3, 3] = (0.5, 0.2, 0.0)
    seen = np.concatenate([_box_scene(mesh, pose, rng), _person(rng, (1.5, 0.0))])
    hidden = _person(rng, (1.5, 0.0))
    frames = [seen] + [hidden] * 30 + [seen, seen]
    calls, rescues = [], []
    real, real_rescue = ot._initialise, ot.rescue
    ot._initialise = lambda *a, **k: calls.append(1) or real(*a, **k)
    ot.rescue = lambda *a, **k: rescues.append(1) or real_rescue(*a, **k)
    try:
        tr = ot.track_object(frames, mesh, ot.ObjectTrackConfig(retry_frames=5,
                                                                retry_max_frames=40))
        backing_off = len(rescues)
        capped = ot.track_object(frames, mesh, ot.ObjectTrackConfig(retry_frames=5,
                                                                    retry_max_frames=5))
    finally:
        ot._initialise, ot.rescue = real, real_rescue
    assert tr.valid.tolist() == [True] + [False] * 30 + [True, True]
    assert capped.valid.tolist() == tr.valid.tolist()
    # frame 0, the lost frames 1, 6 and 16, and the last frame afresh for the backward
    # pass; capped at 5 frames, every 5th lost frame (1, 6, ..., 26) as before
    assert len(calls) == 5 + 1 + 6 + 1
    assert 0 < backing_off < len(rescues) - backing_off  # the rescue backs off as well
    assert max(_errors(tr.poses[32], pose)) < 1.0


def test_a_swung_object_is_found_again_by_the_rescue():
    """A carried bag swings 40 degrees and 10 cm between two frames beside the body (the
    FORCE release's backpack does): the rescue's turned starts find it in that frame;
    without them the track is lost there."""
    from scipy.spatial.transform import Rotation

    from processing.tracking.object_track import ObjectTrackConfig, track_object

    mesh, rng = _l_shape(), np.random.default_rng(6)
    frames, truths = [], []
    for k in range(8):
        pose = np.eye(4)
        swing = 40.0 if k >= 4 else 0.0
        pose[:3, :3] = Rotation.from_euler("x", swing, degrees=True).as_matrix()
        pose[:3, 3] = (0.5 + 0.01 * k + (0.1 if k >= 4 else 0.0), 0.9, 0.0)
        truths.append(pose)
        body = _person(rng, (0.05, 0.0), 20000)
        frames.append(np.concatenate([_box_scene(mesh, pose, rng, 1500), body]))
    keys = (mesh.vertices[:4], mesh.vertices[:4] + truths[0][:3, 3])
    tr = track_object(frames, mesh, ObjectTrackConfig(), keypoints=keys)
    assert tr.valid.all() and tr.reinitialised == [0]
    assert max(max(_errors(p, t)) for p, t in zip(tr.poses, truths, strict=True)) < 2.0
    lost = track_object(frames, mesh, ObjectTrackConfig(rescue_hypotheses=0, backward=False),
                        keypoints=keys)
    assert not lost.valid[4] and 4 not in lost.reinitialised
    # the backward pass's fresh search of the last frame finds the held, tilted object
    # nowhere near (its best pose lies 0.9 m off, on the person, explaining 66 % of its
    # box against the 100 % of the tracked frames): it is refused, so the lost frames
    # stay lost rather than being filled with that pose
    mended = track_object(frames, mesh, ObjectTrackConfig(rescue_hypotheses=0),
                          keypoints=keys)
    assert mended.valid.tolist() == [True] * 4 + [False] * 4


def test_the_backward_pass_fills_what_the_forward_pass_lost_for_good():
    """The object rests at A for 10 frames, then 1.2 m away at B for 20 (beyond where the
    forward pass looks for a lost object): forward, frames 10-29 stay lost; the backward
    pass finds it afresh in the last frame and follows it back to frame 10, and stops
    there (at frame 9 it is at A). Without the backward pass they stay lost."""
    from processing.tracking.object_track import ObjectTrackConfig, track_object

    mesh, rng = _l_shape(), np.random.default_rng(7)
    a, b = np.eye(4), np.eye(4)
    a[:3, 3] = (0.5, 0.2, 0.0)
    b[:3, 3] = (1.7, 0.2, 0.0)
    truths = [a] * 10 + [b] * 20
    person = _person(rng, (1.1, 0.8))
    frames = [np.concatenate([_box_scene(mesh, t, rng), person]) for t in truths]
    keys = (mesh.vertices[:4], mesh.vertices[:4] + a[:3, 3])
    forward = track_object(frames, mesh, ObjectTrackConfig(backward=False), keypoints=keys)
    assert forward.valid[:10].all() and not forward.valid[10:].any()
    tr = track_object(frames, mesh, ObjectTrackConfig(), keypoints=keys)
    assert tr.valid.all()
    assert 29 in tr.reinitialised
    worst = max(max(_errors(p, t)) for p, t in zip(tr.poses, truths, strict=True))
    assert worst < 1.0  # cm and degrees


def test_the_rest_of_a_wrong_track_is_dropped_below_the_floor():
    """Before a frame that the backward pass replaced with a pose elsewhere, the forward
    poses under the fitness floor are the same wrong track and become invalid (their
    poses stay); the first one at or above the floor, or already lost, ends the run."""
    from processing.tracking.object_track import Found, _drop_below, _Frame

    def frame(fit, valid=True):
        pose = np.eye(4)
        pose[0, 3] = fit
        found = Found(pose, fit, 0.01, 500, 0.5) if valid else None
        return _Frame(found, pose, fit, 0.01 if valid else np.nan)

    fits = [0.9, 0.9, 0.0, 0.55, 0.9, 0.55, 0.52, 0.56, 0.9]
    frames = [frame(f, f > 0) for f in fits]
    like = lambda found: found is not None and found.fitness >= 0.8  # noqa: E731
    _drop_below(frames, 8, like)
    assert [f.valid for f in frames] == [True, True, False, True, True, False, False, False,
                                         True]
    assert frames[6].pose[0, 3] == 0.52 and np.isnan(frames[6].rmse_m)
    frames = [frame(f, f > 0) for f in fits[:4]]
    _drop_below(frames, 4, like)  # back to the lost frame 2, which stops it
    assert [f.valid for f in frames] == [True, True, False, False]

