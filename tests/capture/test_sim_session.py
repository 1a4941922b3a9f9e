"""A simulated raw session: schema-valid, seeded, byte-identical for the same seed."""

import hashlib

import numpy as np
import pytest

import schemas
from capture.sim.session import SimConfig, simulate


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    from forcekit.commands.import_force import import_force
    from processing.import_force import ImportForceConfig
    from tests.processing.release_builder import synthetic_sequence, write_release

    root = tmp_path_factory.mktemp("simsrc")
    release = write_release(root / "release", {"s0": synthetic_sequence(frames=120)},
                            [("s0", 1, "B", "F", 1, 5)])
    out = root / "data"
    import_force(ImportForceConfig(release=release, out=out, model="standin", progress=False))
    return out / "sequences" / "s0.npz"


def _digest(root):
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(root).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _cfg(out, src, seed=0):
    return SimConfig(out=out, motion=[src], seconds=0.3, scale=0.25, cameras=2,
                     calibration_poses=3, background_frames=1, seed=seed)


def test_simulated_session_validates_and_is_seeded(processed, tmp_path):
    a = simulate(_cfg(tmp_path / "a", processed))
    assert schemas.validate_path(a) == ("session", [])
    assert len(list((a / "calibration").rglob("*.png"))) == 2 * 3
    take = a / "takes" / "take_000" / "kinect"
    serial = sorted(p.name for p in take.iterdir())[0]
    import cv2

    depth = cv2.imread(str(take / serial / "depth" / "000004.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and (depth > 0).mean() > 0.05
    assert 500 < np.median(depth[depth > 0]) < 5460  # millimetres within the NFOV range
    b = simulate(_cfg(tmp_path / "b", processed))
    assert _digest(a) == _digest(b)
    c = simulate(_cfg(tmp_path / "c", processed, seed=1))
    assert _digest(a) != _digest(c)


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
    assert times[0] == 0  # ms since the recording started
    expected_first = clock["offset_s"] + (1 + 1e-6 * clock["drift_ppm"]) * 1.0  # take at 1 s
    first_ms = int(normal[0].get("ms")) - clock["epoch_ms"]
    assert abs(first_ms / 1000 - expected_first) < 1e-3
    q = np.array(normal[0].find("m:orientation", ns).text.split(), float).reshape(-1, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)
