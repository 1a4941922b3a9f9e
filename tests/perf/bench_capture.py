"""Capture: calibration time for 4 cameras x 20 shared views (plus 15 close-ups each),
segmentation and object tracking frames per second, and the readers' frames per
second (Azure Kinect MKV, Xsens MVNX)."""

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from core.config import RunOptions


def run():
    os.environ.setdefault("FORCEKIT_CACHE", tempfile.mkdtemp())
    from capture.calibration.stage import CalibrateConfig, run_calibration
    from capture.evaluate import evaluate_capture
    from capture.readers.azure_mkv import AzureKinectMkv
    from capture.readers.mvnx import read_mvnx
    from capture.sim import xsens
    from capture.sim.session import SimConfig, simulate

    tmp = Path(tempfile.mkdtemp())
    session = simulate(SimConfig(out=tmp / "s", takes=1, seconds=5.0, scale=0.5, cameras=4,
                                 calibration_poses=20, seed=0))
    t = time.perf_counter()
    run_calibration(CalibrateConfig(session=session, plot=False))
    calib_s = time.perf_counter() - t
    from processing.tracking.pipeline import run_track_objects
    from processing.tracking.segment import fused_clouds, load_rig
    from processing.tracking.stage import TrackObjectsConfig

    t = time.perf_counter()
    n = sum(1 for _ in fused_clouds(session / "takes" / "take_000", load_rig(session),
                                    session / "background"))
    seg_fps = n / (time.perf_counter() - t)
    track = run_track_objects(TrackObjectsConfig(session=session, run=RunOptions(progress=False))
                              )["summary"]["take_000"]
    errors = evaluate_capture(session)
    mkv = sorted((session / "takes" / "take_000" / "kinect").glob("*.mkv"))[0]
    t = time.perf_counter()
    frames = sum(1 for _ in AzureKinectMkv(mkv).captures())
    mkv_fps = frames / (time.perf_counter() - t)
    # a 10-minute MVNX (36,000 frames at 60 Hz, 7 fields)
    n = 36_000
    rng = np.random.default_rng(0)
    data = {k: rng.normal(size=(n, 23, w)) for k, w in (("orientation", 4), ("position", 3),
                                                         ("velocity", 3), ("acceleration", 3),
                                                         ("angularVelocity", 3))}
    data["sensorOrientation"] = rng.normal(size=(n, 17, 4))
    data["sensorFreeAcceleration"] = rng.normal(size=(n, 17, 3))
    path = xsens.write_mvnx(tmp / "long.mvnx", data, np.arange(n) / 60.0, 0)
    t = time.perf_counter()
    rec = read_mvnx(path)
    mvnx_fps = len(rec) / (time.perf_counter() - t)
    return [
        {"figure": "calibrate 4 cameras x 20 shared views + 15 close-ups each (detection, "
                   "intrinsics, pose graph, bundle adjustment, floor)",
         "value": round(calib_s, 2), "unit": "s"},
        {"figure": "that calibration: worst focal error", "value": errors["focal_error_pct"],
         "unit": "%", "target": "< 0.5 %"},
        {"figure": "that calibration: worst camera position error",
         "value": errors["camera_position_error_mm"], "unit": "mm", "target": "< 5 mm"},
        {"figure": "that calibration: worst camera rotation error",
         "value": errors["camera_rotation_error_deg"], "unit": "deg", "target": "< 0.2 deg"},
        {"figure": "segmentation: fused foreground cloud of 4 cameras at --scale 0.5",
         "value": round(seg_fps, 2), "unit": "frames/s"},
        {"figure": "track-objects (segmentation + ICP against the template)",
         "value": track["fps"],
         "unit": "frames/s"},
        {"figure": "that tracking: mean object translation error",
         "value": errors["object_translation_error_cm"], "unit": "cm", "target": "< 1.5 cm"},
        {"figure": "read an Azure Kinect MKV (colour MJPEG 640x360 + depth + IR 320x288, "
                   "decoded and matched)", "value": round(mkv_fps, 1), "unit": "frames/s"},
        {"figure": f"read a 10-minute MVNX ({path.stat().st_size / 2**20:.0f} MiB, 7 fields)",
         "value": round(mvnx_fps), "unit": "frames/s"},
    ]
