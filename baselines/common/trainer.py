"""Training a method on a processed dataset's split.

One trainer for every method: the phase autoencoder first (its phases become an
input), then the motion network (Adam, cosine learning rate 1e-4 -> 5e-6, batch
32), and FORCE's contact network where the method has one. Deterministic for a
seed on a given machine and thread count.

The motion network's length of training is either a number of passes
(``epochs``) or a budget of training frames (``budget_frames``, the same for every
method so that a comparison is fair: a SAMP clip of 8 frames counts 8). The loss
is recorded ``curve_points`` times, on the training batches since the last point
and on a fixed sample of the validation split (``val_split``) with the same
objective, so the learning curve shows whether a method has converged.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict

import numpy as np
import torch

from baselines.common import checkpoint
from baselines.common.checkpoint import Bundle, OutputsToInputs, Stats, build_motion_net
from baselines.common.data import MODEL_FPS
from baselines.common.features import (
    Tracks,
    build_inputs,
    build_outputs,
    has_force,
    input_layout,
    output_layout,
    root_rotations,
    with_known_resistance,
)
from baselines.common.frames import to_root
from baselines.common.phase import PeriodicAutoencoder, windows_for
from baselines.common.train_config import TrainConfig
from baselines.common.training_data import TrainingData
from baselines.common.training_data import split_tracks as training_tracks
from baselines.families import family
from baselines.methods import MethodSpec
from baselines.networks import ContactVAE, kl_normal
from benchmark.data import Dataset, split_hash
from core.errors import ConfigError
from core.provenance import code_version
from core.rotations import matrix_to_rot6d, rot6d_to_matrix

log = logging.getLogger(__name__)

CNET_KL = 0.1
PAE_VERSION = 1
"""bump when the phase autoencoder or its training changes (the shared PAE's cache key)"""


def _cosine(step: int, total: int, lr: float, lr_min: float) -> float:
    return lr_min + 0.5 * (lr - lr_min) * (1 + math.cos(math.pi * min(step, total) / max(total, 1)))


class _Progress:
    def __init__(self, total: int, desc: str, enabled: bool):
        from core.progress import bar

        self.bar = bar(total=total, desc=desc, unit="step", disable=not enabled, leave=False)

    def update(self, loss: float):
        self.bar.set_postfix(loss=f"{loss:.4f}", refresh=False)
        self.bar.update(1)

    def close(self):
        self.bar.close()


def _step(opt: torch.optim.Optimizer, loss: torch.Tensor, bar: _Progress) -> float:
    """One optimiser step on ``loss``; returns its value."""
    opt.zero_grad()
    loss.backward()
    opt.step()
    value = loss.item()
    bar.update(value)
    return value


def train_pae(tracks: Tracks, cfg: TrainConfig, progress: bool = False
              ) -> tuple[PeriodicAutoencoder, list[float]]:
    """Fit the phase autoencoder on every other frame's velocity window."""
    wins = np.concatenate([windows_for(tracks.joints[b, :n], tracks.origin[b, :n],
                                       tracks.yaw[b, :n], MODEL_FPS, np.arange(0, n, 2))
                           for b, n in enumerate(tracks.length)])
    x = torch.from_numpy(wins)
    pae = PeriodicAutoencoder()
    opt = torch.optim.Adam(pae.parameters(), lr=cfg.pae_lr)
    rng = np.random.default_rng(cfg.seed + 1)
    steps = max(1, len(x) // 64)
    bar = _Progress(cfg.pae_epochs * steps, "phase autoencoder", progress)
    history = []
    for _ in range(cfg.pae_epochs):
        order = rng.permutation(len(x))
        total = 0.0
        for i in range(steps):
            xb = x[order[i * 64:(i + 1) * 64]]
            total += _step(opt, ((pae(xb) - xb) ** 2).mean(), bar)
        history.append(total / steps)
    bar.close()
    return pae.eval(), history


@torch.no_grad()
def fill_phases(pae: PeriodicAutoencoder, tracks: Tracks) -> None:
    """Phase features of every frame of ``tracks`` (in place)."""
    for b, n in enumerate(tracks.length):
        for s in range(0, n, 512):
            frames = np.arange(s, min(n, s + 512))
            w = windows_for(tracks.joints[b, :n], tracks.origin[b, :n], tracks.yaw[b, :n],
                            MODEL_FPS, frames)
            tracks.phase[b, frames] = pae.features(torch.from_numpy(w)).numpy()
        tracks.phase[b, n:] = tracks.phase[b, n - 1]


def sample_index(tracks: Tracks) -> tuple[np.ndarray, np.ndarray]:
    """(episode, frame) of every training sample (frames with a next frame)."""
    ep = np.concatenate([np.full(n - 1, b) for b, n in enumerate(tracks.length)])
    t = np.concatenate([np.arange(n - 1) for n in tracks.length])
    return ep, t


def _batches(rng, n: int, cfg: TrainConfig, starts: np.ndarray | None = None,
             per_epoch: int = 0):
    pool = np.arange(n) if starts is None else starts
    order = rng.permutation(pool)
    if per_epoch:
        order = order[:per_epoch]
    for i in range(0, len(order) - cfg.batch_size + 1, cfg.batch_size):
        yield order[i:i + cfg.batch_size]


def _epoch_samples(n: int, cfg: TrainConfig) -> int:
    return min(n, cfg.samples_per_epoch) if cfg.samples_per_epoch else n


def clip_length(spec: MethodSpec) -> int:
    """Consecutive frames one training sample spans (the method's family decides: SAMP's
    scheduled-sampling clip, InterDiff's window, 1 otherwise)."""
    return family(spec.family).clip_length(spec)


def clip_starts(ep: np.ndarray, t: np.ndarray, clip: int) -> np.ndarray:
    """Indices of samples that start ``clip`` consecutive samples of one sequence."""
    nxt = np.r_[ep[1:] == ep[:-1], False] & np.r_[t[1:] == t[:-1] + 1, False]
    ok = np.ones(len(ep), bool)
    for k in range(clip - 1):
        ok &= np.r_[nxt[k:], np.zeros(k, bool)]
    return np.flatnonzero(ok)


def motion_loss(spec: MethodSpec, net: torch.nn.Module, x: torch.Tensor, y: torch.Tensor,
                idx: torch.Tensor, gen: torch.Generator, p: float = 0.0,
                convert: OutputsToInputs | None = None) -> torch.Tensor:
    """The training objective of the method's family on the samples ``idx`` (starts of
    clips): MSE for the mixtures of experts, SAMP's scheduled-sampling VAE loss (own
    predictions fed back with probability ``p``), InterDiff's denoising loss over its
    window (:mod:`baselines.families`)."""
    return family(spec.family).loss(spec, net, x, y, idx, gen, p, convert)


def train_motion(spec: MethodSpec, net: torch.nn.Module, x: torch.Tensor, y: torch.Tensor,
                 ep: np.ndarray, t: np.ndarray, cfg: TrainConfig, stats: tuple[Stats, Stats],
                 progress: bool = False, val: tuple | None = None) -> dict[str, list]:
    """Train the motion network on normalised samples x (N, Din), y (N, Dout); ``stats``
    are their (input, output) normalisation statistics; ``val`` optional
    (x, y, ep, t) of the validation split. Returns the learning curve: ``step``,
    ``frames`` seen, ``train`` and ``val`` loss at each of ``cfg.curve_points``."""
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    clip = clip_length(spec)
    starts = clip_starts(ep, t, clip)
    if len(starts) < cfg.batch_size:
        raise ConfigError(f"{len(starts)} training samples: too few for batch size "
                          f"{cfg.batch_size}")
    # a pass covers each frame once: SAMP's clips of ``clip`` frames count as ``clip``
    per_sample = family(spec.family).frames_per_sample(spec)
    per_epoch = len(starts) // per_sample
    if cfg.samples_per_epoch:
        per_epoch = min(per_epoch, cfg.samples_per_epoch)
    # at least one batch a pass: a small set's clips of 8 frames can number fewer than
    # a batch over 8 (there are at least a batch of clip starts, checked above)
    per_epoch = max(per_epoch, cfg.batch_size)
    steps_per_epoch = max(1, per_epoch // cfg.batch_size)
    frames_per_step = cfg.batch_size * per_sample
    total = max(1, cfg.budget_frames // frames_per_step) if cfg.budget_frames else \
        cfg.epochs * steps_per_epoch
    n_epochs = -(-total // steps_per_epoch)
    marks = set(np.unique(np.linspace(1, total, max(1, cfg.curve_points)).round().astype(int)))
    val_idx = None
    if val is not None:
        vx, vy, vep, vt = val
        vs = clip_starts(vep, vt, clip)
        if len(vs):
            pick = np.random.default_rng(cfg.seed + 7).permutation(vs)[:cfg.val_samples]
            val_idx = torch.from_numpy(np.sort(pick))
    bar = _Progress(total, spec.name, progress)
    curve: dict[str, list] = {"step": [], "frames": [], "train": [], "val": []}
    convert = OutputsToInputs(*stats)
    step, recent = 0, []
    for _ in range(n_epochs):
        net.train()
        for idx in _batches(rng, len(ep), cfg, starts, per_epoch):
            if step >= total:
                break
            for g in opt.param_groups:
                g["lr"] = _cosine(step, total, cfg.lr, cfg.lr_min)
            p = spec.scheduled_max * min(1.0, step / max(1, total - 1) * 1.5)
            loss = motion_loss(spec, net, x, y, torch.from_numpy(idx).to(x.device), gen, p,
                               convert)
            recent.append(_step(opt, loss, bar))
            step += 1
            if step in marks:
                curve["step"].append(step)
                curve["frames"].append(step * frames_per_step)
                curve["train"].append(float(np.mean(recent)))
                recent = []
                curve["val"].append(None if val_idx is None else _val_loss(
                    spec, net, vx, vy, val_idx, cfg.seed, p, convert))
                net.train()
    bar.close()
    net.eval()
    return curve


@torch.no_grad()
def _val_loss(spec, net, vx, vy, idx, seed, p, convert) -> float:
    """The training objective on the validation sample, with fixed noise."""
    net.eval()
    gen = torch.Generator().manual_seed(seed + 11)
    losses = [motion_loss(spec, net, vx, vy, idx[s:s + 512].to(vx.device), gen, p, convert
                          ).item() for s in range(0, len(idx), 512)]
    return float(np.mean(losses))


def cnet_samples(tracks: Tracks, contact_points: list[np.ndarray], ep: np.ndarray,
                 t: np.ndarray) -> dict[str, np.ndarray]:
    """CNet's training samples: frames with a hand contact. geometry (N, 512);
    state (N, 72) = resistance / 100, joints in the object frame, actions;
    points (N, 6) contact points (object frame, zero where absent); mask (N, 6)."""
    sel = tracks.contacts[ep, t].any(axis=1)
    ep, t = ep[sel], t[sel]
    occ = np.stack([tracks.geometry[e].occupancy for e in ep])
    rot, trans = tracks.obj_rot[ep, t], tracks.obj_trans[ep, t]
    joints = np.einsum("nji,nkj->nki", rot, tracks.joints[ep, t] - trans[:, None])
    state = np.concatenate([tracks.resistance[ep, t][:, None] / 100.0,
                            joints.reshape(len(ep), -1), tracks.actions[ep, t]], axis=1)
    pts = np.zeros((len(ep), 2, 3))
    for i, (e, f) in enumerate(zip(ep, t, strict=True)):
        pts[i] = contact_points[e][f]
    mask = np.repeat(tracks.contacts[ep, t][:, :, None], 3, axis=2).reshape(len(ep), 6)
    pts = np.nan_to_num(pts).reshape(len(ep), 6)
    return {"geometry": occ, "state": state, "points": pts * mask, "mask": mask}


def train_cnet(samples: dict[str, np.ndarray], cfg: TrainConfig, progress: bool = False,
               device: torch.device | str = "cpu"
               ) -> tuple[ContactVAE, dict[str, Stats], list[float]]:
    """Train the contact network on ``samples`` (:func:`cnet_samples`) on ``device``;
    returns it on the CPU, its input statistics and its loss per pass."""
    stats = {"state": Stats.of(samples["state"])}

    def tensor(a):
        return torch.from_numpy(a.astype(np.float32)).to(device)

    g, s = tensor(samples["geometry"]), tensor(stats["state"].norm(samples["state"]))
    p, m = tensor(samples["points"]), tensor(samples["mask"])
    net = ContactVAE().to(device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr * 10)
    rng = np.random.default_rng(cfg.seed + 2)
    gen = torch.Generator().manual_seed(cfg.seed + 2)
    if len(g) < cfg.batch_size:
        raise ConfigError(f"{len(g)} contact frames: too few to train the contact network")
    per_epoch = _epoch_samples(len(g), cfg)
    steps = cfg.epochs * max(1, per_epoch // cfg.batch_size)
    bar = _Progress(steps, "contact network", progress)
    history, step = [], 0
    for _ in range(cfg.epochs):
        losses = []
        for idx in _batches(rng, len(g), cfg, None, per_epoch):
            for grp in opt.param_groups:
                grp["lr"] = _cosine(step, steps, cfg.lr * 10, cfg.lr_min)
            noise = torch.randn((len(idx), net.latent), generator=gen).to(device)
            pred, mu, logvar = net(g[idx], s[idx], p[idx], noise)
            rec = (((pred - p[idx]) ** 2) * m[idx]).sum() / m[idx].sum().clamp_min(1)
            loss = rec + CNET_KL * kl_normal(mu, logvar)
            losses.append(_step(opt, loss, bar))
            step += 1
        history.append(float(np.mean(losses)))
    bar.close()
    return net.cpu().eval(), stats, history


def features(tracks: Tracks, ep: np.ndarray, t: np.ndarray, physics: str,
             chunk: int = 16384) -> tuple[np.ndarray, np.ndarray]:
    """Inputs and targets of the samples (ep, t), built in chunks (the geometry
    sensor's intermediates are 12 kB a sample): ((N, Din), (N, Dout)) float32."""
    lin, lout = input_layout(physics), output_layout(physics)
    xa = np.empty((len(ep), lin.size), np.float32)
    ya = np.empty((len(ep), lout.size), np.float32)
    for s in range(0, len(ep), chunk):
        sl = slice(s, s + chunk)
        xa[sl] = build_inputs(tracks, ep[sl], t[sl], physics, lin)
        ya[sl] = build_outputs(tracks, ep[sl], t[sl], physics, lout)
    return xa, ya


def _validation(val: Tracks | None, spec: MethodSpec, pae, xs: Stats, ys: Stats, device):
    """Normalised (x, y, ep, t) of the validation split's tracks, or None without one."""
    if val is None:
        return None
    fill_phases(pae, val)
    vep, vt = sample_index(val)
    vx, vy = features(with_known_resistance(val, spec.resistance_known), vep, vt, spec.physics)
    return (torch.from_numpy(xs.norm(vx).astype(np.float32)).to(device),
            torch.from_numpy(ys.norm(vy).astype(np.float32)).to(device), vep, vt)


def resolve_device(name: str) -> torch.device:
    """A torch device by name; ``cuda`` without a GPU is a clear error."""
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device {name!r}: no CUDA GPU is available to torch here "
                          "(torch.cuda.is_available() is False); use --train-device cpu")
    try:
        return torch.device(name)
    except RuntimeError as exc:
        raise ConfigError(f"device {name!r}: {exc}") from None


def rest_rotations(tracks: Tracks) -> np.ndarray:
    """(22, 6) the mean first-frame joint rotations, the pelvis in its root frame."""
    first = root_rotations(tracks.rotations[:, 0], tracks.yaw[:, 0]).reshape(-1, 22, 6)
    return matrix_to_rot6d(rot6d_to_matrix(first.mean(axis=0)))


def jitter_force_inputs(xa: np.ndarray, physics: str, share: float, seed: int) -> None:
    """Scale the human-force input window of a ``share`` of the samples (in place) by a
    factor drawn from [0, 1.5] per sample, seeded.

    xa : (N, Din) float, un-normalised inputs (force in N, root frame). Online a method
    is fed its own force estimate, which starts from zero; trained only on the data's
    force, the network learns to copy its input and its estimate never grows (FORCE's
    carries stayed below the object's weight). With the input scaled, it must take the
    force's size from the resistance, the contacts and the pose."""
    if share <= 0 or not has_force(physics):
        return
    sl = input_layout(physics)["force"]
    rng = np.random.default_rng(seed + 11)
    pick = rng.random(len(xa)) < share
    xa[pick, sl] *= rng.uniform(0.0, 1.5, size=(int(pick.sum()), 1)).astype(xa.dtype)


def train(spec: MethodSpec, dataset: Dataset, split: str = "train",
          cfg: TrainConfig | None = None, progress: bool = False,
          pae: PeriodicAutoencoder | None = None) -> Bundle:
    """Train ``spec`` on ``dataset``'s ``split``; returns the trained Bundle. ``pae``: a
    phase autoencoder already trained on this split with ``cfg``'s settings (methods
    share it: it does not depend on the method), else one is trained."""
    cfg = cfg or TrainConfig()
    _check(cfg)
    start = time.perf_counter()
    data = TrainingData.from_dataset(dataset, split, cfg.val_split)
    return train_on(spec, data, cfg, progress, pae, split, start)


def _check(cfg: TrainConfig) -> torch.device:
    if not 0.0 <= cfg.force_input_jitter <= 1.0:
        raise ConfigError(f"force_input_jitter: expected a share of the training samples in "
                          f"[0, 1], got {cfg.force_input_jitter}")
    return resolve_device(cfg.device)


def train_on(spec: MethodSpec, data: TrainingData, cfg: TrainConfig,
             progress: bool = False, pae: PeriodicAutoencoder | None = None,
             split: str = "train", start: float | None = None) -> Bundle:
    """Train ``spec`` on prepared training data (from a dataset or a training pack:
    :mod:`baselines.common.pack`), on ``cfg.device``; ``pae`` as for :func:`train`;
    ``start`` the perf-counter time the preparation began (counted in the recorded
    seconds). Fills the tracks' phases in place."""
    start = time.perf_counter() if start is None else start
    device = _check(cfg)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    tracks = data.tracks
    pae_hist = []
    if pae is None:
        pae, pae_hist = train_pae(tracks, cfg, progress)
    fill_phases(pae, tracks)
    ep, t = sample_index(tracks)
    xa, ya = features(with_known_resistance(tracks, spec.resistance_known), ep, t, spec.physics)
    xs, ys = Stats.of(xa), Stats.of(ya)
    jitter_force_inputs(xa, spec.physics, cfg.force_input_jitter, cfg.seed)
    x = torch.from_numpy(xs.norm(xa).astype(np.float32)).to(device)
    y = torch.from_numpy(ys.norm(ya).astype(np.float32)).to(device)
    del xa, ya
    val = _validation(data.val, spec, pae, xs, ys, device)
    torch.manual_seed(cfg.seed)
    net = build_motion_net(spec).to(device)
    t0 = time.perf_counter()
    curve = train_motion(spec, net, x, y, ep, t, cfg, (xs, ys), progress, val)
    motion_s = time.perf_counter() - t0
    net = net.cpu()
    del x, y, val
    cnet, cstats, chist = None, {}, []
    if spec.contacts:
        cnet, cstats, chist = train_cnet(cnet_samples(tracks, data.contact_points, ep, t), cfg,
                                         progress, device)
    n_seq = len(tracks.length)
    first = np.stack([to_root(tracks.joints[b, :1], tracks.origin[b, :1], tracks.yaw[b, :1])[0]
                      for b in range(n_seq)]).mean(axis=0)
    info = {"train": asdict(cfg), "data": data.data, "split": split,
            "speeds": action_speeds(tracks), "speeds_p90": action_speeds(tracks, q=90),
            "body_model": data.body_model,
            "data_hash": data.data_hash, "code_version": code_version(),
            "sequences": n_seq, "samples": len(ep), "model_fps": MODEL_FPS,
            "loss": curve["train"], "curve": curve, "pae_loss": pae_hist, "cnet_loss": chist,
            "frames_per_s": round(curve["frames"][-1] / max(motion_s, 1e-9), 1)
            if curve["frames"] else 0.0, "device": str(device),
            "seconds": round(time.perf_counter() - start, 1)}
    log.info("trained %s on %d sequences (%d samples) in %.1f s; loss %.4f -> %.4f",
             spec.name, n_seq, len(ep), info["seconds"],
             curve["train"][0] if curve["train"] else float("nan"),
             curve["train"][-1] if curve["train"] else float("nan"))
    return Bundle(spec, net, pae, xs, ys, first, data.capacity,
                  rest_rotations(tracks), cnet, cstats, info).eval()


def action_speeds(tracks: Tracks, min_frames: int = 30, q: float = 50) -> dict[str, float]:
    """The ``q``-th percentile (50: median) of the root speed (m/s) per dominant action
    channel (index as a string) over the data's frames, for channels with at least
    ``min_frames`` frames."""
    speed, act = [], []
    for b, n in enumerate(tracks.length):
        speed.append(np.linalg.norm(np.diff(tracks.origin[b, :n], axis=0), axis=1)
                     * tracks.fps[b])
        act.append(tracks.actions[b, :n - 1].argmax(axis=1))
    speed, act = np.concatenate(speed), np.concatenate(act)
    return {str(a): round(float(np.percentile(speed[act == a], q)), 3)
            for a in range(tracks.actions.shape[-1]) if (act == a).sum() >= min_frames}


def shared_pae(dataset: Dataset, split: str, cfg: TrainConfig, folder, progress: bool = False,
               tracks: Tracks | None = None) -> PeriodicAutoencoder:
    """The phase autoencoder of ``split`` for ``cfg``'s settings, trained once and kept
    in ``folder`` (keyed by the split's data hash, the settings and ``PAE_VERSION``; not
    by the code version, which changes with every commit and would retrain it for
    every method of a run that spans one). ``tracks``: the split's, where already
    prepared."""
    import hashlib
    import json
    from pathlib import Path

    from core.atomic_io import atomic_path

    key = hashlib.sha256(json.dumps([split_hash(dataset, split), cfg.pae_epochs, cfg.pae_lr,
                                     cfg.seed, PAE_VERSION]).encode()).hexdigest()[:16]
    path = Path(folder) / f"pae-{key}.pt"
    pae = PeriodicAutoencoder()
    if path.exists():
        pae.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
        return pae.eval()
    torch.manual_seed(cfg.seed)
    if tracks is None:
        _, _, tracks = training_tracks(dataset, split)
    pae, _ = train_pae(tracks, cfg, progress)
    with atomic_path(path) as tmp:
        torch.save(pae.state_dict(), tmp)
    return pae


def train_and_save(spec: MethodSpec, dataset: Dataset, out, split: str = "train",
                   cfg: TrainConfig | None = None, progress: bool = False) -> Bundle:
    bundle = train(spec, dataset, split, cfg, progress)
    checkpoint.save(bundle, out)
    return bundle
