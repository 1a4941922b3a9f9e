"""Tracking measured honestly: the standard evaluation session (4 cameras, --scale
0.5, FORCE motion replayed through the rig from 1 s before each sequence's first
contact (--replay-from contact, so that the 6 s hold the grasp and the interaction):
two-handed carries light and heavy, one-handed carries left and right, a chair and a
box pushed or pulled) with the
rendered person unlike the fitting model (--body mismatch), then calibrate, sync,
track, label and evaluate; and the same session with --body model, so that the cost
of the mismatch shows. Figures overall (worst take) and per action. Needs the FORCE
sample in ../shared/data (skipped without it)."""

import json
import os
import tempfile
from pathlib import Path

SEQUENCES = ("0630_15-2", "040723_6_3", "0630_19-1", "0630_35-2", "260923_04_1_2",
             "260923_10_1_1")
"""container two-handed 0 kg, suitcase two-handed +20 kg, backpack right 0 kg, backpack
left +5 kg, chair 0 kg, huge box +15 kg (the sample's successful attempts)."""
FIGURES = {"body_mpjpe_cm": ("cm", "< 3 cm"), "body_mpjpe_fit_only_cm": ("cm", ""),
           "object_translation_error_cm": ("cm", "< 1.5 cm"),
           "object_rotation_error_deg": ("deg", "< 3 deg"), "contact_f1": ("", "> 0.9"),
           "force_error_pct": ("%", "< 15 %")}


def run():
    os.environ.setdefault("FORCEKIT_CACHE", tempfile.mkdtemp())
    from capture.evaluate import evaluate_capture
    from capture.sim.session import SimConfig, simulate
    from core.config import RunOptions
    from processing.import_force import ImportForceConfig, import_force
    from processing.session_pipeline import process_session

    release = Path(__file__).resolve().parents[2].parent / "shared" / "data" / \
        "force_release_sample"
    if not (release / "force_npz").is_dir():
        return [{"figure": "tracking with body mismatch: skipped (no FORCE sample)",
                 "value": None, "unit": ""}]
    tmp = Path(tempfile.mkdtemp())
    data = tmp / "force"
    import_force(ImportForceConfig(release=release, out=data, only=list(SEQUENCES),
                                   run=RunOptions(workers=2, progress=False)))
    out = []
    for body in ("mismatch", "model"):
        session = simulate(SimConfig(out=tmp / body, motion=f"force:{data}",
                                     takes=len(SEQUENCES), seconds=6.0, scale=0.5, cameras=4,
                                     calibration_poses=20, mkv=False, body=body,
                                     replay_from="contact", seed=0))
        res = process_session(session, run=RunOptions(workers=0, progress=False))
        ev = evaluate_capture(session)
        frames = sum(t["frames"] for t in json.loads(
            (session / "ground_truth" / "truth.json").read_text())["takes"])
        track = res["seconds"]["track"]
        steps = ", ".join(f"{k} {v:.0f} s" for k, v in res["track"]["seconds"].items())
        out.append({"figure": f"body {body}: forcekit track, {frames} camera frames "
                              f"({steps})",
                    "value": round(frames / track, 2), "unit": "frames/s",
                    "target": ">= 15 frames/s (throughput issue; tracking issue: >= 5)"})
        for key, (unit, target) in FIGURES.items():
            w = ev["worst_take"].get(key, {})
            pooled = key in ("contact_f1", "force_error_pct")  # pooled over every take
            out.append({"figure": f"body {body}: {key}, "
                                  f"{'all takes pooled' if pooled else 'worst take'}",
                        "value": ev.get(key), "unit": unit, "target": target})
            if pooled:
                out.append({"figure": f"body {body}: {key}, worst take ({w.get('take')}, "
                                      f"{w.get('action')})", "value": w.get("value"),
                            "unit": unit})
            else:
                out[-1]["figure"] += f" ({w.get('take')}, {w.get('action')})"
            for action, row in sorted(ev["per_action"].items()):
                if key in row:
                    out.append({"figure": f"body {body}: {key}, {action} "
                                          f"({row['takes']} take(s), worst)",
                                "value": row[key], "unit": unit})
        fused_beats_fit = all(b["fused_mpjpe_cm"] < b["fit_mpjpe_cm"]
                              for b in ev["bodies"].values())
        out.append({"figure": f"body {body}: fusion beats the fits alone in every take",
                    "value": fused_beats_fit, "unit": ""})
    return out
