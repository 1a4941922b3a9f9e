"""A stage for testing the runner: each item reads a text file and writes it
upper-cased (atomically), logs every execution, and can sleep or fail."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

from core.atomic_io import atomic_write_text
from core.config import RunOptions, option, run_options
from core.stage import WorkItem


@dataclass
class CountingConfig:
    src: Path = option(help="folder of .txt inputs")
    out: Path = option(help="output folder")
    suffix: str = option("", "appended to every output (changes outputs)")
    sleep: float = option(0.0, "seconds per item", affects_output=False)
    fail: str = option("", "item id that raises", affects_output=False)
    run: RunOptions = run_options(progress=False)


class CountingStage:
    name = "counting"
    version = "1"

    def plan(self, config):
        return [WorkItem(p.stem, [p], [Path(config.out) / f"{p.stem}.out"])
                for p in sorted(Path(config.src).glob("*.txt"))]

    def process(self, item, config):
        Path(config.out).mkdir(parents=True, exist_ok=True)
        from threadpoolctl import threadpool_info

        blas = max((i["num_threads"] for i in threadpool_info()), default=0)
        with open(Path(config.out).parent / "executions.log", "a") as fh:
            fh.write(f"{item.id} {os.getpid()} {blas}\n")
        time.sleep(config.sleep)
        if item.id == config.fail:
            raise ValueError(f"cannot process {item.id}")
        atomic_write_text(item.outputs[0], item.inputs[0].read_text().upper() + config.suffix)


def executions(config) -> list[str]:
    log = Path(config.out).parent / "executions.log"
    return [line.split()[0] for line in log.read_text().splitlines()] if log.exists() else []


if __name__ == "__main__":  # used by the resume test: run slowly until killed
    import sys

    from core.runner import run_stage

    cfg = CountingConfig(src=Path(sys.argv[1]), out=Path(sys.argv[2]), sleep=float(sys.argv[3]))
    run_stage(CountingStage(), cfg)
