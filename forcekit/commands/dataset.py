"""``forcekit splits``: train / val / test of a processed dataset."""

from __future__ import annotations

from forcekit.cli import Command
from processing.splits import SplitsConfig, run_splits


def run(cfg: SplitsConfig) -> int:
    res = run_splits(cfg)
    print(res["report"].summary() + ("" if res["report"].ran else " (--rerun to redo)"))
    sizes = {k: len(v) for k, v in res["splits"].items()}
    print(f"splits (seed {cfg.seed}): train {sizes['train']}, val {sizes['val']}, "
          f"test {sizes['test']} -> {cfg.data / 'splits.json'}")
    for split, path in res["archives"].items():
        print(f"archive {split}: {path} ({path.stat().st_size / 2**20:.1f} MiB)")
    print(f"manifest: {res['manifest']}")
    return 0


COMMANDS = [Command(("splits",), SplitsConfig, run,
                    "stratified, seeded train / val / test splits, archives and manifest")]
