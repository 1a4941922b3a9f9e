"""Bootstrap intervals and paired comparisons against differences known by construction."""

import json

import numpy as np
import pytest

from benchmark import bootstrap, registry
from benchmark.controller import GroundTruthReplay, offline_episode, run_protocol
from benchmark.data import Dataset
from benchmark.scoring import compare
from benchmark.table import Table
from core.atomic_io import atomic_save_npz
from forcekit.cli import main


def test_interval_covers_the_true_mean_at_its_level():
    """Rows drawn from N(5, 2): the 95 % interval of the mean covers 5 about 95 % of
    the time (200 data sets, 40 rows each)."""
    m = registry.BY_KEY["mpjpe_cm"]
    covered = []
    for k in range(200):
        x = np.random.default_rng(k).normal(5.0, 2.0, 40)
        lo, hi = bootstrap.intervals(Table([{"mpjpe_cm": v} for v in x]), (m,),
                                     resamples=400, seed=k)["mpjpe_cm"]
        covered.append(lo <= 5.0 <= hi)
    assert 0.88 <= np.mean(covered) <= 0.99


def test_paired_difference_of_a_known_shift():
    """B = A + 1.5 cm on every row, A spread widely: the paired interval is tight
    around -1.5 though each figure alone is uncertain."""
    rng = np.random.default_rng(1)
    a = rng.uniform(2, 20, 30)
    ta = Table([{"mpjpe_cm": v} for v in a])
    tb = Table([{"mpjpe_cm": v + 1.5} for v in a])
    m = registry.BY_KEY["mpjpe_cm"]
    r = bootstrap.paired(ta, tb, (m,))["mpjpe_cm"]
    assert r["difference"] == pytest.approx(-1.5)
    assert r["ci95"] == pytest.approx([-1.5, -1.5])
    alone = bootstrap.intervals(ta, (m,))["mpjpe_cm"]
    assert alone[1] - alone[0] > 3.0


def test_compare_two_submissions(bench_data, tmp_path):
    ds = Dataset(bench_data)
    eps = [offline_episode(s) for s in ds.sequences("test")]
    base = run_protocol(GroundTruthReplay(ds), eps, "offline")
    subs = {}
    for name, off in (("a", 0.01), ("b", 0.03)):
        arrays = {k: v for k, v in base.items()
                  if not k.endswith(("/poses", "/trans", "/obj_trans", "/obj_rot"))}
        for k in [k for k in arrays if k.endswith("/joints")]:
            arrays[k] = (arrays[k] + np.array([off, 0.0, 0.0])).astype(np.float32)
        subs[name] = atomic_save_npz(tmp_path / f"{name}.npz", arrays)
    res = compare(subs["a"], subs["b"], bench_data)
    r = res["metrics"]["mpjpe_cm"]
    assert r["a"] == pytest.approx(1.0, abs=1e-4) and r["b"] == pytest.approx(3.0, abs=1e-4)
    assert r["difference"] == pytest.approx(-2.0, abs=1e-4)
    assert r["ci95"] == pytest.approx([-2.0, -2.0], abs=1e-4)
    rr = res["metrics"]["mpjpe_root_relative_cm"]   # a rigid shift: no root-relative change
    assert rr["difference"] == pytest.approx(0.0, abs=1e-4)
    out = tmp_path / "cmp.json"
    assert main(["compare", str(subs["a"]), str(subs["b"]), "--data", str(bench_data),
                 "--json", str(out)]) == 0
    assert json.loads(out.read_text())["metrics"]["mpjpe_cm"]["difference"] == \
        pytest.approx(-2.0, abs=1e-4)


def test_compare_refuses_submissions_of_two_protocols(bench_data, tmp_path, capsys):
    from benchmark.controller import ConstantVelocity, online_episode
    from benchmark.scoring import online_trials
    from core.errors import ConfigError

    ds = Dataset(bench_data)
    off = atomic_save_npz(tmp_path / "off.npz", run_protocol(
        ConstantVelocity(), [offline_episode(s) for s in ds.sequences("test")], "offline"))
    on = atomic_save_npz(tmp_path / "on.npz", run_protocol(
        ConstantVelocity(), [online_episode(t) for t in online_trials(ds).trials], "online"))
    with pytest.raises(ConfigError, match="only submissions of one protocol compare"):
        compare(off, on, bench_data)
    assert main(["compare", str(off), str(tmp_path / "missing.npz"), "--data",
                 str(bench_data)]) != 0
    assert "missing.npz" in capsys.readouterr().err
