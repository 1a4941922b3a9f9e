"""Validator throughput on a long processed sequence and a large submission."""

import tempfile
from pathlib import Path

import numpy as np

import schemas
from tests.conftest import processed_arrays
from tests.perf.timing import best_of

FRAMES = 20_000


def run():
    tmp = Path(tempfile.mkdtemp())
    path = tmp / "long.npz"
    np.savez(path, **processed_arrays(FRAMES))
    proc_s = best_of(lambda: schemas.validate_path(path), 3)
    sub = {"schema_version": np.array(schemas.submission.VERSION), "method": np.array("m"),
           "protocol": np.array("offline")}
    rng = np.random.default_rng(0)
    for i in range(50):
        sub[f"joints/seq{i:03d}"] = rng.normal(size=(4, 300, 22, 3)).astype(np.float32)
    sub_path = tmp / "sub.npz"
    np.savez(sub_path, **sub)
    sub_s = best_of(lambda: schemas.validate_path(sub_path), 3)
    return [
        {"figure": f"validate processed NPZ ({FRAMES} frames, "
                   f"{path.stat().st_size / 2**20:.0f} MiB)",
         "value": round(FRAMES / proc_s), "unit": "frames/s"},
        {"figure": f"validate submission (50 sequences x 4 samples x 300 frames, "
                   f"{sub_path.stat().st_size / 2**20:.0f} MiB)",
         "value": round(sub_s, 3), "unit": "s"},
    ]
