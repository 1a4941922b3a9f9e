"""Simulator: time to write a 4-camera, 2-take, 5-second session at --scale 0.5
(target: under 60 s on 2 cores) and its size on disk."""

import os
import tempfile
import time
from pathlib import Path


def run():
    os.environ.setdefault("FORCEKIT_CACHE", tempfile.mkdtemp())
    from capture.sim.session import SimConfig, simulate
    from forcekit.commands.import_force import import_force
    from processing.import_force import ImportForceConfig
    from tests.processing.release_builder import synthetic_sequence, write_release

    tmp = Path(tempfile.mkdtemp())
    seqs = {f"s{i}": synthetic_sequence(frames=360, seed=i) for i in range(2)}
    release = write_release(tmp / "release", seqs, [(n, 1, "B", "F", 1, 10) for n in seqs])
    import_force(ImportForceConfig(release=release, out=tmp / "data", model="standin",
                                   progress=False))
    motion = sorted((tmp / "data" / "sequences").glob("*.npz"))
    t = time.perf_counter()
    root = simulate(SimConfig(out=tmp / "session", motion=motion, seconds=5.0, scale=0.5,
                              cameras=4, calibration_poses=20, seed=0))
    seconds = time.perf_counter() - t
    files = [p for p in root.rglob("*") if p.is_file()]
    size = sum(p.stat().st_size for p in files)
    return [
        {"figure": "simulate 4 cameras x 2 takes x 5 s at --scale 0.5 (20 calibration poses)",
         "value": round(seconds, 1), "unit": "s", "target": "< 60 s"},
        {"figure": "that session on disk", "value": round(size / 2**20, 1), "unit": "MiB"},
        {"figure": "files in that session", "value": len(files), "unit": "files"},
    ]
