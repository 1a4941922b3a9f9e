"""``forcekit import-force``: run the FORCE import (:func:`processing.import_force.import_force`)
and print what it did."""

from __future__ import annotations

from pathlib import Path

from forcekit.cli import Command
from processing import dataset
from processing.import_force import ImportForceConfig, import_force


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
