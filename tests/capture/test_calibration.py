"""Rig calibration on a simulated session, against its ground truth (tolerances of
issue 6: focal < 0.5 %, RMS < 0.5 px, position < 5 mm, rotation < 0.2 deg, up < 0.5 deg)."""

import json
import shutil

import numpy as np
import pytest

from capture.calibration.board import Board
from capture.calibration.stage import CalibrateConfig, run_calibration
from capture.evaluate import evaluate_capture
from capture.readers.opencv_yaml import read_cameras
from core.errors import CaptureError, ConfigError
from tests.conftest import kill_when_writing


def test_calibration_meets_its_targets(calibrated_session):
    res = evaluate_capture(calibrated_session)
    assert res["focal_error_pct"] < 0.5
    assert res["reprojection_rms_px"] < 0.5
    assert res["camera_position_error_mm"] < 5.0
    assert res["camera_rotation_error_deg"] < 0.2
    assert res["up_axis_error_deg"] < 0.5
    # the shared session may have been synced by an earlier test (in any order): the
    # sync's figure is reported exactly when a sync ran
    synced = (calibrated_session / "synced" / "sync.json").is_file()
    assert (res["sync_offset_error_ms"] is None) == (not synced)
    report = json.loads((calibrated_session / "calibrated" / "calibration_report.json").read_text())
    for serial, cam in report["cameras"].items():
        assert cam["intrinsics"]["source"] == "charuco"
        assert cam["extrinsics_rms_px"] <= cam["extrinsics_rms_px_before_adjustment"] + 1e-9
        assert cam["views_used"] >= 3 and cam["view_rms_px"]
        assert all("reason" in r for r in cam["rejected"])
        assert cam["accelerometer_vs_floor_deg"] < 1.0, serial   # gravity agrees with floor
    assert (calibrated_session / "calibrated" / "rig.png").stat().st_size > 10_000


def test_calibrated_rig_and_opencv_files_agree(calibrated_session):
    import schemas

    out = calibrated_session / "calibrated"
    assert schemas.validate_path(out / "rig.json") == ("rig", [])
    rig = json.loads((out / "rig.json").read_text())
    assert rig["calibrated"] is True
    cams = read_cameras(out / "intri.yml", out / "extri.yml")
    for cam in rig["cameras"]:
        w = np.eye(4)
        w[:3, :3], w[:3, 3] = cam["world_from_camera"]["R"], cam["world_from_camera"]["t"]
        inv = np.linalg.inv(w)
        y = cams[cam["serial"]]
        np.testing.assert_allclose(y.R, inv[:3, :3], atol=1e-9)
        np.testing.assert_allclose(y.T, inv[:3, 3], atol=1e-9)
        assert y.K[0, 0] == pytest.approx(cam["color"]["fx"])
        assert cam["color"]["width"] == 640                      # the takes' resolution
        assert 1.9 < cam["world_from_camera"]["t"][1] < 2.1      # cameras about 2 m up


def test_factory_intrinsics_path(rig_session, tmp_path):
    run_calibration(CalibrateConfig(session=rig_session, out=tmp_path / "f", intrinsics="factory",
                                    plot=False))
    rig = json.loads((tmp_path / "f" / "rig.json").read_text())
    report = json.loads((tmp_path / "f" / "calibration_report.json").read_text())
    assert {c["intrinsics"]["source"] for c in report["cameras"].values()} == {"factory"}
    assert not (tmp_path / "f" / "rig.png").exists()
    truth = {c["serial"]: c for c in
             json.loads((rig_session / "ground_truth" / "truth.json").read_text())["cameras"]}
    for cam in rig["cameras"]:
        assert cam["color"]["fx"] == pytest.approx(truth[cam["serial"]]["color"]["fx"])


def test_a_camera_that_never_sees_the_board_is_named(rig_session, tmp_path):
    import cv2

    copy = tmp_path / "s"
    shutil.copytree(rig_session, copy, ignore=shutil.ignore_patterns("takes", "calibrated"))
    doc = json.loads((copy / "session.json").read_text())
    doc["takes"] = [{"take_id": "x", "path": "takes/x"}]
    (copy / "session.json").write_text(json.dumps(doc))
    serial = sorted(p.name for p in (copy / "calibration").iterdir())[1]
    for f in (copy / "calibration" / serial).glob("*.png"):
        cv2.imwrite(str(f), np.full((720, 1280), 128, np.uint8))
    with pytest.raises(CaptureError) as err:
        run_calibration(CalibrateConfig(session=copy, plot=False))
    e = err.value
    assert e.camera == serial and serial in str(e.file) and "none of its" in e.reason
    with pytest.raises(ConfigError, match="intrinsics"):
        run_calibration(CalibrateConfig(session=copy, intrinsics="magic"))


def test_calibrate_intrinsics_command_writes_opencv_yaml(rig_session, tmp_path, capsys):
    from forcekit.cli import main

    serial = sorted(p.name for p in (rig_session / "calibration_intrinsics").iterdir())[0]
    out = tmp_path / "intri.yml"
    assert main(["calibrate-intrinsics", "--images",
                 str(rig_session / "calibration_intrinsics" / serial), "--board",
                 "charuco:7x5:0.12:0.09:DICT_5X5_100", "--out", str(out), "--name", serial]) == 0
    cam = read_cameras(out)[serial]
    truth = {c["serial"]: c for c in
             json.loads((rig_session / "ground_truth" / "truth.json").read_text())["cameras"]}
    # the stills are full resolution: twice the takes' focal length
    assert cam.K[0, 0] == pytest.approx(2 * truth[serial]["color"]["fx"], rel=5e-3)
    assert "RMS" in capsys.readouterr().out
    assert main(["calibrate-intrinsics", "--images", str(tmp_path), "--board", "circles"]) == 2


def test_board_specs():
    b = Board.parse("charuco:7x5:0.12:0.09:DICT_5X5_100")
    assert (b.kind, b.squares, b.square_m, b.marker_m) == ("charuco", (7, 5), 0.12, 0.09)
    c = Board.parse("chessboard:9x6:0.025")
    assert (c.kind, c.squares) == ("chessboard", (9, 6))
    with pytest.raises(ConfigError, match="expected charuco"):
        Board.parse("charuco:7x5")
    with pytest.raises(ConfigError):
        Board.parse("charuco:7xfive:0.1:0.08:DICT_5X5_100")


def test_evaluate_capture_command(calibrated_session, tmp_path, capsys):
    from forcekit.cli import main

    assert main(["evaluate-capture", "--session", str(calibrated_session), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for key in ("focal_error_pct", "reprojection_rms_px", "camera_position_error_mm",
                "camera_rotation_error_deg", "up_axis_error_deg", "sync_offset_error_ms",
                "sync_drift_error_ppm"):
        assert key in doc
    assert main(["evaluate-capture", "--session", str(tmp_path)]) == 2
    assert "ground_truth" in capsys.readouterr().err


def test_chessboard_intrinsics_from_synthetic_photos(tmp_path):
    """Photos of a 9 x 6 (inner corners) chessboard rendered through a known pinhole
    camera at varied poses: calibrate-intrinsics recovers its focal length."""
    import cv2
    from scipy.spatial.transform import Rotation

    from capture.calibration.intrinsics import calibrate_folder

    sq, px_per_m = 0.03, 4000
    tex = np.kron((np.indices((7, 10)).sum(axis=0) % 2) * 255,
                  np.ones((int(sq * px_per_m),) * 2)).astype(np.uint8)
    tex = cv2.copyMakeBorder(tex, 60, 60, 60, 60, cv2.BORDER_CONSTANT, value=255)
    k = np.array([[800.0, 0, 639.5], [0, 800.0, 359.5], [0, 0, 1]])
    rng = np.random.default_rng(3)
    for i in range(12):
        r = Rotation.from_rotvec(rng.uniform(-0.5, 0.5, 3)).as_matrix()
        t = np.array([rng.uniform(-0.1, 0.05), rng.uniform(-0.08, 0.02), rng.uniform(0.5, 0.8)])
        # texture pixel (u, v) -> board metres (u - 60) / px_per_m - sq (first inner corner at 0)
        to_board = np.array([[1 / px_per_m, 0, -60 / px_per_m - sq],
                             [0, 1 / px_per_m, -60 / px_per_m - sq], [0, 0, 1]])
        hmat = k @ np.column_stack([r[:, 0], r[:, 1], t]) @ to_board
        img = cv2.warpPerspective(tex, hmat, (1280, 720), flags=cv2.INTER_AREA,
                                  borderValue=128)
        cv2.imwrite(str(tmp_path / f"{i:02d}.png"), img)
    res, rejected = calibrate_folder(tmp_path, Board.parse("chessboard:9x6:0.03"), "c",
                                     rational=False)
    assert len(res.view_rms_px) >= 8
    assert res.intrinsics.fx == pytest.approx(800.0, rel=0.01)
    assert res.intrinsics.cx == pytest.approx(639.5, abs=5)
    assert res.rms_px < 0.5


def test_one_bad_close_up_is_left_out_of_the_lens():
    """15 views of a 8 x 6-corner board projected through a known lens with 0.1 px
    corner noise; in one of them 6 corners are 2.5 px off (as in seed 11's steep close-up,
    0.75 px RMS against a median of 0.13). That view is left out and the principal
    point stays within 1.5 px; kept (the old 1 px floor) it pulls it 4-5 px away."""
    import cv2
    from scipy.spatial.transform import Rotation

    from capture.calibration.intrinsics import View, calibrate

    k = np.array([[605.0, 0, 639.5], [0, 605.0, 363.5], [0, 0, 1]])
    dist = np.array([0.1, -0.25, 0.0005, -0.0003, 0.1])
    grid = np.stack(np.meshgrid(np.arange(8), np.arange(6)), -1).reshape(-1, 2) * 0.05
    obj = np.column_stack([grid - grid.mean(axis=0), np.zeros(len(grid))])
    rng = np.random.default_rng(11)
    views = []
    for i in range(15):
        rot = Rotation.from_rotvec(rng.uniform(-0.6, 0.6, 3) * [1, 1, 0.3]).as_rotvec()
        t = np.array([rng.uniform(-0.35, 0.35), rng.uniform(-0.2, 0.2), rng.uniform(0.8, 1.4)])
        img = cv2.projectPoints(obj, rot, t, k, dist)[0].reshape(-1, 2)
        img += rng.normal(0, 0.1, img.shape)
        if i == 6:
            img[[0, 1, 2, 8, 16, 24]] += 2.5 * np.array([0.8, -0.6])
        views.append(View(f"{i:06d}.png", obj.astype(np.float32), img.astype(np.float32),
                          np.arange(len(obj))))
    res = calibrate(views, (1280, 720), rational=False)
    assert [r["view"] for r in res.rejected] == ["000006.png"]
    assert "000006.png" not in res.view_rms_px and max(res.view_rms_px.values()) < 0.2
    assert abs(res.intrinsics.cx - 639.5) < 1.5 and abs(res.intrinsics.cy - 363.5) < 1.5
    assert res.intrinsics.fx == pytest.approx(605.0, rel=0.002)


def test_calibrate_is_a_stage_that_skips_and_resumes(calibrated_session, tmp_path,
                                                     monkeypatch):
    import capture.calibration.stage as stage

    done = calibrated_session / "calibrated"
    again = run_calibration(CalibrateConfig(session=calibrated_session))
    assert again["run"].skipped == ["session"] and not again["run"].ran
    stamp = json.loads((done / ".forcekit" / "calibrate" / "session.json").read_text())
    inputs = list(stamp["inputs"])
    assert any("/calibration/" in p for p in inputs)              # the board captures
    assert any("/background/" in p and "/depth/" in p for p in inputs)
    assert stamp["code_version"] and set(stamp["outputs"]) == {
        str(done / n) for n in ("rig.json", "calibration_report.json", "intri.yml",
                                "extri.yml", "rig.png")}

    # killed after the rig and the YAML are written, before the report
    kill_when_writing(monkeypatch, stage, "calibration_report.json")
    cfg = CalibrateConfig(session=calibrated_session, out=tmp_path / "c")
    with pytest.raises(KeyboardInterrupt):
        run_calibration(cfg)
    assert (tmp_path / "c" / "rig.json").is_file()
    assert not (tmp_path / "c" / ".forcekit").exists()          # nothing stamped
    monkeypatch.undo()
    res = run_calibration(cfg)
    assert res["run"].ran == ["session"]
    for name in ("rig.json", "intri.yml", "extri.yml"):
        assert (tmp_path / "c" / name).read_bytes() == (done / name).read_bytes(), name
    rep = json.loads((tmp_path / "c" / "calibration_report.json").read_text())
    ref = json.loads((done / "calibration_report.json").read_text())
    assert {**rep, "seconds": 0} == {**ref, "seconds": 0}
    assert run_calibration(cfg)["run"].skipped == ["session"]


def test_bundle_adjustment_corrects_a_poorly_calibrated_lens(rig_session):
    """One camera's close-up intrinsics 0.5 % off in focal length and 1 px in centre
    (what a few poor close-ups leave): with its lens fixed, the bundle adjustment puts
    the error into the extrinsics; refining that lens under its (wide) prior brings
    focal length and camera positions back within tolerance."""
    from capture.calibration.extrinsics import calibrate_extrinsics
    from capture.calibration.intrinsics import detect_views, image_files
    from capture.camera_model import Intrinsics, pose_from_json

    doc = json.loads((rig_session / "session.json").read_text())
    board = Board.from_json(doc["calibration"]["board"])
    truth = {c["serial"]: c for c in
             json.loads((rig_session / "ground_truth" / "truth.json").read_text())["cameras"]}
    views, lenses, std = {}, {}, {}
    for serial in sorted(truth):
        vs, _, size = detect_views(image_files(rig_session / "calibration" / serial), board,
                                   serial)
        views[serial] = {v.name: v for v in vs}
        true = Intrinsics.from_json(truth[serial]["color"])
        lenses[serial] = true.scaled(size[0] / true.width)
        std[serial] = (0.5, 0.5, 0.35, 0.35)             # a good close-up calibration
    bad = sorted(truth)[1]
    t = lenses[bad]
    lenses[bad] = Intrinsics(t.width, t.height, t.fx * 1.005, t.fy * 1.005, t.cx + 1.0, t.cy,
                             t.k, t.p)
    std[bad] = (2.0, 2.0, 1.0, 1.0)                      # a poor one, and it says so

    def errors(res):
        ref = pose_from_json(truth[res.reference]["world_from_camera"])
        pos = max(1000 * np.linalg.norm(
            res.ref_from_cam[s][:3, 3] - (np.linalg.inv(ref) @ pose_from_json(
                truth[s]["world_from_camera"]))[:3, 3]) for s in truth)
        focal = 100 * abs(res.intrinsics[bad].fx / t.fx - 1)
        return pos, focal

    fixed = errors(calibrate_extrinsics(views, lenses))
    refined = errors(calibrate_extrinsics(views, lenses, refine_intrinsics=True,
                                          intrinsics_std=std))
    assert fixed[1] == pytest.approx(0.5, abs=1e-6)
    assert refined[1] < 0.25, refined
    assert refined[0] < 5.0 and refined[0] < fixed[0], (fixed, refined)
