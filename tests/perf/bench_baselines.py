"""Baselines: FORCE's per-step inference time on CPU at batch 1 (network alone, where
the time goes, and a whole rollout step with features, IK and object update, with the
object's sensor folded into the first layer and without), steps per second at batch 120
(the online protocol's trials together), and training throughput. Timings do not depend
on the weights' values, so the networks are trained only briefly: on a small synthetic
dataset, and for the rollout step on the imported FORCE sample (the fold's saving
depends on the inputs' statistics)."""

import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from core.config import RunOptions
from tests.perf.timing import best_of


def _dataset(root: Path):
    from processing.import_force import ImportForceConfig, import_force
    from processing.splits import SplitsConfig, run_splits
    from tests.processing.release_builder import synthetic_sequence, write_release

    seqs = {f"s{i}": synthetic_sequence(frames=200, seed=i) for i in range(5)}
    ann = [(n, 1 if i % 2 else 2, "B", "F", 1, 5 * i) for i, n in enumerate(seqs)]
    release = write_release(root / "release", seqs, ann)
    import_force(ImportForceConfig(release=release, out=root / "data", model="standin",
                                   run=RunOptions(progress=False)))
    run_splits(SplitsConfig(data=root / "data", test_fraction=0.4, val_fraction=0.2))
    return root / "data"


def _force_sample(root: Path) -> Path | None:
    """The FORCE sample imported under ``root`` (None where the shared data is absent):
    the folded rollout step depends on the inputs' statistics (which sensor values are
    capped or clipped), so it is timed on real sequences where they are at hand."""
    from processing.import_force import ImportForceConfig, import_force
    from processing.splits import SplitsConfig, run_splits

    release = Path(__file__).resolve().parents[3] / "shared" / "data" / "force_release_sample"
    if not release.is_dir():
        return None
    import_force(ImportForceConfig(release=release, out=root / "sample", model="standin",
                                   run=RunOptions(workers=2, progress=False)))
    run_splits(SplitsConfig(data=root / "sample", test_count=4, val_count=4))
    return root / "sample"


def _per_call(fn, calls: int) -> float:
    def many():
        for _ in range(calls):
            fn()
    return best_of(many, 3) / calls


def _training_throughput(ds) -> list[dict]:
    """Training frames per second of every method's motion network (its objective, Adam)
    at batch 32 and 256, on normalised features of the synthetic set (the cost of a
    step does not depend on the data's values)."""
    from baselines.common.checkpoint import OutputsToInputs, Stats, build_motion_net
    from baselines.common.trainer import (
        clip_length,
        clip_starts,
        features,
        sample_index,
        training_tracks,
    )
    from baselines.families import family
    from baselines.methods import METHODS

    _, _, tracks = training_tracks(ds, "train")
    ep, t = sample_index(tracks)
    out = []
    for name, spec in METHODS.items():
        xa, ya = features(tracks, ep, t, spec.physics)
        xs, ys = Stats.of(xa), Stats.of(ya)
        x, y = torch.from_numpy(xs.norm(xa)), torch.from_numpy(ys.norm(ya))
        torch.manual_seed(0)
        net = build_motion_net(spec)
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)
        starts = clip_starts(ep, t, clip_length(spec))
        gen = torch.Generator().manual_seed(0)
        conv = OutputsToInputs(xs, ys)
        frames_per = family(spec.family).frames_per_sample(spec)
        for bs in (32, 256):
            idx = torch.from_numpy(np.resize(starts, bs))
            t_step = _step_seconds(spec, net, opt, x, y, idx, gen, conv)
            out.append({"figure": f"{name} training throughput (batch {bs}, Adam)",
                        "value": round(bs * frames_per / t_step, 1), "unit": "frames/s"})
    return out


def _step_seconds(spec, net, opt, x, y, idx, gen, conv) -> float:
    """Seconds of one optimiser step of ``spec``'s objective on the samples ``idx``."""
    from baselines.common.trainer import motion_loss

    def steps():
        for _ in range(3):
            loss = motion_loss(spec, net, x, y, idx, gen, 0.25, conv)
            opt.zero_grad()
            loss.backward()
            opt.step()
    return best_of(steps, 2) / 3


def _committed_run() -> list[dict]:
    """The committed make baselines run (baselines/results.json): its wall time and each
    method's measured training throughput on the full release."""
    import json

    path = Path(__file__).resolve().parents[2] / "baselines" / "results.json"
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return []
    if "settings" not in doc:
        return []
    from baselines.report import method_seconds

    methods = doc["methods"]  # those merged from earlier calls too (separate_calls)
    total_s = sum(map(method_seconds, methods.values()))
    calls = 1 + len({c.get("code_version") for c in
                     doc["settings"].get("separate_calls", {}).values()})
    out = [{"figure": "make baselines (committed run): train + roll out + score, all methods",
            "value": round(total_s / 60, 1), "unit": "min", "target": "<= 150 min on 2 cores",
            "note": f"the sum over its {len(methods)} methods (from up to {calls} calls, "
                    f"the shared phase autoencoder not counted); data "
                    f"{doc['settings']['data']}; the last call "
                    f"{doc['settings'].get('wall_seconds_this_run', 0) / 60:.1f} min"}]
    for name, m in doc["methods"].items():
        out.append({"figure": f"{name}: training throughput in the committed run",
                    "value": m["training"]["motion_frames_per_s"], "unit": "frames/s",
                    "note": f"{m['training']['frames']:,} frames in "
                            f"{m['training']['seconds']:.0f} s"})
    return out


def run():
    os.environ.setdefault("FORCEKIT_CACHE", tempfile.mkdtemp())
    from baselines.common.rollout import Rollout
    from baselines.common.trainer import TrainConfig, train
    from baselines.methods import method
    from benchmark.controller import online_episode
    from benchmark.data import Dataset
    from benchmark.scoring import online_trials

    ds = Dataset(_dataset(Path(tempfile.mkdtemp())))
    bundle = train(method("force"), ds, cfg=TrainConfig(epochs=1, samples_per_epoch=64,
                                                        pae_epochs=1))
    net = bundle.net
    din = net.layers[0].n_in
    params = sum(p.numel() for p in net.parameters())
    x1 = torch.randn(1, din)
    figures = []
    with torch.no_grad():
        t_out = _per_call(lambda: net(x1), 200)
        net.blend_weights = True
        t_blend = _per_call(lambda: net(x1), 50)
        net.blend_weights = False
        g = net.gate(x1)
        t_gate = _per_call(lambda: net.gate(x1), 500)
        h = x1
        layer_times = []
        for i, layer in enumerate(net.layers):
            hh = h
            layer_times.append(_per_call(lambda hh=hh, layer=layer: layer(hh, g), 200))
            h = layer(h, g)
            if i < len(net.layers) - 1:
                h = torch.nn.functional.elu(h)
    figures += [
        {"figure": "FORCE MNet: parameters (8 experts)", "value": params, "unit": "",
         "note": f"{params * 4 / 2**20:.1f} MiB of float32 weights read every step"},
        {"figure": "FORCE MNet forward, batch 1 (experts' outputs blended)",
         "value": round(t_out * 1e3, 3), "unit": "ms", "target": "< 5 ms"},
        {"figure": "FORCE MNet forward, batch 1 (weights blended first, textbook form)",
         "value": round(t_blend * 1e3, 3), "unit": "ms"},
        {"figure": "  of which gating network", "value": round(t_gate * 1e3, 3), "unit": "ms"},
    ] + [{"figure": f"  of which expert layer {i + 1} ({layer.n_in} -> {layer.n_out})",
          "value": round(t * 1e3, 3), "unit": "ms"}
         for i, (layer, t) in enumerate(zip(net.layers, layer_times, strict=True))]

    sample = _force_sample(Path(tempfile.mkdtemp()))
    if sample is not None:
        step_ds = Dataset(sample)
        step_bundle = train(method("force"), step_ds, cfg=TrainConfig(
            epochs=1, samples_per_epoch=64, pae_epochs=1))
    else:
        step_ds, step_bundle = ds, bundle
    step_trials = online_trials(step_ds).trials
    one = [online_episode(step_trials[60])]
    steps = one[0].frames - 1
    step1 = {}
    for fold in (False, True):  # the same trial without and with the sensor folded in
        roll = Rollout(step_bundle, step_ds, fold=fold)
        roll.run(one)  # warm-up (object geometry, distance field and folded rows)
        in_net = [0.0]
        predict = roll.predict

        def timed(*args, predict=predict, in_net=in_net):
            t0 = time.perf_counter()
            y = predict(*args)
            in_net[0] += time.perf_counter() - t0
            return y
        roll.predict = timed
        runs = []
        for _ in range(3):  # best of three whole rollouts
            in_net[0] = 0.0
            t = time.perf_counter()
            roll.run(one)
            runs.append(((time.perf_counter() - t) / steps, in_net[0] / steps))
        step1[fold] = min(runs)
    trials = online_trials(ds).trials
    roll = Rollout(bundle, ds)
    where = ("the FORCE sample's trial 60, a " + step_trials[60].action) if sample else (
        "the synthetic set (the shared FORCE sample is absent)")
    figures += [
        {"figure": "FORCE rollout step, batch 1 (features, network, IK, object update)",
         "value": round(step1[True][0] * 1e3, 2), "unit": "ms", "target": "< 5 ms",
         "note": f"the object's sensor folded into the first layer; {where}; best of 3 "
                 f"rollouts of {steps} steps"},
        {"figure": "  of which the network inside the rollout (weights not in cache)",
         "value": round(step1[True][1] * 1e3, 2), "unit": "ms"},
        {"figure": "FORCE rollout step, batch 1, without the fold (before)",
         "value": round(step1[False][0] * 1e3, 2), "unit": "ms"},
        {"figure": "  of which the network inside the rollout, without the fold",
         "value": round(step1[False][1] * 1e3, 2), "unit": "ms"},
    ]
    eps = [online_episode(tr) for tr in trials]
    t = time.perf_counter()
    roll.run(eps)
    total = time.perf_counter() - t
    figures += [
        {"figure": "FORCE online rollout, batch 120 (the 120 trials together)",
         "value": round(len(eps) * (eps[0].frames - 1) / total, 1), "unit": "steps/s",
         "note": f"{total:.1f} s for 120 trials x {eps[0].frames} frames"},
    ]

    figures += _training_throughput(ds)
    info = bundle.info
    figures += [
        {"figure": "torch CPU threads", "value": torch.get_num_threads(), "unit": ""},
        {"figure": "training samples of the synthetic set", "value": info["samples"],
         "unit": ""},
    ] + _committed_run()
    np.random.seed(0)
    return figures
