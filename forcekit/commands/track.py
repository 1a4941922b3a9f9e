"""``forcekit track-objects``, ``fit-bodies``, ``fuse-imu``, ``label`` and ``track``
(all four): print what :mod:`processing.tracking.pipeline` returns."""

from __future__ import annotations

from forcekit.cli import Command
from processing.tracking.body_stage import FitBodiesConfig, FuseConfig, LabelConfig
from processing.tracking.pipeline import (
    TrackConfig,
    run_fit_bodies,
    run_fuse,
    run_label,
    run_track,
    run_track_objects,
)
from processing.tracking.stage import TrackObjectsConfig


def _print(res: dict) -> None:
    print(res["report"].summary())
    for tid, row in res["summary"].items():
        print(f"  {tid}: " + ", ".join(f"{k} {v}" for k, v in row.items()))


def run_track_objects_command(cfg: TrackObjectsConfig) -> int:
    res = run_track_objects(cfg)
    _print(res)
    print(f"wrote {res['objects_report']} and tracked/<take>/object_track.npz, clouds.npz")
    return 0


def run_fit_bodies_command(cfg: FitBodiesConfig) -> int:
    _print(run_fit_bodies(cfg))
    print("wrote tracked/<take>/body_fit.npz")
    return 0


def run_fuse_command(cfg: FuseConfig) -> int:
    _print(run_fuse(cfg))
    print("wrote tracked/<take>/fused.npz")
    return 0


def run_label_command(cfg: LabelConfig) -> int:
    res = run_label(cfg)
    _print(res)
    print(f"wrote {res['out']}/sequences/<take>.npz, {res['tracking_report']} and "
          f"{res['plot']}")
    return 0


def run_track_command(cfg: TrackConfig) -> int:
    res = run_track(cfg)
    for stage in ("track-objects", "fit-bodies", "fuse-imu", "label"):
        _print(res[stage])
    print("seconds per stage: " + ", ".join(f"{k} {v}" for k, v in res["seconds"].items()))
    print(f"wrote {res['label']['out']} (processed dataset), {res['label']['tracking_report']} and "
          f"{res['label']['plot']}")
    return 0


COMMANDS = [
    Command(("track-objects",), TrackObjectsConfig, run_track_objects_command,
            "track each take's object against its template (fused depth, ICP, "
            "lost-track re-initialisation)"),
    Command(("fit-bodies",), FitBodiesConfig, run_fit_bodies_command,
            "fit the body model to each frame's human points (point-to-surface, IMU "
            "orientations, pose prior, smoothness; torch, batched)"),
    Command(("fuse-imu",), FuseConfig, run_fuse_command,
            "fuse the suit's motion with the body fits (translation, heading and per-joint "
            "corrections)"),
    Command(("label",), LabelConfig, run_label_command,
            "contacts, actions, forces and resistance on the fused bodies; write the "
            "processed sequences with a per-frame quality record and report"),
    Command(("track",), TrackConfig, run_track_command,
            "track-objects, fit-bodies, fuse-imu and label in one go"),
]
