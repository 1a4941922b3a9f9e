"""A simulated raw session: schema-valid, seeded, byte-identical for the same seed;
its MKV holds the image sequence's frames; its ground truth is a processed dataset."""

import hashlib
import json

import numpy as np
import pytest

import schemas
from capture.sim.session import SimConfig, simulate


def _digest(root):
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(root).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _cfg(out, src, seed=0, **kw):
    return SimConfig(out=out, motion=f"force:{src}", takes=1, seconds=0.3, scale=0.25,
                     cameras=2, calibration_poses=3, background_frames=1, seed=seed, **kw)


def test_simulated_session_validates_and_is_seeded(processed, tmp_path):
    a = simulate(_cfg(tmp_path / "a", processed, workers=2))
    assert schemas.validate_path(a) == ("session", [])
    assert len(list((a / "calibration").rglob("*.png"))) == 2 * 3
    take = a / "takes" / "take_000" / "kinect"
    serial = sorted(p.name for p in take.iterdir())[0]
    import cv2

    depth = cv2.imread(str(take / serial / "depth" / "000004.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and (depth > 0).mean() > 0.05
    assert 500 < np.median(depth[depth > 0]) < 5460  # millimetres within the NFOV range
    b = simulate(_cfg(tmp_path / "b", processed, workers=1))
    assert _digest(a) == _digest(b)  # rendered by two worker processes or by this one
    c = simulate(_cfg(tmp_path / "c", processed, seed=1))
    assert _digest(a) != _digest(c)


def test_render_workers_must_be_counted(processed, tmp_path):
    from core.errors import ConfigError

    with pytest.raises(ConfigError, match="--workers"):
        simulate(_cfg(tmp_path / "bad", processed, workers=-1))


def test_mvnx_parses_and_its_counts_match_its_header(processed, tmp_path):
    import json
    import xml.etree.ElementTree as ET

    root = simulate(_cfg(tmp_path / "s", processed))
    path = root / "takes" / "take_000" / "xsens" / "take.mvnx"
    ns = {"m": "http://www.xsens.com/mvn/mvnx"}
    doc = ET.parse(path).getroot()
    assert doc.tag.endswith("mvnx") and doc.get("version") == "4"
    subject = doc.find("m:subject", ns)
    n_seg = int(subject.get("segmentCount"))
    assert n_seg == 23 == len(subject.findall("m:segments/m:segment", ns))
    frames = subject.find("m:frames", ns)
    n_sens, n_joint = int(frames.get("sensorCount")), int(frames.get("jointCount"))
    assert n_sens == 17 == len(subject.findall("m:sensors/m:sensor", ns))
    assert n_joint == len(subject.findall("m:joints/m:joint", ns)) == 22
    all_frames = frames.findall("m:frame", ns)
    calib = [f.get("type") for f in all_frames if f.get("type") != "normal"]
    assert calib == ["identity", "tpose", "tpose-isb"]
    normal = [f for f in all_frames if f.get("type") == "normal"]
    assert len(normal) == round(0.3 * 60)
    widths = {"orientation": 4 * n_seg, "position": 3 * n_seg, "velocity": 3 * n_seg,
              "sensorOrientation": 4 * n_sens, "sensorFreeAcceleration": 3 * n_sens}
    for f in normal:
        for key, width in widths.items():
            assert len(f.find(f"m:{key}", ns).text.split()) == width, key
    times = np.array([int(f.get("time")) for f in normal])
    assert np.all(np.diff(times) > 0) and np.all(np.abs(np.diff(times) - 1000 / 60) <= 1)
    truth = json.loads((root / "ground_truth" / "truth.json").read_text())
    clock = truth["suit_clock"]
    assert abs(clock["offset_s"]) <= 5 and abs(clock["drift_ppm"]) <= 50
    sensors = truth["sensors"]                   # every noise model's settings, recorded
    assert sensors["depth_noise"]["flying_pixels"] == 0.0
    assert sensors["depth_noise"]["sigma2_mm_per_m2"] > 0
    assert sensors["suit_noise"]["heading_drift_deg_per_min"] == 1.0
    assert times[0] == 0  # ms since the recording started
    delay = truth["takes"][0]["suit"]["start_delay_s"]          # the suit starts apart
    assert abs(delay) <= 1.5
    expected_first = clock["offset_s"] + (1 + 1e-6 * clock["drift_ppm"]) * (1.0 + delay)
    first_ms = int(normal[0].get("ms")) - clock["epoch_ms"]
    assert abs(first_ms / 1000 - expected_first) < 1e-3
    q = np.array(normal[0].find("m:orientation", ns).text.split(), float).reshape(-1, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)


def _camera_streams(root, take="take_000"):
    doc = json.loads((root / "takes" / take / "take.json").read_text())
    return [s for s in doc["streams"] if s["kind"] in ("rgbd", "mkv")]


def test_mkv_holds_the_image_sequence(processed, tmp_path):
    import av
    import cv2

    from capture.sim import mkv

    root = simulate(_cfg(tmp_path / "s", processed))
    take = root / "takes" / "take_000"
    rig = {c["serial"]: c for c in
           json.loads((root / "ground_truth" / "truth.json").read_text())["cameras"]}
    files = sorted((take / "kinect").glob("*.mkv"))
    assert len(files) == 2
    modes = set()
    for path in files:
        serial = path.stem
        base = take / "kinect" / serial
        stamps = np.loadtxt(base / "timestamps.csv", delimiter=",", skiprows=1, dtype=np.int64)
        with av.open(str(path)) as c:
            tags = dict(c.metadata)
            modes.add(tags["K4A_WIRED_SYNC_MODE"])
            assert tags["K4A_DEVICE_SERIAL_NUMBER"] == serial
            start_ns = int(tags["K4A_START_OFFSET_NS"])
            assert start_ns == stamps[0, 1] * 1000
            by_title = {s.metadata.get("title"): s for s in c.streams if s.type != "attachment"}
            assert set(by_title) == {"COLOR", "DEPTH", "IR", "IMU"}
            assert by_title["COLOR"].metadata["K4A_COLOR_MODE"] == "MJPG_720P"
            assert by_title["DEPTH"].metadata["K4A_DEPTH_MODE"] == "NFOV_UNBINNED"
            assert by_title["DEPTH"].codec_context.codec_tag == "b16g"
            att = [s for s in c.streams if s.type == "attachment"]
            assert [a.name for a in att] == ["calibration.json"]
            calib = json.loads(bytes(att[0].data))["CalibrationInformation"]
            depth = [f.to_ndarray() for f in c.decode(by_title["DEPTH"])]
        with av.open(str(path)) as c:
            colour = [(f.pts, f.to_ndarray(format="rgb24")) for f in c.decode(video=0)]
        with av.open(str(path)) as c:
            imu_stream = [s for s in c.streams if s.metadata.get("title") == "IMU"][0]
            blocks = [bytes(p) for p in c.demux(imu_stream) if p.size]
        assert len(depth) == len(colour) == len(stamps) == 9
        for k, (pts, rgb) in enumerate(colour):
            png = cv2.imread(str(base / "depth" / f"{k:06d}.png"), cv2.IMREAD_UNCHANGED)
            np.testing.assert_array_equal(depth[k], png)              # depth exactly
            jpg = cv2.imread(str(base / "color" / f"{k:06d}.jpg"))[..., ::-1]
            assert np.abs(rgb.astype(int) - jpg).mean() < 1.5       # same JPEG, two decoders
            # block times: device time relative to the start offset, in milliseconds
            assert abs(pts * 1000 - (stamps[k, 1] - stamps[0, 1])) <= 500
        samples = np.frombuffer(b"".join(blocks), dtype=mkv.IMU_SAMPLE)
        assert samples.size == pytest.approx(0.3 * mkv.IMU_RATE_HZ, abs=2)
        assert np.all(np.diff(samples["acc_timestamp_ns"].astype(np.int64)) > 0)
        acc = samples["acc"].mean(axis=0)
        assert np.linalg.norm(acc) == pytest.approx(9.81, abs=0.1)
        # the accelerometer sees gravity where the rig's pose says "up" is
        imu = [s for s in calib["InertialSensors"]
               if s["SensorType"].endswith("Accelerometer")][0]
        acc_from_depth = np.array(imu["Rt"]["Rotation"]).reshape(3, 3)
        cam = rig[serial]
        d2c = np.eye(4)
        d2c[:3, :3], d2c[:3, 3] = cam["depth_to_color"]["R"], cam["depth_to_color"]["t"]
        w2c = np.eye(4)
        w2c[:3, :3] = cam["world_from_camera"]["R"]
        world_from_depth = (w2c @ d2c)[:3, :3]
        up = world_from_depth @ acc_from_depth.T @ (acc / np.linalg.norm(acc))
        assert up[1] > 0.999
        # calibration.json gives back the recorded lens, cropped and scaled to the frames
        for loc, key, mode in (("D0", "depth", mkv.DEPTH_MODE), ("PV0", "color", mkv.COLOR_MODE)):
            cal = [x for x in calib["Cameras"] if x["Location"].endswith(loc)][0]
            assert (cal["SensorWidth"], cal["SensorHeight"]) == mode.native
            p = cal["Intrinsics"]["ModelParameters"]
            want = cam[key]
            k = want["width"] / mode.size[0]
            cx = ((p[0] * mode.native[0] - mode.crop[0]) * mode.scale) * k - 0.5
            fy = p[3] * mode.native[1] * mode.scale * k
            assert cx == pytest.approx(want["cx"], abs=1e-9)
            assert fy == pytest.approx(want["fy"], rel=1e-12)
            assert p[12:14] == [want["distortion"]["p"][1], want["distortion"]["p"][0]]
    assert modes == {"MASTER", "SUBORDINATE"}


def test_procedural_session_ground_truth_is_a_processed_dataset(tmp_path):
    from capture.sim.procedural import Scenario

    cfg = SimConfig(out=tmp_path / "p", takes=2, seconds=5.0, scale=0.2, cameras=1,
                    calibration_poses=2, background_frames=1, mkv=False, suit_drop_rate=0.05,
                    scenarios=[Scenario("carry", "left", 3.0),
                               Scenario("pull", "both", 70.0, 6.0)])
    root = simulate(cfg)
    assert schemas.validate_path(root) == ("session", [])
    cfg.out = tmp_path / "again"
    assert _digest(simulate(cfg)) == _digest(root)     # procedural takes are seeded too
    truth = json.loads((root / "ground_truth" / "truth.json").read_text())
    assert [t["outcome"] for t in truth["takes"]] == ["success", "failed"]
    assert truth["takes"][1]["suit"]["dropped_frames"] > 0
    table = json.loads((root / "objects" / "objects.json").read_text())
    assert [o["name"] for o in table["objects"]] == ["sim_bag_000", "sim_crate_001"]
    for t in truth["takes"]:
        seq = root / t["ground_truth"]
        assert schemas.validate_path(seq) == ("processed", [])
        with np.load(seq) as z:
            assert z["joints"].shape == (150, 22, 3) and float(z["fps"]) == 30.0
            assert str(z["obj_id"]) == t["object_id"]
            stamps = np.loadtxt(root / "takes" / t["take_id"] / "kinect" /
                                truth["cameras"][0]["serial"] / "timestamps.csv",
                                delimiter=",", skiprows=1, dtype=np.int64)[:, 1]
            np.testing.assert_array_equal(z["extra/device_time_us"], stamps)
            assert (root / "ground_truth" / "objects" / f"{z['obj_id']}.ply").is_file()
            if t["outcome"] == "failed":
                assert np.ptp(z["obj_trans"], axis=0).max() < 1e-6
                assert z["contacts"].any() and str(z["outcome"]) == "failed"
            else:
                assert z["contacts"][:, 0].any() and not z["contacts"][:, 1].any()
    doc = json.loads((root / "takes" / "take_000" / "take.json").read_text())
    assert doc["object_id"] == "sim_bag_000"
    doc["object_id"] = "nothing"
    (root / "takes" / "take_000" / "take.json").write_text(json.dumps(doc))
    errors = schemas.validate_path(root)[1]
    assert any(e.key == "object_id" for e in errors)


def test_replay_from_contact_starts_a_second_before_the_grasp(processed):
    """--replay-from contact: the window begins 1 s before the first hand contact (the
    object still at rest), and the take records where it began and what it shows."""
    from capture.sim.motion import replay
    from core.errors import SchemaError

    path = processed
    with np.load(path) as z:
        contacts, fps, joints = z["contacts"], float(z["fps"]), z["joints"]
        hand_mode = str(z["hand_mode"])
    first = int(np.argmax(contacts.any(axis=1)))
    assert first > fps  # the synthetic sequence has a walk before the grasp
    m = replay(path, 1.5, "contact")
    assert m.extra["source_start_frame"] == first - int(fps)
    shift = np.asarray(m.extra["world_shift_m"])
    np.testing.assert_allclose(m.arrays["joints"][0], joints[first - int(fps)] + shift,
                               atol=1e-5)
    assert m.extra["hands"] == ("both" if hand_mode == "both" else "one")
    assert m.extra["action"] in ("carry", "push", "pull")
    assert replay(path, 1.5).extra["source_start_frame"] == 0
    with pytest.raises(SchemaError, match="replay start"):
        replay(path, 1.5, "middle")


def test_a_15_fps_session_says_so_everywhere(processed, tmp_path):
    """--fps 15 (an Azure Kinect mode): half the frames, 66.7 ms apart, and the rate in
    take.json, the rig, the MKV, the ground truth, and the tracker's reading of the take;
    the suit keeps its 60 Hz for as long as the cameras record."""
    import av

    from capture.readers.mvnx import read_mvnx
    from core.errors import ConfigError
    from processing.tracking.takes import session_takes

    cfg = SimConfig(out=tmp_path / "s", motion=f"force:{processed}", takes=1, seconds=0.6,
                    scale=0.25, cameras=2, calibration_poses=3, background_frames=1, fps=15.0)
    root = simulate(cfg)
    assert schemas.validate_path(root) == ("session", [])
    take = root / "takes" / "take_000"
    doc = json.loads((take / "take.json").read_text())
    assert {s["fps"] for s in doc["streams"] if s["kind"] in ("rgbd", "mkv")} == {15.0}
    assert json.loads((root / "rig.json").read_text())["sync"]["frame_rate"] == 15.0
    serial = next(s["serial"] for s in doc["streams"] if s["kind"] == "rgbd")
    stamps = np.loadtxt(take / "kinect" / serial / "timestamps.csv", delimiter=",",
                        skiprows=1, dtype=np.int64)[:, 1]
    assert len(stamps) == 9 and set(np.diff(stamps).tolist()) <= {66666, 66667}
    with av.open(str(take / "kinect" / f"{serial}.mkv")) as c:
        depth = next(s for s in c.streams if s.metadata.get("title") == "DEPTH")
        assert float(depth.average_rate or depth.base_rate) == 15.0
    with np.load(root / "ground_truth" / "sequences" / "take_000.npz") as gt:
        assert float(gt["fps"]) == 15.0 and len(gt["joints"]) == 9
    assert abs(len(read_mvnx(take / "xsens" / "take.mvnx").time_ms) - 0.6 * 60) <= 1
    assert [t.fps() for t in session_takes(root)] == [15.0]
    with pytest.raises(ConfigError, match="5, 15, 30"):
        simulate(SimConfig(out=tmp_path / "bad", motion=f"force:{processed}", fps=25.0))


def test_a_failing_render_worker_stops_the_take_and_leaves_no_mkv(processed, tmp_path):
    """A camera frame that cannot be written in a worker process stops the session with
    that error; the takes' MKVs, written through temp files, are not left behind."""
    from capture.sim.cameras import lab_rig

    out = tmp_path / "s"
    serial = lab_rig(2, scale=0.25, seed=0)[1].serial
    blocked = out / "takes" / "take_000" / "kinect" / serial / "depth"
    blocked.parent.mkdir(parents=True)
    blocked.write_text("not a folder")  # the worker's PNG write fails here
    with pytest.raises(OSError):
        simulate(_cfg(out, processed, workers=2))
    kinect = out / "takes" / "take_000" / "kinect"
    assert not list(kinect.glob("*.mkv")) and not list(kinect.rglob(".tmp-*"))
    assert not (out / "session.json").exists()
