"""``forcekit calibrate``: a raw session's rig -> calibrated cameras in a
gravity-aligned world frame.

Inputs (raw-session layout): ``rig.json`` (serials, factory lenses and
depth-to-colour extrinsics), ``calibration/<serial>/`` (the board seen by
several cameras at once), optionally ``calibration_intrinsics/<serial>/``
(close-up views per camera), ``background/<serial>/depth/`` (empty room) and,
when the takes hold Azure Kinect MKV files, their factory calibration and
accelerometers.

Outputs in ``--out`` (default ``<session>/calibrated``): ``rig.json`` (the
rig with calibrated intrinsics and ``world_from_camera``, ``calibrated: true``),
``calibration_report.json`` (per camera: intrinsics source and RMS, views used
and rejected with reasons, RMS reprojection before and after bundle
adjustment, per-view residuals, accelerometer-vs-floor angle; the floor fit),
``rig.png`` (camera frusta over the floor) and OpenCV ``intri.yml`` / ``extri.yml``.

It is a stage (:class:`CalibrateStage`): one work item, the session, whose inputs are
every file the calibration reads; a second ``forcekit calibrate`` skips while they and
the outputs are unchanged, and the stamp in ``<out>/.forcekit/calibrate/`` records
their hashes, the settings and the code version.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.calibration import extrinsics as ext
from capture.calibration import floor
from capture.calibration.board import Board
from capture.calibration.intrinsics import calibrate, detect_views, image_files
from capture.camera_model import Intrinsics, pose_from_json, pose_to_json
from core.atomic_io import atomic_write_json, read_json
from core.config import RunOptions, option, run_options
from core.errors import CaptureError, ConfigError
from core.optional import require
from core.stage import WorkItem

log = logging.getLogger(__name__)


@dataclass
class CalibrateConfig:
    """Configuration of ``forcekit calibrate``."""

    session: Path = option(help="raw session folder")
    out: Path | None = option(None, "output folder (default: <session>/calibrated)")
    intrinsics: str = option("auto", "colour intrinsics from 'charuco' close-ups, the "
                             "'factory' calibration (rig.json / MKV), 'auto' (close-ups "
                             "when the session has them), or a FILE / FOLDER: an OpenCV YAML "
                             "of the cameras (EasyMocap intri.yml named by serial) or a "
                             "folder of <serial>.yml files in any layout forcekit reads "
                             "(OpenCV, ROS, iai_kinect2, K/dist)")
    max_view_rms_px: float = option(2.0, "reject a board view whose PnP reprojection error "
                                    "exceeds this (px)")
    floor_threshold_m: float = option(0.01, "RANSAC inlier distance of the floor plane (m)")
    depth_sigma0_mm: float = option(1.0, "depth noise at the camera (mm): the floor refit "
                                    "weighs each point by 1 / sigma^2")
    depth_sigma2_mm_per_m2: float = option(1.5, "depth noise growth with the squared "
                                           "distance (mm / m^2; Kinect-style sensors: about "
                                           "1.5, sigma 4 cm at 5 m)")
    refine_intrinsics: bool = option(True, "let the bundle adjustment refine each camera's "
                                     "focal lengths and principal point (under a weak prior "
                                     "on the intrinsics calibration)")
    plot: bool = option(True, "write rig.png")
    run: RunOptions = run_options(progress=False)


def _recordings(session: Path, doc: dict) -> dict:
    """serial -> the opened device recording (a stream whose reader has the
    ``camera_recording`` role: Azure Kinect MKV) of that device in the first take that
    has them, for its factory calibration and accelerometer."""
    from capture.readers import registry

    for take in doc.get("takes", []):
        tdoc = session / take["path"] / "take.json"
        if not tdoc.is_file():
            continue
        found = {s["serial"]: (s, r) for s, r in registry.streams_with_role(
            read_json(tdoc), "camera_recording", tdoc) if "serial" in s}
        if found:
            return {serial: r.open_stream(session / take["path"], s)
                    for serial, (s, r) in found.items()}
    return {}


def _files(folder: Path | None, pattern: str = "*") -> list[Path]:
    if folder is None or not folder.is_dir():
        return []
    return sorted(p for p in folder.rglob(pattern) if p.is_file()
                  and ".forcekit" not in p.relative_to(folder).parts)


INTRINSICS_SOURCES = ("auto", "charuco", "factory")


def check_intrinsics_source(value: str) -> None:
    """``--intrinsics`` is one of :data:`INTRINSICS_SOURCES` or an existing path."""
    if value not in INTRINSICS_SOURCES and not Path(value).exists():
        raise ConfigError(f"--intrinsics must be {', '.join(INTRINSICS_SOURCES)} or an "
                          f"intrinsics file or folder; {value!r} is neither")


def intrinsics_from_files(path: Path, serials: list[str]) -> dict[str, tuple[Path, object]]:
    """serial -> (file, :class:`~capture.readers.opencv_yaml.IntrinsicsFile`) from a
    multi-camera YAML (cameras named by serial), a single-camera file (a one-camera rig)
    or a folder of ``<serial>.yml`` / ``.yaml`` files."""
    from capture.readers.opencv_yaml import read_intrinsics

    path = Path(path)
    if path.is_dir():
        out = {}
        for serial in serials:
            files = [path / f"{serial}{ext}" for ext in (".yml", ".yaml")]
            found = [f for f in files if f.is_file()]
            if not found:
                raise CaptureError("intrinsics", f"no {serial}.yml or {serial}.yaml in the "
                                   "intrinsics folder", serial, path)
            cams = read_intrinsics(found[0])
            if serial not in cams and len(cams) != 1:
                raise CaptureError("intrinsics", f"{found[0].name} holds cameras "
                                   f"{', '.join(cams)}, not {serial}", serial, found[0])
            out[serial] = (found[0], cams.get(serial) or next(iter(cams.values())))
        return out
    cams = read_intrinsics(path)
    if len(cams) == 1 and len(serials) == 1:
        return {serials[0]: (path, next(iter(cams.values())))}
    missing = [s for s in serials if s not in cams]
    if missing:
        raise CaptureError("intrinsics", f"no intrinsics for camera(s) {', '.join(missing)} "
                           f"(the file names {', '.join(cams)}); give a multi-camera file "
                           "named by serial or a folder of <serial>.yml files",
                           missing[0], path)
    return {s: (path, cams[s]) for s in serials}


def calibration_inputs(session: Path, intrinsics: str = "auto") -> list[Path]:
    """Every file ``forcekit calibrate`` reads: ``session.json``, the rig, the board
    captures (shared and close-up), the empty-room depth, the takes' MKV files and an
    ``--intrinsics`` file or folder."""
    from capture.readers import registry

    session = Path(session)
    doc = read_json(session / "session.json")
    paths = [session / "session.json", session / doc.get("rig", "rig.json")]
    cal = doc.get("calibration") or {}
    for key in ("path", "intrinsics"):
        if cal.get(key):
            paths += _files(session / cal[key])
    if doc.get("background"):
        paths += _files(session / doc["background"], "*.png")
    for take in doc.get("takes", []):
        tdoc = session / take["path"] / "take.json"
        if tdoc.is_file():
            paths.append(tdoc)
            paths += registry.stream_files(session / take["path"], read_json(tdoc),
                                           ("camera_recording",))
    if intrinsics not in INTRINSICS_SOURCES:
        given = Path(intrinsics)
        paths += sorted(p for p in given.iterdir() if p.suffix in (".yml", ".yaml")) \
            if given.is_dir() else [given]
    return list(dict.fromkeys(paths))


def calibration_outputs(cfg: CalibrateConfig) -> list[Path]:
    """The files ``forcekit calibrate`` writes (in this order)."""
    out = Path(cfg.out) if cfg.out else Path(cfg.session) / "calibrated"
    return [out / "rig.json", out / "calibration_report.json", out / "intri.yml",
            out / "extri.yml"] + ([out / "rig.png"] if cfg.plot else [])


class CalibrateStage:
    """``calibrate`` as a stage: one item (the session) from its calibration inputs to
    the calibrated rig, report, OpenCV YAML and picture."""

    name = "calibrate"
    version = "4"
    """2: the floor (world frame) by a noise-weighted, re-selected refit; 3: close-up
    lenses refined in the bundle adjustment; 4: a close-up over 3x the median RMS is
    left out of its lens from 0.5 px (was 1.0 px)"""

    def plan(self, cfg: CalibrateConfig) -> list[WorkItem]:
        session = Path(cfg.session)
        if not (session / "session.json").is_file():
            raise ConfigError(f"{session}: not a raw session (no session.json)")
        check_intrinsics_source(cfg.intrinsics)
        return [WorkItem("session", calibration_inputs(session, cfg.intrinsics),
                         calibration_outputs(cfg))]

    def process(self, item: WorkItem, cfg: CalibrateConfig) -> None:
        calibrate_session(cfg)


def run_calibration(cfg: CalibrateConfig) -> dict:
    """Run the calibrate stage (skipped while up to date); returns {"rig": path,
    "report": path, "plot": path | None, "yaml": [intri, extri], "summary": report dict,
    "run": the runner's report}."""
    from core.runner import run_single

    report = run_single(CalibrateStage(), cfg)
    rig, rep, intri, extri, *plot = calibration_outputs(cfg)
    return {"rig": rig, "report": rep, "plot": plot[0] if plot else None,
            "yaml": [intri, extri], "summary": json.loads(rep.read_text()), "run": report}


def calibrate_session(cfg: CalibrateConfig) -> dict:
    """Calibrate (what the stage's one item does); returns {"rig": path, "report": path,
    "plot": path | None, "yaml": [...], "summary": report dict}."""
    t0 = time.perf_counter()
    session = Path(cfg.session)
    from_file = {}
    check_intrinsics_source(cfg.intrinsics)
    doc = read_json(session / "session.json")
    rig = read_json(session / doc.get("rig", "rig.json"))
    cal = doc.get("calibration")
    if not cal or "board" not in cal:
        raise ConfigError(f"{session / 'session.json'}: no calibration captures (calibration."
                          "path and calibration.board)")
    board = Board.from_json(cal["board"])
    shared_dir = session / cal["path"]
    closeup_dir = session / cal["intrinsics"] if cal.get("intrinsics") else None
    out = Path(cfg.out) if cfg.out else session / "calibrated"
    mkvs = _recordings(session, doc)
    cameras = {c["serial"]: c for c in rig["cameras"]}
    if cfg.intrinsics not in INTRINSICS_SOURCES:
        from_file = intrinsics_from_files(Path(cfg.intrinsics), list(cameras))
    report: dict = {"session": str(session), "board": cal["board"], "cameras": {}}
    views, intr_shared, intr_std = {}, {}, {}
    stream_color = {}
    for serial, cam in cameras.items():
        entry: dict = {}
        folder = shared_dir / serial
        if not folder.is_dir():
            raise CaptureError("calibration", "no calibration captures", serial, folder)
        files = image_files(folder)
        vs, rejected, size = detect_views(files, board, serial)
        entry["shared_views_detected"] = len(vs)
        entry["rejected"] = rejected
        if not vs:
            raise CaptureError("calibration", f"the board was detected in none of its "
                               f"{len(files)} calibration images", serial, folder)
        factory = Intrinsics.from_json(cam["color"])
        stream_color[serial] = factory
        source = cfg.intrinsics
        cdir = closeup_dir / serial if closeup_dir else None
        if source == "auto":
            source = "charuco" if cdir is not None and cdir.is_dir() and image_files(cdir) \
                else "factory"
        if serial in from_file:
            src_path, f = from_file[serial]
            width, height = f.size or (factory.width, factory.height)
            intr = Intrinsics.from_opencv(width, height, f.K, f.dist.ravel())
            entry["intrinsics"] = {"source": "file", "file": str(src_path), "layout": f.layout,
                                   "size_from": "file" if f.size else "the rig's colour "
                                   "stream (the file has no image size)",
                                   "intrinsics": intr.to_json()}
            lens = intr.scaled(size[0] / intr.width)
        elif source == "charuco":
            if cdir is None or not cdir.is_dir():
                raise CaptureError("intrinsics", "no close-up captures for --intrinsics "
                                   "charuco", serial, cdir)
            cviews, crej, csize = detect_views(image_files(cdir), board, serial)
            res = calibrate(cviews, csize, serial)
            entry["intrinsics"] = {"source": "charuco", **res.to_json(),
                                   "rejected": crej + res.rejected}
            lens = res.intrinsics.scaled(size[0] / csize[0]) if csize != size else res.intrinsics
            if res.std is not None:
                scale = size[0] / csize[0]
                intr_std[serial] = tuple(v * scale for v in res.std)
        else:
            if serial in mkvs:
                factory = mkvs[serial].color_intrinsics()
            entry["intrinsics"] = {"source": "factory", "intrinsics": factory.to_json()}
            lens = factory.scaled(size[0] / factory.width)
        intr_shared[serial] = lens
        views[serial] = {v.name: v for v in vs}
        report["cameras"][serial] = entry
    res = ext.calibrate_extrinsics(views, intr_shared, cfg.max_view_rms_px,
                                   {s: str(shared_dir / s) for s in cameras},
                                   refine_intrinsics=cfg.refine_intrinsics,
                                   intrinsics_std=intr_std)
    for serial, lens in res.intrinsics.items():
        before = intr_shared[serial]
        report["cameras"][serial]["bundle_adjustment_lens_change"] = {
            "fx_pct": round(100 * (lens.fx / before.fx - 1), 4),
            "fy_pct": round(100 * (lens.fy / before.fy - 1), 4),
            "cx_px": round(lens.cx - before.cx, 3), "cy_px": round(lens.cy - before.cy, 3)}
        intr_shared[serial] = lens
    report["reference_camera"] = res.reference
    for r in res.rejected:
        log.info("calibrate: camera %s view %s rejected: %s", r["camera"], r["view"],
                 r["reason"])
    report["bundle_adjustment_evaluations"] = res.iterations
    for r in res.rejected:
        report["cameras"][r["camera"]]["rejected"].append({"view": r["view"],
                                                           "reason": r["reason"]})
    for serial in cameras:
        e = report["cameras"][serial]
        e["extrinsics_rms_px"] = round(res.rms_px[serial], 4)
        e["extrinsics_rms_px_before_adjustment"] = round(res.initial_rms_px[serial], 4)
        e["views_used"] = len(res.view_rms_px[serial])
        e["view_rms_px"] = {k: round(v, 4) for k, v in res.view_rms_px[serial].items()}

    # floor and world frame
    depth_to_color = {s: pose_from_json(c["depth_to_color"]) for s, c in cameras.items()}
    for s, mkv in mkvs.items():
        if s in depth_to_color:
            depth_to_color[s] = mkv.depth_to_color()
    cv2 = require("cv2", "calibration", "opencv-contrib-python-headless")
    pts, sigmas = [], []
    bg_root = session / doc["background"] if doc.get("background") else None
    for s, cam in cameras.items():
        frames = sorted((bg_root / s / "depth").glob("*.png")) if bg_root else []
        if not frames:
            raise CaptureError("world frame", "no empty-room depth frames to find the floor",
                               s, bg_root / s / "depth" if bg_root else None)
        depth = cv2.imread(str(frames[0]), cv2.IMREAD_UNCHANGED)
        p = floor.depth_points(depth, Intrinsics.from_json(cam["depth"]))
        m = res.ref_from_cam[s] @ depth_to_color[s]
        pts.append(p @ m[:3, :3].T + m[:3, 3])
        sigmas.append((cfg.depth_sigma0_mm + cfg.depth_sigma2_mm_per_m2 * p[:, 2] ** 2) / 1000)
    centres = np.stack([res.ref_from_cam[s][:3, 3] for s in cameras])
    normal, d, inliers = floor.fit_floor(np.concatenate(pts), centres, cfg.floor_threshold_m,
                                         sigma_m=np.concatenate(sigmas))
    first = next(iter(cameras))
    world_from_ref = floor.world_from_reference(normal, d, centres, res.ref_from_cam[first][:3, 3])
    report["floor"] = {"normal_in_reference": normal.tolist(), "offset_m": d,
                       "inliers": inliers, "points": int(sum(len(p) for p in pts))}
    world_from_cam = {s: world_from_ref @ res.ref_from_cam[s] for s in cameras}
    for s, mkv in mkvs.items():
        imu = mkv.imu() if s in cameras else None
        if imu is None or not imu.size:
            continue
        up_depth = floor.accelerometer_up(imu["acc"][:400], mkv.accel_from_depth())
        up_world = (world_from_cam[s] @ depth_to_color[s])[:3, :3] @ up_depth
        angle = float(np.degrees(np.arccos(np.clip(up_world[1], -1, 1))))
        report["cameras"][s]["accelerometer_vs_floor_deg"] = round(angle, 4)

    # outputs
    calibrated = dict(rig)
    calibrated["calibrated"] = True
    calibrated["world_frame"] = {"up": "+y", "units": "m", "floor_height": 0.0,
                                 "origin": "on the floor below the centroid of the cameras; "
                                           "+z towards the first camera"}
    cams_out = []
    yaml_cams = {}
    from capture.readers.opencv_yaml import CameraYaml, write_cameras

    for s, cam in cameras.items():
        c = dict(cam)
        stream = stream_color[s]
        lens = intr_shared[s].scaled(stream.width / intr_shared[s].width) \
            if intr_shared[s].width != stream.width else intr_shared[s]
        c["color"] = lens.to_json()
        c["depth_to_color"] = pose_to_json(depth_to_color[s])
        c["world_from_camera"] = pose_to_json(world_from_cam[s])
        cams_out.append(c)
        cam_from_world = np.linalg.inv(world_from_cam[s])
        yaml_cams[s] = CameraYaml(lens.matrix, lens.dist.reshape(1, -1), cam_from_world[:3, :3],
                                  cam_from_world[:3, 3])
    calibrated["cameras"] = cams_out
    report["seconds"] = round(time.perf_counter() - t0, 3)
    rig_path = atomic_write_json(out / "rig.json", calibrated)
    yaml = write_cameras(yaml_cams, out / "intri.yml", out / "extri.yml")
    plot_path = None
    if cfg.plot:
        from capture.calibration.plot import plot_rig

        plot_path = plot_rig(calibrated, {v: world_from_ref @ m
                                          for v, m in res.board_poses.items()}, board,
                             out / "rig.png")
    report_path = atomic_write_json(out / "calibration_report.json", report)
    return {"rig": rig_path, "report": report_path, "plot": plot_path, "yaml": yaml,
            "summary": report}
