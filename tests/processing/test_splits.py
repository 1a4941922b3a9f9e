"""``splits`` as a stage: skipped while up to date, rerun when a sequence changes, with
provenance in its stamp (synthetic release, no shared data needed)."""

from __future__ import annotations

import json
import shutil

import numpy as np

from core.atomic_io import atomic_save_npz
from core.config import RunOptions
from processing.splits import SplitsConfig, run_splits


def test_splits_skip_when_up_to_date_and_rerun_on_a_change(bench_data, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(bench_data, data, ignore=shutil.ignore_patterns(".forcekit"))
    cfg = SplitsConfig(data=data, test_fraction=0.4, val_fraction=0.2)
    first = run_splits(cfg)
    assert first["report"].ran == ["dataset"]
    assert sorted(sum(first["splits"].values(), [])) == sorted(
        p.stem for p in (data / "sequences").glob("*.npz"))
    stamp = json.loads((data / ".forcekit" / "splits" / "dataset.json").read_text())
    assert stamp["stage"] == "splits" and str(data / "splits.json") in stamp["outputs"]
    before = (data / "archives" / "test.tar.gz").read_bytes()
    second = run_splits(cfg)
    assert second["report"].skipped == ["dataset"] and second["splits"] == first["splits"]
    assert (data / "archives" / "test.tar.gz").read_bytes() == before
    # another seed changes the outputs: it reruns; --rerun forces
    assert run_splits(SplitsConfig(data=data, test_fraction=0.4, val_fraction=0.2, seed=1)
                      )["report"].ran == ["dataset"]
    assert run_splits(SplitsConfig(data=data, test_fraction=0.4, val_fraction=0.2, seed=1,
                                   run=RunOptions(rerun=True, progress=False))
                      )["report"].ran == ["dataset"]
    assert run_splits(cfg)["report"].ran == ["dataset"]  # back to seed 0: its outputs again
    assert run_splits(cfg)["report"].skipped == ["dataset"]
    # a touched but identical sequence file is still up to date; a changed one reruns it
    victim = sorted((data / "sequences").glob("*.npz"))[0]
    victim.write_bytes(victim.read_bytes())
    assert run_splits(cfg)["report"].skipped == ["dataset"]
    with np.load(victim) as z:
        arrays = dict(z)
    arrays["joints"] = arrays["joints"] + np.float32(0.001)
    atomic_save_npz(victim, arrays)
    assert run_splits(cfg)["report"].ran == ["dataset"]
