"""``forcekit baselines`` as a stage: one work item per method (train, roll out on the
test split and on the online trials, score both, draw the learning curve).

Each method's outputs are stamped by the stage runner, so a killed run goes on with
the methods not yet done, and a finished method is not retrained unless its data,
its training settings or this stage's version change. Every method gets the same
training budget (``train.budget_frames``) and seed.

Outputs under ``out``::

    checkpoints/<method>.pt           the trained method
    submissions/<method>_offline.npz  its test-split submission
    submissions/<method>_online.npz   its online-trials submission
    submissions/<method>_sweep.npz    the online trials at each added mass of the
                                      resistance sweep (``sweep_methods`` only; Figure 5)
    scores/<method>.json              both scores (95 % intervals), training record
    tables/<method>_offline.npz       its scoring rows (one per test sequence), and
    tables/<method>_online.npz        per online trial: what ``forcekit compare``
                                      pairs with another method's without rescoring
    curves/<method>.png               train and validation loss against frames seen
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from baselines.common.train_config import TrainConfig
from baselines.methods import comparison
from core.atomic_io import atomic_write_json
from core.config import RunOptions, option, run_options
from core.stage import WorkItem

DEFAULT_TRAIN = dict(budget_frames=400_000, batch_size=256, lr=3e-4, lr_min=1e-5,
                     pae_epochs=3)
"""``make baselines``' training, the same for every method: 400k frames (about 2.4
passes over the full release's train split at 30 Hz) at batch 256, sized so that the
nine methods train, roll out and score within 150 minutes on 2 cores (the throughput
behind it is in ``baselines/RESULTS.md``)"""


def slug(name: str) -> str:
    """A method's name as a file name (``nsm+`` -> ``nsm-plus``)."""
    return name.replace("+", "-plus")


@dataclass
class BaselinesConfig:
    """Configuration of ``forcekit baselines``."""

    data: Path = option(help="processed dataset folder with splits.json")
    out: Path = option(Path("baselines_out"), "checkpoints, submissions, scores, curves")
    results: Path | None = option(None, "also write results.json and RESULTS.md here "
                                  "(default: in --out)", affects_output=False)
    methods: list[str] = option(default_factory=comparison,
                                help="methods to train and score (default: the comparison's; "
                                "experiments when named)", affects_output=False)
    train: TrainConfig = option(default_factory=lambda: TrainConfig(**DEFAULT_TRAIN),
                                help="training (the same for every method)")
    seed: int = option(0, "seed of the sampling noise at run time")
    force_horizons_s: list[float] = option(
        default_factory=lambda: [0.5, 1.0],
        help="online, methods with a force: the horizons (s) a frame's force is ensembled "
        "over (the mean of the network's predictions for it made at most that long "
        "before); with several, the one that drives the object hardest "
        "(rollout.HORIZONS_S, rollout.strongest; stage 9 used 0.5 alone)")
    sweep_methods: list[str] = option(
        default_factory=lambda: ["force"],
        help="methods also rolled out on the online trials at each added mass of the "
        "resistance sweep (com_response.SWEEP_KG), for the paper's Figure 5",
        affects_output=False)
    merge: bool = option(False, "keep the methods of the results folder's results.json that "
                         "this run does not score (each recorded with the code and data it "
                         "was scored at) and RESULTS.md's analyses after its marker",
                         affects_output=False)
    run: RunOptions = run_options()


class BaselinesStage:
    """Train, predict and score each method (one item per method)."""

    name = "baselines"
    version = "12"
    """12: FORCE and force-no-contact see the task's resistance from the episode's first
    frame (``MethodSpec.resistance_known``; was: felt on contact frames only), and their
    mixture's gating sees the action and the resistance beside the phase
    (``MethodSpec.gate_inputs``), so their checkpoints retrain (FORCE seed 0: Figure 5's
    swept r 0.03 -> 0.48, online trials 0.07 -> 0.61; online success 93.3 -> 80.0 %);
    11: FORCE and its ablations train with scheduled sampling (``MethodSpec.scheduled``;
    their checkpoints retrain), and FORCE is also rolled out on the online trials with
    the resistance swept (``sweep_methods``, ``submissions/<method>_sweep.npz``) for the
    paper's Figure 5 (FORCE seed 0: 18.5 -> 9.4 cm offline MPJPE, 98.3 -> 93.3 % online);
    10: online, methods with a force ensemble each frame's force over 0.5 s and over
    1 s and take the one that drives the object hardest (``force_horizons_s``,
    ``rollout.strongest``; was 0.5 s alone): a network that predicts a lift late still
    starts the object (FORCE seeds 1-3: 81.7 / 66.7 / 90.0 -> 81.7 / 94.2 / 90.8 %
    online success; checkpoints are reused, only the rollouts change);
    9: the rollout's object-motion test sets an object at rest moving by the current
    frame's force and keeps it moving by the mean since it started (at most the 0.5 s
    window; ``rollout.gate_start``): in the data the static contact frames' force ramps
    up from zero, so the trailing mean let under half of the ground truth's objects
    start when they did; online, the force of a frame is the mean of the network's
    predictions for it made within the last 0.5 s (``rollout.ensemble_force``: a
    network at an object at rest predicts little force now and the lift 0.3-0.5 s
    ahead, as the data's static frames ramp up to it); methods without the physics
    encoding roll out as before (FORCE seed 1: 55.0 -> 81.7 % online success);
    8: FORCE sees and predicts its force in units of the episode's resistance
    (``features.force_unit``), and every method with a force has a fourth channel per
    force sample, the horizontal part's length (``features.force_features``: the data's
    push / pull directions spread over every angle and their mean is short); checkpoint
    format 4, so older checkpoints retrain;
    7: online, the approach blends 0.8 of the planned path into the root update (was
    0.5: objects 5-6 m away were not reached in 10 s); FORCE's fed-back force is 0 where no
    hand touches the object (as in the data), and during the interaction its force
    window's future samples are the planned force against the trial's resistance (as its
    trajectory window is the planned path); on one FORCE training: 61.7 -> 84.2 % online
    success (blend alone 72.5 %, force alone 71.7 %); 6: online, FORCE's IK first bends
    the upper body forward at the spine (up to LEAN_MAX_DEG) where the contact targets
    are beyond the arms' reach (two FORCE trainings at this code: 35.0 -> 62.5 % and
    37.5 -> 61.7 % online success); 5:
    online, the approach stops with the pelvis STOP_M from the object's surface (was:
    from its half-width, so a long box's broad side was out of reach); 4: online, the
    network feels the resistance only while a hand touches the object (as in the data)
    and the planner's interaction holds the trial's hands' future contacts; 3:
    object-relative interaction, observed contacts and reachable contact points
    (checkpoints of versions 2 to 7 were reused: same training)"""

    def __init__(self, trials: Path):
        self.trials = Path(trials)

    def plan(self, cfg: BaselinesConfig) -> list[WorkItem]:
        from baselines.common.rollout import check_horizons
        from baselines.methods import method
        from benchmark.data import Dataset

        ds = Dataset(cfg.data)
        root = Path(cfg.data)
        inputs = [root / "splits.json", self.trials]
        for split in ("train", cfg.train.val_split, "test"):
            inputs += [root / "sequences" / f"{n}.npz" for n in split_names(ds, split)]
        out = Path(cfg.out)
        items = []
        check_horizons(cfg.force_horizons_s)  # refused before any training, not after
        for name in cfg.sweep_methods:
            method(name)  # a mistyped name is refused, not silently left without a sweep
        for name in cfg.methods:
            method(name)  # an unknown name is a ConfigError before anything runs
            s = slug(name)
            sweep = [out / "submissions" / f"{s}_sweep.npz"] if name in cfg.sweep_methods \
                else []
            items.append(WorkItem(name, inputs, [
                out / "scores" / f"{s}.json", out / "checkpoints" / f"{s}.pt",
                out / "submissions" / f"{s}_offline.npz",
                out / "submissions" / f"{s}_online.npz", out / "curves" / f"{s}.png",
                out / "tables" / f"{s}_offline.npz", out / "tables" / f"{s}_online.npz",
                *sweep]))
        return items

    def process(self, item: WorkItem, cfg: BaselinesConfig) -> None:
        from baselines.com_response import sweep_trials
        from baselines.common import checkpoint
        from baselines.common.rollout import rollout_arrays
        from baselines.common.trainer import shared_pae, train
        from baselines.methods import method
        from baselines.plots import plot_curve
        from benchmark.controller import offline_episode, online_episode
        from benchmark.data import Dataset, legacy_split_hash, split_hash
        from benchmark.protocols import read_trials
        from benchmark.scoring import save_rows, score_table, targets_sha256
        from core.atomic_io import atomic_save_npz

        scores_path, ckpt, off_path, on_path, curve_path, off_rows, on_rows = item.outputs[:7]
        ds = Dataset(cfg.data)
        spec = method(item.id)
        t0 = time.perf_counter()
        data_hash = split_hash(ds, "train")
        bundle = reusable_checkpoint(ckpt, spec, {data_hash, legacy_split_hash(ds, "train")},
                                     cfg.train)
        if bundle is None:
            pae = shared_pae(ds, "train", cfg.train, Path(cfg.out) / "checkpoints",
                             cfg.run.progress)
            bundle = train(spec, ds, "train", cfg.train, cfg.run.progress, pae)
            t_train = time.perf_counter() - t0
            bundle.info["train_seconds"] = round(t_train, 1)  # with the shared PAE's
            checkpoint.save(bundle, ckpt)
        else:  # trained before with the same data and settings: only roll out and score
            t_train = float(bundle.info.get("train_seconds", bundle.info["seconds"]))
        meta = {"split": "test", "baseline": "true", "paper": spec.paper,
                "description": spec.description, "data_hash": data_hash,  # this data's
                "code_version": bundle.info["code_version"]}
        t1 = time.perf_counter()
        atomic_save_npz(off_path, rollout_arrays(
            bundle, ds, [offline_episode(s) for s in ds.sequences("test")], "offline",
            cfg.seed, meta=meta, progress=cfg.run.progress, device=cfg.train.device))
        trial_set = read_trials(self.trials)
        online = [(on_path, trial_set.trials)] + [
            (p, sweep_trials(trial_set.trials, trial_set.capacity_N)) for p in item.outputs[7:]]
        t_roll = None
        for path, trials in online:
            atomic_save_npz(path, rollout_arrays(
                bundle, ds, [online_episode(t) for t in trials], "online", cfg.seed,
                meta={**meta, "split": "online"}, progress=cfg.run.progress,
                device=cfg.train.device, horizons_s=tuple(cfg.force_horizons_s)))
            if t_roll is None:  # the comparison's rollouts, the sweep's apart
                t_roll = time.perf_counter() - t1
        bundle.net.cpu()
        t_sweep = time.perf_counter() - t1 - t_roll
        t2 = time.perf_counter()
        (s_off, t_off), (s_on, t_on) = (score_table(p, cfg.data) for p in (off_path, on_path))
        save_rows(s_off, t_off, cfg.data, off_rows)
        save_rows(s_on, t_on, cfg.data, on_rows)
        t_score = time.perf_counter() - t2
        info = bundle.info
        plot_curve(info["curve"], f"{item.id}: {info['sequences']} training sequences, "
                   f"{info['curve']['frames'][-1]:,} frames", curve_path)
        atomic_write_json(scores_path, {
            "method": item.id, "offline": s_off, "online": s_on,
            "training": {"seconds": round(t_train, 1), "motion_frames_per_s":
                         info["frames_per_s"], "samples": info["samples"],
                         "sequences": info["sequences"], "curve": info["curve"],
                         "final_loss": info["loss"][-1], "data_hash": data_hash,
                         "code_version": info["code_version"], "settings": info["train"],
                         "device": info["device"]},
            "scored_on": {"offline": targets_sha256(cfg.data, "offline", "test"),
                          "online": targets_sha256(cfg.data, "online")},
            "rollout_seconds": round(t_roll, 1), "scoring_seconds": round(t_score, 1),
            "sweep_seconds": round(t_sweep, 1)})


def reusable_checkpoint(path: Path, spec, data_hash: str | set[str], train_cfg: TrainConfig):
    """The checkpoint at ``path`` if it holds ``spec`` trained on the train split of
    hash ``data_hash`` (or any of a set: the split's hash and its legacy form,
    :func:`benchmark.data.legacy_split_hash`) with ``train_cfg``'s settings (so a change
    to the rollout or the scoring need not retrain); the device and thread count it
    trained with do not count (a GPU's checkpoint from ``forcekit baselines-train`` is
    reused); else None."""
    from dataclasses import asdict

    from baselines.common import checkpoint
    from core.errors import SchemaError

    if not Path(path).exists():
        return None
    try:
        bundle = checkpoint.load(path, spec.name)
    except SchemaError:  # another code version's layout: retrain
        return None
    same = (asdict(bundle.spec) == asdict(spec)
            and _settings(bundle.info.get("train") or {}) == _settings(asdict(train_cfg))
            and bundle.info.get("data_hash") in ({data_hash} if isinstance(data_hash, str)
                                                 else data_hash))
    return bundle if same else None


def _settings(train: dict) -> dict:
    """Training settings that decide what is learnt (not where or on how many threads);
    a setting a checkpoint predates counts at its default (what it trained with)."""
    from dataclasses import asdict

    full = {**asdict(TrainConfig()), **train}
    return {k: v for k, v in full.items() if k not in ("device", "threads")}


def split_names(ds, split: str) -> list[str]:
    """The sequence names of ``split``, or none where the dataset has no such split."""
    from core.errors import SchemaError

    if not split:
        return []
    try:
        return ds.split(split)
    except SchemaError:
        return []


def read_scores(out: Path, methods: list[str]) -> dict[str, dict]:
    """The finished methods' score files under ``out/scores``, in ``methods`` order."""
    res = {}
    for name in methods:
        p = Path(out) / "scores" / f"{slug(name)}.json"
        if p.exists():
            res[name] = json.loads(p.read_text())
    return res
