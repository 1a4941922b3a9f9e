"""``forcekit track-objects``: the object of every take tracked against its template.

Outputs ``<session>/tracked/<take>/object_track.npz``: ``device_time_us`` (T,),
``world_from_object`` (T, 4, 4) in the calibrated world (NaN before the object is
found), ``fitness`` (T,), ``rmse_m`` (T,), ``valid`` (T,) and ``reinitialised``
(frames where the object was looked for again), plus ``tracked/objects.json``
with per-take summaries. Takes whose output is newer than their inputs are
skipped (``--force`` reruns them); every file is written atomically.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.atomic_io import atomic_save_npz, atomic_write_json
from core.config import option
from core.errors import CaptureError
from core.mesh import ObjectMesh
from processing.tracking.object_track import ObjectTrackConfig, track_object
from processing.tracking.segment import fused_clouds, load_rig


@dataclass
class TrackObjectsConfig:
    """Configuration of ``forcekit track-objects``."""

    session: Path = option(help="raw session folder, calibrated")
    out: Path | None = option(None, "output folder (default <session>/tracked)")
    voxel_m: float = option(0.01, "voxel size of the fused clouds (m)")
    force: bool = option(False, "rerun takes whose output is up to date")


def object_mesh(session: Path, doc: dict, object_id: str) -> ObjectMesh:
    folder = session / doc.get("objects", "objects")
    table = folder / "objects.json"
    mesh = f"{object_id}.ply"
    if table.is_file():
        for row in json.loads(table.read_text()).get("objects", []):
            if row.get("name") == object_id and row.get("mesh"):
                mesh = row["mesh"]
    path = folder / mesh
    if not path.is_file():
        raise CaptureError("object tracking", f"no template mesh for object '{object_id}'",
                           file=path)
    return ObjectMesh.load(path, object_id)


def run_track_objects(cfg: TrackObjectsConfig) -> dict:
    session = Path(cfg.session)
    doc = json.loads((session / "session.json").read_text())
    rig = load_rig(session)
    out = Path(cfg.out) if cfg.out else session / "tracked"
    background = session / doc.get("background", "background")
    summary = {}
    for take in doc["takes"]:
        tid, tdir = take["take_id"], session / take["path"]
        target = out / tid / "object_track.npz"
        tdoc = json.loads((tdir / "take.json").read_text())
        inputs = [tdir / "take.json", session / "calibrated" / "rig.json"]
        if not cfg.force and target.is_file() and \
                target.stat().st_mtime >= max(p.stat().st_mtime for p in inputs):
            summary[tid] = {"skipped": "up to date"}
            continue
        mesh = object_mesh(session, doc, tdoc["object_id"])
        t0 = time.perf_counter()
        stamps, clouds = [], []
        for _, t_us, pts in fused_clouds(tdir, rig, background, cfg.voxel_m):
            stamps.append(t_us)
            clouds.append(pts)
        t1 = time.perf_counter()
        tr = track_object(clouds, mesh, ObjectTrackConfig())
        t2 = time.perf_counter()
        atomic_save_npz(target, {"device_time_us": np.array(stamps, np.int64),
                                 "world_from_object": tr.poses, "fitness": tr.fitness,
                                 "rmse_m": tr.rmse_m, "valid": tr.valid,
                                 "reinitialised": np.array(tr.reinitialised, np.int64),
                                 "object_id": tdoc["object_id"]})
        n = len(clouds)
        summary[tid] = {"object_id": tdoc["object_id"], "frames": n,
                        "valid": int(tr.valid.sum()), "reinitialised": tr.reinitialised,
                        "mean_fitness": round(float(np.mean(tr.fitness)), 4),
                        "segmentation_fps": round(n / (t1 - t0), 2),
                        "tracking_fps": round(n / (t2 - t1), 2)}
    report = atomic_write_json(out / "objects.json", summary)
    return {"report": report, "summary": summary}
