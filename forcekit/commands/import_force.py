"""``forcekit import-force``: wire the FORCE-import stages to the runner."""

from __future__ import annotations

from pathlib import Path

from core.errors import StageError
from forcekit.cli import Command
from forcekit.runner import run_stage
from processing import dataset
from processing.import_force import (
    AnalyseStage,
    AssembleStage,
    ImportForceConfig,
    class_maxima,
    plan_import,
    resolve_body_model,
    write_objects,
    write_report,
)


def import_force(cfg: ImportForceConfig) -> dict:
    """Run the whole import; returns a summary (counts, paths, failures)."""
    plan = plan_import(cfg)
    model, _ = resolve_body_model(cfg)
    failures: dict[str, str] = {}
    opts = {"workers": cfg.workers, "force": cfg.rerun, "progress": cfg.progress}
    try:
        first = run_stage(AnalyseStage(plan, model.id), cfg, **opts)
    except StageError as err:
        first = err.report
        failures.update(first.failed)
    analyses = {Path(p).name[: -len(".analysis.npz")]: Path(p) for p in first.outputs}
    class_max = class_maxima(analyses, plan)
    try:
        second = run_stage(AssembleStage(analyses, plan, class_max), cfg, **opts)
    except StageError as err:
        second = err.report
        failures.update(second.failed)
    write_objects(plan, cfg)
    report = write_report(plan, cfg, class_max, failures)
    manifest = dataset.write_manifest(cfg.out)
    return {"plan": plan, "analyse": first, "assemble": second, "failures": failures,
            "report": report, "manifest": manifest, "class_max": class_max}


def run_import(cfg: ImportForceConfig) -> int:
    res = import_force(cfg)
    plan = res["plan"]
    print(res["analyse"].summary())
    print(res["assemble"].summary())
    print(f"imported {len(res['assemble'].outputs)} sequence(s) into "
          f"{Path(cfg.out) / dataset.SEQUENCES}")
    missing = plan.index.annotated_without_npz
    print(f"annotated without an npz: {len(missing)}"
          + (f" (e.g. {', '.join(missing[:5])})" if missing else ""))
    if plan.index.npz_without_annotation:
        print(f"npz without an annotation: {', '.join(plan.index.npz_without_annotation)}")
    for name, why in plan.skipped.items():
        print(f"skipped {name}: {why}")
    print("class maxima (N): " + ", ".join(f"{k} {v:.1f}" for k, v in res["class_max"].items()))
    print(f"report: {res['report']}\nmanifest: {res['manifest']}")
    if res["failures"]:
        for name, why in sorted(res["failures"].items()):
            print(f"FAILED {name}: {why.splitlines()[0]}")
        return 1
    return 0


COMMANDS = [Command(("import-force",), ImportForceConfig, run_import,
                    "import the public FORCE release into a processed dataset folder")]
