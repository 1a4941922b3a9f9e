"""Readers read back what the simulator and the exporters wrote; bad files are refused
with the file, key or track and frame named."""

import json
import shutil

import numpy as np
import pytest

from capture.readers.azure_mkv import AzureKinectMkv
from capture.readers.bvh import read_bvh
from capture.readers.image_sequence import ImageSequence, take_streams
from capture.readers.mvnx import read_mvnx
from capture.readers.opencv_yaml import CameraYaml, read_cameras, write_cameras
from capture.sim import xsens
from core.errors import SchemaError


def _rig(root):
    return {c["serial"]: c for c in json.loads((root / "rig.json").read_text())["cameras"]}


def test_mkv_reads_back_the_simulated_recording(short_session):
    take = short_session / "takes" / "take_000"
    rig = _rig(short_session)
    seqs = {s.serial: s for s in take_streams(take)}
    for path in sorted((take / "kinect").glob("*.mkv")):
        mkv = AzureKinectMkv(path)
        cam, seq = rig[mkv.serial], seqs[mkv.serial]
        assert mkv.sync_mode in ("MASTER", "SUBORDINATE")
        assert (mkv.color_format, mkv.color_mode.name, mkv.depth_mode.name) == \
            ("MJPG", "720P", "NFOV_UNBINNED")
        for got, want in ((mkv.color_intrinsics(), cam["color"]),
                          (mkv.depth_intrinsics(), cam["depth"])):
            j = got.to_json()
            assert (j["width"], j["height"]) == (want["width"], want["height"])
            for key in ("fx", "fy", "cx", "cy"):
                assert j[key] == pytest.approx(want[key], abs=1e-9), key
            assert j["distortion"]["k"] == pytest.approx(want["distortion"]["k"])
            assert j["distortion"]["p"] == pytest.approx(want["distortion"]["p"])
        np.testing.assert_allclose(mkv.depth_to_color()[:3, :3], cam["depth_to_color"]["R"],
                                   atol=1e-12)
        np.testing.assert_allclose(mkv.depth_to_color()[:3, 3], cam["depth_to_color"]["t"])
        frames = list(mkv.captures())
        assert len(frames) == len(seq) == 9
        for f in frames:
            np.testing.assert_array_equal(f.depth, seq.depth(f.index))        # exact
            assert np.abs(f.color.astype(int) - seq.color(f.index)).mean() < 1.5
            assert f.ir.dtype == np.uint16 and f.ir.shape == f.depth.shape
            assert abs(f.device_time_us - seq.timestamps[f.index]) <= 500    # ms blocks
        imu = mkv.imu()
        t = imu["acc_timestamp_ns"].astype(np.int64)
        assert t[0] == seq.timestamps[0] * 1000 and np.all(np.diff(t) > 0)
        summary = mkv.summary()
        assert summary["streams"]["DEPTH"]["frames"] == 9
        assert summary["streams"]["COLOR"]["rate_hz"] == pytest.approx(30, abs=0.2)


def test_truncated_or_incomplete_mkv_is_refused(short_session, tmp_path):
    src = sorted((short_session / "takes" / "take_000" / "kinect").glob("*.mkv"))[0]
    cut = tmp_path / "cut.mkv"
    data = src.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(SchemaError, match="truncated") as err:
        AzureKinectMkv(cut)
    assert str(err.value.file) == str(cut)
    junk = tmp_path / "junk.mkv"
    junk.write_bytes(b"not a matroska file at all" * 10)
    with pytest.raises(SchemaError, match="Matroska"):
        AzureKinectMkv(junk)
    with pytest.raises(SchemaError, match="no such file"):
        AzureKinectMkv(tmp_path / "missing.mkv")


def test_image_sequence_errors_name_file_and_frame(short_session, tmp_path):
    take = tmp_path / "take"
    shutil.copytree(short_session / "takes" / "take_000", take)
    stream = json.loads((take / "take.json").read_text())["streams"][0]
    csv = take / stream["timestamps"]
    good = csv.read_text().splitlines()
    lines = list(good)
    lines[4] = lines[4].split(",")[0] + ",5"
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(SchemaError) as err:
        ImageSequence(take, stream)
    assert err.value.frame == 3 and err.value.key == "device_time_us"
    csv.write_text("\n".join(good[:-2]) + "\n")
    with pytest.raises(SchemaError, match="image files"):
        ImageSequence(take, stream)


def test_mvnx_round_trip_keeps_values_calibration_frames_and_drops(tmp_path):
    rng = np.random.default_rng(0)
    t = 12
    q = rng.normal(size=(t, 23, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    sq = rng.normal(size=(t, 17, 4))
    sq /= np.linalg.norm(sq, axis=-1, keepdims=True)
    data = {"orientation": q, "position": rng.normal(size=(t, 23, 3)),
            "velocity": rng.normal(size=(t, 23, 3)), "acceleration": rng.normal(size=(t, 23, 3)),
            "angularVelocity": rng.normal(size=(t, 23, 3)), "sensorOrientation": sq,
            "sensorFreeAcceleration": rng.normal(size=(t, 17, 3))}
    times = 3.25 + np.arange(t) / 60.0
    keep = np.ones(t, bool)
    keep[[4, 5]] = False
    path = xsens.write_mvnx(tmp_path / "a.mvnx", data, times, 1_700_000_000_000, keep)
    rec = read_mvnx(path)
    assert (rec.version, rec.frame_rate, rec.configuration) == ("4", 60.0, "FullBody")
    assert rec.segments[0] == "Pelvis" and len(rec.sensors) == 17 and len(rec.joints) == 22
    assert sorted(rec.calibration) == ["identity", "tpose", "tpose-isb"]
    assert rec.calibration["tpose"]["orientation"].shape == (23, 4)
    assert len(rec) == 10 and rec.index.tolist() == [0, 1, 2, 3, 6, 7, 8, 9, 10, 11]
    assert rec.summary()["dropped_frames"] == 2
    for key, want in data.items():
        np.testing.assert_allclose(rec.fields[key], want[keep], atol=5e-7, err_msg=key)
    np.testing.assert_array_equal(rec.epoch_ms, 1_700_000_000_000 + np.rint(times[keep] * 1000))


UPPER = """<?xml version="1.0" encoding="UTF-8"?>
<mvnx version="4" xmlns="http://www.xsens.com/mvn/mvnx">
<subject label="s" frameRate="240" segmentCount="3" configuration="UpperBody">
<segments><segment label="Pelvis" id="1"/><segment label="T8" id="2"/>
<segment label="Head" id="3"/></segments>
<sensors><sensor label="T8"/></sensors>
<joints><joint label="jL5S1"/><joint label="jT1C7"/></joints>
<frames segmentCount="3" sensorCount="1" jointCount="2">
<frame time="0" index="0" tc="00:00:00:00" ms="1000" type="normal">
<position>0 0 1 0 0 1.4 0 0 1.7</position>
<jointAngle>1 2 3 4 5 6</jointAngle>
<centerOfMass>0 0 1 0 0 0 0 0 0</centerOfMass>
</frame>
<frame time="4" index="1" tc="00:00:00:01" ms="1004" type="normal">
<position>0 0 1 0 0 1.4 0 0 1.7</position>
<jointAngle>1 2 3 4 5 6</jointAngle>
<centerOfMass>0 0 1 0 0 0 0 0 0</centerOfMass>
</frame>
</frames></subject></mvnx>
"""


def test_mvnx_any_configuration_and_subset_of_fields(tmp_path):
    path = tmp_path / "upper.mvnx"
    path.write_text(UPPER)
    rec = read_mvnx(path)
    assert rec.configuration == "UpperBody" and rec.segments == ["Pelvis", "T8", "Head"]
    assert sorted(rec.fields) == ["centerOfMass", "jointAngle", "position"]
    assert rec.fields["position"].shape == (2, 3, 3)
    assert rec.fields["jointAngle"].shape == (2, 2, 3)
    assert rec.fields["centerOfMass"].shape == (2, 3, 3)
    np.testing.assert_allclose(rec.time_s, [1.0, 1.004])


def test_mvnx_whose_counts_disagree_with_its_header_is_refused(tmp_path):
    path = tmp_path / "bad.mvnx"
    path.write_text(UPPER.replace("<jointAngle>1 2 3 4 5 6</jointAngle>\n<centerOfMass>0 0 1 0 0 "
                                  "0 0 0 0</centerOfMass>\n</frame>\n<frame time=\"4\"",
                                  "<jointAngle>1 2 3 4 5 6</jointAngle>\n<centerOfMass>0 0 1 0 0"
                                  " 0 0 0 0</centerOfMass>\n</frame>\n<frame time=\"4\"", 1)
                  .replace('ms="1004" type="normal">\n<position>0 0 1 0 0 1.4 0 0 1.7',
                           'ms="1004" type="normal">\n<position>0 0 1 0 0 1.4 0 0'))
    with pytest.raises(SchemaError) as err:
        read_mvnx(path)
    e = err.value
    assert (str(e.file), e.key, e.frame) == (str(path), "position", 1)
    assert "9 values" in e.expected and "8 values" in e.actual
    path.write_text(UPPER.replace('segmentCount="3" sensorCount', 'segmentCount="4" sensorCount'))
    with pytest.raises(SchemaError, match="segmentCount"):
        read_mvnx(path)
    path.write_text(UPPER[: len(UPPER) // 2])
    with pytest.raises(SchemaError, match="well-formed"):
        read_mvnx(path)


def test_bvh_export_reads_back_to_the_sequence_joints(processed, tmp_path):
    from processing.export_bvh import export_bvh

    path = export_bvh(processed, tmp_path / "s0.bvh")
    bvh = read_bvh(path)
    assert bvh.units == "cm" and bvh.units_inferred
    with np.load(processed) as z:
        joints, fps = z["joints"], float(z["fps"])
    assert bvh.frames == joints.shape[0] and bvh.fps == pytest.approx(fps, rel=1e-5)
    assert set(bvh.rotation_orders()) == {"ZXY"}
    from core.body.skeleton import BODY_JOINT_NAMES

    order = [bvh.names.index(n) for n in BODY_JOINT_NAMES]      # BVH lists depth first
    np.testing.assert_allclose(bvh.positions()[:, order], joints, atol=2e-4)
    assert read_bvh(path, units="m").units == "m"


def test_bvh_any_rotation_order_and_declared_units(tmp_path):
    from scipy.spatial.transform import Rotation

    text = """HIERARCHY
ROOT hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT spine
  {
    OFFSET 0 0.5 0
    CHANNELS 3 Xrotation Zrotation Yrotation
    End Site
    {
      OFFSET 0 0.3 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.008333
0.1 1.0 0.2 30 10 -5 20 40 0
0 1.0 0 0 0 0 0 0 90
"""
    path = tmp_path / "two.bvh"
    path.write_text(text)
    bvh = read_bvh(path)
    assert bvh.units == "m" and bvh.rotation_orders() == ["YXZ", "XZY"]
    p = bvh.positions()
    r0 = Rotation.from_euler("YXZ", [30, 10, -5], degrees=True).as_matrix()
    np.testing.assert_allclose(p[0, 1], [0.1, 1.0, 0.2] + r0 @ [0, 0.5, 0], atol=1e-12)
    np.testing.assert_allclose(p[1, 1], [0, 1.5, 0], atol=1e-12)
    assert bvh.fps == pytest.approx(120, rel=1e-3)
    bad = tmp_path / "bad.bvh"
    bad.write_text(text.replace("0 1.0 0 0 0 0 0 0 90\n", "0 1.0 0 0\n"))
    with pytest.raises(SchemaError, match="2 frames x 9 channels") as err:
        read_bvh(bad)
    assert err.value.frame == 1


def test_opencv_yaml_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    cams = {}
    for name in ("cam0", "cam1"):
        from scipy.spatial.transform import Rotation

        k = np.array([[600.0, 0, 320], [0, 601, 240], [0, 0, 1]])
        cams[name] = CameraYaml(k, rng.normal(scale=0.1, size=(1, 8)),
                                Rotation.random(random_state=rng).as_matrix(),
                                rng.normal(size=3))
    write_cameras(cams, tmp_path / "intri.yml", tmp_path / "extri.yml")
    back = read_cameras(tmp_path / "intri.yml", tmp_path / "extri.yml")
    assert list(back) == ["cam0", "cam1"]
    for n, c in cams.items():
        np.testing.assert_allclose(back[n].K, c.K)
        np.testing.assert_allclose(back[n].dist, c.dist)
        np.testing.assert_allclose(back[n].R, c.R, atol=1e-12)
        np.testing.assert_allclose(back[n].T, c.T)
    assert not list(tmp_path.glob(".*"))          # no temporary files left behind
    (tmp_path / "intri.yml").write_text("%YAML:1.0\n---\nnames: [\"a\"]\n")
    with pytest.raises(SchemaError, match="K_a"):
        read_cameras(tmp_path / "intri.yml")


def test_inspect_json_for_every_format(short_session, tmp_path, capsys):
    from forcekit.cli import main

    take = short_session / "takes" / "take_000"
    mkv = sorted((take / "kinect").glob("*.mkv"))[0]
    assert main(["inspect", str(mkv), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "azure_kinect_mkv" and doc["serial"] == mkv.stem
    assert doc["color_mode"] == "MJPG_720P" and doc["streams"]["DEPTH"]["frames"] == 9
    assert "fx" in doc["color_intrinsics"]
    assert main(["inspect", str(take / "xsens" / "take.mvnx"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert (doc["segments"], doc["sensors"], doc["normal_frames"]) == (23, 17, 18)
    assert main(["inspect", str(take)]) == 0
    text = capsys.readouterr().out
    assert "format: take" in text and "azure_kinect_mkv" in text and "mvnx" in text
    odd = tmp_path / "x.txt"
    odd.write_text("hello")
    assert main(["inspect", str(odd)]) == 2
    assert "not a format forcekit reads" in capsys.readouterr().err


def test_mkv_raw_colour_mode_reads_back_exactly(tmp_path):
    from capture.sim.cameras import lab_rig
    from capture.sim.mkv import KinectMkvWriter, imu_samples

    cam = lab_rig(1, scale=0.1, seed=4)[0]
    rng = np.random.default_rng(0)
    rgb = [rng.integers(0, 256, (cam.color.height, cam.color.width, 3), dtype=np.uint8)
           for _ in range(3)]
    depth = [rng.integers(0, 6000, (cam.depth.height, cam.depth.width), dtype=np.uint16)
             for _ in range(3)]
    path = tmp_path / "raw.mkv"
    with KinectMkvWriter(path, cam, 2_000_000, "STANDALONE", color_format="BGRA") as w:
        imu = imu_samples(cam, 2_000_000, 2_100_000, rng)
        for k in range(3):
            w.add(2_000_000 + k * 33_333, rgb[k], depth[k], depth[k], imu[k * 50:(k + 1) * 50])
    mkv = AzureKinectMkv(path)
    assert (mkv.color_format, mkv.sync_mode) == ("BGRA", "STANDALONE")
    frames = list(mkv.captures())
    assert len(frames) == 3
    for k, f in enumerate(frames):
        np.testing.assert_array_equal(f.color, rgb[k])             # raw: lossless
        np.testing.assert_array_equal(f.depth, depth[k])
    assert mkv.imu().size == 150
    np.testing.assert_array_equal(mkv.imu(), imu[:150])


def test_mkv_imu_track_has_the_recorders_layout(tmp_path):
    """As in a file from Microsoft's recorder: the IMU track's codec id is S_K4A/IMU,
    FFmpeg has no decoder for it (no codec context), and the reader still takes every
    sample from its raw blocks (issue: inspect crashed on real recordings)."""
    import av

    from capture.sim.cameras import lab_rig
    from capture.sim.mkv import KinectMkvWriter, imu_samples

    cam = lab_rig(1, scale=0.1, seed=4)[0]
    rng = np.random.default_rng(1)
    path = tmp_path / "real_layout.mkv"
    depth = np.zeros((cam.depth.height, cam.depth.width), np.uint16)
    imu = imu_samples(cam, 1_000_000, 1_100_000, rng)
    with KinectMkvWriter(path, cam, 1_000_000, "MASTER", color_format="BGRA") as w:
        for k in range(2):
            w.add(1_000_000 + k * 33_333, np.zeros((cam.color.height, cam.color.width, 3),
                                                    np.uint8), depth, depth,
                  imu[k * 80:(k + 1) * 80])
    data = path.read_bytes()
    assert b"\x86\x89S_K4A/IMU" in data and b"S_TEXT/UTF8" not in data
    with av.open(str(path)) as c:
        (s,) = [s for s in c.streams if s.metadata.get("title") == "IMU"]
        assert s.type == "subtitle" and s.codec_context is None
    mkv = AzureKinectMkv(path)
    np.testing.assert_array_equal(mkv.imu(), imu[:160])
    summary = mkv.summary()
    assert summary["streams"]["IMU"]["samples"] == 160
    assert mkv.tags["K4A_IMU_MODE"] == "ON" and mkv.sync_mode == "MASTER"
