"""``forcekit calibrate``, ``forcekit calibrate-intrinsics``, ``forcekit sync`` and
``forcekit evaluate-capture``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from capture.calibration.board import Board
from capture.calibration.intrinsics import calibrate_folder
from capture.calibration.stage import CalibrateConfig, run_calibration
from capture.evaluate import evaluate_capture
from capture.oak import RecordOakConfig, record_oak
from capture.sync import SyncConfig, run_sync
from core.atomic_io import atomic_write_json
from core.config import option
from forcekit.cli import Command


def run_calibrate(cfg: CalibrateConfig) -> int:
    res = run_calibration(cfg)
    rep = res["summary"]
    if res["run"].skipped:
        print(f"calibration up to date ({res['report']}; --rerun to redo it)")
    print(f"calibrated {len(rep['cameras'])} cameras in {rep['seconds']:.1f} s "
          f"(reference {rep['reference_camera']}):")
    for serial, c in rep["cameras"].items():
        intr = c["intrinsics"]
        src = intr["source"] + (f", RMS {intr['rms_px']:.3f} px" if "rms_px" in intr else "")
        acc = c.get("accelerometer_vs_floor_deg")
        print(f"  {serial}: intrinsics {src}; {c['views_used']} shared views, RMS "
              f"{c['extrinsics_rms_px_before_adjustment']:.3f} -> {c['extrinsics_rms_px']:.3f} px"
              f" after bundle adjustment; {len(c['rejected'])} views rejected"
              + (f"; accelerometer vs floor {acc:.2f} deg" if acc is not None else ""))
    print(f"floor: {rep['floor']['inliers']} of {rep['floor']['points']} depth points")
    for key in ("rig", "report", "plot"):
        if res[key]:
            print(f"wrote {res[key]}")
    print(f"wrote {', '.join(str(p) for p in res['yaml'])}")
    return 0


@dataclass
class IntrinsicsConfig:
    """Configuration of ``forcekit calibrate-intrinsics``."""

    images: Path = option(help="folder of photos of one camera showing the board")
    board: str = option(help="charuco:SXxSY:SQUARE_M:MARKER_M:DICT (e.g. "
                        "charuco:7x5:0.12:0.09:DICT_5X5_100) or chessboard:NXxNY:SQUARE_M "
                        "(inner corners)")
    out: Path = option(Path("intri.yml"), "OpenCV YAML to write (names, K_<name>, dist_<name>)")
    name: str = option("cam", "camera name in the YAML")
    rational: bool = option(True, "rational distortion (k1..k6), else k1 k2 p1 p2 k3")


def run_intrinsics(cfg: IntrinsicsConfig) -> int:
    from capture.readers.opencv_yaml import CameraYaml, write_cameras

    res, _ = calibrate_folder(cfg.images, Board.parse(cfg.board), cfg.name, cfg.rational)
    intr = res.intrinsics
    write_cameras({cfg.name: CameraYaml(intr.matrix, intr.dist.reshape(1, -1))}, cfg.out)
    report = atomic_write_json(Path(cfg.out).with_suffix(".report.json"), res.to_json())
    print(f"{cfg.name}: {len(res.view_rms_px)} views, RMS {res.rms_px:.3f} px, fx {intr.fx:.2f} "
          f"fy {intr.fy:.2f} cx {intr.cx:.2f} cy {intr.cy:.2f}; {len(res.rejected)} rejected")
    print(f"wrote {cfg.out} and {report}")
    return 0


def run_sync_command(cfg: SyncConfig) -> int:
    res = run_sync(cfg)
    rep = res["summary"]
    if res["run"].skipped:
        print(f"sync up to date ({res['report']}; --rerun to redo it)")
    drift = f"{rep['drift_ppm']:.2f} ppm" if rep["drift_measured"] else \
        "not measurable (takes less than a minute apart)"
    print(f"suit clock: offset {rep['offset_s']:.6f} s, drift {drift} ({rep['seconds']:.1f} s)")
    for t in rep["takes"]:
        print(f"  {t['take_id']}: by {t['method']}, correlation {t['correlation']:.3f}, residual "
              f"{t['residual_ms']:+.2f} ms" + ("" if t["used_in_fit"] else " (weak: not used)"))
    print(f"wrote {res['report']} and the suit's streams on the camera frame times beside it")
    return 0


@dataclass
class EvaluateCaptureConfig:
    """Configuration of ``forcekit evaluate-capture``."""

    session: Path = option(help="a simulated session, calibrated (and synced, tracked)")
    json: bool = option(False, "print one JSON object")


def run_evaluate(cfg: EvaluateCaptureConfig) -> int:
    res = evaluate_capture(cfg.session)
    if cfg.json:
        print(json.dumps(res, indent=2))
        return 0
    for k, v in res.items():
        if not isinstance(v, dict):
            print(f"{k:<28} {'not evaluated' if v is None else v}")
    for action, row in res.get("per_action", {}).items():
        figures = ", ".join(f"{k} {v}" for k, v in row.items() if k != "takes")
        print(f"{action} ({row['takes']} take(s), worst take): {figures}")
    for figure, w in res.get("worst_take", {}).items():
        print(f"worst {figure:<28} {w['value']} in {w['take']} ({w['action']})")
    return 0


def run_record_oak(cfg: RecordOakConfig) -> int:
    out = record_oak(cfg)
    print(f"wrote {out}")
    return 0


COMMANDS = [
    Command(("calibrate",), CalibrateConfig, run_calibrate,
            "calibrate a session's rig: intrinsics, extrinsics (pose graph + bundle "
            "adjustment), gravity-aligned world frame, report and picture"),
    Command(("calibrate-intrinsics",), IntrinsicsConfig, run_intrinsics,
            "intrinsics of one camera from a folder of board photos, as OpenCV YAML"),
    Command(("sync",), SyncConfig, run_sync_command,
            "the Xsens clock against the Kinect clock (offset, drift) from the motion both "
            "see; the suit's streams resampled onto the camera frames"),
    Command(("evaluate-capture",), EvaluateCaptureConfig, run_evaluate,
            "compare calibration, sync, object and body tracking, contacts and forces of a "
            "simulated session with its ground truth"),
    Command(("record", "oak"), RecordOakConfig, run_record_oak,
            "record colour + stereo depth from the connected OAK devices into the "
            "raw-session layout"),
]
