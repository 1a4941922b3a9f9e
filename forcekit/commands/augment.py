"""``forcekit augment`` and ``forcekit shapes``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from augmentation.shapes import CATEGORIES
from augmentation.stage import AugmentConfig, AugmentStage, finalize
from core.config import option
from core.runner import run_stage
from forcekit.cli import Command


def run_augment(cfg: AugmentConfig) -> int:
    report = run_stage(AugmentStage(), cfg)
    print(report.summary())
    for item, reason in report.failed.items():
        print(f"failed: {item}: {reason}")
    res = finalize(cfg)
    vs = res["variants"]
    worst = max((v["results"]["hand_surface_max_mm"] or 0.0 for v in vs), default=0.0)
    spine = sum(v["results"]["spine_used"] for v in vs)
    print(f"{len(vs)} variants in {cfg.out} ({res['objects']} objects); worst hand-to-surface "
          f"gap at contact frames {worst:.1f} mm; spine bent in {spine}; records: "
          f"{Path(cfg.out) / 'augmentation.json'}")
    return 1 if report.failed else 0


@dataclass
class ShapesConfig:
    """Configuration of ``forcekit shapes``."""

    out: Path = option(help="library folder (meshes + catalogue.json)")
    library: Path | None = option(None, "folder of user meshes to clean and add")
    categories: list[str] | None = option(None, "procedural categories (default: all)")
    per_category: int = option(3, "procedural shapes per category")
    seed: int = option(0, "first seed of the procedural shapes")
    max_faces: int = option(3000, "face budget")
    progress: bool = option(True, "show a progress bar", affects_output=False)


def run_shapes(cfg: ShapesConfig) -> int:
    from augmentation.library import CATALOGUE, build_library

    cat = build_library(cfg.out, tuple(cfg.categories or CATEGORIES), cfg.per_category,
                        cfg.seed, cfg.library, cfg.max_faces, cfg.progress)
    for e in cat.entries:
        size = " x ".join(f"{x:.2f}" for x in e.size_m) if e.size_m else "-"
        state = "ok" if e.status == "ok" else f"skipped: {e.reason}"
        print(f"{e.id:<40} {e.category:<9} {size:<20} faces {e.faces:<6} "
              f"{'closed' if e.watertight else 'open':<6} {state}")
    print(f"{len(cat.usable)} usable of {len(cat.entries)}; catalogue {Path(cfg.out) / CATALOGUE}")
    return 0


COMMANDS = [
    Command(("augment",), AugmentConfig, run_augment,
            "new object shapes per sequence: contact transfer and full-body IK"),
    Command(("shapes",), ShapesConfig, run_shapes,
            "build the shape library (procedural + user meshes) and its catalogue"),
]
