"""Tracking: frames per second of each stage (track-objects, fit-bodies, fuse-imu,
label) and end to end on one simulated take (4 cameras, 5 s at --scale 0.5, 150
frames), each stage as its own ``forcekit`` process as a dataset builder runs it, and
the peak memory of the largest; with the accuracy the run reached."""

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _stage(*args) -> float:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "forcekit", *args], check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - t


def run():
    os.environ.setdefault("FORCEKIT_CACHE", tempfile.mkdtemp())
    from capture.calibration.stage import CalibrateConfig, run_calibration
    from capture.evaluate import evaluate_capture
    from capture.sim.session import SimConfig, simulate
    from capture.sync import SyncConfig, run_sync

    tmp = Path(tempfile.mkdtemp())
    session = simulate(SimConfig(out=tmp / "s", takes=1, seconds=5.0, scale=0.5, cameras=4,
                                 calibration_poses=20, seed=0))
    run_calibration(CalibrateConfig(session=session, plot=False))
    run_sync(SyncConfig(session=session))
    frames = 150
    secs = {name: _stage(name, "--session", str(session))
            for name in ("track-objects", "fit-bodies", "fuse-imu", "label")}
    peak_mib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    ev = evaluate_capture(session)
    total = sum(secs.values())
    figures = [{"figure": f"{name} (one process, 150 frames incl. start-up)",
                "value": round(frames / s, 2), "unit": "frames/s"} for name, s in secs.items()]
    return figures + [
        {"figure": "tracking end to end (track-objects + fit-bodies + fuse-imu + label)",
         "value": round(frames / total, 2), "unit": "frames/s", "target": ">= 5 frames/s"},
        {"figure": "tracking: peak resident memory of a stage process", "value":
         round(peak_mib, 1), "unit": "MiB"},
        {"figure": "that run: body MPJPE after fusion", "value": ev["body_mpjpe_cm"],
         "unit": "cm", "target": "< 3 cm"},
        {"figure": "that run: body MPJPE of the fits alone", "value":
         ev["body_mpjpe_fit_only_cm"], "unit": "cm"},
        {"figure": "that run: contact F1", "value": ev["contact_f1"], "unit": "",
         "target": "> 0.9"},
        {"figure": "that run: human-force error on moving contact frames",
         "value": ev["force_error_pct"], "unit": "%", "target": "< 15 %"},
    ]
