"""The tracking pipeline as library code: ``track-objects``, ``fit-bodies``, ``fuse-imu``
and ``label``, each a stage run by :func:`core.runner.run_stage`, and :func:`run_track`,
all four in order. ``forcekit track ...`` prints what these return."""

from __future__ import annotations

import contextlib
import json
import time
from dataclasses import dataclass
from pathlib import Path

from core.atomic_io import atomic_write_json
from core.config import RunOptions, option, run_options
from core.runner import RunReport, process_pool, run_stage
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


def _run(stage, cfg, key: str = SUMMARY_KEY, pool=None) -> dict:
    """Run ``stage`` (on ``pool``'s processes where given: :func:`core.runner.process_pool`);
    its report and the per-take summaries (with frames per second)."""
    report: RunReport = run_stage(stage, cfg, pool=pool)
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


def run_track_objects(cfg: TrackObjectsConfig, pool=None) -> dict:
    res = _run(TrackObjectsStage(), cfg, pool=pool)
    out = Path(cfg.out) if cfg.out else Path(cfg.session) / "tracked"
    res["objects_report"] = atomic_write_json(out / "objects.json", res["summary"])
    return res


def run_fit_bodies(cfg: FitBodiesConfig, pool=None) -> dict:
    return _run(FitBodiesStage(), cfg, pool=pool)


def run_fuse(cfg: FuseConfig, pool=None) -> dict:
    return _run(FuseStage(), cfg, pool=pool)


def run_label(cfg: LabelConfig, pool=None) -> dict:
    res = _run(LabelStage(class_maxima(cfg)), cfg, LABEL_SUMMARY, pool=pool)
    return {**res, **finish_labels(cfg, res["summary"])}


@dataclass
class TrackConfig:
    """Configuration of ``forcekit track``: track-objects, fit-bodies, fuse-imu, label.
    Takes run in parallel, one worker process per CPU unless ``--workers`` says otherwise
    (object tracking keeps open3d on one thread, so that a track is reproducible, and gets
    its parallelism from the takes: the standard evaluation session tracks at 11.7
    frames/s with two workers against 7.5 with one)."""

    session: Path = option(help="raw session folder, calibrated and synced")
    model: str = option("standin", "body model: standin, smpl, smplh")
    fit: BodyFitConfig = option(default_factory=BodyFitConfig, help="body fitting")
    fusion: FusionConfig = option(default_factory=FusionConfig, help="IMU fusion")
    run: RunOptions = run_options(workers=0)


def run_track(cfg: TrackConfig) -> dict:
    common = {"session": cfg.session, "run": cfg.run}
    steps = [
        ("track-objects", run_track_objects, TrackObjectsConfig(**common)),
        ("fit-bodies", run_fit_bodies, FitBodiesConfig(**common, model=cfg.model, fit=cfg.fit)),
        ("fuse-imu", run_fuse, FuseConfig(**common, model=cfg.model, fusion=cfg.fusion)),
        ("label", run_label, LabelConfig(**common, model=cfg.model)),
    ]
    out, times = {}, {}
    with contextlib.ExitStack() as stack:
        pool = None
        if cfg.run.executor == "local":
            # the four stages on the same worker processes: they start and import their
            # libraries once (each stage's own pool paid that four times: 1.5-3 s a stage)
            pool = stack.enter_context(process_pool(cfg.run.workers))
        for name, step, step_cfg in steps:
            t0 = time.perf_counter()
            out[name] = step(step_cfg, pool)
            times[name] = round(time.perf_counter() - t0, 3)
    out["seconds"] = times
    return out
