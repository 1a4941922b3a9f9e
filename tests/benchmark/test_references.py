"""The reference methods as library code (benchmark.references): both references on
both protocols, written and scored; the ground-truth replay is the data itself."""

from __future__ import annotations

import pytest

from benchmark.references import episodes, score_references, write_reference
from core.errors import ConfigError


def test_references_bound_the_scores(bench_data, tmp_path):
    scores = score_references(bench_data, tmp_path)
    assert [(s["protocol"]) for s in scores] == ["offline", "online"] * 2
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == sorted(
        f"{m}_{p}.npz" for m in ("ground-truth-replay", "constant-velocity")
        for p in ("offline", "online"))
    gt_off, gt_on, cv_off, cv_on = scores
    assert gt_off["mpjpe_cm"] < 1e-3 < cv_off["mpjpe_cm"]          # the data scores itself
    assert gt_on["success_rate_pct"] >= cv_on["success_rate_pct"]


def test_reference_errors_name_the_choices(bench_data, tmp_path):
    from benchmark.data import Dataset

    ds = Dataset(bench_data)
    with pytest.raises(ConfigError, match="gt-replay, constant-velocity"):
        write_reference("oracle", ds, "offline", tmp_path / "x.npz")
    with pytest.raises(ConfigError, match="offline, online"):
        episodes(ds, "sideways")
    assert not (tmp_path / "x.npz").exists()


def test_the_replay_says_when_it_has_nothing_to_replay(bench_data, tmp_path):
    """Online, the ground-truth replay needs a successful attempt in the train split; a
    dataset whose train split holds only failed ones gets that said, not an IndexError."""
    import json
    import shutil

    from benchmark.data import Dataset

    data = tmp_path / "d"
    shutil.copytree(bench_data, data)
    doc = json.loads((data / "splits.json").read_text())
    failed = [n for n in doc["train"] + doc["val"] + doc["test"]
              if str(Dataset(data).sequence(n)["outcome"]) == "failed"]
    doc["train"] = failed
    (data / "splits.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="needs a successful attempt in split 'train'"):
        write_reference("gt-replay", Dataset(data), "online", tmp_path / "x.npz")
    assert not (tmp_path / "x.npz").exists()
