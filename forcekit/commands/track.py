"""``forcekit fit-bodies``, ``fuse-imu``, ``label`` and ``track`` (all four tracking stages)."""

from __future__ import annotations

from forcekit.cli import Command
from processing.tracking.body_stage import (
    FitBodiesConfig,
    FuseConfig,
    LabelConfig,
    TrackConfig,
    run_fit_bodies,
    run_fuse,
    run_label,
    run_track,
)


def _print(stage: str, summary: dict) -> None:
    for tid, row in summary.items():
        text = ", ".join(f"{k} {v}" for k, v in row.items())
        print(f"  {stage} {tid}: {text}")


def run_fit_bodies_command(cfg: FitBodiesConfig) -> int:
    _print("fit-bodies", run_fit_bodies(cfg)["summary"])
    print("wrote tracked/<take>/body_fit.npz")
    return 0


def run_fuse_command(cfg: FuseConfig) -> int:
    _print("fuse-imu", run_fuse(cfg)["summary"])
    print("wrote tracked/<take>/fused.npz")
    return 0


def run_label_command(cfg: LabelConfig) -> int:
    res = run_label(cfg)
    _print("label", res["summary"])
    print(f"wrote {res['out']}/sequences/<take>.npz, {res['report']} and {res['plot']}")
    return 0


def run_track_command(cfg: TrackConfig) -> int:
    res = run_track(cfg)
    for stage in ("track-objects", "fit-bodies", "fuse-imu", "label"):
        _print(stage, res[stage]["summary"])
    print("seconds per stage: " + ", ".join(f"{k} {v}" for k, v in res["seconds"].items()))
    print(f"wrote {res['label']['out']} (processed dataset), {res['label']['report']} and "
          f"{res['label']['plot']}")
    return 0


COMMANDS = [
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
