"""Stage runner overhead: planning + up-to-date checks when nothing needs doing."""

import tempfile
from pathlib import Path

from core.config import RunOptions
from core.runner import run_stage
from tests.forcekit.counting_stage import CountingConfig, CountingStage
from tests.perf.timing import best_of

ITEMS = 500


def run():
    tmp = Path(tempfile.mkdtemp())
    (tmp / "src").mkdir()
    for i in range(ITEMS):
        (tmp / "src" / f"t{i:04d}.txt").write_text("x" * 1000)
    cfg = CountingConfig(src=tmp / "src", out=tmp / "out")
    first = best_of(lambda: run_stage(CountingStage(), cfg,
                                      run=RunOptions(progress=False, rerun=True)), 1)
    skip = best_of(lambda: run_stage(CountingStage(), cfg), 3)
    return [
        {"figure": f"runner, {ITEMS} trivial items executed (stamps written)",
         "value": round(1000 * first / ITEMS, 3), "unit": "ms/item"},
        {"figure": f"runner, {ITEMS} up-to-date items skipped",
         "value": round(1000 * skip / ITEMS, 3), "unit": "ms/item"},
    ]
