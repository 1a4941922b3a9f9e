"""``forcekit export amass|usd|gltf|bvh``."""

from __future__ import annotations

from core.runner import run_stage
from forcekit.cli import Command
from processing.export_stage import ExportConfig, ExportStage


def run(cfg: ExportConfig) -> int:
    stage = ExportStage()
    report = run_stage(stage, cfg)
    print(report.summary())
    if report.outputs:
        print(f"outputs in {report.outputs[0].parent}")
    return 0


COMMANDS = [Command(("export",), ExportConfig, run,
                    "export processed sequences as AMASS NPZ, USD (UsdSkel), glTF (.glb) or BVH")]
