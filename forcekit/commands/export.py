"""``forcekit export amass|usd|bvh``."""

from __future__ import annotations

from forcekit.cli import Command
from forcekit.runner import run_stage
from processing.export_stage import ExportConfig, ExportStage


def run(cfg: ExportConfig) -> int:
    stage = ExportStage()
    report = run_stage(stage, cfg, workers=cfg.workers, force=cfg.rerun, progress=cfg.progress)
    print(report.summary())
    if report.outputs:
        print(f"outputs in {report.outputs[0].parent}")
    return 0


COMMANDS = [Command(("export",), ExportConfig, run,
                    "export processed sequences as AMASS NPZ, USD (UsdSkel) or BVH")]
