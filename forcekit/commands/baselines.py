"""``forcekit train | predict | online | baselines``: the shipped methods."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from baselines.common.train_config import TrainConfig
from baselines.pack_stage import PackConfig
from baselines.pack_train_stage import PackTrainConfig
from baselines.stage import BaselinesConfig
from core.atomic_io import atomic_save_npz
from core.config import option
from forcekit.cli import Command

METHOD_HELP = "method (the list below; forcekit train --help)"


def _methods_help() -> str:
    from baselines.methods import methods_help

    return methods_help()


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
    device: str = option("cpu", "torch device of the network: cpu | cuda")
    progress: bool = option(True, "show progress bars", affects_output=False)


def _roll_out(cfg, episodes_of, protocol: str, split: str):
    """Load the checkpoint, roll it out on ``episodes_of(dataset)``, write the submission."""
    from baselines.common import checkpoint
    from baselines.common.rollout import rollout_arrays
    from benchmark.data import Dataset

    ds = Dataset(cfg.data)
    bundle = checkpoint.load(cfg.checkpoint, cfg.method)
    eps = episodes_of(ds)
    from baselines.common.trainer import resolve_device

    arrays = rollout_arrays(bundle, ds, eps, protocol, cfg.seed, cfg.batch,
                            _meta(bundle, split), cfg.progress, str(resolve_device(cfg.device)))
    return atomic_save_npz(cfg.out, arrays), len(eps)


def predict_offline(cfg: PredictConfig):
    from benchmark.inputs import offline_episodes

    return _roll_out(cfg, lambda ds: offline_episodes(ds, cfg.split), "offline", cfg.split)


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
    device: str = option("cpu", "torch device of the network: cpu | cuda")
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


def run_baselines(cfg: BaselinesConfig) -> int:
    """Run the baselines stage (resumable), then collect every finished method's
    scores into results.json, RESULTS.md, the report and the paper's Figure 5."""
    from baselines.stage import BaselinesStage, read_scores
    from benchmark.data import Dataset
    from benchmark.protocols import write_trials
    from benchmark.scoring import online_trials
    from core.errors import StageError
    from core.runner import run_stage

    start = time.perf_counter()
    ds = Dataset(cfg.data)
    out = Path(cfg.out)
    trials = online_trials(ds)
    trials_path = out / "trials.json"
    if not trials_path.exists() or json.loads(trials_path.read_text()) != trials.to_json():
        write_trials(trials, trials_path)
    failed = {}
    try:
        report = run_stage(BaselinesStage(trials_path), cfg)
    except StageError as err:
        report = err.report
        failed = report.failed
    print(report.summary())
    scores = read_scores(out, cfg.methods)
    for name, s in scores.items():
        off, on = s["offline"], s["online"]
        print(f"{name:<20} offline MPJPE {_num(off['mpjpe_cm'], 1)} cm, foot slide "
              f"{_num(off['foot_slide_cm'], 1)} cm/step, non-collision "
              f"{_num(off.get('non_collision_pct'), 1)} % | online success "
              f"{_num(on['success_rate_pct'], 1)} %, diversity {_num(on.get('diversity'), 3)}"
              f" | {s['training']['curve']['frames'][-1]:,} frames in "
              f"{s['training']['seconds']:.0f} s")
    if scores:
        from baselines.report import write_results

        paths = write_results(cfg, ds, scores, trials, time.perf_counter() - start)
        print(f"results: {paths['results']}, {paths['markdown']}; report: {paths['report']}"
              + (f"; Figure 5: {paths['figure5']}" if paths.get("figure5") else ""))
    for name, why in sorted(failed.items()):
        print(f"FAILED {name}: {why.splitlines()[0]}")
    return 1 if failed else 0


def run_pack(cfg: PackConfig) -> int:
    """Write a training pack (resumable through the stage runner's stamp)."""
    from baselines.common.pack import read_meta
    from baselines.pack_stage import PackStage
    from core.runner import run_stage

    report = run_stage(PackStage(), cfg)
    meta = read_meta(cfg.out)
    size = Path(cfg.out).stat().st_size / 2**20
    print(f"{report.summary()}\npack: {cfg.out} ({size:.1f} MiB): {len(meta['sequences'])} train "
          f"and {len(meta.get('val_sequences', []))} validation sequences of {meta['data']}, "
          f"training settings and phase autoencoder; train from it with forcekit "
          f"baselines-train --pack {cfg.out} --out DIR --device cuda")
    return 0


def run_pack_train(cfg: PackTrainConfig) -> int:
    """Train the methods from a pack (resumable: finished methods are kept)."""
    from baselines.pack_train_stage import PackTrainStage
    from core.errors import StageError
    from core.runner import run_stage

    stage = PackTrainStage()
    failed = {}
    try:
        report = run_stage(stage, cfg)
    except StageError as err:
        report, failed = err.report, err.report.failed
    print(report.summary())
    from baselines.common import checkpoint
    from baselines.stage import slug

    for name in cfg.methods:
        path = Path(cfg.out) / "checkpoints" / f"{slug(name)}.pt"
        if name in failed or not path.exists():
            continue
        i = checkpoint.load(path, name).info
        frames, loss = (i["curve"].get("frames") or [0])[-1], i["loss"] or [float("nan")]
        print(f"{name:<20} {frames:,} frames on {i['device']} in {i['seconds']:.0f} s "
              f"({i['frames_per_s']:,.0f} frames/s); loss {loss[0]:.4f} -> {loss[-1]:.4f}; "
              f"{path}")
    for name, why in sorted(failed.items()):
        print(f"FAILED {name}: {why.splitlines()[0]}")
    print(f"checkpoints: {Path(cfg.out) / 'checkpoints'}; roll out and score them with "
          f"forcekit baselines --data DATA --out {cfg.out}")
    return 1 if failed else 0


def _num(v, digits: int = 0) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def _code_version() -> str:
    from core.provenance import code_version

    return code_version()


COMMANDS = [
    Command(("train",), TrainCommandConfig, run_train,
            "train a shipped method (FORCE, its ablations, NSM, SAMP, InterDiff) on a split",
            _methods_help),
    Command(("predict",), PredictConfig, run_predict,
            "roll a trained method out on a split (offline protocol) into a submission",
            _methods_help),
    Command(("online",), OnlineConfig, run_online,
            "roll a trained method out on the online trials into a submission",
            _methods_help),
    Command(("baselines",), BaselinesConfig, run_baselines,
            "train, predict and score every shipped method; results.json + RESULTS.md"),
    Command(("baselines-pack",), PackConfig, run_pack,
            "write the baselines' training data, settings and phase autoencoder into one "
            "compact file (to train on a GPU machine)"),
    Command(("baselines-train",), PackTrainConfig, run_pack_train,
            "train the shipped methods from a training pack (numpy + torch only; --device "
            "cuda) into forcekit baselines' checkpoints folder", _methods_help),
]
