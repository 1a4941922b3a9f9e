"""Augmentation speed: 10 variants of a 1000-frame two-handed carry (the first 1000
frames of the FORCE sample's 0630_59-3), library shapes prebuilt (target: under 60 s on
2 cores); the library build (7 categories x 2 procedural shapes) is timed apart."""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from core.config import RunOptions
from tests.conftest import FORCE_SAMPLE

SOURCE, FRAMES, VARIANTS = "0630_59-3", 1000, 10


def _dataset(tmp: Path) -> Path | None:
    from processing.import_force import ImportForceConfig, import_force

    if not (FORCE_SAMPLE / "force_npz").is_dir():
        return None
    full = tmp / "full"
    import_force(ImportForceConfig(release=FORCE_SAMPLE, out=full, model="standin",
                                   only=[SOURCE], run=RunOptions(progress=False)))
    out = tmp / "data"
    (out / "sequences").mkdir(parents=True)
    shutil.copytree(full / "objects", out / "objects")
    with np.load(full / "sequences" / f"{SOURCE}.npz", allow_pickle=False) as z:
        t = z["joints"].shape[0]
        cut = {k: (z[k][:FRAMES] if z[k].ndim and z[k].shape[0] == t else z[k]) for k in z.files}
    np.savez(out / "sequences" / f"{SOURCE}.npz", **cut)
    return out


def run() -> list[dict]:
    from augmentation.stage import AugmentConfig, AugmentStage, finalize
    from core.runner import run_stage

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        data = _dataset(tmp)
        if data is None:
            return [{"name": "augmentation: skipped (no FORCE sample)", "value": None,
                     "unit": "s"}]
        cfg = AugmentConfig(input=data, out=tmp / "aug", variants=VARIANTS, per_category=2,
                            include_source=False, run=RunOptions(progress=False))
        t = time.perf_counter()
        items = AugmentStage().plan(cfg)  # builds the library
        build = time.perf_counter() - t
        t = time.perf_counter()
        report = run_stage(AugmentStage(), cfg)
        seconds = time.perf_counter() - t - 0.0
        assert not report.failed, report.failed
        res = finalize(cfg)
        gaps = [v["results"]["hand_surface_max_mm"] for v in res["variants"]]
        spine = sum(v["results"]["spine_used"] for v in res["variants"])
        del items
        return [
            {"name": f"augment {VARIANTS} variants of a {FRAMES}-frame carry (library "
             "prebuilt, 2 cores; target < 60 s)", "value": round(seconds, 1), "unit": "s",
             "target": 60.0, "per_variant_s": round(seconds / VARIANTS, 2),
             "spine_bent": spine},
            {"name": "shape library build, 7 categories x 2 procedural shapes",
             "value": round(build, 1), "unit": "s"},
            {"name": "worst hand-to-surface gap at contact frames over the variants",
             "value": round(max(gaps), 2), "unit": "mm",
             "shapes": json.dumps(sorted(v["shape_id"] for v in res["variants"]))},
        ]
