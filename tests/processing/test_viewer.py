"""The viewer's session view: a tracked simulated session's scene against the
tracking's own files (the page in chromium: tests/forcekit/test_view.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest


@pytest.fixture(scope="module")
def tracked_session(calibrated_session):
    from processing.session_pipeline import process_session

    process_session(calibrated_session)     # up to date when the tracking tests ran first
    return calibrated_session


def test_a_take_scene_holds_the_rig_the_clouds_and_the_fits(tracked_session):
    from processing.tracking.stage import read_clouds
    from processing.viewer.session import session_source

    names, load = session_source(tracked_session)
    assert names == ["take_000", "take_001", "take_002"]
    scene = load("take_000")
    tdir = tracked_session / "tracked" / "take_000"
    track = np.load(tdir / "object_track.npz")
    np.testing.assert_allclose(scene.obj_trans, track["world_from_object"][:, :3, 3], atol=1e-6)
    rig = json.loads((tracked_session / "calibrated" / "rig.json").read_text())["cameras"]
    assert [c.name for c in scene.cameras] == [str(c["serial"]) for c in rig]
    np.testing.assert_allclose(scene.cameras[0].position, rig[0]["world_from_camera"]["t"])
    clouds = read_clouds(tdir / "clouds.npz")
    assert len(scene.clouds) == scene.frames and len(scene.clouds[10]) == len(clouds[10])
    fused = np.load(tdir / "fused.npz")
    shown = np.flatnonzero(scene.body_visible)
    assert len(shown) == len(fused["frames"])
    np.testing.assert_allclose(scene.body.joints[shown][:, :22], fused["joints"], atol=1e-5)
    assert {"object ICP RMSE (cm)", "body fit residual (cm)",
            "IMU orientation error (deg)"} <= set(scene.quality)
    assert all(len(v) == scene.frames for v in scene.quality.values())
    assert not scene.labelled


def test_an_untracked_take_shows_the_rig_and_its_fused_depth(tracked_session, tmp_path):
    """A calibrated take before tracking: the cameras and each frame's foreground
    depth, which lies on the tracking's own fused cloud of that frame."""
    import os
    import shutil

    from scipy.spatial import cKDTree

    from processing.tracking.stage import read_clouds
    from processing.viewer.session import session_source

    raw = tmp_path / "raw"
    shutil.copytree(tracked_session, raw, copy_function=os.link,
                    ignore=shutil.ignore_patterns("tracked", "processed"))
    names, load = session_source(raw)
    scene = load(names[0])
    assert scene.body is None and scene.object_mesh is None and not scene.labelled
    assert len(scene.cameras) == 4 and "no (forcekit track" in scene.info["tracked"]
    tracked = read_clouds(tracked_session / "tracked" / names[0] / "clouds.npz")
    assert scene.frames == len(tracked)
    for t in (0, scene.frames // 2, scene.frames - 1):
        d, _ = cKDTree(tracked[t]).query(scene.clouds[t])
        assert len(scene.clouds[t]) > 500 and np.percentile(d, 95) < 0.03, t
