"""Calibration accuracy over many rigs, not one: ten seeded simulated sessions
(4 cameras, --scale 0.5, 20 shared board views, 15 close-ups per camera), each
calibrated and compared with its ground truth. Prints the median and the worst of
each figure, and every session's row, against the tolerances (focal 0.5 %,
reprojection 0.5 px, camera position 5 mm, rotation 0.2 deg, up axis 0.5 deg)."""

import os
import tempfile
from pathlib import Path

import numpy as np

SEEDS = (1, 2, 3, 4, 5, 6, 7, 8, 9, 11)
FIGURES = {"focal_error_pct": ("%", 0.5), "reprojection_rms_px": ("px", 0.5),
           "camera_position_error_mm": ("mm", 5.0), "camera_rotation_error_deg": ("deg", 0.2),
           "up_axis_error_deg": ("deg", 0.5)}


def run():
    os.environ.setdefault("FORCEKIT_CACHE", tempfile.mkdtemp())
    from capture.calibration.stage import CalibrateConfig, run_calibration
    from capture.evaluate import evaluate_calibration
    from capture.sim.procedural import Scenario
    from capture.sim.session import SimConfig, simulate

    tmp = Path(tempfile.mkdtemp())
    rows = {}
    for seed in SEEDS:
        session = simulate(SimConfig(out=tmp / f"s{seed}", takes=1, seconds=5.0, scale=0.5,
                                     cameras=4, calibration_poses=20, mkv=False, seed=seed,
                                     scenarios=[Scenario("carry", "both", 3.0)]))
        run_calibration(CalibrateConfig(session=session, plot=False))
        ev = evaluate_calibration(session)
        rows[seed] = {k: ev[k] for k in FIGURES}
    out = []
    for key, (unit, tol) in FIGURES.items():
        vals = np.array([r[key] for r in rows.values()])
        worst_seed = SEEDS[int(np.argmax(vals))]
        out += [{"figure": f"calibration over {len(SEEDS)} seeded rigs: median {key}",
                 "value": round(float(np.median(vals)), 4), "unit": unit},
                {"figure": f"calibration over {len(SEEDS)} seeded rigs: worst {key} "
                           f"(seed {worst_seed}); rigs over the tolerance: "
                           f"{int((vals > tol).sum())}",
                 "value": round(float(vals.max()), 4), "unit": unit, "target": f"< {tol} {unit}"}]
    for seed, r in rows.items():
        out.append({"figure": f"calibration, seed {seed}: " + ", ".join(
            f"{k} {v}" for k, v in r.items()), "value": r["camera_position_error_mm"],
            "unit": "mm"})
    return out
