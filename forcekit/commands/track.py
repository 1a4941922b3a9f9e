"""``forcekit track-objects``, ``fit-bodies``, ``fuse-imu``, ``label`` and ``track``
(all four): the tracking stages wired to the runner."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from core.atomic_io import atomic_write_json
from core.config import executor_option, option
from forcekit.cli import Command
from forcekit.runner import RunReport, run_stage
from processing.tracking.body_fit import BodyFitConfig
from processing.tracking.body_stage import (
    LABEL_SUMMARY,
    FitBodiesConfig,
    FitBodiesStage,
    FuseConfig,
    FuseStage,
    LabelConfig,
    LabelStage,
    class_maxima,
    finish_labels,
)
from processing.tracking.fusion import FusionConfig
from processing.tracking.stage import TrackObjectsConfig, TrackObjectsStage
from processing.tracking.takes import SUMMARY_KEY, summaries


def _run(stage, cfg, key: str = SUMMARY_KEY) -> dict:
    """Run ``stage``; its report and the per-take summaries (with frames per second)."""
    report: RunReport = run_stage(stage, cfg, workers=cfg.workers, force=cfg.force,
                                  progress=cfg.progress)
    items = {it.id: it for it in stage.plan(cfg)}
    summary = summaries({k: it.outputs[0] for k, it in items.items()}, report.skipped, key)
    for tid, row in summary.items():
        seconds = _stamp_seconds(items[tid], stage.name)
        if "frames" in row and seconds:
            row["fps"] = round(row["frames"] / seconds, 2)
    return {"report": report, "summary": summary}


def _stamp_seconds(item, stage: str) -> float | None:
    try:
        return json.loads(item.stamp_path(stage).read_text()).get("seconds")
    except (OSError, ValueError):
        return None


def run_track_objects(cfg: TrackObjectsConfig) -> dict:
    res = _run(TrackObjectsStage(), cfg)
    out = Path(cfg.out) if cfg.out else Path(cfg.session) / "tracked"
    res["objects_report"] = atomic_write_json(out / "objects.json", res["summary"])
    return res


def run_fit_bodies(cfg: FitBodiesConfig) -> dict:
    return _run(FitBodiesStage(), cfg)


def run_fuse(cfg: FuseConfig) -> dict:
    return _run(FuseStage(), cfg)


def run_label(cfg: LabelConfig) -> dict:
    res = _run(LabelStage(class_maxima(cfg)), cfg, LABEL_SUMMARY)
    return {**res, **finish_labels(cfg, res["summary"])}


@dataclass
class TrackConfig:
    """Configuration of ``forcekit track``: track-objects, fit-bodies, fuse-imu, label."""

    session: Path = option(help="raw session folder, calibrated and synced")
    model: str = option("standin", "body model: standin, smpl, smplh")
    fit: BodyFitConfig = option(default_factory=BodyFitConfig, help="body fitting")
    fusion: FusionConfig = option(default_factory=FusionConfig, help="IMU fusion")
    workers: int = option(1, "parallel worker processes (one take each)", affects_output=False)
    executor: str = executor_option()
    force: bool = option(False, "rerun every stage even when up to date", affects_output=False)
    progress: bool = option(True, "show progress bars", affects_output=False)


def run_track(cfg: TrackConfig) -> dict:
    common = {"session": cfg.session, "workers": cfg.workers, "executor": cfg.executor,
              "force": cfg.force,
              "progress": cfg.progress}
    steps = [
        ("track-objects", run_track_objects, TrackObjectsConfig(**common)),
        ("fit-bodies", run_fit_bodies, FitBodiesConfig(**common, model=cfg.model, fit=cfg.fit)),
        ("fuse-imu", run_fuse, FuseConfig(**common, model=cfg.model, fusion=cfg.fusion)),
        ("label", run_label, LabelConfig(**common, model=cfg.model)),
    ]
    out, times = {}, {}
    for name, step, step_cfg in steps:
        t0 = time.perf_counter()
        out[name] = step(step_cfg)
        times[name] = round(time.perf_counter() - t0, 3)
    out["seconds"] = times
    return out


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
