"""Stage ``track-objects``: the object of every take tracked against its template.

Per take, ``<tracked>/<take>/object_track.npz``: ``device_time_us`` (T,),
``world_from_object`` (T, 4, 4) in the calibrated world (NaN before the object is
found), ``fitness`` (T,), ``rmse_m`` (T,), ``valid`` (T,), ``reinitialised``
(frames where the object was looked for again) and a JSON ``summary``; and
``clouds.npz``, the fused foreground of every frame (``points`` (N, 3) float32,
metres, calibrated world; frame k is ``points[offsets[k]:offsets[k + 1]]``),
which body fitting reads instead of fusing the depth again. A take.json may
carry ``object_keypoints`` (``object``: template points, ``world``: where they lie
in the calibrated world in the first frame; three or more) to start the track
from. Run by
:mod:`core.runner` (skips up-to-date takes, resumes after a kill).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.atomic_io import atomic_save_npz
from core.config import RunOptions, option, run_options
from core.errors import SchemaError
from core.stage import WorkItem
from processing.tracking.object_track import ObjectTrackConfig, open3d_threads, track_object
from processing.tracking.prefetch import ahead
from processing.tracking.segment import fused_clouds, load_rig
from processing.tracking.takes import (
    SUMMARY_KEY,
    object_mesh,
    object_mesh_path,
    session_doc,
    session_takes,
)

OBJECT_TRACK = "object_track.npz"
CLOUDS = "clouds.npz"


@dataclass
class TrackObjectsConfig:
    """Configuration of ``forcekit track-objects``."""

    session: Path = option(help="raw session folder, calibrated")
    out: Path | None = option(None, "tracked folder (default <session>/tracked)")
    voxel_m: float = option(0.01, "voxel size of the fused clouds (m)")
    run: RunOptions = run_options(workers=0)


def read_clouds(path: Path) -> list[np.ndarray]:
    """The per-frame clouds of a ``clouds.npz``: T arrays (N_k, 3) float64, metres."""
    with np.load(path, allow_pickle=False) as z:
        pts, off = z["points"].astype(np.float64), z["offsets"]
    return [pts[a:b] for a, b in zip(off[:-1], off[1:], strict=True)]


class TrackObjectsStage:
    name = "track-objects"
    version = "7"  # 6: the backward pass; 7: one open3d thread, searches back off, a wrong
    # forward track dropped where the backward pass finds the object elsewhere

    def plan(self, cfg: TrackObjectsConfig) -> list[WorkItem]:
        session = Path(cfg.session)
        rig = session / "calibrated" / "rig.json"
        load_rig(session)  # a clear error before any work when uncalibrated
        return [WorkItem(t.id, [t.dir / "take.json", rig, object_mesh_path(
            session, t.doc["object_id"])], [t.out / OBJECT_TRACK, t.out / CLOUDS],
            {"take": str(t.dir)}) for t in session_takes(session, cfg.out)]

    def process(self, item: WorkItem, cfg: TrackObjectsConfig) -> None:
        session = Path(cfg.session)
        tdir = Path(item.params["take"])
        tdoc = json.loads((tdir / "take.json").read_text())
        background = session / session_doc(session).get("background", "background")
        keys = tdoc.get("object_keypoints")
        keypoints = None
        if keys is not None:
            keypoints = (np.asarray(keys["object"], float), np.asarray(keys["world"], float))
            if keypoints[0].shape != keypoints[1].shape or keypoints[0].shape[0] < 3:
                raise SchemaError(tdir / "take.json", "object_keypoints", "as many world "
                                  "points as object points, three or more",
                                  f"{len(keypoints[0])} object and {len(keypoints[1])} world "
                                  "points")
        mesh = object_mesh(session, tdoc["object_id"])
        stamps, clouds = [], []
        track_cfg = ObjectTrackConfig()

        def frames():
            for _, t_us, pts in ahead(fused_clouds(tdir, load_rig(session), background,
                                                   cfg.voxel_m)):
                stamps.append(t_us)
                clouds.append(pts)
                yield pts

        with open3d_threads(track_cfg.threads):  # the voxel filter's point order as well
            tr = track_object(frames(), mesh, track_cfg, keypoints)
        summary = {"object_id": tdoc["object_id"], "frames": len(clouds),
                   "valid": int(tr.valid.sum()), "reinitialised": tr.reinitialised,
                   "mean_fitness": round(float(np.mean(tr.fitness)), 4)}
        # stored: deflate shrinks the points (float noise) by 7 % in 0.65 s per 5 s take
        atomic_save_npz(item.outputs[1], {
            "points": np.concatenate(clouds).astype(np.float32),
            "offsets": np.cumsum([0] + [len(c) for c in clouds]).astype(np.int64)},
            compress=False)
        atomic_save_npz(item.outputs[0], {
            "device_time_us": np.array(stamps, np.int64), "world_from_object": tr.poses,
            "fitness": tr.fitness, "rmse_m": tr.rmse_m, "valid": tr.valid,
            "reinitialised": np.array(tr.reinitialised, np.int64),
            "object_id": tdoc["object_id"], SUMMARY_KEY: json.dumps(summary)})
