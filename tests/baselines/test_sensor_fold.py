"""The object's sensor folded into the first layer: the same product as the full layer,
on the states a rollout visits (near objects, corrected capped or clipped inputs, and
far objects that take the full product), and the same rollout."""

import numpy as np
import pytest
import torch

from baselines.common.rollout import INPUT_CLIP, Rollout
from baselines.common.trainer import train
from baselines.methods import method
from benchmark.controller import online_episode
from benchmark.scoring import online_trials
from tests.baselines.conftest import TINY


def _trials(ds, n_per_action=1):
    trials, seen = [], {}
    for t in online_trials(ds).trials:
        if seen.get(t.action, 0) < n_per_action:
            trials.append(t)
            seen[t.action] = seen.get(t.action, 0) + 1
    return trials


@pytest.fixture(scope="module")
def visited(ds, force_bundle):
    """(rollout, [(inputs (N, Din), sensor)]) of every step of one online trial per action."""
    roll = Rollout(force_bundle, ds)
    calls = []
    predict = roll.predict

    def capture(x, eps, sensor=None):
        calls.append((x.copy(), sensor))
        return predict(x, eps, sensor)
    roll.predict = capture
    roll.run([online_episode(t) for t in _trials(ds)])
    roll.predict = predict
    return roll, calls


def test_the_folded_first_layer_equals_the_full_product_on_a_rollouts_states(force_bundle, visited):
    roll, calls = visited
    fold, layer = roll.fold, force_bundle.net.layers[0]
    assert fold is not None
    folded = corrected_rows = full = 0
    worst = 0.0
    for x, (rot, pos, objects) in calls:
        delta, corrected = fold.corrections(rot, pos, [g for _, g in objects])
        ok = fold.foldable(corrected)
        full += int((~ok).sum())
        if not ok.any():
            continue
        z = np.clip(force_bundle.x_stats.norm(x[ok]), -INPUT_CLIP, INPUT_CLIP)
        xn = torch.from_numpy(z.astype(np.float32))
        got = fold.product(xn, rot[ok], pos[ok], [o for o, k in zip(objects, ok, strict=True)
                                                  if k], delta[ok], corrected[ok])
        with torch.no_grad():
            want = layer.product(xn)
        worst = max(worst, float((got - want).abs().max() / want.abs().max()))
        folded += int(ok.sum())
        corrected_rows += int(corrected[ok].any(axis=1).sum())
    # every kind of row occurs: folded, folded with corrected inputs, and full
    assert folded > 100 and corrected_rows > 0 and full > 0
    assert worst < 1e-5  # float32 rounding of a 2,623-term sum


def test_a_far_object_takes_the_full_product(visited):
    """Beyond SENSOR_M every centre is capped (not affine): a folded state with its
    object moved 5 m further away is not folded."""
    roll, calls = visited
    for _, (rot, pos, objects) in calls:
        geo = [g for _, g in objects]
        ok = roll.fold.foldable(roll.fold.corrections(rot, pos, geo)[1])
        if ok.any():
            away = pos + 5.0 * pos / np.linalg.norm(pos, axis=1, keepdims=True)
            assert not roll.fold.foldable(roll.fold.corrections(rot, away, geo)[1]).any()
            return
    raise AssertionError("no folded state")


def test_the_rollout_with_the_fold_matches_the_rollout_without(ds, force_bundle):
    eps = [online_episode(t) for t in _trials(ds)]
    with_fold = Rollout(force_bundle, ds).run(eps)
    without = Rollout(force_bundle, ds, fold=False).run(eps)
    for a, b in zip(with_fold, without, strict=True):
        for key in ("joints", "obj_trans", "poses"):
            np.testing.assert_allclose(a[key], b[key], atol=1e-4)


def test_the_families_without_a_mixture_of_experts_do_not_fold(ds):
    samp = train(method("samp"), ds, cfg=TINY)
    assert Rollout(samp, ds).fold is None


def test_a_given_first_layer_product_is_what_the_network_computes_itself():
    from baselines.common.moe import MixtureOfExperts

    torch.manual_seed(0)
    net = MixtureOfExperts(40, 7, [0, 1, 2], experts=4, hidden=16, gate_hidden=8)
    x = torch.randn(5, 40)
    with torch.no_grad():
        torch.testing.assert_close(net(x, first=net.layers[0].product(x)), net(x),
                                   rtol=0, atol=0)
