"""Train / val / test splits of a processed dataset, stratified and deterministic.

Sequences are ordered by their stratum (object, outcome, hand mode, added
mass) with a seeded random tie-break, then the test set is drawn by
systematic sampling (every N/n-th sequence from a seeded offset), and the
validation set the same way from the rest. Systematic sampling over the
stratum order spreads each split across all strata in proportion, also when
most strata hold a single sequence (as in a small sample). The default test
fraction is 30 / 398, about 30 test sequences on the full FORCE release.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.config import RunOptions, option, run_options
from core.errors import ConfigError, SchemaError
from core.stage import WorkItem

STRATA = ("obj_id", "outcome", "hand_mode", "added_mass_kg")
FULL_RELEASE_TEST_FRACTION = 30 / 398


@dataclass
class SplitsConfig:
    """Configuration of ``forcekit splits``."""

    data: Path = option(help="processed dataset folder (with sequences/)")
    seed: int = option(0, "seed of the split")
    test_fraction: float = option(FULL_RELEASE_TEST_FRACTION, "share of sequences for test")
    val_fraction: float = option(FULL_RELEASE_TEST_FRACTION, "share of sequences for val")
    test_count: int = option(0, "sequences for test (0: by --test-fraction); the FORCE "
                             "paper's test split holds 30")
    val_count: int = option(0, "sequences for val (0: by --val-fraction)")
    archives: bool = option(True, "write one .tar.gz per split under archives/")
    run: RunOptions = run_options(progress=False)


def sequence_strata(paths: list[Path]) -> dict[str, tuple]:
    """name -> (object, outcome, hand mode, added mass) read from each sequence."""
    out = {}
    for p in paths:
        try:
            with np.load(p, allow_pickle=False) as z:
                out[p.stem] = (str(z["obj_id"]), str(z["outcome"]), str(z["hand_mode"]),
                               float(z["added_mass_kg"]))
        except KeyError as exc:
            raise SchemaError(p, exc.args[0], "a processed sequence key", "missing") from exc
    return out


def _tie(seed: int, name: str) -> str:
    return hashlib.sha256(f"{seed}:{name}".encode()).hexdigest()


def _systematic(names: list[str], count: int, rng: np.random.Generator) -> list[str]:
    if count <= 0 or not names:
        return []
    step = len(names) / count
    start = rng.uniform(0, step)
    idx = sorted({min(len(names) - 1, int(start + k * step)) for k in range(count)})
    return [names[i] for i in idx]


def make_splits(strata: dict[str, tuple], seed: int, test_fraction: float,
                val_fraction: float, test_count: int = 0, val_count: int = 0
                ) -> dict[str, list[str]]:
    """{'train', 'val', 'test'} -> sorted sequence names; a count (> 0) overrides its
    fraction."""
    if not 0 <= test_fraction < 1 or not 0 <= val_fraction < 1 or \
            test_fraction + val_fraction >= 1:
        raise ConfigError(f"split fractions must be in [0, 1) and sum below 1, got test "
                          f"{test_fraction} and val {val_fraction}")
    n = len(strata)
    if n < 3:
        raise ConfigError(f"{n} sequence(s): at least 3 are needed for train / val / test")
    rng = np.random.default_rng(seed)
    order = sorted(strata, key=lambda k: (strata[k], _tie(seed, k)))
    n_test = test_count or max(1, round(n * test_fraction))
    n_val = val_count or max(1, round(n * val_fraction))
    if test_count < 0 or val_count < 0 or n_test + n_val >= n:
        raise ConfigError(f"{n} sequence(s) cannot hold {n_test} test and {n_val} val "
                          "sequences and still leave some to train on")
    test = _systematic(order, n_test, rng)
    rest = [k for k in order if k not in set(test)]
    val = _systematic(rest, n_val, rng)
    train = [k for k in rest if k not in set(val)]
    return {"train": sorted(train), "val": sorted(val), "test": sorted(test)}


def split_document(splits: dict[str, list[str]], strata: dict[str, tuple], cfg: SplitsConfig
                   ) -> dict:
    """The ``splits.json`` content: the three lists, seed, stratification and counts."""
    counts = {}
    for split, names in splits.items():
        per = {}
        for key_i, key in enumerate(STRATA):
            vals = [str(strata[n][key_i]) for n in names]
            per[key] = {v: vals.count(v) for v in sorted(set(vals))}
        counts[split] = per
    return {**splits, "seed": cfg.seed, "stratified_by": list(STRATA),
            "method": "systematic sampling over stratum order (processing/splits.py)",
            "fractions": {"test": cfg.test_fraction, "val": cfg.val_fraction},
            "sizes": {k: len(v) for k, v in splits.items()}, "counts": counts}


def write_archive(path: Path, root: Path, members: list[str]) -> Path:
    """A reproducible .tar.gz (sorted members, zero mtimes) written atomically."""
    import gzip
    import io
    import tarfile

    from core.atomic_io import atomic_write

    with atomic_write(path, "wb") as fh:
        with gzip.GzipFile(fileobj=fh, mode="wb", mtime=0) as gz, \
                tarfile.open(fileobj=gz, mode="w") as tar:
            for rel in sorted(members):
                data = (root / rel).read_bytes()
                info = tarfile.TarInfo(rel)
                info.size, info.mtime, info.mode = len(data), 0, 0o644
                tar.addfile(info, io.BytesIO(data))
    return path


SPLIT_NAMES = ("train", "val", "test")


class SplitsStage:
    """``splits`` as a stage: one work item, the dataset folder, whose inputs are every
    sequence and object file and whose outputs are ``splits.json``, the per-split
    archives and the manifest. The runner skips it while those are up to date (a
    second ``forcekit splits`` costs the hashing only) and stamps its provenance."""

    name = "splits"
    version = "1"

    def plan(self, cfg: SplitsConfig) -> list[WorkItem]:
        from processing import dataset

        root = Path(cfg.data)
        inputs = dataset.sequence_paths(root)
        if not inputs:
            raise ConfigError(f"{root}: no processed sequences in {root / dataset.SEQUENCES}")
        inputs += sorted(p for p in (root / dataset.OBJECTS).glob("*") if p.is_file())
        outputs = [root / dataset.SPLITS_FILE]
        if cfg.archives:
            outputs += [root / dataset.ARCHIVES / f"{s}.tar.gz" for s in SPLIT_NAMES]
        outputs.append(root / dataset.MANIFEST_FILE)
        return [WorkItem("dataset", inputs, outputs)]

    def process(self, item: WorkItem, cfg: SplitsConfig) -> None:
        write_splits(cfg)


def write_splits(cfg: SplitsConfig) -> dict:
    """Write ``splits.json``, the per-split archives and a fresh manifest (what the
    stage's one item does)."""
    from core.atomic_io import atomic_write_json
    from processing import dataset

    root = Path(cfg.data)
    paths = dataset.sequence_paths(root)
    if not paths:
        raise ConfigError(f"{root}: no processed sequences in {root / dataset.SEQUENCES}")
    strata = sequence_strata(paths)
    splits = make_splits(strata, cfg.seed, cfg.test_fraction, cfg.val_fraction,
                         cfg.test_count, cfg.val_count)
    doc = split_document(splits, strata, cfg)
    atomic_write_json(root / dataset.SPLITS_FILE, doc)
    archives = {}
    if cfg.archives:
        objects = sorted(p.relative_to(root).as_posix() for p in (root / dataset.OBJECTS).glob("*")
                         if p.is_file())
        for split, names in splits.items():
            members = [f"{dataset.SEQUENCES}/{n}.npz" for n in names] + objects
            archives[split] = write_archive(root / dataset.ARCHIVES / f"{split}.tar.gz", root,
                                            members)
    manifest = dataset.write_manifest(root, splits=splits)
    return {"splits": splits, "document": doc, "archives": archives, "manifest": manifest}


def run_splits(cfg: SplitsConfig) -> dict:
    """Run the splits stage (skipped while its outputs are up to date); the split
    lists, ``splits.json``'s document, the archives, the manifest and the run report."""
    import json

    from core.runner import run_single
    from processing import dataset

    report = run_single(SplitsStage(), cfg)
    root = Path(cfg.data)
    doc = json.loads((root / dataset.SPLITS_FILE).read_text())
    archives = {s: root / dataset.ARCHIVES / f"{s}.tar.gz" for s in SPLIT_NAMES} \
        if cfg.archives else {}
    return {"splits": {s: doc[s] for s in SPLIT_NAMES}, "document": doc,
            "archives": archives, "manifest": root / dataset.MANIFEST_FILE, "report": report}
