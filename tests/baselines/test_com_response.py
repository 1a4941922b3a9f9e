"""Figure 5's statistic (baselines/com_response.py): the sign of the lean, the
same-object correlation, the resistance sweep, and the release's own pushes and pulls
(whose lean rises with the resistance as in the paper, and stays so when resampled and
lightly smoothed)."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import com_response as cr
from tests.conftest import FORCE_SAMPLE, need


def test_lean_is_signed_by_the_load():
    shift = np.array([0.1, 0.1, 0.1])
    np.testing.assert_allclose(cr.lean(shift, np.array(["push", "pull", "carry"])),
                               [0.1, -0.1, -0.1])


def _series(res, lean, acts, objs, moved=None):
    n = len(res)
    return cr.Series(np.asarray(res, float), np.asarray(lean, float), np.asarray(acts),
                     np.asarray(objs), np.ones(n, bool) if moved is None else np.asarray(moved))


def test_response_compares_resistances_on_the_same_object():
    # the heavy object's own posture leans less, but on each object the lean rises
    # with the resistance: the same-object r is 1, the raw correlation is negative
    res = [10, 20, 30, 200, 210, 220]
    lean = [0.30, 0.31, 0.32, 0.10, 0.11, 0.12]
    s = _series(res, lean, ["push"] * 6, ["light"] * 3 + ["heavy"] * 3)
    assert np.corrcoef(res, lean)[0, 1] < -0.8
    out = cr.response(s)
    assert out["push"] == {"n": 6, "r": pytest.approx(1.0)}
    assert out["all"]["r"] == pytest.approx(1.0) and "pull" not in out
    # failed attempts are left out unless asked for
    failed = _series(res + [400], lean + [-1.0], ["push"] * 7, ["light"] * 3 + ["heavy"] * 4,
                     [True] * 6 + [False])
    assert cr.response(failed)["push"]["n"] == 6
    assert cr.response(failed, moved_only=False)["push"]["r"] < 0.5
    # no spread of resistance on any object: no r
    flat = _series([10, 10, 10], [0.1, 0.2, 0.3], ["pull"] * 3, ["a"] * 3)
    assert cr.response(flat)["pull"]["r"] is None
    line = cr.finding("x", out)
    assert "Pearson r = 1.00 (n=6" in line and "push 1.00 (n=6)" in line


def test_sweep_repeats_each_trial_at_each_added_mass_within_capacity():
    from benchmark.protocols import Trial

    base = dict(seed=7, hands="both", feasible=True, object_position=(1.0, 0.0, 2.0),
                object_yaw=0.3)
    trials = [Trial("push_00", action="push", object="chair", added_mass_kg=10.0,
                    resistance_N=160.0, **base),      # own mass 6 kg
              Trial("carry_two_00", action="carry", object="suitcase", added_mass_kg=0.0,
                    resistance_N=35.0, **base)]
    sweep = cr.sweep_trials(trials, {"push_pull": 200.0, "carry": 600.0}, masses=(0, 10, 20))
    ids = [t.trial_id for t in sweep]
    assert ids == ["push_00@0kg", "push_00@10kg", "carry_two_00@0kg", "carry_two_00@10kg",
                   "carry_two_00@20kg"]                 # the chair at 26 kg exceeds 200 N
    assert [t.resistance_N for t in sweep] == pytest.approx([60, 160, 35, 135, 235])
    assert all(t.object_position == (1.0, 0.0, 2.0) and t.object_yaw == 0.3 and t.seed == 7
               for t in sweep)


@pytest.fixture(scope="module")
def release_push_pull(tmp_path_factory):
    """The full release's chair and huge-box sequences (its pushes and pulls, about a
    hundred), imported with the stand-in body."""
    need("data")
    from core.config import RunOptions
    from processing.force_release import scan_release
    from processing.import_force import ImportForceConfig, import_force
    from processing.objects import load_object_table

    release = FORCE_SAMPLE.parent / "force_release"
    if not (release / "force_npz").is_dir():
        need("data", f"the full FORCE release at {release}")
    index, table = scan_release(release), load_object_table()
    names = [n for n in index.matched
             if table.by_index(index.annotations[n].object_index).name in ("chair", "huge_box")]
    out = tmp_path_factory.mktemp("push_pull")
    import_force(ImportForceConfig(release=release, out=out, model="standin", only=names,
                                   run=RunOptions(workers=2, progress=False)))
    from benchmark.data import Dataset

    return Dataset(out)


def test_release_lean_rises_with_resistance_and_is_stable(release_push_pull):
    """The paper's Figure 5 on the data: pushing, the lean into the object rises with
    the resistance (r 0.93 over 42 pushes that moved their object); pulling, the lean
    back from it (0.54 over 45). Resampled to 30 Hz or smoothed over 5 frames (83 ms)
    the figures stay within 0.05."""
    from scipy.ndimage import uniform_filter1d

    from benchmark import metrics

    base = cr.data_series(release_push_pull)
    out = cr.response(base)
    assert out["push"]["n"] >= 40 and out["push"]["r"] > 0.85
    assert out["pull"]["n"] >= 40 and out["pull"]["r"] > 0.45
    assert cr.response(base, moved_only=False)["push"]["r"] < 0  # the failed 340 N pushes

    names = sorted(p.stem for p in (release_push_pull.root / "sequences").glob("*.npz"))
    seqs = [release_push_pull.sequence(n) for n in names]

    def variant(fn):
        shift = [metrics.com_shift(*fn(s["joints"], s["obj_trans"], s.active)) for s in seqs]
        shift = np.array([np.nan if c is None else c for c in shift])
        return cr.response(base._replace(lean=cr.lean(shift, base.action)))

    for alt in (variant(lambda j, o, a: (j[::2], o[::2], a[::2])),
                variant(lambda j, o, a: (uniform_filter1d(j, 5, axis=0), o, a))):
        for act in ("push", "pull"):
            assert alt[act]["r"] == pytest.approx(out[act]["r"], abs=0.05), act


def test_before_contact_is_the_frames_before_the_first_touch():
    active = np.array([0, 0, 0, 0, 1, 1, 0, 1], bool)
    np.testing.assert_array_equal(cr.before_contact(active, 2), [0, 0, 1, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(cr.before_contact(active, 9), [1, 1, 1, 1, 0, 0, 0, 0])
    assert not cr.before_contact(np.zeros(5, bool), 3).any()
    assert not cr.before_contact(np.ones(5, bool), 3).any()     # touching from frame 0


def test_release_pushes_lean_into_a_heavy_load_before_the_hands_touch(release_push_pull):
    """Why FORCE is given the task's resistance from the first frame (baselines stage
    12): over the half second before the hands first touch, the release's pushes already
    lean further into the heavier object (r 0.73 on the same object over 42 pushes; the
    chair at 210 N 29 cm, at 60 N 15 cm), while its pulls do not yet lean back (r 0.07),
    so a network that feels the resistance only on contact cannot set its approach."""
    out = cr.response(cr.data_series(release_push_pull, before_s=0.5))
    assert out["push"]["n"] >= 40 and out["push"]["r"] > 0.6
    assert out["pull"]["r"] < 0.3


def test_the_resistance_probe_rolls_out_the_pushes_and_pulls_at_each_scale(ds, force_bundle):
    """resistance_probe: the data's lean and the method's at each scale of the resistance
    input, for the pushes and pulls of the splits; at scale 1 the method's is its plain
    offline rollout's."""
    from baselines.common.rollout import Rollout
    from benchmark import metrics
    from benchmark.controller import offline_episode

    out = cr.resistance_probe(force_bundle, ds, splits=("train",), scales=(1.0, 3.0),
                              actions=cr.ACTIONS)      # (the synthetic set's are carries)
    n = out["n"]
    assert sum(n.values()) > 0 and set(out) == {"n", "data", 1.0, 3.0}
    seqs = [s for s in ds.sequences("train") if s.action in cr.ACTIONS
            and ("outcome" not in s.data or str(s["outcome"]) != "failed")]
    plain = Rollout(force_bundle, ds).run([offline_episode(s) for s in seqs])
    a = seqs[0].action
    lean = [cr.LOAD_SIGN[s.action] * metrics.com_shift(r["joints"], s["obj_trans"], s.active)
            for s, r in zip(seqs, plain, strict=True) if s.action == a]
    assert out[1.0][a] == pytest.approx(np.mean(lean), abs=1e-6)
    assert all(np.isfinite(v) for k in ("data", 1.0, 3.0) for v in out[k].values())
