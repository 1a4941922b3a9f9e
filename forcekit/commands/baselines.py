"""``forcekit train | predict | online | baselines``: the shipped methods."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from baselines.common.trainer import TrainConfig
from baselines.methods import METHODS
from benchmark import registry
from core.atomic_io import atomic_save_npz, atomic_write_json, atomic_write_text
from core.config import option
from forcekit.cli import Command

METHOD_HELP = "method: " + " | ".join(METHODS)


@dataclass
class TrainCommandConfig:
    """Configuration of ``forcekit train``."""

    method: str = option(help=METHOD_HELP, positional=True)
    data: Path = option(help="processed dataset folder with splits.json")
    out: Path = option(help="checkpoint to write (.pt)")
    split: str = option("train", "split to train on")
    train: TrainConfig = option(default_factory=TrainConfig, help="training")
    progress: bool = option(True, "show progress bars", affects_output=False)


def run_train(cfg: TrainCommandConfig) -> int:
    from baselines.common.trainer import train_and_save
    from baselines.methods import method
    from benchmark.data import Dataset

    b = train_and_save(method(cfg.method), Dataset(cfg.data), cfg.out, cfg.split, cfg.train,
                       cfg.progress)
    i = b.info
    print(f"trained {cfg.method} on {i['sequences']} sequences ({i['samples']} samples at "
          f"{i['model_fps']:g} Hz) in {i['seconds']} s; loss {i['loss'][0]:.4f} -> "
          f"{i['loss'][-1]:.4f}; checkpoint {cfg.out}")
    return 0


@dataclass
class PredictConfig:
    """Configuration of ``forcekit predict`` (offline protocol)."""

    method: str = option(help=METHOD_HELP, positional=True)
    checkpoint: Path = option(help="checkpoint from forcekit train")
    data: Path = option(help="processed dataset folder with splits.json")
    out: Path = option(help="submission .npz to write")
    split: str = option("test", "split to predict")
    seed: int = option(0, "seed of the sampling noise")
    batch: int = option(120, "episodes rolled out together", affects_output=False)
    progress: bool = option(True, "show progress bars", affects_output=False)


def _roll_out(cfg, episodes_of, protocol: str, split: str):
    """Load the checkpoint, roll it out on ``episodes_of(dataset)``, write the submission."""
    from baselines.common import checkpoint
    from baselines.common.rollout import rollout_arrays
    from benchmark.data import Dataset

    ds = Dataset(cfg.data)
    bundle = checkpoint.load(cfg.checkpoint, cfg.method)
    eps = episodes_of(ds)
    arrays = rollout_arrays(bundle, ds, eps, protocol, cfg.seed, cfg.batch,
                            _meta(bundle, split), cfg.progress)
    return atomic_save_npz(cfg.out, arrays), len(eps)


def predict_offline(cfg: PredictConfig):
    from benchmark.controller import offline_episode

    return _roll_out(cfg, lambda ds: [offline_episode(s) for s in ds.sequences(cfg.split)],
                     "offline", cfg.split)


def _meta(bundle, split: str) -> dict[str, str]:
    return {"split": split, "baseline": "true", "paper": bundle.spec.paper,
            "description": bundle.spec.description,
            "data_hash": bundle.info.get("data_hash", ""),
            "code_version": bundle.info.get("code_version", "")}


def run_predict(cfg: PredictConfig) -> int:
    path, n = predict_offline(cfg)
    print(f"wrote {path}: {cfg.method}, offline, {n} sequences of split {cfg.split!r}")
    return 0


@dataclass
class OnlineConfig:
    """Configuration of ``forcekit online`` (online protocol)."""

    method: str = option(help=METHOD_HELP, positional=True)
    checkpoint: Path = option(help="checkpoint from forcekit train")
    trials: Path = option(help="trial specs (forcekit benchmark trials)")
    data: Path = option(help="processed dataset folder (the trials' object meshes)")
    out: Path = option(help="submission .npz to write")
    seed: int = option(0, "seed of the sampling noise")
    batch: int = option(120, "trials rolled out together", affects_output=False)
    progress: bool = option(True, "show progress bars", affects_output=False)


def predict_online(cfg: OnlineConfig):
    from benchmark.controller import online_episode
    from benchmark.protocols import read_trials

    trials = read_trials(cfg.trials).trials
    return _roll_out(cfg, lambda ds: [online_episode(t) for t in trials], "online", "online")


def run_online(cfg: OnlineConfig) -> int:
    path, n = predict_online(cfg)
    print(f"wrote {path}: {cfg.method}, online, {n} trials")
    return 0


@dataclass
class BaselinesConfig:
    """Configuration of ``forcekit baselines``."""

    data: Path = option(help="processed dataset folder with splits.json")
    out: Path = option(Path("baselines_out"), "checkpoints, submissions and reports")
    results: Path | None = option(None, "also write results.json and RESULTS.md here "
                                  "(default: in --out)")
    methods: list[str] = option(default_factory=lambda: list(METHODS),
                                help="methods to train and score")
    train: TrainConfig = option(default_factory=lambda: TrainConfig(epochs=4),
                                help="training (small by default)")
    seed: int = option(0, "seed of the sampling noise at run time")
    progress: bool = option(True, "show progress bars", affects_output=False)


OFFLINE_KEYS = registry.keys("offline")
ONLINE_KEYS = registry.keys("online")


def run_baselines(cfg: BaselinesConfig) -> int:
    from baselines.common.trainer import train_and_save
    from baselines.methods import method
    from benchmark.data import Dataset
    from benchmark.protocols import write_trials
    from benchmark.report import write_reports
    from benchmark.scoring import online_trials, score

    ds = Dataset(cfg.data)
    out = Path(cfg.out)
    trials = write_trials(online_trials(ds), out / "trials.json")
    results, scores = {}, []
    for name in cfg.methods:
        spec = method(name)
        slug = name.replace("+", "-plus")
        ckpt = out / "checkpoints" / f"{slug}.pt"
        t0 = time.perf_counter()
        bundle = train_and_save(spec, ds, ckpt, "train", cfg.train, cfg.progress)
        t_train = time.perf_counter() - t0
        off, _ = predict_offline(PredictConfig(name, ckpt, cfg.data, out / "submissions" /
                                               f"{slug}_offline.npz", "test", cfg.seed,
                                               progress=cfg.progress))
        on, _ = predict_online(OnlineConfig(name, ckpt, trials, cfg.data, out / "submissions" /
                                            f"{slug}_online.npz", cfg.seed,
                                            progress=cfg.progress))
        s_off, s_on = score(off, cfg.data), score(on, cfg.data)
        scores += [s_off, s_on]
        results[name] = {"offline": {k: s_off.get(k) for k in OFFLINE_KEYS},
                         "online": {k: s_on.get(k) for k in ONLINE_KEYS},
                         "training": {"seconds": round(t_train, 1),
                                      "samples": bundle.info["samples"],
                                      "final_loss": bundle.info["loss"][-1],
                                      "data_hash": bundle.info["data_hash"]}}
        print(f"{name:<20} offline MPJPE {s_off['mpjpe_cm']:.1f} cm, foot slide "
              f"{_num(s_off['foot_slide_cm'])} cm/step | online success "
              f"{s_on['success_rate_pct']:.0f} %, feasibility "
              f"{_num(s_on['force_feasibility_pct'])} % | trained in {t_train:.0f} s")
    paths = write_reports(scores, out / "report")
    dest = Path(cfg.results) if cfg.results is not None else out
    settings = {"data": str(cfg.data), "train": asdict(cfg.train), "seed": cfg.seed,
                "sequences": {s: len(ds.split(s)) for s in ("train", "test")},
                "code_version": _code_version()}
    atomic_write_json(dest / "results.json", results)
    atomic_write_text(dest / "RESULTS.md", results_markdown(results, settings))
    print(f"results: {dest / 'results.json'}, {dest / 'RESULTS.md'}; report: "
          f"{paths['markdown']}")
    return 0


def _num(v) -> str:
    return "–" if v is None else f"{v:.0f}"


def _code_version() -> str:
    from core.provenance import code_version

    return code_version()


def results_markdown(results: dict, settings: dict) -> str:
    """The offline and online tables of ``results`` (method -> scores), with settings."""
    def fmt(v):
        return "–" if v is None else (f"{v:.3f}" if abs(v) < 1 else f"{v:.2f}")

    lines = ["# Baseline results", "",
             "Produced by `make baselines RESULTS=baselines` (`forcekit baselines`); "
             "every method trained from scratch on the train split and scored on the "
             "held-out test split (offline) and the 120 online trials.", "",
             "## Data and settings", "", "```json", json.dumps(settings, indent=2), "```", ""]
    for proto, keys in (("offline", OFFLINE_KEYS), ("online", ONLINE_KEYS)):
        lines += [f"## {proto.capitalize()} protocol", "",
                  "| method | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
        for name, r in results.items():
            lines.append(f"| {name} | " + " | ".join(fmt(r[proto][k]) for k in keys) + " |")
        lines.append("")
    lines += ["Mesh metrics (non-collision, penetration) are empty: the baselines predict "
              "joints, not body-model parameters. Each metric is defined in "
              "docs/submitting.md (benchmark/registry.py).", ""]
    return "\n".join(lines)


COMMANDS = [
    Command(("train",), TrainCommandConfig, run_train,
            "train a shipped method (FORCE, its ablations, NSM, SAMP, InterDiff) on a split"),
    Command(("predict",), PredictConfig, run_predict,
            "roll a trained method out on a split (offline protocol) into a submission"),
    Command(("online",), OnlineConfig, run_online,
            "roll a trained method out on the online trials into a submission"),
    Command(("baselines",), BaselinesConfig, run_baselines,
            "train, predict and score every shipped method; results.json + RESULTS.md"),
]
