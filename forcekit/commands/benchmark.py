"""``forcekit check-submission``, ``forcekit score``, ``forcekit benchmark trials|reference``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from benchmark import registry
from benchmark.controller import (
    ConstantVelocity,
    run_protocol,
)
from benchmark.data import Dataset
from benchmark.protocols import write_trials
from benchmark.report import write_reports
from benchmark.scoring import compare, online_trials, protocol_targets, score
from core.atomic_io import atomic_save_npz, atomic_write_json
from core.config import option
from core.errors import ConfigError
from forcekit.cli import Command


@dataclass
class CheckConfig:
    """Configuration of ``forcekit check-submission``."""

    file: Path = option(help="submission .npz", positional=True)
    data: Path | None = option(None, "dataset folder: also check the split's sequences "
                               "and frame counts")
    split: str = option("test", "split the submission is for (offline)")


def run_check(cfg: CheckConfig) -> int:
    from benchmark.checker import check_file
    from benchmark.scoring import dataset_num_betas

    if cfg.data is None:
        _, errors = check_file(cfg.file)
    else:  # what the server and the scorer check, in the same order
        ds = Dataset(cfg.data)
        _, errors = check_file(cfg.file, lambda p: protocol_targets(ds, p, cfg.split)[1],
                               None, num_betas=dataset_num_betas(ds))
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
    workers: int = option(0, "threads scoring the sequences or trials (0: one per CPU)")


def run_score(cfg: ScoreConfig) -> int:
    if cfg.workers < 0:
        raise ConfigError(f"--workers {cfg.workers}: expected 0 (one per CPU) or more")
    res = score(cfg.file, cfg.data, cfg.split, cfg.tolerance_m, cfg.workers or None)
    if cfg.json is not None:
        atomic_write_json(cfg.json, res)
    if cfg.report is not None:
        paths = write_reports([res], cfg.report)
        print("report: " + ", ".join(str(p) for p in paths.values()))
    summary = {}
    for m in registry.for_protocol(res["protocol"]):
        ci = res.get(f"{m.key}_ci95")
        summary[m.key] = res.get(m.key)
        if ci is not None:
            summary[f"{m.key}_ci95"] = ci
    print(json.dumps({"method": res["method"], "protocol": res["protocol"], **summary,
                      "dataset": res.get("dataset"), "seconds": res["seconds"]}, indent=2))
    return 0


@dataclass
class CompareConfig:
    """Configuration of ``forcekit compare``."""

    a: Path = option(help="submission A (.npz)", positional=True)
    b: Path = option(help="submission B (.npz), the same protocol", positional=True)
    data: Path = option(help="processed dataset folder with splits.json")
    split: str = option("test", "split to score against (offline protocol)")
    json: Path | None = option(None, "write the comparison as JSON here")
    resamples: int = option(1000, "bootstrap resamples")
    seed: int = option(0, "bootstrap seed")
    tolerance_m: float = option(0.02, "penetration tolerance (m)")


def _fmt(v) -> str:
    return "–" if v is None else f"{v:.3f}"


def run_compare(cfg: CompareConfig) -> int:
    res = compare(cfg.a, cfg.b, cfg.data, cfg.split, cfg.tolerance_m, cfg.resamples, cfg.seed)
    if cfg.json is not None:
        atomic_write_json(cfg.json, res)
    print(f"A: {res['a']['method']} ({cfg.a})\nB: {res['b']['method']} ({cfg.b})\n"
          f"{res['protocol']}, {res['rows']} paired rows, 95 % bootstrap intervals "
          f"({cfg.resamples} resamples, seed {cfg.seed})")
    print(f"{'metric':<26}{'A':>10}{'B':>10}{'A - B':>10}  {'95 % interval':<22}verdict")
    for key, r in res["metrics"].items():
        m = registry.BY_KEY[key]
        ci = r["ci95"]
        verdict = ""
        if ci is not None and r["difference"] is not None and m.direction in ("lower", "higher"):
            if ci[0] > 0 or ci[1] < 0:
                better_a = (ci[1] < 0) == (m.direction == "lower")
                verdict = "A better" if better_a else "B better"
            else:
                verdict = "no clear difference"
        interval = "–" if ci is None else f"[{ci[0]:.3f}, {ci[1]:.3f}]"
        print(f"{key:<26}{_fmt(r['a']):>10}{_fmt(r['b']):>10}{_fmt(r['difference']):>10}  "
              f"{interval:<22}{verdict}")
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
    data: Path | None = option(None, "processed dataset folder with splits.json")
    inputs: Path | None = option(None, "instead of --data: a split's inputs package "
                                 "(forcekit download --split test --inputs; offline, "
                                 "constant-velocity only)")
    protocol: Literal["offline", "online"] = option("offline", "protocol to run")
    split: str = option("test", "split (offline)")
    out: Path = option(Path("submission.npz"), "submission to write")


def run_reference(cfg: ReferenceConfig) -> int:
    if cfg.inputs is not None:
        from benchmark.inputs import read_episodes

        if cfg.method != "constant-velocity" or cfg.protocol != "offline":
            raise ConfigError("--inputs runs the offline protocol of constant-velocity (the "
                              "ground-truth replay needs the ground truth)")
        episodes, ctl = read_episodes(cfg.inputs), ConstantVelocity()
        atomic_save_npz(cfg.out, run_protocol(ctl, episodes, "offline",
                                              {"reference": "true", "split": cfg.split}))
        print(f"wrote {cfg.out}: {ctl.name}, offline, {len(episodes)} episodes from "
              f"{cfg.inputs}")
        return 0
    if cfg.data is None:
        raise ConfigError("give --data (a processed dataset) or --inputs (an inputs package)")
    from benchmark.references import write_reference

    path, n = write_reference(cfg.method, Dataset(cfg.data), cfg.protocol, cfg.out, cfg.split)
    print(f"wrote {path}: {cfg.method}, {cfg.protocol}, {n} episodes")
    return 0


@dataclass
class InputsConfig:
    """Configuration of ``forcekit benchmark inputs``."""

    data: Path = option(help="processed dataset folder with splits.json")
    split: str = option("test", "split whose inputs package to write")


def run_inputs(cfg: InputsConfig) -> int:
    from benchmark.inputs import package_files, package_name, write_inputs

    manifest = write_inputs(cfg.data, cfg.split)
    files = package_files(cfg.data, package_name(cfg.split))
    print(f"inputs package {package_name(cfg.split)}: {len(files)} files "
          f"({sum(f['size'] for f in files) / 2**20:.1f} MB), manifest {manifest}")
    return 0


COMMANDS = [
    Command(("check-submission",), CheckConfig, run_check,
            "check a benchmark submission; exit 1 naming every problem"),
    Command(("score",), ScoreConfig, run_score,
            "score a submission against a split or the online trials; JSON and reports"),
    Command(("compare",), CompareConfig, run_compare,
            "paired difference of every metric between two submissions, with 95-percent intervals"),
    Command(("benchmark", "trials"), TrialsConfig, run_trials,
            "write the online protocol's 120 trial specs (JSON)"),
    Command(("benchmark", "inputs"), InputsConfig, run_inputs,
            "write a split's inputs package (control signals, no body motion) for download"),
    Command(("benchmark", "reference"), ReferenceConfig, run_reference,
            "run a reference method (ground-truth replay, constant velocity) to a submission"),
]
