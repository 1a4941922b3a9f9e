"""Simulator: time to write a 4-camera, 2-take, 5-second session at --scale 0.5
(target: under 30 s on 2 cores) and its size on disk, with procedural motion and
every writer (image sequences, MKV, MVNX, ground truth); the same without MKV.

The stand-in body model is loaded first and timed on its own. Since 2026-12-25 it ships
built (``core.body.standin.STANDIN_FILE``), so this is a load; before, a machine built it
once into ``$FORCEKIT_CACHE`` (about 4 s on the AVX2 host), and before 2026-12-24 the
session's figure included that build because the benchmark starts from an empty cache."""

import os
import tempfile
import time
from pathlib import Path


def _session(out: Path, mkv: bool):
    from capture.sim.session import SimConfig, simulate

    t = time.perf_counter()
    root = simulate(SimConfig(out=out, takes=2, seconds=5.0, scale=0.5, cameras=4,
                              calibration_poses=20, seed=0, mkv=mkv))
    seconds = time.perf_counter() - t
    files = [p for p in root.rglob("*") if p.is_file()]
    return seconds, sum(p.stat().st_size for p in files), len(files), files


def run():
    os.environ.setdefault("FORCEKIT_CACHE", tempfile.mkdtemp())
    from core.body.standin import STANDIN_FILE, load_standin, standin_path

    t = time.perf_counter()
    cold = not STANDIN_FILE.is_file() and not standin_path().is_file()
    load_standin()
    build = time.perf_counter() - t
    tmp = Path(tempfile.mkdtemp())
    seconds, size, count, files = _session(tmp / "session", mkv=True)
    mkv_size = sum(p.stat().st_size for p in files if p.suffix == ".mkv")
    plain, plain_size, _, _ = _session(tmp / "plain", mkv=False)
    return [
        {"figure": "simulate 4 cameras x 2 takes x 5 s at --scale 0.5 (procedural; 20 shared "
                   "+ 15 close-up calibration stills per camera at full resolution; images "
                   "+ MKV + MVNX + ground truth; the stand-in body model cached)",
         "value": round(seconds, 1), "unit": "s", "target": "< 30 s"},
        {"figure": "the stand-in body model: "
                   + ("built, once per machine (the shipped file is missing)" if cold
                      else "loaded (it ships built)"),
         "value": round(build, 1), "unit": "s"},
        {"figure": "that session on disk", "value": round(size / 2**20, 1), "unit": "MiB"},
        {"figure": "of which MKV (raw 16-bit depth and IR, as the Azure Kinect records)",
         "value": round(mkv_size / 2**20, 1), "unit": "MiB"},
        {"figure": "files in that session", "value": count, "unit": "files"},
        {"figure": "the same session without MKV (--no-mkv)", "value": round(plain, 1),
         "unit": "s"},
        {"figure": "its size on disk", "value": round(plain_size / 2**20, 1), "unit": "MiB"},
    ]
