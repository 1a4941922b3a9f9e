"""``forcekit train | predict | online | baselines``: the shipped methods."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from baselines.common.trainer import TrainConfig
from baselines.methods import METHODS
from baselines.stage import BaselinesConfig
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


CLAIMS = (("offline", "mpjpe_cm"), ("offline", "non_collision_pct"),
          ("offline", "foot_slide_cm"), ("online", "success_rate_pct"),
          ("online", "execution_time_s"))
"""The paper's orderings checked: FORCE better than each baseline on these."""
BASELINE_NAMES = ("nsm", "samp", "interdiff")


def run_baselines(cfg: BaselinesConfig) -> int:
    """Run the baselines stage (resumable), then collect every finished method's
    scores into results.json, RESULTS.md, the report and the paper's Figure 5."""
    from baselines.stage import BaselinesStage, read_scores
    from benchmark.data import Dataset
    from benchmark.protocols import write_trials
    from benchmark.scoring import online_trials
    from core.errors import StageError
    from forcekit.runner import run_stage

    start = time.perf_counter()
    ds = Dataset(cfg.data)
    out = Path(cfg.out)
    trials = online_trials(ds)
    trials_path = out / "trials.json"
    if not trials_path.exists() or json.loads(trials_path.read_text()) != trials.to_json():
        write_trials(trials, trials_path)
    failed = {}
    try:
        report = run_stage(BaselinesStage(trials_path), cfg, workers=1, force=cfg.rerun,
                           progress=cfg.progress)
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
        _write_results(cfg, ds, scores, trials, time.perf_counter() - start)
    for name, why in sorted(failed.items()):
        print(f"FAILED {name}: {why.splitlines()[0]}")
    return 1 if failed else 0


def _paired(out: Path, data: Path, a: str, b: str, protocol: str) -> dict:
    from baselines.stage import slug
    from benchmark.scoring import compare

    sub = out / "submissions"
    return compare(sub / f"{slug(a)}_{protocol}.npz", sub / f"{slug(b)}_{protocol}.npz",
                   data)["metrics"]


def _findings(cfg: BaselinesConfig, scores: dict) -> tuple[list[str], dict]:
    """The paper's orderings, each as FORCE - baseline with its paired 95 % interval."""
    from benchmark import registry

    notes, pairs = [], {}
    if "force" not in scores:
        return notes, pairs
    for b in (n for n in BASELINE_NAMES if n in scores):
        for proto in ("offline", "online"):
            m = _paired(Path(cfg.out), Path(cfg.data), "force", b, proto)
            pairs[f"force-vs-{b}/{proto}"] = m
            for p, key in CLAIMS:
                if p != proto or m.get(key, {}).get("difference") is None:
                    continue
                d, ci = m[key]["difference"], m[key]["ci95"]
                lower = registry.BY_KEY[key].direction == "lower"
                holds = ci is not None and None not in ci and (ci[1] < 0 if lower else ci[0] > 0)
                notes.append(f"FORCE vs {b}, {proto} {key}: difference {d:+.2f} "
                             f"[{_num(ci and ci[0], 2)}, {_num(ci and ci[1], 2)}] — "
                             + ("FORCE better (interval excludes 0)" if holds else
                                "the paper's ordering does NOT hold here"))
    div = {n: s["online"].get("diversity") for n, s in scores.items()}
    data_div = (scores["force"]["online"].get("dataset") or {}).get("diversity")
    if data_div is not None and div.get("force") is not None:
        gaps = {n: abs(v - data_div) for n, v in div.items() if v is not None}
        best = min(gaps, key=gaps.get)
        notes.append(f"online diversity closest to the data's ({data_div:.3f} m): {best} "
                     f"({div[best]:.3f}); FORCE {div['force']:.3f}")
    return notes, pairs


def _write_results(cfg: BaselinesConfig, ds, scores: dict, trials, seconds: float) -> None:
    from baselines.plots import pearson, plot_com_resistance
    from baselines.report import com_series, results_doc, results_markdown
    from baselines.stage import slug
    from benchmark.report import write_reports

    out = Path(cfg.out)
    notes, pairs = _findings(cfg, scores)
    fig5 = None
    if "force" in scores:
        sub = out / "submissions"
        series = com_series(ds, sub / f"{slug('force')}_offline.npz",
                            sub / f"{slug('force')}_online.npz", trials.trials)
        labelled = {"data (all sequences)": series["data"],
                    "FORCE, test split (offline)": series["offline"],
                    "FORCE, online trials": series["online"]}
        fig5 = plot_com_resistance(labelled, out / "figure5_com_resistance.png")
        for label, (r, c) in labelled.items():
            rr = pearson(r, c)
            notes.append(f"CoM shift against resistance, {label}: Pearson r = "
                         f"{'–' if rr is None else f'{rr:.2f}'} (paper's Figure 5: rises)")
    paths = write_reports([s[p] for s in scores.values() for p in ("offline", "online")],
                          out / "report")
    dest = Path(cfg.results) if cfg.results is not None else out
    settings = {"data": str(cfg.data), "train": asdict(cfg.train), "seed": cfg.seed,
                "sequences": {s: len(ds.split(s)) for s in ("train", "val", "test")
                              if _has_split(ds, s)},
                "code_version": _code_version(), "wall_seconds_this_run": round(seconds, 1)}
    doc = {"settings": settings, "methods": results_doc(scores), "paired": pairs,
           "findings": notes}
    atomic_write_json(dest / "results.json", doc)
    atomic_write_text(dest / "RESULTS.md", results_markdown(scores, settings, notes))
    print(f"results: {dest / 'results.json'}, {dest / 'RESULTS.md'}; report: "
          f"{paths['markdown']}" + (f"; Figure 5: {fig5}" if fig5 else ""))


def _has_split(ds, name: str) -> bool:
    from baselines.stage import split_names

    return bool(split_names(ds, name))


def _num(v, digits: int = 0) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def _code_version() -> str:
    from core.provenance import code_version

    return code_version()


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
