"""Checker, scoring, protocols and reports on a small synthetic dataset."""

import json
import pickle

import numpy as np
import pytest

from benchmark.checker import check_submission
from benchmark.controller import (
    ConstantVelocity,
    GroundTruthReplay,
    offline_episode,
    online_episode,
    run_protocol,
)
from benchmark.data import Dataset
from benchmark.protocols import read_trials, write_trials
from benchmark.report import markdown, write_reports
from benchmark.scoring import online_trials, score
from core.atomic_io import atomic_save_npz
from forcekit.cli import main


@pytest.fixture(scope="module")
def dataset(bench_data):
    return Dataset(bench_data)


def _submit(tmp_path, ctl, ds, protocol="offline", name="sub.npz"):
    if protocol == "offline":
        eps = [offline_episode(s) for s in ds.sequences("test")]
    else:
        eps = [online_episode(t) for t in online_trials(ds).trials]
    return atomic_save_npz(tmp_path / name, run_protocol(ctl, eps, protocol))


def test_ground_truth_scores_like_the_data(dataset, tmp_path):
    path = _submit(tmp_path, GroundTruthReplay(dataset), dataset)
    res = score(path, dataset.root)
    assert res["sequences"] == len(dataset.split("test")) == 2
    assert res["mpjpe_cm"] == 0.0 and res["mpjpe_root_relative_cm"] == 0.0
    d = res["dataset"]
    assert res["non_collision_pct"] == pytest.approx(d["non_collision_pct"])
    assert res["penetration_cm"] == pytest.approx(d["penetration_cm"])
    assert res["foot_slide_cm"] == pytest.approx(d["foot_slide_cm"])
    assert res["jerk_m_s3"] == pytest.approx(d["jerk_m_s3"])
    assert res["contact_f1_pct"] == pytest.approx(d["contact_f1_pct"])
    assert res["diversity"] == pytest.approx(d["diversity"])  # the same motions, same APD
    assert res["non_collision_rel_pct"] == 0.0 and res["penetration_rel_cm"] == 0.0
    assert res["sample_diversity"] is None  # one sample
    assert res["force_feasibility_pct"] == 100.0
    assert set(res["per_action"]) == {"carry"}


def test_threads_do_not_change_a_figure(dataset, tmp_path):
    """Sequences and trials scored on threads give the figures of one thread, in order."""
    for protocol, ctl in (("offline", GroundTruthReplay(dataset)), ("online", ConstantVelocity())):
        path = _submit(tmp_path, ctl, dataset, protocol, f"{protocol}.npz")
        one, many = score(path, dataset.root, workers=1), score(path, dataset.root, workers=3)
        one.pop("seconds"), many.pop("seconds")
        assert json.dumps(one, sort_keys=True) == json.dumps(many, sort_keys=True), protocol


def test_constant_velocity_is_exact_on_a_constant_velocity_glide(dataset, tmp_path):
    """The synthetic person glides rigidly at 0.5 m/s: constant velocity matches it."""
    path = _submit(tmp_path, ConstantVelocity(), dataset)
    res = score(path, dataset.root)
    assert res["mpjpe_cm"] < 1.0 and res["non_collision_pct"] is None
    assert res["mpjpe_root_relative_cm"] < 0.5


def test_samples_give_best_of_n_and_diversity(dataset, tmp_path):
    sub = dict(np.load(_submit(tmp_path, GroundTruthReplay(dataset), dataset)))
    for k in [k for k in sub if k.endswith("/joints")]:
        gt = sub[k]
        sub[k] = np.stack([gt + 0.05, gt, gt - [0.0, 0.0, 0.1]]).astype(np.float32)
    for k in [k for k in sub if k.endswith(("/poses", "/trans", "/obj_trans", "/obj_rot"))]:
        del sub[k]
    path = atomic_save_npz(tmp_path / "samples.npz", sub)
    res = score(path, dataset.root)
    assert res["mpjpe_cm"] == pytest.approx(0.0, abs=1e-4)
    # rigid offsets: the root-relative samples are the same
    assert res["sample_diversity"] == pytest.approx(0.0, abs=1e-6)


def test_checker_names_every_problem(dataset, tmp_path):
    good = dict(np.load(_submit(tmp_path, GroundTruthReplay(dataset), dataset)))
    names = dataset.split("test")
    expected = {n: dataset.sequence(n).frames for n in names}
    bad = dict(good)
    bad[f"{names[0]}/joints"] = bad[f"{names[0]}/joints"][:, :20]
    bad[f"{names[1]}/joints"] = bad[f"{names[1]}/joints"].copy()
    bad[f"{names[1]}/joints"][7, 2, 0] = np.nan
    bad["stranger/joints"] = np.zeros((10, 22, 3), np.float32)
    path = atomic_save_npz(tmp_path / "bad.npz", bad)
    _, errors = check_submission(path, expected, "offline")
    text = "\n".join(e.message() for e in errors)
    assert f"key '{names[0]}/joints'" in text and "(S, T, 22, 3) or (T, 22, 3)" in text
    assert f"key '{names[1]}/joints', frame 7" in text or "NaN or inf" in text
    assert "stranger/joints" in text and "not in it" in text
    missing = {k: v for k, v in good.items() if not k.startswith(names[0] + "/")}
    _, errors = check_submission(atomic_save_npz(tmp_path / "m.npz", missing), expected)
    assert [e.key for e in errors] == [f"{names[0]}/joints"]
    short = dict(good)
    short[f"{names[0]}/joints"] = short[f"{names[0]}/joints"][:-3]
    _, errors = check_submission(atomic_save_npz(tmp_path / "s.npz", short), expected)
    assert any("frames" in e.expected for e in errors)
    evil = tmp_path / "evil.npz"
    np.savez(evil, **{"meta/method": np.array([{"x": 1}], dtype=object),
                      "meta/protocol": np.array("offline"),
                      "a/joints": np.zeros((3, 22, 3), np.float32)})
    _, errors = check_submission(evil)
    assert errors[0].actual == "a pickled object array"
    raw = tmp_path / "raw.npz"
    raw.write_bytes(pickle.dumps({"a": 1}))
    _, errors = check_submission(raw)
    assert errors and errors[0].key is None
    assert main(["check-submission", str(path), "--data", str(dataset.root)]) == 1


def test_online_protocol_trials_and_reference_methods(dataset, tmp_path):
    trials = online_trials(dataset)
    assert len(trials.trials) == 120
    kinds = [t.trial_id.rsplit("_", 1)[0] for t in trials.trials]
    assert {k: kinds.count(k) for k in set(kinds)} == {"push": 30, "pull": 30,
                                                       "carry_one": 30, "carry_two": 30}
    assert len({o["object"] + str(o["added_mass_kg"]) for o in trials.objects}) <= 10
    for t in trials.trials:
        assert 1.0 <= np.hypot(t.object_position[0], t.object_position[2]) <= 6.0
    assert all(t.hands in ("left", "right") for t in trials.trials if "one" in t.trial_id)
    again = online_trials(dataset)
    assert again.trials == trials.trials  # fixed seeds
    path = write_trials(trials, tmp_path / "trials.json")
    assert read_trials(path).trials == trials.trials
    assert json.loads(path.read_text())["trials"][0]["time_limit_s"] == 10.0
    cv = score(_submit(tmp_path, ConstantVelocity(), dataset, "online", "cv.npz"),
               dataset.root)
    assert cv["success_rate_pct"] == 0.0 and cv["execution_time_s"] is None
    gt = score(_submit(tmp_path, GroundTruthReplay(dataset), dataset, "online", "gt.npz"),
               dataset.root)
    assert 0 <= gt["success_rate_pct"] <= 100 and gt["sequences"] == 120
    assert gt["success_rate_pct"] >= cv["success_rate_pct"]


def test_reports_and_cli(dataset, tmp_path):
    sub = _submit(tmp_path, GroundTruthReplay(dataset), dataset)
    out = tmp_path / "scores.json"
    assert main(["score", str(sub), "--data", str(dataset.root), "--json", str(out),
                 "--report", str(tmp_path / "report")]) == 0
    res = json.loads(out.read_text())
    from benchmark import registry

    for key in registry.keys("offline"):
        assert key in res and f"{key}_ci95" in res
    md = (tmp_path / "report" / "report.md").read_text()
    assert "Table 1" in md and "ground-truth replay" in md and "Data (ground truth)" in md
    assert "per added mass" in md
    html = (tmp_path / "report" / "report.html").read_text()
    assert html.startswith("<!doctype html>") and "<table>" in html
    assert (tmp_path / "report" / "report.png").stat().st_size > 5000
    paths = write_reports([res], tmp_path / "r2")
    assert set(paths) >= {"markdown", "html"}
    assert "| Method |" in markdown([res])
    assert main(["benchmark", "reference", "constant-velocity", "--data", str(dataset.root),
                 "--out", str(tmp_path / "cv.npz")]) == 0
    assert main(["check-submission", str(tmp_path / "cv.npz"), "--data",
                 str(dataset.root)]) == 0
    assert main(["score", str(sub), "--data", str(dataset.root), "--workers", "-1"]) == 2


def test_data_motions_are_cached_by_content(dataset):
    from benchmark.apd import apd
    from benchmark.scoring import data_motions

    first = data_motions(dataset)
    cached = sorted((dataset.root / ".forcekit" / "benchmark").glob("motions.train.*.npz"))
    assert len(cached) == 1
    again = data_motions(dataset)
    np.testing.assert_array_equal(first[0], again[0])
    assert apd(*first) == apd(*again) and apd(*first) > 0


def test_the_report_figure_has_one_axis_per_unit_and_every_group():
    """report.png: offline MPJPE (cm) and online success (%) on panels of their own; every
    action a protocol was scored on is a group of that panel, whichever method lacks it;
    a zero is a labelled bar; the legend lies outside both panels."""
    import matplotlib.pyplot as plt

    from benchmark.report import figure

    def sc(method, protocol, key, per):
        return {"method": method, "protocol": protocol,
                "per_action": {a: {key: v} for a, v in per.items()}}

    fig = figure([sc("gt", "offline", "mpjpe_cm", {"carry": 0.0, "pull": 0.0}),
                  sc("cv", "offline", "mpjpe_cm", {"carry": 20.0, "push": 18.0}),
                  sc("gt", "online", "success_rate_pct", {"push": 70.0})])
    try:
        off, on = fig.axes
        assert "cm" in off.get_title() and "%" not in off.get_title()
        assert "%" in on.get_title()
        assert [t.get_text() for t in off.get_xticklabels()] == ["carry", "pull", "push"]
        labels = [t.get_text() for t in off.texts]
        assert labels.count("0.0") == 2 and "20.0" in labels and "18.0" in labels
        assert len(off.patches) == 4 and len(on.patches) == 1
        fig.canvas.draw()
        legend = fig.legends[0].get_window_extent()
        for ax in fig.axes:
            assert not legend.overlaps(ax.get_window_extent())
        assert fig.texts and fig.texts[0].get_text()  # a title
    finally:
        plt.close(fig)
    assert figure([]) is None
