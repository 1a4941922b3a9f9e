"""``forcekit check-submission``, ``forcekit score``, ``forcekit benchmark trials|reference``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from benchmark.checker import check_against, load_submission
from benchmark.controller import (
    ConstantVelocity,
    GroundTruthReplay,
    offline_episode,
    online_episode,
    run_protocol,
)
from benchmark.data import Dataset
from benchmark.protocols import write_trials
from benchmark.report import write_reports
from benchmark.scoring import online_trials, protocol_targets, score
from core.atomic_io import atomic_save_npz, atomic_write_json
from core.config import option
from forcekit.cli import Command


@dataclass
class CheckConfig:
    """Configuration of ``forcekit check-submission``."""

    file: Path = option(help="submission .npz", positional=True)
    data: Path | None = option(None, "dataset folder: also check the split's sequences "
                               "and frame counts")
    split: str = option("test", "split the submission is for (offline)")


def run_check(cfg: CheckConfig) -> int:
    data, errors = load_submission(cfg.file)
    if cfg.data is not None and not errors:
        protocol = str(data["meta/protocol"])
        _, expected = protocol_targets(Dataset(cfg.data), protocol, cfg.split)
        errors = check_against(data, cfg.file, expected, protocol)
    for e in errors:
        print(f"problem: {e.message()}")
    print(f"{cfg.file}: " + (f"{len(errors)} problem(s)" if errors else "valid submission"))
    return 1 if errors else 0


@dataclass
class ScoreConfig:
    """Configuration of ``forcekit score``."""

    file: Path = option(help="submission .npz", positional=True)
    data: Path = option(help="processed dataset folder with splits.json")
    split: str = option("test", "split to score against (offline protocol)")
    json: Path | None = option(None, "write the scores as JSON here")
    report: Path | None = option(None, "write report.md / report.html / report.png here")
    tolerance_m: float = option(0.02, "penetration tolerance (m)")


def run_score(cfg: ScoreConfig) -> int:
    res = score(cfg.file, cfg.data, cfg.split, cfg.tolerance_m)
    if cfg.json is not None:
        atomic_write_json(cfg.json, res)
    if cfg.report is not None:
        paths = write_reports([res], cfg.report)
        print("report: " + ", ".join(str(p) for p in paths.values()))
    keys = ("mpjpe_cm", "mpjpe_root_relative_cm", "non_collision_pct", "penetration_cm",
            "foot_slide_cm", "diversity", "success_rate_pct", "execution_time_s",
            "force_feasibility_pct", "com_resistance_r")
    print(json.dumps({"method": res["method"], "protocol": res["protocol"],
                      **{k: res[k] for k in keys if k in res}, "seconds": res["seconds"]},
                     indent=2))
    return 0


@dataclass
class TrialsConfig:
    """Configuration of ``forcekit benchmark trials``."""

    data: Path = option(help="processed dataset folder")
    out: Path = option(Path("trials.json"), "trial specs to write")


def run_trials(cfg: TrialsConfig) -> int:
    trials = online_trials(Dataset(cfg.data))
    write_trials(trials, cfg.out)
    print(f"wrote {len(trials.trials)} online trials (seed {trials.seed}) to {cfg.out}")
    return 0


@dataclass
class ReferenceConfig:
    """Configuration of ``forcekit benchmark reference``."""

    method: Literal["gt-replay", "constant-velocity"] = option(help="reference method",
                                                              positional=True)
    data: Path = option(help="processed dataset folder with splits.json")
    protocol: Literal["offline", "online"] = option("offline", "protocol to run")
    split: str = option("test", "split (offline)")
    out: Path = option(Path("submission.npz"), "submission to write")


def run_reference(cfg: ReferenceConfig) -> int:
    ds = Dataset(cfg.data)
    ctl = GroundTruthReplay(ds) if cfg.method == "gt-replay" else ConstantVelocity()
    if cfg.protocol == "offline":
        episodes = [offline_episode(s) for s in ds.sequences(cfg.split)]
    else:
        episodes = [online_episode(t) for t in online_trials(ds).trials]
    atomic_save_npz(cfg.out, run_protocol(ctl, episodes, cfg.protocol,
                                          {"reference": "true", "split": cfg.split}))
    print(f"wrote {cfg.out}: {ctl.name}, {cfg.protocol}, {len(episodes)} episodes")
    return 0


COMMANDS = [
    Command(("check-submission",), CheckConfig, run_check,
            "check a benchmark submission; exit 1 naming every problem"),
    Command(("score",), ScoreConfig, run_score,
            "score a submission against a split or the online trials; JSON and reports"),
    Command(("benchmark", "trials"), TrialsConfig, run_trials,
            "write the online protocol's 120 trial specs (JSON)"),
    Command(("benchmark", "reference"), ReferenceConfig, run_reference,
            "run a reference method (ground-truth replay, constant velocity) to a submission"),
]
