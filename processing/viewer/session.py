"""A captured session in the viewer: per take, the rig's cameras, the fused depth
clouds of every frame, the tracked object and the body fit (after IMU fusion where
``fuse-imu`` ran), and the tracking's per-frame quality (the object track's ICP
RMSE and fitness, and the labelled sequence's quality record where ``label`` ran).

Frames are the object track's (the cameras' frame times); the body fit, on its own
frames, is placed by device time and hidden where the take has none. A calibrated
take that is not tracked yet shows the cameras and its fused foreground depth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.body.loaders import load_body_model_by_id
from core.errors import ConfigError
from core.rotations import matrix_to_quat
from processing.objects import ObjectMesh
from processing.tracking.segment import fused_clouds, load_rig
from processing.tracking.stage import CLOUDS, OBJECT_TRACK, read_clouds
from processing.tracking.takes import object_mesh_path, session_doc, session_takes
from processing.viewer.scene import Camera, Scene, pose_body
from processing.viewer.sources import Source

BODY_FILES = ("fused.npz", "body_fit.npz")  # after IMU fusion where it ran, else the fit


def rig_cameras(rig: dict) -> list[Camera]:
    """The cameras of a calibrated rig (``calibrated/rig.json``, as ``load_rig`` reads it)."""
    out = []
    for cam in rig.get("cameras", []):
        pose = cam.get("world_from_camera")
        if pose is None:
            continue
        k = cam["color"]
        out.append(Camera(str(cam["serial"]), matrix_to_quat(np.asarray(pose["R"], float)),
                          np.asarray(pose["t"], float), 2 * np.arctan(k["height"] / (2 * k["fy"])),
                          k["width"] / k["height"]))
    return out


def _nearest(times: np.ndarray, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest of ``times`` to each of ``at`` and whether it lies within
    half a frame (both int64 microseconds)."""
    if len(times) < 2:
        return np.zeros(len(at), np.int64), np.ones(len(at), bool)
    i = np.clip(np.searchsorted(times, at), 1, len(times) - 1)
    i = np.where(np.abs(times[i - 1] - at) <= np.abs(times[i] - at), i - 1, i)
    return i, np.abs(times[i] - at) <= 0.5 * np.median(np.diff(times))


def raw_take_scene(session: Path, take) -> Scene:
    """A calibrated take that is not tracked yet: the rig's cameras and every frame's
    foreground depth of all cameras fused in the world (as tracking segments it, on
    every second pixel, 2 cm voxels)."""
    rig = load_rig(session)               # raises: calibrate first
    background = session / session_doc(session).get("background", "background")
    clouds, times = [], []
    for _, t_us, pts in fused_clouds(take.dir, rig, background, voxel_m=0.02, stride=2):
        clouds.append(np.asarray(pts, np.float32))
        times.append(t_us)
    t_count = len(clouds)
    times = np.asarray(times, np.int64)
    return Scene(
        name=take.id, fps=float(1e6 / np.median(np.diff(times))) if t_count > 1 else 30.0,
        frames=t_count, body=None, object_mesh=None,
        obj_wxyz=np.tile(np.float32([1, 0, 0, 0]), (t_count, 1)),
        obj_trans=np.zeros((t_count, 3), np.float32), contacts=np.zeros((t_count, 2), bool),
        human_force=np.zeros((t_count, 3), np.float32), resistance=np.zeros(t_count, np.float32),
        com=None, info={"take": take.id, "frames": f"{t_count}",
                        "tracked": f"no (forcekit track --session {session})"},
        cameras=rig_cameras(rig), clouds=clouds, labelled=False)


def take_scene(session: Path, take) -> Scene:
    """One take as a :class:`Scene`: tracked, or (see :func:`raw_take_scene`) not yet."""
    tdir = take.out
    track_path = tdir / OBJECT_TRACK
    if not track_path.is_file():
        return raw_take_scene(session, take)
    with np.load(track_path, allow_pickle=False) as z:
        times = z["device_time_us"].astype(np.int64)
        world_from_object = z["world_from_object"]
        valid, rmse, fitness = z["valid"], z["rmse_m"], z["fitness"]
        obj_id = str(z["object_id"])
    t_count = len(times)
    mesh = ObjectMesh.load(object_mesh_path(session, obj_id), obj_id)
    scene = Scene(
        name=take.id, fps=float(1e6 / np.median(np.diff(times))) if t_count > 1 else 30.0,
        frames=t_count, body=None, object_mesh=mesh,
        obj_wxyz=matrix_to_quat(world_from_object[:, :3, :3]).astype(np.float32),
        obj_trans=world_from_object[:, :3, 3].astype(np.float32),
        contacts=np.zeros((t_count, 2), bool), human_force=np.zeros((t_count, 3), np.float32),
        resistance=np.zeros(t_count, np.float32), com=None,
        info={"take": take.id, "object": obj_id, "frames": f"{t_count}"},
        cameras=rig_cameras(load_rig(session)), object_visible=valid.astype(bool),
        quality={"object ICP RMSE (cm)": 100 * rmse, "object fitness": fitness},
        labelled=False)
    clouds = tdir / CLOUDS
    if clouds.is_file():
        scene.clouds = read_clouds(clouds)[:t_count]
    body_file = next((tdir / f for f in BODY_FILES if (tdir / f).is_file()), None)
    if body_file is not None:
        with np.load(body_file, allow_pickle=False) as z:
            fit = {k: z[k] for k in z.files}
        model = load_body_model_by_id(str(fit["body_model"]), "neutral", body_file)
        idx, near = _nearest(fit["device_time_us"].astype(np.int64), times)
        scene.body = pose_body(model, fit["poses"][idx], fit["betas"], fit["trans"][idx])
        scene.body_visible = near
        scene.info["body"] = f"{body_file.name}, {len(fit['poses'])} frames"
        for name, series in _quality_record(session, take.id, len(fit["poses"])).items():
            scene.quality[name] = np.where(near, series[idx], np.nan)
    return scene


QUALITY = {"fit_residual_m": ("body fit residual (cm)", 100.0),
           "fused_to_fit_m": ("fused vs fit (cm)", 100.0),
           "imu_orientation_error_deg": ("IMU orientation error (deg)", 1.0),
           "sync_residual_ms": ("sync residual (ms)", 1.0)}


def _quality_record(session: Path, take_id: str, frames: int) -> dict[str, np.ndarray]:
    """The labelled sequence's per-frame quality record (``extra/quality/*``, written by
    ``forcekit label`` on the body fit's frames), where it exists."""
    path = session / "processed" / "sequences" / f"{take_id}.npz"
    if not path.is_file():
        return {}
    out = {}
    with np.load(path, allow_pickle=False) as z:
        for key, (label, scale) in QUALITY.items():
            k = f"extra/quality/{key}"
            if k in z.files and len(z[k]) == frames:
                out[label] = scale * z[k].astype(np.float64)
    return out


def session_source(session: str | Path) -> Source:
    """A raw session folder, calibrated (``forcekit calibrate``), tracked or not: one
    entry per take."""
    session = Path(session)
    takes = {t.id: t for t in session_takes(session)}
    if not takes:
        raise ConfigError(f"{session}: the session lists no takes")
    return sorted(takes), lambda name: take_scene(session, takes[name])
