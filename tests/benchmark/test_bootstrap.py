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


def _scored_pair(bench_data, tmp_path, protocol):
    """Two submissions of one protocol on the bench data: the ground truth replayed
    (offline, joints shifted 1 and 3 cm) or two controllers (online)."""
    from benchmark.controller import ConstantVelocity, online_episode
    from benchmark.scoring import online_trials

    ds = Dataset(bench_data)
    if protocol == "online":
        eps = [online_episode(t) for t in online_trials(ds).trials]
        return (atomic_save_npz(tmp_path / "a.npz", run_protocol(GroundTruthReplay(ds), eps,
                                                                 "online")),
                atomic_save_npz(tmp_path / "b.npz", run_protocol(ConstantVelocity(), eps,
                                                                 "online")))
    base = run_protocol(GroundTruthReplay(ds), [offline_episode(s) for s in ds.sequences("test")],
                        "offline")
    subs = []
    for name, off in (("a", 0.01), ("b", 0.03)):
        arrays = dict(base)
        for k in [k for k in arrays if k.endswith("/joints")]:
            arrays[k] = (arrays[k] + np.array([off, 0.0, 0.0])).astype(np.float32)
        subs.append(atomic_save_npz(tmp_path / f"{name}.npz", arrays))
    return tuple(subs)


@pytest.mark.parametrize("protocol", ["offline", "online"])
def test_saved_scoring_rows_pair_exactly_as_their_submission(bench_data, tmp_path, protocol):
    """A's rows saved (save_rows) and compared with B give every figure and interval
    the two submissions give, diversity (the motions' pair distances) included; the
    saved file is recognised by compare from its contents, not its name."""
    from benchmark.scoring import save_rows, score_table

    a, b = _scored_pair(bench_data, tmp_path, protocol)
    res, table = score_table(a, bench_data)
    rows = save_rows(res, table, bench_data, tmp_path / "a_rows.npz")
    direct = compare(a, b, bench_data)
    via_rows = compare(rows, b, bench_data)
    assert via_rows["rows"] == direct["rows"] == len(table) > 0
    assert via_rows["metrics"] == direct["metrics"]
    assert compare(b, rows, bench_data)["metrics"] == compare(b, a, bench_data)["metrics"]
    if protocol == "online":
        assert direct["metrics"]["diversity"]["a"] is not None
    else:
        assert direct["metrics"]["mpjpe_cm"]["difference"] == pytest.approx(-2.0, abs=1e-4)
    out = tmp_path / "cmp.json"
    assert main(["compare", str(rows), str(b), "--data", str(bench_data), "--json",
                 str(out)]) == 0
    assert json.loads(out.read_text())["metrics"] == json.loads(json.dumps(direct["metrics"]))


def test_saved_scoring_rows_of_other_ground_truth_or_code_are_refused(bench_data, tmp_path,
                                                                      capsys):
    """Rows scored on other data, another scorer version or with another penetration
    tolerance would pair with rows of a different question: refused, naming the key;
    a damaged file is a SchemaError too, not a crash."""
    from benchmark.scoring import save_rows, score_table
    from core.errors import SchemaError

    a, b = _scored_pair(bench_data, tmp_path, "offline")
    res, table = score_table(a, bench_data)
    good = save_rows(res, table, bench_data, tmp_path / "a_rows.npz")
    with np.load(good, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for key, value in (("meta/targets_sha256", "0" * 64), ("meta/metrics_version", "0"),
                       ("meta/tolerance_m", "0.05")):
        bad = atomic_save_npz(tmp_path / "bad.npz", {**arrays, key: value})
        with pytest.raises(SchemaError, match=key) as err:
            compare(bad, b, bench_data)
        assert "score the submission again" in str(err.value)
    with pytest.raises(SchemaError, match="tolerance_m"):  # asked with another tolerance
        compare(good, b, bench_data, tolerance_m=0.05)
    for key, value in (("rows", "{not json"), ("rows", json.dumps({"a": 1})),
                       ("format", "forcekit-scoring-rows/9")):
        bad = atomic_save_npz(tmp_path / "bad.npz", {**arrays, key: value})
        with pytest.raises(SchemaError, match=f"{key}"):
            compare(bad, b, bench_data)
    dist = {**arrays, "motions/pred/dist": np.zeros((2, 3)),
            "motions/pred/groups": np.array(["carry", "push"])}
    with pytest.raises(SchemaError, match="motions/pred/dist"):
        compare(atomic_save_npz(tmp_path / "bad.npz", dist), b, bench_data)
    assert main(["compare", str(atomic_save_npz(tmp_path / "bad.npz", {
        **arrays, "meta/targets_sha256": "0" * 64})), str(b), "--data", str(bench_data)]) != 0
    assert "targets_sha256" in capsys.readouterr().err


def test_another_import_of_the_same_data_hashes_alike(bench_data, tmp_path):
    """Each import records its code version in every sequence's provenance, so the
    files' bytes differ between commits: the content hashes (split_hash,
    targets_sha256, hence the saved rows' check) leave that out and stay equal, the
    legacy byte hashes do not, and a changed array changes the content hash."""
    import shutil

    from benchmark.data import content_sha256, legacy_split_hash, split_hash
    from benchmark.scoring import save_rows, score_table, targets_sha256

    other = tmp_path / "reimported"
    shutil.copytree(bench_data, other, ignore=shutil.ignore_patterns(".forcekit*"))
    names = sorted((other / "sequences").glob("*.npz"))
    for p in names:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        prov = json.loads(str(arrays["provenance"]))
        prov["code_version"] = "forcekit 0.1.0 (another commit)"
        atomic_save_npz(p, {**arrays, "provenance": json.dumps(prov)})
    a, b = Dataset(bench_data), Dataset(other)
    assert (bench_data / "sequences" / names[0].name).read_bytes() != names[0].read_bytes()
    assert content_sha256(bench_data / "sequences" / names[0].name) == content_sha256(names[0])
    assert split_hash(a, "train") == split_hash(b, "train")
    assert legacy_split_hash(a, "train") != legacy_split_hash(b, "train")
    for proto in ("offline", "online"):
        assert targets_sha256(bench_data, proto) == targets_sha256(other, proto)
        assert targets_sha256(bench_data, proto, content=False) != \
            targets_sha256(other, proto, content=False)
    sa, sb = _scored_pair(bench_data, tmp_path, "offline")
    res, table = score_table(sa, bench_data)
    rows = save_rows(res, table, bench_data, tmp_path / "rows.npz")
    assert compare(rows, sb, other)["metrics"] == compare(sa, sb, bench_data)["metrics"]
    with np.load(names[0], allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["joints"] = arrays["joints"] + np.float32(0.001)
    atomic_save_npz(names[0], arrays)
    assert content_sha256(bench_data / "sequences" / names[0].name) != content_sha256(names[0])
