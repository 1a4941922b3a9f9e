"""Tracking: frames per second of each stage (track-objects, fit-bodies, fuse-imu,
label, from the runner's stamps) and end to end (``forcekit track`` as one process,
start-up included, as ``make track`` runs it) on one simulated take (4 cameras, 5 s
at --scale 0.5, 150 camera frames), the peak memory of that process, and the
accuracy the run reached."""

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

STAGES = ("track-objects", "fit-bodies", "fuse-imu", "label")


def run():
    os.environ.setdefault("FORCEKIT_CACHE", tempfile.mkdtemp())
    from capture.calibration.stage import CalibrateConfig, run_calibration
    from capture.evaluate import evaluate_capture
    from capture.sim.session import SimConfig, simulate
    from capture.sync import SyncConfig, run_sync
    from core.body.loaders import load_body_model

    load_body_model("standin")  # built once into the cache, not timed
    tmp = Path(tempfile.mkdtemp())
    session = simulate(SimConfig(out=tmp / "s", takes=1, seconds=5.0, scale=0.5, cameras=4,
                                 calibration_poses=20, seed=0))
    run_calibration(CalibrateConfig(session=session, plot=False))
    run_sync(SyncConfig(session=session))
    frames = 150
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "forcekit", "track", "--session", str(session),
                    "--no-progress"], check=True, stdout=subprocess.DEVNULL)
    total = time.perf_counter() - t
    peak_mib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    stamps = {"track-objects": session / "tracked" / "take_000",
              "fit-bodies": session / "tracked" / "take_000",
              "fuse-imu": session / "tracked" / "take_000",
              "label": session / "processed" / "sequences"}
    ev = evaluate_capture(session)
    with np.load(session / "tracked" / "take_000" / "body_fit.npz") as z:
        suit_frames = len(z["frames"])  # the body stages run where the suit recorded
    figures = []
    for name in STAGES:
        stamp = json.loads((stamps[name] / ".forcekit" / name / "take_000.json").read_text())
        n = frames if name == "track-objects" else suit_frames
        figures.append({"figure": f"{name} ({n} frames)",
                        "value": round(n / stamp["seconds"], 2), "unit": "frames/s"})
    return figures + [
        {"figure": "tracking end to end (forcekit track: the four stages in one process, "
                   "start-up included)", "value": round(frames / total, 2), "unit": "frames/s",
         "target": ">= 15 frames/s (throughput issue; tracking issue: >= 5)"},
        {"figure": "tracking: peak resident memory of forcekit track", "value":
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
