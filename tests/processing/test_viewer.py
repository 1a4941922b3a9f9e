"""The viewer's session view: a tracked simulated session, its scene against the
tracking's own files, and the page in Debian's chromium."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.conftest import ViewerPage, free_port, need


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


def test_a_session_in_the_browser(tracked_session, tmp_path):
    need("chromium")
    pytest.importorskip("viser")
    from processing.viewer.app import Viewer
    from processing.viewer.session import session_source

    names, load = session_source(tracked_session)
    port = free_port()
    viewer = Viewer(names, load, port=port)
    try:
        with ViewerPage(f"http://127.0.0.1:{port}") as v:
            page = v.page
            assert page.get_by_text("take: take_000").count() == 1
            assert page.get_by_text("tracking quality per frame").count() == 1
            assert page.get_by_text("object ICP RMSE (cm)").count() >= 1
            v.scrub(40)
            m = ViewerPage.masks(v.shot(tmp_path / "view_session.png"))
            assert m["cloud"].sum() > 2000       # the fused depth of the frame
            assert m["object"].sum() > 300       # the tracked box
            assert m["body"].sum() > 200         # the body fit (inside the cloud)
            assert m["camera"].sum() > 300       # the rig's frusta
            assert ViewerPage.touching(m["cloud"], m["object"]) > 100
    finally:
        viewer.close()
