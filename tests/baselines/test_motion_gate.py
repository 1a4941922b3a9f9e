"""The rollout's object-motion test (baselines.common.rollout: gate_start, replay_gate)
checked on real data: the FORCE sample's ground-truth force sets its objects moving when
they start to move and keeps them moving, where the trailing-mean test alone lags."""

import numpy as np
import pytest

from baselines.common.rollout import gate_start, replay_gate
from benchmark.physics import GATE, can_move, driving_force
from processing.kinematics import butterworth_derivatives


def test_the_test_reads_the_current_frame_at_rest_and_the_frames_since_the_start_after():
    assert gate_start(40, 15, held=False, held_since=0) == 40
    assert gate_start(40, 15, held=True, held_since=35) == 35
    assert gate_start(40, 15, held=True, held_since=10) == 26     # at most the window
    assert gate_start(3, 15, held=True, held_since=0) == 0


def test_a_force_that_ramps_up_sets_the_object_moving_when_it_reaches_the_resistance():
    fps, r = 30.0, 100.0
    drive = np.r_[np.linspace(0.0, 100.0, 31), np.full(30, 100.0), np.full(30, 40.0)]
    ok = replay_gate(drive, np.full(len(drive), r), fps)
    assert not ok[:27].any() and ok[27:61].all()   # from 0.9 r on; held while it lasts
    assert not ok[-20:].any()                       # a force that drops lets it go
    trailing = can_move(np.c_[np.zeros(len(drive)), drive, np.zeros(len(drive))],
                        np.full(len(drive), r), "carry", fps)
    assert np.flatnonzero(trailing)[0] > 27 + 5     # the trailing mean alone lags


def test_ground_truth_force_starts_and_keeps_its_objects_moving(sample_sequences):
    ds, seqs = sample_sequences
    table = {o["name"]: o["action"] for o in ds.object_table()["objects"]}
    moving_ok, onset_ok, onset_trailing = [], [], []
    for s in seqs:
        if str(s["outcome"]) == "failed":
            continue
        _, vel, _ = butterworth_derivatives(np.asarray(s["obj_trans"], np.float64), s.fps, 3.0)
        moving = (np.linalg.norm(vel, axis=1) > 0.05) & s["contacts"].any(axis=1) & (
            s["resistance"] > 0)
        if not moving.any():
            continue
        action = "carry" if table[str(s["obj_id"])] == "carry" else s.action
        ok = replay_gate(driving_force(s["human_force"], action), s["resistance"], s.fps)
        trailing = can_move(s["human_force"], s["resistance"], action, s.fps)
        first, soon = int(np.flatnonzero(moving)[0]), int(round(0.1 * s.fps)) + 1
        moving_ok.append(ok[moving])
        onset_ok.append(ok[first:first + soon].any())
        onset_trailing.append(trailing[first:first + soon].any())
    moving_rate = float(np.concatenate(moving_ok).mean())
    print({"moving": moving_rate, "onset": np.mean(onset_ok),
           "onset trailing": np.mean(onset_trailing), "sequences": len(onset_ok)})
    assert len(onset_ok) >= 15
    assert moving_rate >= 0.97                       # keeps them moving
    assert np.mean(onset_ok) >= 0.75                 # starts them within 0.1 s
    assert np.mean(onset_ok) > np.mean(onset_trailing) + 0.2
    assert GATE.window_s == 0.5


def test_the_fed_back_force_is_the_mean_of_the_predictions_for_its_frame():
    from baselines.common.features import FORCE_CHANNELS, FUTURE
    from baselines.common.rollout import ENSEMBLED, ensemble_force

    assert list(np.r_[0, FUTURE][ENSEMBLED]) == [0, 5, 10, 15]   # within the test's 0.5 s
    frames = 40
    fsum, fn = np.zeros((frames, FORCE_CHANNELS)), np.zeros(frames)
    k = 1 + len(FUTURE)
    first = np.tile([100.0, 50.0, 0.0], (k, 1))        # +x, predicted at frame 10
    second = np.tile([-100.0, 10.0, 0.0], (k, 1))      # -x, predicted at frame 15
    ensemble_force(fsum, fn, 10, first)
    f = ensemble_force(fsum, fn, 15, second)
    assert fn[15] == 2 and fn[20] == 2 and fn[25] == 2 and fn[30] == 1 and fn[35] == 0
    assert np.hypot(f[0], f[2]) == pytest.approx(100.0)   # opposite directions: not shortened
    assert f[1] == pytest.approx(30.0)
    late = np.zeros((frames, FORCE_CHANNELS)), np.zeros(frames)
    ensemble_force(*late, frames - 3, first)             # samples past the end are dropped
    assert late[1].sum() == 1


def test_a_frame_ensembled_over_several_horizons_takes_the_force_that_drives_hardest():
    from baselines.common.features import FORCE_CHANNELS, FUTURE
    from baselines.common.rollout import ENSEMBLED, HORIZONS_S, ensemble_force, ensembled, strongest
    from baselines.stage import BaselinesConfig

    assert list(np.r_[0, FUTURE][ensembled(1.0)]) == [0, 5, 10, 15, 20, 25, 30]
    assert (ensembled(HORIZONS_S[0]) == ENSEMBLED).all()
    assert BaselinesConfig(data="x").force_horizons_s == list(HORIZONS_S)
    # a network that predicts the lift late: little now, the full lift 0.67-1 s ahead
    k = 1 + len(FUTURE)
    late = np.zeros((k, 3))
    late[:, 1] = [10, 20, 30, 40, 100, 100, 100]
    frames = 80
    sums = [(np.zeros((frames, FORCE_CHANNELS)), np.zeros(frames)) for _ in range(2)]
    for t in range(0, 31):
        got = [ensemble_force(s, n, t, late, keep)
               for (s, n), keep in zip(sums, (ensembled(0.5), ensembled(1.0)), strict=True)]
    short, long = got   # frame 30: every step from 0 on predicted for it
    assert long[1] > short[1] + 10
    assert strongest(np.stack(got), "carry")[1] == long[1]
    # a push is driven by the horizontal part: the vertical one does not count
    push = np.array([[80.0, 0.0, 0.0], [10.0, 200.0, 0.0]])
    assert strongest(push, "push")[0] == 80.0
    assert strongest(push, "carry")[1] == 200.0
    equal = np.array([[80.0, 0.0, 0.0], [0.0, 5.0, 80.0]])  # the same horizontal drive
    assert strongest(equal, "push").tolist() == [80.0, 0.0, 0.0]   # the first of equals


def test_the_rollout_refuses_an_empty_or_negative_horizon():
    from baselines.common.rollout import Rollout
    from core.errors import ConfigError

    for bad in ((), (-0.5,)):
        with pytest.raises(ConfigError, match="horizons"):
            Rollout(None, None, horizons_s=bad)
