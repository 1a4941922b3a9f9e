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


def test_a_killed_splits_run_resumes_to_identical_outputs(bench_data, tmp_path, monkeypatch):
    """Killed after splits.json and the archives, before the manifest: nothing is
    stamped, and the next run writes what an uninterrupted run writes."""
    import processing.dataset as dataset
    from tests.conftest import kill_when_writing

    runs = {}
    for name in ("whole", "killed"):
        data = tmp_path / name
        shutil.copytree(bench_data, data, ignore=shutil.ignore_patterns(
            ".forcekit", "splits.json", "archives", "manifest.json"))
        runs[name] = data
    cfg = SplitsConfig(data=runs["whole"], test_fraction=0.4, val_fraction=0.2)
    run_splits(cfg)
    killed = SplitsConfig(data=runs["killed"], test_fraction=0.4, val_fraction=0.2)
    kill_when_writing(monkeypatch, dataset, "manifest.json")
    try:
        run_splits(killed)
    except KeyboardInterrupt:
        pass
    else:
        raise AssertionError("the run was not interrupted")
    assert (runs["killed"] / "splits.json").is_file()
    assert not (runs["killed"] / "manifest.json").exists()
    assert not (runs["killed"] / ".forcekit" / "splits").exists()
    monkeypatch.undo()
    assert run_splits(killed)["report"].ran == ["dataset"]
    a, b = runs["whole"], runs["killed"]
    assert _without_root(a / "splits.json", a) == _without_root(b / "splits.json", b)
    for split in ("train", "val", "test"):
        assert (a / "archives" / f"{split}.tar.gz").read_bytes() == (
            b / "archives" / f"{split}.tar.gz").read_bytes(), split
    assert run_splits(killed)["report"].skipped == ["dataset"]


def _without_root(path, root) -> dict:
    return json.loads(path.read_text().replace(str(root), "<data>"))
