"""The shipped methods: blending, features, IK, training, checkpoints, rollouts, CLI.

Training runs with tiny settings on the small synthetic dataset (``bench_data``) and
on the imported FORCE sample where it is present.
"""

import dataclasses
import json
import os

import numpy as np
import pytest
import torch

from baselines.common import checkpoint
from baselines.common.features import (
    FORCE_UNIT_FLOOR_N,
    FUTURE,
    build_inputs,
    build_outputs,
    force_features,
    force_unit,
    force_vectors,
    input_layout,
    output_layout,
)
from baselines.common.ik import ARMS, reach
from baselines.common.moe import ExpertLinear, MixtureOfExperts
from baselines.common.rollout import STOP_M, BaselineController, Rollout, rollout_arrays
from baselines.common.trainer import (
    TrainConfig,
    fill_phases,
    sample_index,
    train,
    train_pae,
    training_tracks,
)
from baselines.methods import METHODS, MethodSpec, method
from benchmark.checker import check_against, check_submission
from benchmark.controller import offline_episode, online_episode, run_protocol
from benchmark.data import Dataset, split_hash
from benchmark.protocols import write_trials
from benchmark.scoring import online_trials, score
from core.atomic_io import atomic_save_npz
from core.errors import SchemaError
from forcekit.cli import main
from tests.baselines.conftest import TINY


@pytest.fixture
def few_trials(monkeypatch):
    """The online protocol cut to 3 trials per kind (12, not 120) for the tests that
    drive whole commands: they test the commands' plumbing and resumption, not the
    protocol, and a 120-trial rollout costs half a minute per method on 2 cores."""
    import benchmark.protocols

    monkeypatch.setattr(benchmark.protocols, "TRIALS_PER_KIND", 3)


def test_expert_blending_equals_an_explicit_weighted_sum():
    torch.manual_seed(0)
    layer = ExpertLinear(5, 7, 4)
    with torch.no_grad():
        layer.bias.normal_()
    x = torch.randn(3, 7)
    g = torch.softmax(torch.randn(3, 5), dim=1)
    explicit = torch.stack([
        x[b] @ sum(g[b, k] * layer.weight[:, k] for k in range(5))
        + sum(g[b, k] * layer.bias[k] for k in range(5)) for b in range(3)])
    torch.testing.assert_close(layer(x, g), explicit, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(layer.forward_blended(x, g), explicit, rtol=1e-5, atol=1e-6)
    # one expert with all the weight is that expert's plain linear layer
    one = torch.zeros(3, 5)
    one[:, 2] = 1
    torch.testing.assert_close(layer(x, one), x @ layer.weight[:, 2] + layer.bias[2])
    net = MixtureOfExperts(7, 4, [0, 1], experts=5, hidden=16)
    a = net(x)
    net.blend_weights = True
    torch.testing.assert_close(net(x), a, rtol=1e-5, atol=1e-6)


def test_output_pose_is_the_next_input_pose(ds):
    """Inputs and outputs share the pose / phase definitions (the rollout feeds one into
    the other): the target of frame t equals the input of frame t+1."""
    _, _, tracks = training_tracks(ds, "train")
    ep, t = sample_index(tracks)
    for physics in ("full", "none"):
        lin, lout = input_layout(physics), output_layout(physics)
        x = build_inputs(tracks, ep, t, physics)
        y = build_outputs(tracks, ep, t, physics)
        same = np.flatnonzero(ep[1:] == ep[:-1])
        np.testing.assert_allclose(y[same, lout["pose"]], x[same + 1, lin["pose"]], atol=1e-4)
        assert x.shape[1] == lin.size and y.shape[1] == lout.size
    geometry = input_layout("full")["geometry"]
    assert geometry.stop - geometry.start == 2048
    # the root update integrates to the next root position
    nxt = tracks.origin[ep[same + 1], t[same + 1]]
    step = y[same, lout["root"]][:, :2] / 30.0
    yaw = tracks.yaw[ep[same], t[same]]
    world = np.stack([np.cos(yaw) * step[:, 0] + np.sin(yaw) * step[:, 1],
                      -np.sin(yaw) * step[:, 0] + np.cos(yaw) * step[:, 1]], 1)
    np.testing.assert_allclose(tracks.origin[ep[same], t[same]][:, [0, 2]] + world,
                               nxt[:, [0, 2]], atol=1e-6)
    # the future trajectory in the object frame maps back onto the future root positions
    lout = output_layout("none")
    y = build_outputs(tracks, ep, t, "none")
    local = y[:, lout["object_trajectory"]].reshape(-1, 6, 3)
    t1 = t + 1
    back = np.einsum("nij,nkj->nki", tracks.obj_rot[ep, t1], local) + \
        tracks.obj_trans[ep, t1][:, None]
    future = np.clip(t1[:, None] + np.arange(5, 31, 5), 0, tracks.length[ep][:, None] - 1)
    np.testing.assert_allclose(back, tracks.origin[ep[:, None], future], atol=1e-4)


def test_force_is_in_units_of_the_resistance_for_a_method_given_both(ds):
    """FORCE (force and resistance in its inputs) sees and predicts the force in units
    of the episode's resistance, so an object k times heavier moved by a k times larger
    force gives the same force features; a method without the resistance (or without
    the force) keeps newtons. The unit is the episode's resistance, floored."""
    _, _, tracks = training_tracks(ds, "train")
    ep, t = sample_index(tracks)
    r = tracks.resistance.max(axis=1)
    assert (r > FORCE_UNIT_FLOOR_N).any()
    np.testing.assert_allclose(force_unit(tracks, ep, "full"),
                               np.maximum(r[ep], FORCE_UNIT_FLOOR_N))
    assert (force_unit(tracks, ep, "no-resistance") == 1).all()
    heavy = dataclasses.replace(tracks, force=tracks.force * 7.0,
                                resistance=tracks.resistance * 7.0)
    keep = r[ep] * 7.0 > FORCE_UNIT_FLOOR_N  # (the floor is not scaled)
    for physics, factor in (("full", 1.0), ("no-resistance", 7.0)):
        lin, lout = input_layout(physics), output_layout(physics)
        x, y = build_inputs(tracks, ep, t, physics), build_outputs(tracks, ep, t, physics)
        xh, yh = build_inputs(heavy, ep, t, physics), build_outputs(heavy, ep, t, physics)
        assert np.abs(x[keep, lin["force"]]).max() > 0
        np.testing.assert_allclose(xh[keep, lin["force"]], factor * x[keep, lin["force"]],
                                   rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(yh[keep, lout["force"]], factor * y[keep, lout["force"]],
                                   rtol=1e-5, atol=1e-5)
    # in newtons again: the unit times the features is the data's force (root frame)
    x = build_inputs(tracks, ep, t, "full")
    xn = build_inputs(tracks, ep, t, "no-resistance")
    sl, sln = input_layout("full")["force"], input_layout("no-resistance")["force"]
    np.testing.assert_allclose(x[:, sl] * force_unit(tracks, ep, "full")[:, None], xn[:, sln],
                               rtol=1e-5, atol=1e-3)
    # per sample x, y, z and the horizontal length; the window is the data's force
    f = xn[:, sln].reshape(len(t), len(FUTURE) * 2 + 1, 4)
    np.testing.assert_allclose(f[..., 3], np.linalg.norm(f[..., [0, 2]], axis=-1), atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(force_vectors(f), axis=-1),
                               np.linalg.norm(tracks.force[ep[:, None], np.clip(
                                   t[:, None] + np.arange(-30, 31, 5), 0, tracks.length[
                                       ep][:, None] - 1)], axis=-1), rtol=1e-4, atol=1e-3)


def test_a_predicted_horizontal_length_sets_the_force_a_rollout_feeds_back():
    """force_vectors inverts force_features, and where a prediction's x, z and its
    horizontal length disagree (the mean of spread directions is short), the length
    wins and the direction is kept; a negative length is none; no direction: +z."""
    rng = np.random.default_rng(0)
    f = rng.normal(size=(50, 7, 3)) * 40.0
    np.testing.assert_allclose(force_vectors(force_features(f)), f, atol=1e-9)
    pred = np.array([[3.0, -2.0, 4.0, 10.0], [1.0, 5.0, 0.0, -1.0], [0.0, 7.0, 0.0, 2.0]])
    out = force_vectors(pred)
    np.testing.assert_allclose(out[0], [6.0, -2.0, 8.0])
    np.testing.assert_allclose(out[1], [0.0, 5.0, 0.0])
    np.testing.assert_allclose(out[2], [0.0, 7.0, 2.0])


def test_a_rollout_knows_each_episodes_force_unit(ds, force_bundle):
    """Online the unit is the trial's resistance from the first frame (the network's
    resistance input stays 0 until a hand touches); offline the given resistance
    signal's, as in training."""
    from baselines.common.features import resistance_unit

    roll = Rollout(force_bundle, ds)
    trials = [t for t in online_trials(ds).trials if t.action == "carry"][:2]
    seq = ds.sequences("test")[0]
    eps = [roll._episode(online_episode(t)) for t in trials] + [
        roll._episode(offline_episode(seq))]
    tr, _, _ = roll._tracks(eps)
    assert not tr.resistance[:2].any()
    expect = [max(t.resistance_N, FORCE_UNIT_FLOOR_N) for t in trials] + [
        float(resistance_unit(eps[2].ctrl["resistance"]))]
    np.testing.assert_allclose(force_unit(tr, np.arange(3), "full"), expect)
    assert expect[2] == pytest.approx(max(float(np.max(eps[2].ctrl["resistance"])),
                                          FORCE_UNIT_FLOOR_N))


def test_arm_ik_reaches_and_keeps_bone_lengths(ds):
    seq = ds.sequences("train")[0]
    j = np.asarray(seq["joints"][:4], np.float64)
    s, e, w = ARMS[1]
    target = j[:, s] + np.array([0.2, -0.3, 0.25])
    out = reach(j, 1, target, np.ones(4))
    np.testing.assert_allclose(out[:, w], target, atol=1e-6)
    for a, b in ((s, e), (e, w)):
        np.testing.assert_allclose(np.linalg.norm(out[:, a] - out[:, b], axis=1),
                                   np.linalg.norm(j[:, a] - j[:, b], axis=1), atol=1e-9)
    np.testing.assert_array_equal(out[:, :16], j[:, :16])  # nothing else moves
    np.testing.assert_allclose(reach(j, 1, target, np.zeros(4)), j, atol=1e-9)


def test_a_forward_bend_brings_a_low_target_within_reach_and_keeps_the_legs(ds):
    from baselines.common.ik import UPPER, bend, bend_axis, bend_for_reach

    j = np.asarray(ds.sequences("train")[0]["joints"][0], np.float64)
    arm = {h: np.linalg.norm(j[ARMS[h][0]] - j[ARMS[h][1]])
           + np.linalg.norm(j[ARMS[h][1]] - j[ARMS[h][2]]) for h in (0, 1)}
    fwd = np.cross(j[ARMS[0][0]] - j[ARMS[1][0]], [0.0, 1.0, 0.0])  # the body's forward
    fwd /= np.linalg.norm(fwd)
    # within reach already: no bend
    near = np.stack([j[ARMS[h][0]] + 0.5 * arm[h] * fwd for h in (0, 1)])
    assert bend_for_reach(j, [0, 1], near, np.radians(80)) == 0.0
    # a target low in front (a box on the floor): beyond the arms, reached once bent
    # a target low in front: what the wrists reach from the shoulders bent by 45 deg
    axis = np.cross([0.0, 1.0, 0.0], fwd)
    bent45 = bend(j, axis, np.radians(45))
    down = 0.3 * fwd - np.array([0.0, 1.0, 0.0])
    low = np.stack([bent45[ARMS[h][0]] + (arm[h] - 0.05) * down / np.linalg.norm(down)
                    for h in (0, 1)])
    assert min(np.linalg.norm(low[h] - j[ARMS[h][0]]) - arm[h] for h in (0, 1)) > 0.05
    angle = bend_for_reach(j, [0, 1], low, np.radians(80))
    assert np.radians(10) < angle <= np.radians(46)
    out = bend(j, bend_axis(j, low), angle)
    for h in (0, 1):
        assert np.linalg.norm(low[h] - out[ARMS[h][0]]) <= arm[h] - 0.02 + 1e-9
        out = reach(out[None], h, low[h][None], np.ones(1))[0]
        np.testing.assert_allclose(out[ARMS[h][2]], low[h], atol=1e-6)
    assert (out[list(UPPER), 1] <= j[list(UPPER), 1] + 1e-9).all()  # forward and down
    still = [k for k in range(22) if k not in UPPER]
    np.testing.assert_array_equal(out[still], j[still])  # pelvis, legs and spine1 stay
    dist = np.linalg.norm(j[:, None] - j[None], axis=-1)
    bent = bend(j, bend_axis(j, low), angle)
    np.testing.assert_allclose(np.linalg.norm(bent[:, None] - bent[None], axis=-1)[
        np.ix_(UPPER, UPPER)], dist[np.ix_(UPPER, UPPER)], atol=1e-9)  # rigid
    # out of reach even bent (a target on the floor 2 m ahead): the closest bend, capped
    far = low + 2.0 * fwd
    assert bend_for_reach(j, [0, 1], far, np.radians(80)) <= np.radians(80)


def test_the_online_lean_turns_spine1s_rotation_with_the_joints_and_is_rate_limited(ds):
    """Rollout._lean bends the joints and the submitted rotations alike: spine1's world
    rotation turns by the bend; the bend grows at most LEAN_RATE_DEG_S."""
    from types import SimpleNamespace

    from baselines.common import rollout as R
    from baselines.common.ik import SPINE, UPPER, axis_rotation, bend_axis
    from core.rotations import matrix_to_rot6d, rot6d_to_matrix

    seq = ds.sequences("train")[0]
    j = np.asarray(seq["joints"][0], np.float64)
    rng = np.random.default_rng(0)
    rots = matrix_to_rot6d(rot6d_to_matrix(rng.normal(size=(1, 2, 22, 6))))
    tr = SimpleNamespace(rotations=rots.copy())
    e = SimpleNamespace(lean=0.0)
    fwd = np.cross(j[ARMS[0][0]] - j[ARMS[1][0]], [0.0, 1.0, 0.0])
    fwd /= np.linalg.norm(fwd)
    low = np.stack([j[ARMS[h][0]] + 0.3 * fwd for h in (0, 1)])
    low[:, 1] = j[SPINE, 1] - 0.5  # needs a deep bend
    w = np.ones(2)
    out = R.Rollout._lean(tr, 0, e, 1, j, low, w)
    step = np.radians(R.LEAN_RATE_DEG_S) / R.MODEL_FPS
    assert e.lean == pytest.approx(step)  # one frame's worth, not the whole bend
    r = axis_rotation(bend_axis(j, low), e.lean)
    np.testing.assert_allclose(out[list(UPPER)] - j[SPINE], (j[list(UPPER)] - j[SPINE]) @ r.T,
                               atol=1e-9)
    g = rot6d_to_matrix(rots[0, 1])
    new = rot6d_to_matrix(tr.rotations[0, 1])
    np.testing.assert_allclose(new[0] @ new[SPINE], r @ g[0] @ g[SPINE], atol=1e-6)
    others = [k for k in range(22) if k != SPINE]
    np.testing.assert_allclose(tr.rotations[0, 1, others], rots[0, 1, others])
    np.testing.assert_array_equal(tr.rotations[0, 0], rots[0, 0])  # other frames untouched
    for _ in range(60):
        R.Rollout._lean(tr, 0, e, 1, j, low, w)
    assert e.lean <= np.radians(R.LEAN_MAX_DEG) + 1e-9
    e.lean = 0.0  # the bend scales with the IK weight (its ramp towards the object)
    np.testing.assert_allclose(R.Rollout._lean(tr, 0, e, 1, j, low, np.full(2, 1e-9)), j,
                               atol=1e-6)


def test_force_input_jitter_scales_only_the_force_window_of_a_share():
    from baselines.common.trainer import jitter_force_inputs

    lin = input_layout("full")
    width = lin.size
    xa = np.ones((4000, width), np.float32)
    before = xa.copy()
    jitter_force_inputs(xa, "full", 0.5, seed=3)
    f = lin["force"]
    rest = np.ones(width, bool)
    rest[f] = False
    assert np.array_equal(xa[:, rest], before[:, rest])        # nothing else moves
    scaled = ~np.all(xa[:, f] == 1.0, axis=1)
    assert 0.45 < scaled.mean() < 0.55
    k = xa[scaled, f][:, 0]
    assert np.allclose(xa[scaled, f], k[:, None])               # one factor per window
    assert k.min() >= 0.0 and k.max() <= 1.5
    again = before.copy()
    jitter_force_inputs(again, "full", 0.5, seed=3)
    assert np.array_equal(again, xa)                            # seeded
    none = before.copy()
    jitter_force_inputs(none, "resistance-contacts", 0.5, seed=3)   # no force input
    assert np.array_equal(none, before)


def test_phase_autoencoder_reconstructs(ds):
    _, _, tracks = training_tracks(ds, "train")
    pae, history = train_pae(tracks, dataclasses.replace(TINY, pae_epochs=4))
    assert history[-1] < history[0]
    fill_phases(pae, tracks)
    assert np.isfinite(tracks.phase).all() and tracks.phase.std() > 0


def test_training_is_deterministic_for_a_seed(ds):
    a = train(method("samp+"), ds, cfg=TINY)
    b = train(method("samp+"), ds, cfg=TINY)
    for k, v in a.net.state_dict().items():
        torch.testing.assert_close(v, b.net.state_dict()[k], rtol=0, atol=0)
    c = train(method("samp+"), ds, cfg=dataclasses.replace(TINY, seed=4))
    assert not torch.equal(c.net.decoder.layers[0].weight, a.net.decoder.layers[0].weight)


def test_checkpoint_reloads_to_identical_predictions(ds, force_bundle, tmp_path):
    path = checkpoint.save(force_bundle, tmp_path / "force.pt")
    back = checkpoint.load(path, "force")
    assert back.info["data_hash"] == force_bundle.info["data_hash"]
    assert back.info["code_version"] and back.info["train"]["seed"] == 3
    eps = [offline_episode(s) for s in ds.sequences("test")]
    a = rollout_arrays(force_bundle, ds, eps, "offline")
    b = rollout_arrays(back, ds, eps, "offline")
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    with pytest.raises(Exception, match="a checkpoint of 'nsm'"):
        checkpoint.load(path, "nsm")
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(Exception, match="bad.pt"):
        checkpoint.load(tmp_path / "bad.pt")
    doc = torch.load(path, weights_only=True)  # a layout another code version wrote
    doc["net"]["layers.2.bias"] = doc["net"]["layers.2.bias"][:, :-1]
    torch.save(doc, tmp_path / "old.pt")
    with pytest.raises(SchemaError, match="network layout") as err:
        checkpoint.load(tmp_path / "old.pt")
    assert err.value.key == "net" and "old.pt" in str(err.value.file)


def test_controller_interface_equals_the_batched_rollout(ds, force_bundle):
    seq = ds.sequences("test")[0]
    ep = offline_episode(seq)
    via_protocol = run_protocol(BaselineController(force_bundle, ds), [ep], "offline")
    batched = rollout_arrays(force_bundle, ds, [ep, offline_episode(ds.sequences("test")[1])],
                             "offline")
    for key in ("joints", "obj_trans"):
        np.testing.assert_allclose(via_protocol[f"{seq.name}/{key}"],
                                   batched[f"{seq.name}/{key}"], atol=1e-4)


def test_resistance_above_capacity_never_lifts_the_object(ds, force_bundle):
    trials = online_trials(ds).trials
    carry = [t for t in trials if t.action == "carry"][:4]
    cap = max(force_bundle.capacity.values())
    heavy = [dataclasses.replace(t, resistance_N=3 * cap + 100, feasible=False) for t in carry]
    out = Rollout(force_bundle, ds).run([online_episode(t) for t in heavy])
    for t, res in zip(heavy, out, strict=True):
        rest = 0.5 * ds.object_mesh(t.object).extent[1]
        assert res["obj_trans"][:, 1].max() <= rest + 1e-6
        np.testing.assert_allclose(res["obj_trans"][:, [0, 2]],
                                   np.tile(np.array(t.object_position)[[0, 2]], (t.frames, 1)),
                                   atol=1e-6)


@pytest.mark.parametrize("name", list(METHODS))
def test_every_method_trains_and_predicts_valid_submissions(ds, name, tmp_path):
    spec = method(name)
    if spec.family == "diffusion":  # fewer denoising steps keep the test short
        spec = dataclasses.replace(spec, sample_steps=3)
    bundle = train(spec, ds, cfg=TINY)
    eps = [offline_episode(s) for s in ds.sequences("test")]
    sub = atomic_save_npz(tmp_path / "off.npz", rollout_arrays(bundle, ds, eps, "offline"))
    res = score(sub, ds.root)
    assert res["method"] == name and np.isfinite(res["mpjpe_cm"])
    assert res["mpjpe_cm"] < 200
    trials = online_trials(ds).trials[::30]  # one of each kind
    arrays = rollout_arrays(bundle, ds, [online_episode(t) for t in trials], "online")
    assert not check_against(arrays, "online.npz", {t.trial_id: t.frames for t in trials},
                             "online")
    for t in trials:
        assert np.isfinite(arrays[f"{t.trial_id}/joints"]).all()


def test_cli_train_predict_online_score(bench_data, tmp_path, capsys, few_trials):
    ckpt, off, on = tmp_path / "nsm.pt", tmp_path / "off.npz", tmp_path / "on.npz"
    trials = write_trials(online_trials(Dataset(bench_data)), tmp_path / "trials.json")
    assert main(["train", "nsm", "--data", str(bench_data), "--out", str(ckpt),
                 "--train-epochs", "1", "--train-samples-per-epoch", "64",
                 "--train-pae-epochs", "1", "--no-progress"]) == 0
    assert "trained nsm" in capsys.readouterr().out
    assert main(["predict", "nsm", "--checkpoint", str(ckpt), "--data", str(bench_data),
                 "--out", str(off), "--no-progress"]) == 0
    assert main(["online", "nsm", "--checkpoint", str(ckpt), "--trials", str(trials),
                 "--data", str(bench_data), "--out", str(on), "--no-progress"]) == 0
    for path, protocol in ((off, "offline"), (on, "online")):
        data, errors = check_submission(path)
        assert not errors and str(data["meta/protocol"]) == protocol
        assert str(data["meta/method"]) == "nsm"
        capsys.readouterr()
        assert main(["score", str(path), "--data", str(bench_data)]) == 0
        out = json.loads(capsys.readouterr().out)
        key = "mpjpe_cm" if protocol == "offline" else "success_rate_pct"
        assert out[key] is not None
    assert main(["predict", "force", "--checkpoint", str(ckpt), "--data", str(bench_data),
                 "--out", str(tmp_path / "x.npz")]) != 0  # wrong method for the checkpoint
    for bad in (tmp_path / "none.json", tmp_path / "broken.json"):
        if bad.name == "broken.json":
            bad.write_text('{"seed": 0}')
        assert main(["online", "nsm", "--checkpoint", str(ckpt), "--trials", str(bad),
                     "--data", str(bench_data), "--out", str(tmp_path / "y.npz")]) != 0
        assert bad.name in capsys.readouterr().err
    assert not (tmp_path / "y.npz").exists()


def test_trains_on_the_imported_force_sample(imported_sample, tmp_path):
    ds = Dataset(imported_sample["root"])
    bundle = train(method("force"), ds, cfg=dataclasses.replace(TINY, samples_per_epoch=64))
    assert bundle.info["sequences"] == len(ds.split("train"))
    assert set(bundle.capacity) <= {"carry", "push_pull"} and bundle.capacity
    eps = [offline_episode(s) for s in ds.sequences("test")]
    sub = atomic_save_npz(tmp_path / "sub.npz", rollout_arrays(bundle, ds, eps, "offline"))
    data, errors = check_submission(sub, {s.name: s.frames for s in ds.sequences("test")},
                                    "offline")
    assert not errors


def test_trains_on_a_simulated_session(rig_session, tmp_path):
    """The simulator's ground truth is a processed dataset like any other."""
    import shutil

    from processing.splits import SplitsConfig, run_splits

    data = tmp_path / "sim"
    for sub in ("sequences", "objects"):
        shutil.copytree(rig_session / "ground_truth" / sub, data / sub)
    run_splits(SplitsConfig(data=data, test_fraction=0.34, val_fraction=0.0))
    ds = Dataset(data)
    bundle = train(method("nsm+"), ds, cfg=TINY)
    assert bundle.info["sequences"] == len(ds.split("train")) >= 1
    eps = [offline_episode(s) for s in ds.sequences("test")]
    sub = atomic_save_npz(tmp_path / "sub.npz", rollout_arrays(bundle, ds, eps, "offline"))
    assert np.isfinite(score(sub, data)["mpjpe_cm"])


# --- defects of the first comparison (issue 19) ------------------------------------------

def test_constant_outputs_come_back_as_their_mean(ds, force_bundle):
    """The pelvis' x/z in its own root frame is always 0 in training: whatever the network
    outputs there must come back as exactly 0, not in metres."""
    lout = output_layout("full")
    ys = force_bundle.y_stats
    pelvis_xz = [lout["pose"].start + 0, lout["pose"].start + 2]
    assert ys.constant[pelvis_xz].all()
    varying = int(np.flatnonzero(~ys.constant[lout["pose"]])[0]) + lout["pose"].start
    np.testing.assert_array_equal(ys.mean[pelvis_xz], 0.0)
    wild = np.random.default_rng(0).normal(0, 50, (7, lout.size)).astype(np.float32)
    back = ys.denorm(wild)
    np.testing.assert_array_equal(back[:, pelvis_xz], 0.0)
    assert np.abs(back[:, varying] - ys.mean[varying]).max() > 0  # a varying one does vary
    torch.testing.assert_close(ys.denorm(torch.from_numpy(wild)), torch.from_numpy(back))
    # the rollout's predictions, and what normalisation does with a constant input
    x = build_inputs(*_frame_inputs(ds), "full")
    y = Rollout(force_bundle, ds).predict(x, [None] * len(x))
    np.testing.assert_array_equal(y[:, pelvis_xz], 0.0)
    xs = force_bundle.x_stats
    assert np.isfinite(xs.norm(x)).all() and (xs.divisor > 0).all()


def _frame_inputs(ds):
    _, _, tracks = training_tracks(ds, "train")
    ep, t = sample_index(tracks)
    return tracks, ep[::25], t[::25]


def test_rotations_are_features_and_submissions_pose_the_body(ds, force_bundle, tmp_path):
    """Inputs and outputs carry the 22 joints' 6D rotations; every method submits
    poses / trans whose body model puts the pelvis where its joints are, so the mesh
    metrics are measured."""
    tracks, ep, t = _frame_inputs(ds)
    lin, lout = input_layout("full"), output_layout("full")
    assert lin["rotations"].stop - lin["rotations"].start == 22 * 6
    y = build_outputs(tracks, ep, t, "full")
    x1 = build_inputs(tracks, ep, t + 1, "full")
    np.testing.assert_allclose(y[:, lout["rotations"]], x1[:, lin["rotations"]], atol=1e-5)
    eps = [offline_episode(s) for s in ds.sequences("test")]
    arrays = rollout_arrays(force_bundle, ds, eps, "offline")
    model = ds.body_model(force_bundle.info["body_model"], "neutral")
    for e in eps:
        poses, trans = arrays[f"{e.name}/poses"], arrays[f"{e.name}/trans"]
        assert poses.shape == (e.frames, 66) and trans.shape == (e.frames, 3)
        out = model.forward(poses[::20].astype(np.float64), arrays[f"{e.name}/betas"],
                            trans[::20].astype(np.float64))
        np.testing.assert_allclose(out.joints[:, 0], arrays[f"{e.name}/joints"][::20, 0],
                                   atol=1e-4)
        # the first frame's rotations are the given pose's
        np.testing.assert_allclose(poses[0], e.init_poses[:66], atol=1e-4)
    sub = atomic_save_npz(tmp_path / "off.npz", arrays)
    res = score(sub, ds.root)
    assert res["non_collision_pct"] is not None and res["penetration_cm"] is not None


def test_facing_is_smoothed_over_the_gait():
    """A pelvis that swings +-15 deg with every stride on a straight walk: the smoothed
    facing turns far less than the raw one and keeps the walking direction."""
    from baselines.common.frames import orient_yaw, turn_rate

    fps = 30.0
    tt = np.arange(0, 6, 1 / fps)
    yaw = np.radians(15) * np.sin(2 * np.pi * 1.0 * tt) + 0.2
    aa = np.stack([np.zeros_like(yaw), yaw, np.zeros_like(yaw)], 1)
    raw, smooth = orient_yaw(aa), orient_yaw(aa, fps)
    np.testing.assert_allclose(raw, yaw, atol=1e-9)
    assert turn_rate(raw, fps) > 50 and turn_rate(smooth, fps) < 0.25 * turn_rate(raw, fps)
    assert abs(np.median(smooth) - 0.2) < 0.02


def test_interdiff_plays_out_its_denoised_window(ds):
    spec = dataclasses.replace(method("interdiff"), sample_steps=2)
    bundle = train(spec, ds, cfg=TINY)
    roll = Rollout(bundle, ds)
    calls = []
    real = roll.predict

    def counting(x, eps):
        calls.append(len(x))
        return real(x, eps)

    roll.predict = counting
    ep = offline_episode(ds.sequences("test")[0])
    frames = len(np.arange(0.0, (ep.frames - 1) / ep.fps + 1e-9, 1 / 30.0))
    roll.run([ep])
    stride = spec.window // 2
    assert len(calls) == -(-(frames - 1) // stride)


def test_online_planner_walks_briskly_and_stops_short_of_the_object(ds, force_bundle):
    roll = Rollout(force_bundle, ds)
    speeds = force_bundle.info["speeds_p90"]
    assert roll.approach_speed >= roll.speed[1] and roll.approach_speed <= 1.4
    assert roll.approach_speed == pytest.approx(min(max(speeds.get("1", 0), roll.speed[1]),
                                                    1.4))
    trial = dataclasses.replace(online_trials(ds).trials[0], object_position=(0.0, 0.0, 6.0),
                                start_root=(0.0, 0.0, 0.0))
    e = roll._episode(online_episode(trial))
    tr, _, _ = roll._tracks([e])
    roll._plan(tr, 0, e, 0)
    ahead = tr.origin[0, 30]  # the plan one second ahead: straight at the object
    assert ahead[2] == pytest.approx(roll.approach_speed, rel=1e-6) and abs(ahead[0]) < 1e-9
    # near the stopping point the plan halts there (STOP_M from the surface, never
    # closer) and takes over the root entirely
    half_z = 0.5 * ds.object_mesh(trial.object).extent[2]
    tr.origin[0, 1] = np.array([0.0, 0.0, 6.0 - half_z - STOP_M - 0.2])
    gap = roll._gap(tr, 0, e, 1)
    roll._plan(tr, 0, e, 1)
    assert e.remaining == pytest.approx(gap - STOP_M) and 0.1 < e.remaining < roll.approach_speed
    assert tr.origin[0, 31][2] == pytest.approx(tr.origin[0, 1][2] + e.remaining)
    assert roll._gap(tr, 0, e, 31) >= STOP_M - 1e-6


@pytest.mark.parametrize("yaw", [0.0, np.pi / 2, 0.7])
def test_online_approach_stands_the_pelvis_stop_m_from_the_surface(ds, force_bundle, yaw):
    """Whichever side of the object the person comes to (a long box's broad side
    included), the approach ends with the pelvis STOP_M from the object's surface (as the
    data's people stand at first touch), not from its half-width."""
    roll = Rollout(force_bundle, ds)
    trial = dataclasses.replace(online_trials(ds).trials[0], object_position=(0.0, 0.0, 4.0),
                                object_yaw=yaw, start_root=(0.0, 0.0, 0.0))
    e = roll._episode(online_episode(trial))
    tr, _, _ = roll._tracks([e])
    k = int(FUTURE[0])
    for t in range(e.frames - 1):  # follow the plan frame by frame
        roll._plan(tr, 0, e, t)
        if e.mode == "interact":
            break
        tr.origin[0, t + 1] = tr.origin[0, t] + (tr.origin[0, t + k] - tr.origin[0, t]) / k
    assert e.mode == "interact"
    assert STOP_M - 0.02 <= roll._gap(tr, 0, e, t) <= STOP_M + 0.1
    stand = np.array([0.0, 0.0, 4.0]) - e.stand * np.array([np.sin(e.interact_yaw), 0.0,
                                                            np.cos(e.interact_yaw)])
    tr.origin[0, t] = stand
    assert roll._gap(tr, 0, e, t) == pytest.approx(STOP_M, abs=0.02)


def test_online_resistance_is_felt_only_on_touch(ds, force_bundle):
    """In the data the resistance is non-zero on contact frames only: online the network
    must see it the same way (the object-motion test still uses the trial's)."""
    roll = Rollout(force_bundle, ds)
    trial = next(t for t in online_trials(ds).trials if t.hands == "right")
    e = roll._episode(online_episode(trial))
    tr, sub_t, sub_r = roll._tracks([e])
    assert not tr.resistance.any()          # nothing felt before the hands touch
    wrists = [ARMS[0][2], ARMS[1][2]]
    tr.joints[0, 1, wrists] = sub_t[0, 0] + np.array([0.0, 3.0, 0.0])   # far above it
    roll._move_object(tr, sub_t, sub_r, 0, e, 0, True, sub_t[0, 0], True, 0.0)
    assert tr.resistance[0, 1] == 0.0 and not e.held
    tr.joints[0, 2, wrists] = sub_t[0, 1]    # both wrists at the object's centre
    roll._move_object(tr, sub_t, sub_r, 0, e, 1, True, sub_t[0, 1], True, 0.0)
    assert tr.resistance[0, 2] == pytest.approx(trial.resistance_N)
    assert roll._resistance(tr, 0, e, 0) == pytest.approx(trial.resistance_N)


def test_a_known_resistance_is_the_tasks_from_the_first_frame(ds, force_bundle):
    """FORCE (``resistance_known``) sees each episode's resistance from its first frame,
    in training (the sequence's largest, also before the hands touch) and at run time
    (online the trial's, offline the given signal's largest), while the felt track stays
    0 until a hand touches; a method without it sees the felt track."""
    from baselines.common.features import task_resistance, with_known_resistance

    assert method("force").resistance_known and not method("nsm+").resistance_known
    _, _, tracks = training_tracks(ds, "train")
    ep, t = sample_index(tracks)
    col = input_layout("full")["resistance"]
    task = tracks.resistance.max(axis=1)
    felt = build_inputs(tracks, ep, t, "full")[:, col][:, 0]
    known = build_inputs(with_known_resistance(tracks, True), ep, t, "full")[:, col][:, 0]
    np.testing.assert_allclose(felt, tracks.resistance[ep, t], rtol=1e-6)
    np.testing.assert_allclose(known, task[ep], rtol=1e-6)
    before = (tracks.resistance[ep, t] == 0) & (task[ep] > 0)
    assert before.sum() > 10            # frames before the hands touch: 0 felt, known > 0
    assert with_known_resistance(tracks, False) is tracks
    np.testing.assert_allclose(task_resistance(np.zeros((2, 0))), [0.0, 0.0])
    # the trained network's input statistics are the known resistance's
    np.testing.assert_allclose(force_bundle.x_stats.mean[col][0], known.mean(), rtol=1e-4)

    trials = [tr for tr in online_trials(ds).trials if tr.action == "push"][:2]
    seq = ds.sequences("test")[0]
    for bundle, expect_known in ((force_bundle, True), (dataclasses.replace(
            force_bundle, spec=dataclasses.replace(force_bundle.spec,
                                                   resistance_known=False)), False)):
        roll = Rollout(bundle, ds)
        eps = [roll._episode(online_episode(tr)) for tr in trials] + [
            roll._episode(offline_episode(seq))]
        tr, _, _ = roll._tracks(eps)
        assert not tr.resistance[:2].any()  # the felt track: nothing before a touch
        x0 = build_inputs(tr, np.arange(3), np.zeros(3, int), "full")[:, col][:, 0]
        if expect_known:
            np.testing.assert_allclose(x0, [trials[0].resistance_N, trials[1].resistance_N,
                                            float(np.max(eps[2].ctrl["resistance"]))])
        else:
            assert tr.task_resistance is None
            np.testing.assert_allclose(x0[:2], 0.0)


def test_online_force_is_fed_back_only_where_a_hand_touches(ds, force_bundle):
    """In the data only contact frames carry force: online the network's own force is
    fed back as 0 while no hand touches the object, now and at the future samples where
    no contact is predicted or planned (a force that drifted during the approach kept
    carries from lifting); a touching hand keeps the prediction."""
    roll = Rollout(force_bundle, ds)
    trial = next(t for t in online_trials(ds).trials if t.hands == "right")
    e = roll._episode(online_episode(trial))
    tr, sub_t, sub_r = roll._tracks([e])
    wrists = [ARMS[0][2], ARMS[1][2]]
    fut = 1 + FUTURE
    tr.force[0, :] = np.array([0.0, -150.0, 0.0])   # a drifted prediction everywhere
    tr.contacts[0, fut[-1], 1] = 1.0                 # one future contact is expected
    tr.joints[0, 1, wrists] = sub_t[0, 0] + np.array([0.0, 3.0, 0.0])   # far above it
    roll._move_object(tr, sub_t, sub_r, 0, e, 0, True, sub_t[0, 0], True, 0.0)
    assert not tr.force[0, 1].any() and not tr.force[0, fut[:-1]].any()
    assert tr.force[0, fut[-1], 1] == -150.0         # the expected contact keeps it
    tr.force[0, 2] = np.array([0.0, 80.0, 0.0])
    tr.joints[0, 2, wrists] = sub_t[0, 1]            # both wrists at the object's centre
    roll._move_object(tr, sub_t, sub_r, 0, e, 1, True, sub_t[0, 1], True, 0.0)
    assert tr.force[0, 2, 1] == 80.0


@pytest.mark.parametrize("action, facing, expect", [
    ("carry", 0.3, (0.0, 1.0, 0.0)), ("push", 0.0, (0.0, 0.0, 1.0)),
    ("push", np.pi / 2, (1.0, 0.0, 0.0)), ("pull", 0.0, (0.0, 0.0, -1.0))])
def test_the_planned_force_works_against_the_resistance(action, facing, expect):
    """The planner's intended force has the trial's resistance as its driving part
    (benchmark.physics.driving_force), lifting or along / against the facing."""
    from baselines.common.rollout import planned_force
    from benchmark.physics import driving_force

    f = planned_force(action, 120.0, facing)
    assert f == pytest.approx(120.0 * np.array(expect), abs=1e-9)
    assert driving_force(f, action) == pytest.approx(120.0)


def test_online_force_window_holds_the_plan_during_the_interaction(ds, force_bundle):
    """Once the approach ends, the force window's future samples are the planned force
    (as the trajectory window is the planned path) for FORCE, which is given the
    resistance; the force the object-motion test checks stays the network's own."""
    trial = dataclasses.replace(next(t for t in online_trials(ds).trials
                                     if t.action == "carry"),
                                object_position=(0.0, 0.5, 0.45), start_root=(0.0, 0.95, 0.0))
    roll = Rollout(force_bundle, ds)
    seen = {}
    orig = roll._move_object

    def spy(tr, sub_trans, sub_rot, i, e, t, online, pred, physics, contact):
        if e.mode == "interact" and "future" not in seen:
            seen["future"] = tr.force[i, np.minimum(t + 1 + FUTURE, e.frames - 1)].copy()
        orig(tr, sub_trans, sub_rot, i, e, t, online, pred, physics, contact)

    roll._move_object = spy
    roll.run([online_episode(trial)])
    assert "future" in seen, "the approach never ended"
    plan = np.array([0.0, trial.resistance_N, 0.0])
    assert seen["future"] == pytest.approx(np.tile(plan, (len(FUTURE), 1)))


def test_online_traces_record_what_the_object_motion_test_saw(ds, force_bundle):
    """The rollout's trace of an online trial: a frame with the hands on the object and a
    force above its resistance moves it, with that force recorded; a frame with the hands
    away records no force and no motion; above the strongest force of the training data
    the object never moves in a whole rollout."""
    from baselines.report import online_traces, trace_summary
    from benchmark.physics import GATE

    cap = force_bundle.capacity.get("carry", max(force_bundle.capacity.values()))
    trial = next(t for t in online_trials(ds).trials if t.action == "carry" and t.feasible
                 and t.resistance_N < 0.5 * cap)
    roll = Rollout(force_bundle, ds)
    e = roll._episode(online_episode(trial))
    tr, sub_t, sub_r = roll._tracks([e])
    wrists = [ARMS[0][2], ARMS[1][2]]
    lift = 2 * trial.resistance_N
    tr.force[0, :] = np.array([0.0, lift, 0.0])
    tr.joints[0, 1, wrists] = sub_t[0, 0]                # both wrists at the centre
    roll._move_object(tr, sub_t, sub_r, 0, e, 0, True, sub_t[0, 0] + 0.05, True, 0.0)
    tr.joints[0, 2, wrists] = sub_t[0, 1] + np.array([0.0, 3.0, 0.0])   # far above it
    roll._move_object(tr, sub_t, sub_r, 0, e, 1, True, sub_t[0, 1], True, 0.0)
    t = e.trace
    assert t["touching"][1].all() and t["held"][1] and not t["held"][2]
    assert t["drive_n"][1] == pytest.approx(lift)
    assert t["resistance_n"][1] == pytest.approx(trial.resistance_N)
    assert np.isnan(t["drive_n"][2]) and not t["touching"][2].any()
    s = trace_summary(t, trial.hands)
    assert s["touched"] == 1 and s["first_touch"] == 1 and s["held_pct"] == 100.0
    assert s["drive_ratio"] == pytest.approx(lift / trial.resistance_N)

    heavy = dataclasses.replace(trial, feasible=False,
                                resistance_N=3 * max(force_bundle.capacity.values()) + 100)
    traces = online_traces(force_bundle, ds, [heavy])
    h = traces[heavy.trial_id]
    assert h["held"].shape == (heavy.frames,) and not h["held"].any()
    finite = np.isfinite(h["drive_n"])
    assert (h["drive_n"][finite] < (1 - GATE.margin) * heavy.resistance_N).all()


def test_baselines_stage_resumes_and_writes_results(bench_data, tmp_path, capsys, monkeypatch,
                                                    few_trials):
    out = tmp_path / "bl"
    args = ["baselines", "--data", str(bench_data), "--out", str(out), "--methods", "nsm",
            "force", "--train-budget-frames", "768", "--train-batch-size", "32",
            "--train-pae-epochs", "1",
            "--train-curve-points", "3", "--no-progress"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "2 ran" in text
    for name in ("nsm", "force"):
        for f in (f"scores/{name}.json", f"checkpoints/{name}.pt", f"curves/{name}.png",
                  f"submissions/{name}_offline.npz", f"submissions/{name}_online.npz",
                  f"tables/{name}_offline.npz", f"tables/{name}_online.npz"):
            assert (out / f).stat().st_size > 0, f
        doc = json.loads((out / "scores" / f"{name}.json").read_text())
        curve = doc["training"]["curve"]
        assert len(curve["train"]) == 3 and curve["frames"][-1] == 768  # 3 of FORCE's
        # 8-frame clips at batch 32, 24 of NSM's one-frame steps
        assert all(v is not None and np.isfinite(v) for v in curve["val"])
        assert doc["offline"]["mpjpe_cm_ci95"] and doc["offline"]["non_collision_pct"] is not None
    results = json.loads((out / "results.json").read_text())
    assert set(results["methods"]) == {"nsm", "force"}
    assert results["settings"]["train"]["budget_frames"] == 768
    assert results["settings"]["force_horizons_s"] == [0.5, 1.0]   # the default
    from core.provenance import cpu_model
    assert results["settings"]["processor"] == {"model": cpu_model()[0], "simd": cpu_model()[1],
                                                "cpus": os.cpu_count()}
    md = (out / "RESULTS.md").read_text()
    assert "| force |" in md and "FORCE paper" in md and "[" in md
    assert (out / "figure5_com_resistance.png").stat().st_size > 0
    assert any("FORCE vs nsm, offline mpjpe_cm" in n for n in results["findings"])
    com = [n for n in results["findings"] if n.startswith("CoM lean against the load")]
    assert len(com) == 4 and all("per action: " in n and "(n=" in n for n in com)
    assert any("resistance swept" in n for n in com)  # FORCE's sweep (Figure 5)
    assert (out / "submissions" / "force_sweep.npz").stat().st_size > 0
    assert not (out / "submissions" / "nsm_sweep.npz").exists()  # force only, by default
    from baselines.com_response import sweep_trials
    from benchmark.protocols import read_trials

    trial_set = read_trials(out / "trials.json")
    swept = sweep_trials(trial_set.trials, trial_set.capacity_N)
    assert len(swept) >= 2 * len(trial_set.trials)  # three masses, the feasible ones
    with np.load(out / "submissions" / "force_sweep.npz") as z:
        assert {t.trial_id for t in swept} <= {k.split("/")[0] for k in z.files}
    outcomes = results["online_outcomes"]
    assert set(outcomes) == {"nsm", "force"}
    n_trials = 3 * 4  # few_trials: 3 per kind
    assert all(sum(o["all"].values()) == n_trials for o in outcomes.values())
    assert "## Why online trials fail" in md and "| force | all |" in md
    # a second run retrains nothing; a method whose outputs went missing reruns alone
    stamp = (out / "checkpoints" / "force.pt").stat().st_mtime_ns
    assert main(args) == 0
    assert "0 ran, 2 up to date" in capsys.readouterr().out
    (out / "scores" / "nsm.json").unlink()
    assert main(args) == 0
    assert "1 ran, 1 up to date" in capsys.readouterr().out
    assert (out / "checkpoints" / "force.pt").stat().st_mtime_ns == stamp
    # a new stage version (a changed rollout) rolls out and scores again, reusing the
    # checkpoints trained with the same data and settings
    from baselines.stage import BaselinesStage

    score_stamp = (out / "scores" / "force.json").stat().st_mtime_ns
    trained_s = json.loads((out / "scores" / "force.json").read_text())["training"]["seconds"]
    monkeypatch.setattr(BaselinesStage, "version", BaselinesStage.version + "-test")
    assert main(args) == 0
    assert "2 ran" in capsys.readouterr().out
    assert (out / "checkpoints" / "force.pt").stat().st_mtime_ns == stamp
    assert (out / "scores" / "force.json").stat().st_mtime_ns != score_stamp
    # the training's seconds (with the shared autoencoder's) travel with the checkpoint
    assert json.loads((out / "scores" / "force.json").read_text())["training"]["seconds"] \
        == trained_s
    # other training settings do retrain (the stage keeps a checkpoint only when
    # reusable_checkpoint accepts it; the retraining path itself ran in the first call)
    from baselines.stage import DEFAULT_TRAIN, reusable_checkpoint

    train_cfg = TrainConfig(**{**DEFAULT_TRAIN, "budget_frames": 768, "batch_size": 32,
                               "pae_epochs": 1, "curve_points": 3})
    ds = split_hash(Dataset(bench_data), "train")
    assert reusable_checkpoint(out / "checkpoints" / "nsm.pt", method("nsm"), ds,
                               train_cfg) is not None
    for change in ({"lr": 2e-4}, {"budget_frames": 384}, {"seed": 1}):
        assert reusable_checkpoint(out / "checkpoints" / "nsm.pt", method("nsm"), ds,
                                   dataclasses.replace(train_cfg, **change)) is None, change
    # where and on how many threads it trained does not count (a GPU's checkpoint is kept)
    assert reusable_checkpoint(out / "checkpoints" / "nsm.pt", method("nsm"), ds,
                               dataclasses.replace(train_cfg, device="cuda", threads=7))
    assert reusable_checkpoint(out / "checkpoints" / "nsm.pt", method("nsm"), "other-hash",
                               train_cfg) is None  # other data
    assert reusable_checkpoint(out / "checkpoints" / "nsm.pt", method("nsm"),
                               {"its-legacy-form", ds}, train_cfg) is not None  # either form
    assert reusable_checkpoint(out / "checkpoints" / "force.pt", method("nsm"), ds,
                               train_cfg) is None  # another method's checkpoint
    # a later run of FORCE alone pairs with the baselines' scoring rows an earlier run
    # left in the results folder (as the committed baselines/tables): the same pairs
    import shutil

    from baselines.report import ANALYSES_MARKER

    dest = tmp_path / "results"
    shutil.copytree(out / "tables", dest / "tables")
    (dest / "tables" / "force_offline.npz").unlink()
    (dest / "tables" / "force_online.npz").unlink()
    first = json.loads((out / "results.json").read_text())
    (dest / "results.json").write_text(json.dumps(first))
    md = (out / "RESULTS.md").read_text()
    assert md.rstrip().endswith(ANALYSES_MARKER)
    analysis = "\n## An analysis written by hand\n\nkept across merges\n"
    (dest / "RESULTS.md").write_text(md + analysis)
    later = [a if a != str(out) else str(tmp_path / "bl2") for a in args]
    later[later.index("--methods") + 1:later.index("--methods") + 3] = ["force"]
    for _ in range(2):  # the second merge keeps the same (nothing doubles)
        assert main(later + ["--results", str(dest), "--merge"]) == 0
        capsys.readouterr()
        res = json.loads((dest / "results.json").read_text())
        assert set(res["methods"]) == {"force", "nsm"}  # nsm kept from the earlier run
        assert res["methods"]["nsm"] == first["methods"]["nsm"]
        assert res["online_outcomes"]["nsm"] == first["online_outcomes"]["nsm"]
        assert res["settings"]["separate_calls"]["nsm"]["data_hash_differs"] is False
        assert "force" not in res["settings"]["separate_calls"]
        text = (dest / "RESULTS.md").read_text()
        assert text.count("| nsm |") == md.count("| nsm |") > 0  # its table rows, once
        assert text.count("kept across merges") == 1
        assert text.index(ANALYSES_MARKER) < text.index("An analysis written by hand")
    for proto in ("offline", "online"):
        now, before = (r["paired"][f"force-vs-nsm/{proto}"] for r in (res, first))
        assert now.keys() == before.keys()
        for key, m in now.items():  # nsm's side read back exactly; FORCE retrained the
            assert m["b"] == before[key]["b"], key  # same up to torch's threads' rounding
            assert (m["a"] is None) == (before[key]["a"] is None), key
            assert m["a"] is None or m["a"] == pytest.approx(before[key]["a"], rel=1e-6,
                                                             abs=1e-9), key
        assert (dest / "tables" / f"force_{proto}.npz").exists()  # this run's rows, kept
    assert any("nsm's rows from an earlier run: tables/nsm_" in n for n in res["findings"])
    div = [n for n in res["findings"] if "diversity closest" in n]  # over nsm (kept) too
    assert len(div) == 1 and "over the 2 methods" in div[0], div
    # other force horizons roll out again without retraining; a method without a force
    # rolls out exactly as before, and the results record the horizons
    before = {n: dict(np.load(out / "submissions" / f"{n}_online.npz")) for n in ("nsm", "force")}
    assert main(args + ["--force-horizons-s", "0.5"]) == 0   # stage 9's rule
    assert "2 ran" in capsys.readouterr().out
    assert (out / "checkpoints" / "force.pt").stat().st_mtime_ns == stamp
    assert json.loads((out / "results.json").read_text())["settings"]["force_horizons_s"] \
        == [0.5]
    after = {n: dict(np.load(out / "submissions" / f"{n}_online.npz")) for n in ("nsm", "force")}
    assert after["nsm"].keys() == before["nsm"].keys()
    assert all(np.array_equal(after["nsm"][k], before["nsm"][k]) for k in before["nsm"])



def test_a_training_setting_a_checkpoint_predates_counts_at_its_default():
    # a checkpoint written before a setting existed trained as its default says, so a new
    # setting left at its default does not retrain every checkpoint
    from baselines.stage import _settings

    full = dataclasses.asdict(TrainConfig())
    older = {k: v for k, v in full.items() if k != "force_input_jitter"}
    assert _settings(older) == _settings(full)
    assert _settings(older) != _settings({**full, "force_input_jitter": 0.5})
    assert _settings({**full, "threads": 3, "device": "cuda"}) == _settings(full)

def test_a_gpu_device_without_a_gpu_is_a_clear_error(bench_data, tmp_path, capsys):
    from baselines.common.trainer import resolve_device
    from core.errors import ConfigError

    assert resolve_device("cpu").type == "cpu"
    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")  # the error path needs a machine without
    with pytest.raises(ConfigError, match="no CUDA GPU"):
        resolve_device("cuda")
    assert main(["train", "nsm", "--data", str(bench_data), "--out", str(tmp_path / "x.pt"),
                 "--train-device", "cuda", "--no-progress"]) != 0
    assert "no CUDA GPU" in capsys.readouterr().err
    assert not (tmp_path / "x.pt").exists()


def test_the_phase_autoencoder_is_trained_once_per_split_and_settings(ds, tmp_path):
    from baselines.common.trainer import shared_pae

    cfg = dataclasses.replace(TINY, pae_epochs=1)
    a = shared_pae(ds, "train", cfg, tmp_path)
    files = list(tmp_path.glob("pae-*.pt"))
    assert len(files) == 1
    stamp = files[0].stat().st_mtime_ns
    b = shared_pae(ds, "train", cfg, tmp_path)  # read back, not retrained
    assert files[0].stat().st_mtime_ns == stamp
    for k, v in a.state_dict().items():
        torch.testing.assert_close(v, b.state_dict()[k], rtol=0, atol=0)
    shared_pae(ds, "train", dataclasses.replace(cfg, pae_lr=2e-3), tmp_path)
    assert len(list(tmp_path.glob("pae-*.pt"))) == 2  # other settings: another one


@pytest.fixture
def toy_method():
    """The toy baseline registered for one test (and taken out again, so that later
    tests see the shipped methods only)."""
    import sys

    from tests.baselines import toy_baseline  # registers on import

    yield toy_baseline.TOY
    METHODS.pop("toy", None)
    sys.modules.pop("tests.baselines.toy_baseline", None)


def test_a_toy_baseline_trains_rolls_out_and_is_listed(ds, toy_method, tmp_path, capsys):
    from baselines.families import families
    from baselines.report import results_doc

    assert {"moe", "cvae", "diffusion", "toy-linear"} <= {f.name for f in families()}
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    assert "toy (toy-linear): toy: a linear next-frame regressor" in capsys.readouterr().out
    bundle = train(method("toy"), ds, cfg=TINY)
    assert isinstance(bundle.net, torch.nn.Linear)
    back = checkpoint.load(checkpoint.save(bundle, tmp_path / "toy.pt"), "toy")
    eps = [offline_episode(s) for s in ds.sequences("test")]
    sub = atomic_save_npz(tmp_path / "toy.npz", rollout_arrays(back, ds, eps, "offline"))
    s = score(sub, ds.root)
    assert s["method"] == "toy" and np.isfinite(s["mpjpe_cm"])
    doc = results_doc({"toy": {"offline": s, "online": s, "training": {
        **{k: bundle.info.get(k) for k in ("seconds", "motion_frames_per_s", "samples",
                                           "sequences", "final_loss", "data_hash",
                                           "code_version", "device")},
        "curve": {"frames": [1], "val": [None]}}}})
    assert doc["toy"]["about"]["url"] == "https://example.org/toy"
    with pytest.raises(Exception, match="unknown method family 'nope'"):
        checkpoint.build_motion_net(dataclasses.replace(method("toy"), family="nope"))


def test_results_tables_list_methods_in_registry_order_whatever_the_merge_order():
    from baselines.report import OUTCOMES, in_registry_order, results_markdown

    assert in_registry_order(["zz-plugin", "samp+", "interdiff", "nsm", "force-no-contact",
                              "a-plugin", "force"]) == [
        "force", "force-no-contact", "nsm", "samp+", "interdiff", "a-plugin", "zz-plugin"]
    entry = {"offline": {"mpjpe_cm": 1.0}, "online": {"success_rate_pct": 2.0},
             "training": {"frames": 1, "motion_frames_per_s": 1.0, "seconds": 1.0,
                          "final_loss": 0.1, "final_val_loss": 0.1},
             "rollout_seconds": 1.0, "scoring_seconds": 1.0}
    merged = ["samp", "force-no-resistance", "nsm", "force"]  # as a merge appends them
    counts = {k: 0 for k in OUTCOMES}
    md = results_markdown({n: entry for n in merged}, {}, [],
                          {n: {"all": counts} for n in merged})
    checked = []
    for section in md.split("\n## ")[1:]:  # offline, online, outcomes, training
        rows = [line.split(" | ")[0][2:] for line in section.splitlines()
                if line.startswith("| ") and line[2:].split(" | ")[0] in merged]
        if rows:
            assert rows == ["force", "force-no-resistance", "nsm", "samp"], section[:20]
            checked.append(section.split("\n")[0])
    assert len(checked) == 4, checked


def test_negative_force_horizons_are_refused_before_any_training(bench_data, tmp_path, capsys):
    out = tmp_path / "bl"
    assert main(["baselines", "--data", str(bench_data), "--out", str(out), "--methods", "force",
                 "--force-horizons-s", "0.5", "-1", "--no-progress"]) != 0
    err = capsys.readouterr().err
    assert "force ensemble horizons" in err and "-1.0" in err, err
    assert not (out / "checkpoints").exists() and not (out / "scores").exists()


def test_an_unknown_sweep_method_is_refused_before_any_training(bench_data, tmp_path, capsys):
    out = tmp_path / "bl"
    assert main(["baselines", "--data", str(bench_data), "--out", str(out), "--methods", "force",
                 "--sweep-methods", "forse", "--no-progress"]) != 0
    err = capsys.readouterr().err
    assert "unknown method 'forse'" in err, err
    assert not (out / "checkpoints").exists() and not (out / "scores").exists()


@pytest.mark.parametrize("share", [-0.1, 1.5])
def test_a_force_input_jitter_outside_0_1_is_refused_before_training(bench_data, tmp_path,
                                                                     capsys, share):
    assert main(["train", "force", "--data", str(bench_data), "--out", str(tmp_path / "x.pt"),
                 "--train-force-input-jitter", str(share), "--no-progress"]) != 0
    err = capsys.readouterr().err
    assert "force_input_jitter" in err and str(share) in err
    assert not (tmp_path / "x.pt").exists()


def test_online_trial_outcomes_say_why_a_trial_failed(ds):
    from baselines.report import OUTCOMES, trial_outcome

    trial = dataclasses.replace(next(t for t in online_trials(ds).trials
                                     if t.action == "push"), hands="both")
    t = trial.frames
    still = np.zeros((t, 3))
    slid = np.zeros((t, 3))
    slid[:, 2] = np.linspace(0.0, 0.5, t)     # 50 cm over the trial
    nudged = np.zeros((t, 3))
    nudged[:, 2] = np.linspace(0.0, 0.1, t)   # 10 cm: moved, but under the 20 cm
    far, near = np.full((t, 2), 0.5), np.full((t, 2), 0.05)
    one_hand = near.copy()
    one_hand[:, 1] = 0.5                       # the right hand never arrives
    assert trial_outcome(trial, near, slid) == OUTCOMES[0]
    assert trial_outcome(trial, far, slid) == OUTCOMES[1]
    assert trial_outcome(trial, one_hand, slid) == OUTCOMES[1]
    assert trial_outcome(trial, near, still) == OUTCOMES[2]
    assert trial_outcome(trial, near, nudged) == OUTCOMES[3]


def _normalised_samples(ds, physics):
    _, _, tracks = training_tracks(ds, "train")
    ep, t = sample_index(tracks)
    x = build_inputs(tracks, ep, t, physics)
    y = build_outputs(tracks, ep, t, physics)
    xs, ys = checkpoint.Stats.of(x), checkpoint.Stats.of(y)
    return (torch.from_numpy(xs.norm(x).astype(np.float32)),
            torch.from_numpy(ys.norm(y).astype(np.float32)), ep, t,
            checkpoint.OutputsToInputs(xs, ys))


def test_fed_back_inputs_are_the_prediction_in_input_units(ds):
    """Scheduled sampling's next input: with p = 1 its pose, rotations, phase and the
    force window's current and future samples are the prediction converted to input
    normalisation, everything else is the data's; with p = 0 it is the data's next
    input. Fed the targets (the next frame's data), those parts come back as the data's
    next inputs: the definitions and the conversion round-trip."""
    from baselines.families import fed_back, fed_back_slices

    spec = method("force")
    x, y, ep, t, conv = _normalised_samples(ds, spec.physics)
    same = np.flatnonzero((ep[1:] == ep[:-1]) & (t[1:] == t[:-1] + 1))[:64]
    cur, nxt = torch.from_numpy(same), torch.from_numpy(same + 1)
    gen = torch.Generator().manual_seed(0)
    lin, lout = input_layout(spec.physics), output_layout(spec.physics)
    force = lin["force"]
    parts = {k: (lin[k], lout[k]) for k in ("pose", "rotations", "phase")}
    parts["force"] = (slice(force.stop - 28, force.stop), lout["force"])  # offsets 0..30
    assert sorted(fed_back_slices(spec), key=lambda p: p[0].start) == sorted(
        parts.values(), key=lambda p: p[0].start)
    assert len(fed_back_slices(method("nsm"))) == 3  # no force input: none fed back
    pred = y[cur] + 0.3  # a prediction off the data by 0.3 output standard deviations
    own = fed_back(spec, x, nxt, pred, 1.0, gen, conv)
    data = fed_back(spec, x, nxt, pred, 0.0, gen, conv)
    torch.testing.assert_close(data, x[nxt])
    for sl_in, sl_out in parts.values():
        torch.testing.assert_close(own[:, sl_in], conv.convert(pred, sl_in, sl_out))
    for k in ("pose", "rotations", "force"):  # (the synthetic set's phases are all 0)
        assert not torch.allclose(own[:, parts[k][0]], x[nxt][:, parts[k][0]], atol=1e-3)
    exact = fed_back(spec, x, nxt, y[cur], 1.0, gen, conv)
    for k in ("pose", "force"):
        torch.testing.assert_close(exact[:, parts[k][0]], x[nxt][:, parts[k][0]], atol=2e-3,
                                   rtol=0)
    rest = np.ones(lin.size, bool)
    for sl_in, _ in parts.values():
        rest[sl_in] = False
    torch.testing.assert_close(own[:, rest], x[nxt][:, rest])


def test_a_scheduled_mixture_of_experts_trains_through_its_own_predictions(ds):
    """``scheduled``: the mixture's loss is the mean over a clip of ``scheduled_clip``
    frames; with p = 0 that is the one-step MSE averaged over the clip's frames; with
    p = 1 the later frames see the network's own outputs (a different loss, with
    gradients through them). Unscheduled, the clip is one frame. A clip counts its
    frames against the training budget."""
    from baselines.families import family

    plain = method("force-1step")  # FORCE trained one step ahead
    sched = dataclasses.replace(method("force"), scheduled_clip=4)
    fam = family("moe")
    assert fam.clip_length(plain) == 1 and fam.frames_per_sample(plain) == 1
    assert fam.clip_length(sched) == 4 and fam.frames_per_sample(sched) == 4
    x, y, ep, t, conv = _normalised_samples(ds, plain.physics)
    from baselines.common.trainer import clip_starts

    idx = torch.from_numpy(clip_starts(ep, t, 4)[:32])
    torch.manual_seed(0)
    net = checkpoint.build_motion_net(sched)
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        one = fam.loss(plain, net, x, y, idx, gen, 0.0, conv)
        assert torch.isclose(one, ((net(x[idx]) - y[idx]) ** 2).mean())
        teacher = fam.loss(sched, net, x, y, idx, gen, 0.0, conv)
        mean = sum(((net(x[idx + k]) - y[idx + k]) ** 2).mean() for k in range(4)) / 4
        assert torch.isclose(teacher, mean, rtol=1e-5)
    free = fam.loss(sched, net, x, y, idx, gen, 1.0, conv)
    lin, lout = input_layout(plain.physics), output_layout(plain.physics)
    with torch.no_grad():  # the free-running clip, unrolled by hand
        cur, manual = x[idx], 0.0
        for k in range(4):
            pred = net(cur)
            manual = manual + ((pred - y[idx + k]) ** 2).mean() / 4
            if k == 3:
                break
            cur = x[idx + k + 1].clone()
            for part in ("pose", "rotations", "phase"):
                cur[:, lin[part]] = conv.convert(pred, lin[part], lout[part])
            ahead = slice(lin["force"].stop - 28, lin["force"].stop)
            cur[:, ahead] = conv.convert(pred, ahead, lout["force"])
    assert torch.isclose(free, manual, rtol=1e-5)
    assert not torch.isclose(free, teacher, rtol=1e-5)
    free.backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters()
               if p.requires_grad)
    bundle = train(sched, ds, cfg=dataclasses.replace(TINY, budget_frames=32 * 4 * 3))
    assert bundle.info["curve"]["frames"][-1] == 32 * 4 * 3


def test_experiments_run_when_named_and_stay_out_of_the_default_comparison():
    from baselines.methods import comparison, methods_help
    from baselines.stage import BaselinesConfig

    assert METHODS["force-1step"].experiment and not METHODS["force-1step"].scheduled
    assert "force-1step" not in comparison() and "force" in comparison()
    # FORCE and its ablations train as SAMP does, through their own predictions
    assert all(METHODS[n].scheduled for n in comparison() if n.startswith("force"))
    assert len(comparison()) == 9  # the FORCE paper's comparison
    assert BaselinesConfig(data="x").methods == comparison()
    assert "force-1step (moe, experiment)" in methods_help()
    assert method("force-1step").name == "force-1step"  # runnable by name


def test_a_method_is_compared_with_the_data_on_the_same_rows():
    """against_data: the method minus the ground truth of the same sequences, paired;
    a method that is the data differs by 0, one whose planted feet travel twice as far
    slides twice the data's figure per step and per second of stance."""
    from baselines.report import against_data, against_data_note
    from benchmark.table import Table

    rng = np.random.default_rng(1)
    rows = []
    for _ in range(12):
        gt = {"non_collision_pct": float(rng.uniform(60, 95)),
              "foot_travel_m": float(rng.uniform(0.5, 2.0)),
              "foot_steps": float(rng.integers(10, 40)), "foot_stance_s": float(rng.uniform(5, 25))}
        rows.append({**gt, **{f"gt_{k}": v for k, v in gt.items()}})
    same = against_data(Table(rows))
    for key in ("non_collision_pct", "foot_slide_cm", "foot_slide_cm_s"):
        assert same[key]["difference"] == pytest.approx(0.0, abs=1e-9)
        assert same[key]["ci95"] == pytest.approx([0.0, 0.0], abs=1e-9)
    slid = against_data(Table([{**r, "foot_travel_m": 2 * r["gt_foot_travel_m"],
                                "non_collision_pct": r["gt_non_collision_pct"] - 5} for r in rows]))
    for key in ("foot_slide_cm", "foot_slide_cm_s"):
        assert slid[key]["difference"] == pytest.approx(slid[key]["data"])
        assert slid[key]["ci95"][0] > 0
    assert slid["non_collision_pct"]["difference"] == pytest.approx(-5.0)
    assert slid["foot_steps"]["method"] == pytest.approx(slid["foot_steps"]["data"])
    line = against_data_note("force", slid)
    assert line.startswith("force against the data") and "non_collision_pct" in line


def test_the_gating_sees_the_inputs_a_method_names():
    """``gate_inputs``: the mixture's gating network reads the named parts' columns (the
    phase by default; FORCE's since stage 12 also the action and the resistance); a part
    the method does not have is a clear error."""
    from baselines.common.checkpoint import build_motion_net, gate_columns
    from core.errors import ConfigError

    lin = input_layout("full")
    force = method("force")
    phase_only = dataclasses.replace(force, gate_inputs=MethodSpec.gate_inputs)
    assert MethodSpec.gate_inputs == "phase"
    assert gate_columns(phase_only) == list(range(lin["phase"].start, lin["phase"].stop))
    wide = dataclasses.replace(force, gate_inputs="phase, goal,resistance")
    cols = gate_columns(wide)
    assert cols == (list(range(lin["phase"].start, lin["phase"].stop))
                    + list(range(lin["goal"].start, lin["goal"].stop)) + [lin["resistance"].start])
    assert gate_columns(force) == cols == gate_columns(method("force-no-contact"))
    net = build_motion_net(wide)
    assert net.gating.net[0].in_features == len(cols)
    x = torch.zeros((3, lin.size))
    x[:, lin["resistance"].start] = torch.tensor([-1.0, 0.0, 2.0])
    g = net.gate(x)                              # the resistance alone changes the blend
    assert not torch.allclose(g[0], g[2])
    g = build_motion_net(phase_only).gate(x)     # the phase alone: the same blend
    assert torch.allclose(g[0], g[2])
    with pytest.raises(ConfigError, match="resistance"):
        gate_columns(dataclasses.replace(method("nsm"), gate_inputs="phase,resistance"))


def test_history_noise_perturbs_only_the_first_frames_own_motion(ds):
    """``history_noise``: the clip's first input has noise on its pose, velocity and
    rotation columns only (the loss differs from the noiseless one), seeded."""
    from baselines.families import family
    from baselines.families.moe import history_columns

    spec = dataclasses.replace(method("force"), scheduled_clip=2)
    noisy = dataclasses.replace(spec, history_noise=1.0)
    x, y, ep, t, conv = _normalised_samples(ds, spec.physics)
    lin = input_layout(spec.physics)
    cols = history_columns(spec)
    assert cols == list(range(lin["pose"].start, lin["pose"].stop)) + list(
        range(lin["rotations"].start, lin["rotations"].stop))
    seen = []

    class Spy(torch.nn.Module):
        def forward(self, v):
            seen.append(v.clone())
            return torch.zeros((len(v), y.shape[1]))

    idx = torch.from_numpy(np.flatnonzero((ep[1:] == ep[:-1]) & (t[1:] == t[:-1] + 1))[:32])
    fam = family("moe")
    clean = fam.loss(spec, Spy(), x, y, idx, torch.Generator().manual_seed(0), 0.0, conv)
    first_clean = seen[0]
    seen.clear()
    fam.loss(noisy, Spy(), x, y, idx, torch.Generator().manual_seed(0), 0.0, conv)
    diff = seen[0] - first_clean
    rest = np.ones(lin.size, bool)
    rest[cols] = False
    assert diff[:, cols].std() == pytest.approx(1.0, rel=0.1)
    assert float(diff[:, rest].abs().max()) == 0.0
    torch.testing.assert_close(seen[1], x[idx + 1])     # later frames: the data's (p = 0)
    assert torch.isfinite(clean)
