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
