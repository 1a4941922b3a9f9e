"""How tracking time grows with work: each tracking stage (track-objects, fit-bodies,
fuse-imu, label) timed on simulated sessions (--scale 0.25) that vary one thing at a
time: frames (5 and 10 s of one take at 30 Hz, 2 cameras), takes (1 and 2 takes of
5 s, 2 cameras) and cameras (2 and 4 on one 5 s take; procedural takes last at least
5 s). Four simulated sessions in all. ``make perf`` plots the figures
(``perf_out/tracking_scaling.png``)."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from core.config import RunOptions

STAGES = ("track-objects", "fit-bodies", "fuse-imu", "label")
POINTS = [("frames", dict(seconds=s, takes=1, cameras=2)) for s in (5.0, 10.0)] + \
         [("takes", dict(seconds=5.0, takes=n, cameras=2)) for n in (1, 2)] + \
         [("cameras", dict(seconds=5.0, takes=1, cameras=c)) for c in (2, 4)]


def _timed_session(tmp: Path, seconds: float, takes: int, cameras: int) -> dict:
    from capture.calibration.stage import CalibrateConfig, run_calibration
    from capture.sim.session import SimConfig, simulate
    from capture.sync import SyncConfig, run_sync
    from processing.tracking.pipeline import TrackConfig, run_track

    name = f"s{seconds:g}-t{takes}-c{cameras}"
    session = simulate(SimConfig(out=tmp / name, takes=takes, seconds=seconds, scale=0.25,
                                 cameras=cameras, calibration_poses=20, seed=0, mkv=False))
    run_calibration(CalibrateConfig(session=session, plot=False))
    run_sync(SyncConfig(session=session))
    t = time.perf_counter()
    res = run_track(TrackConfig(session=session, run=RunOptions(progress=False)))
    return {"total": time.perf_counter() - t, **res["seconds"]}


def run() -> list[dict]:
    os.environ.setdefault("FORCEKIT_CACHE", tempfile.mkdtemp())
    from core.body.loaders import load_body_model

    load_body_model("standin")  # built once into the cache, not timed
    figures = []
    cache: dict[tuple, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for axis, kw in POINTS:
            key = (kw["seconds"], kw["takes"], kw["cameras"])
            if key not in cache:
                cache[key] = _timed_session(Path(tmp), *key)
            x = {"frames": int(round(30 * kw["seconds"])), "takes": kw["takes"],
                 "cameras": kw["cameras"]}[axis]
            for stage in (*STAGES, "total"):
                figures.append({
                    "name": f"tracking scaling, {axis} = {x}: {stage}",
                    "value": round(cache[key][stage], 2), "unit": "s",
                    "scaling": {"axis": axis, "x": x, "stage": stage, **kw}})
    return figures
