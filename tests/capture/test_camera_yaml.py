"""Camera intrinsics in the OpenCV YAML layouts people actually have, written as the
tools that make them write them (not by forcekit's own writer): OpenCV's calibration
sample, ROS camera_calibration, the iai_kinect2 bridge and K / dist files. Each is
read by ``forcekit inspect`` and used by ``forcekit calibrate --intrinsics``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from capture.readers.opencv_yaml import read_intrinsics
from core.errors import CaptureError, SchemaError


def _list(values) -> str:
    return ", ".join(f"{v:.17g}" for v in values)


def _ocv(key: str, rows: int, cols: int, values) -> str:
    """A matrix as cv::FileStorage writes it."""
    return (f"{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n"
            f"   data: [ {_list(values)} ]\n")


def opencv_sample(K, dist, size) -> str:       # samples/cpp/calibration.cpp's output
    return (f"""%YAML:1.0
---
calibration_time: "Wed Dec 16 10:00:00 2026"
nr_of_frames: 25
image_width: {size[0]}
image_height: {size[1]}
board_width: 9
board_height: 6
square_size: 2.5000000000000001e-02
flags: 0
""" + _ocv("camera_matrix", 3, 3, K.ravel())
            + _ocv("distortion_coefficients", len(dist), 1, dist)
            + "avg_reprojection_error: 3.9e-01\n")


def ros_camera_info(K, dist, size) -> str:     # camera_calibration's ost.yaml
    return f"""image_width: {size[0]}
image_height: {size[1]}
camera_name: kinect_rgb
camera_matrix:
  rows: 3
  cols: 3
  data: [{_list(K.ravel())}]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: {len(dist)}
  data: [{_list(dist)}]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [{_list(K[0])}, 0, {_list(K[1])}, 0, 0, 0, 1, 0]
"""


def iai_kinect2(K, dist, size) -> str:         # kinect2_calibration's calib_color.yaml
    return ("%YAML:1.0\n" + _ocv("cameraMatrix", 3, 3, K.ravel())
            + _ocv("distortionCoefficients", 1, len(dist), dist)
            + _ocv("rotation", 3, 3, np.eye(3).ravel())
            + _ocv("projection", 4, 4, np.r_[K[0], 0, K[1], 0, 0, 0, 1, 0, 0, 0, 0, 1]))


def k_dist(K, dist, size) -> str:
    return "%YAML:1.0\n---\n" + _ocv("K", 3, 3, K.ravel()) + _ocv("dist", 1, len(dist), dist)


WRITERS = {"opencv": opencv_sample, "ros": ros_camera_info, "iai_kinect2": iai_kinect2,
           "k_dist": k_dist}
SIZED = {"opencv", "ros"}
K0 = np.array([[1059.9, 0.0, 954.9], [0.0, 1053.9, 523.7], [0.0, 0.0, 1.0]])
D0 = np.array([0.0563, -0.0742, 0.00143, -0.00170, 0.0241])


@pytest.mark.parametrize("layout", sorted(WRITERS))
def test_each_layout_is_read_and_inspected(layout, tmp_path, capsys):
    from forcekit.cli import main

    path = tmp_path / f"calib_{layout}.yaml"
    path.write_text(WRITERS[layout](K0, D0, (1920, 1080)))
    (name, cam), = read_intrinsics(path).items()
    assert name == path.stem and cam.layout == layout
    np.testing.assert_allclose(cam.K, K0)
    np.testing.assert_allclose(cam.dist.ravel(), D0)
    assert cam.size == ((1920, 1080) if layout in SIZED else None)
    assert main(["inspect", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)["cameras"][path.stem]
    assert out["layout"] == layout and out["K"][0][0] == pytest.approx(1059.9)


def test_a_file_of_no_known_layout_says_what_it_expected(tmp_path):
    path = tmp_path / "other.yml"
    path.write_text("%YAML:1.0\nfocal: 500\n")
    with pytest.raises(SchemaError, match="camera_matrix \\+ distortion_coefficients"):
        read_intrinsics(path)


def _truth(session):
    return {c["serial"]: c["color"] for c in
            json.loads((session / "ground_truth" / "truth.json").read_text())["cameras"]}


def test_calibrate_takes_intrinsics_from_a_folder_of_files(rig_session, tmp_path):
    """Each camera's file in another layout; the calibrated rig carries their values."""
    from capture.calibration.stage import CalibrateConfig, run_calibration

    folder = tmp_path / "intrinsics"
    folder.mkdir()
    truth = _truth(rig_session)
    layouts = {}
    for (serial, c), layout in zip(sorted(truth.items()), sorted(WRITERS) * 2, strict=False):
        K = np.array([[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1]])
        d = c["distortion"]
        dist = np.array([d["k"][0], d["k"][1], d["p"][0], d["p"][1], d["k"][2]])
        (folder / f"{serial}.yaml").write_text(WRITERS[layout](K, dist,
                                                               (c["width"], c["height"])))
        layouts[serial] = layout
    res = run_calibration(CalibrateConfig(session=rig_session, out=tmp_path / "cal",
                                          intrinsics=str(folder), plot=False))
    report = res["summary"]["cameras"]
    rig = {c["serial"]: c for c in json.loads(res["rig"].read_text())["cameras"]}
    for serial, layout in layouts.items():
        src = report[serial]["intrinsics"]
        assert src["source"] == "file" and src["layout"] == layout
        assert src["size_from"] == "file" if layout in SIZED else "rig" in src["size_from"]
        for k in ("fx", "fy", "cx", "cy"):
            assert rig[serial]["color"][k] == pytest.approx(truth[serial][k], rel=1e-9), k
    assert any(str(folder / f"{s}.yaml") in p for s in layouts
               for p in json.loads((tmp_path / "cal" / ".forcekit" / "calibrate" /
                                    "session.json").read_text())["inputs"])
    (folder / f"{sorted(layouts)[0]}.yaml").unlink()
    with pytest.raises(CaptureError, match="no .*\\.yml or .*\\.yaml") as err:
        run_calibration(CalibrateConfig(session=rig_session, out=tmp_path / "cal2",
                                        intrinsics=str(folder), plot=False))
    assert err.value.camera == sorted(layouts)[0]
