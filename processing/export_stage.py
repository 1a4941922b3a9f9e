"""Stage ``export``: processed sequences to AMASS NPZ, USD, glTF or BVH, one file each."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from core.config import RunOptions, option, run_options
from core.errors import ConfigError
from core.stage import WorkItem
from processing import dataset

SUFFIX = {"amass": ".amass.npz", "usd": ".usdc", "gltf": ".glb", "bvh": ".bvh"}


@dataclass
class ExportConfig:
    """Configuration of ``forcekit export``."""

    format: Literal["amass", "usd", "gltf", "bvh"] = option(help="target format", positional=True)
    data: Path = option(help="processed dataset folder, or one processed sequence .npz")
    out: Path | None = option(None, "output folder (default: <data>/exports/<format>)")
    only: list[str] | None = option(None, "export only these sequences")
    run: RunOptions = run_options()


def export_one(fmt: str, src: Path, out: Path) -> Path:
    if fmt == "amass":
        from processing.export_amass import export_amass

        return export_amass(src, out)
    if fmt == "usd":
        from processing.export_usd import export_usd

        return export_usd(src, out)
    if fmt == "gltf":
        from processing.export_gltf import export_gltf

        return export_gltf(src, out)
    from processing.export_bvh import export_bvh

    return export_bvh(src, out)


class ExportStage:
    name = "export"
    version = "1"

    def plan(self, cfg: ExportConfig) -> list[WorkItem]:
        src = Path(cfg.data)
        if src.is_file():
            files, root = [src], src.parent.parent
        else:
            files, root = dataset.sequence_paths(src), src
        if cfg.only is not None:
            files = [p for p in files if p.stem in cfg.only]
        if not files:
            raise ConfigError(f"{src}: no processed sequences to export")
        out = Path(cfg.out) if cfg.out is not None else root / "exports" / cfg.format
        items = []
        for p in files:
            outputs = [out / f"{p.stem}{SUFFIX[cfg.format]}"]
            if cfg.format == "amass":
                outputs.append(out / f"{p.stem}.amass.json")
            inputs = [p]
            if cfg.format in ("usd", "gltf"):
                inputs.append(root / dataset.OBJECTS / "objects.json")
            items.append(WorkItem(f"{cfg.format}-{p.stem}", inputs, outputs))
        return items

    def process(self, item: WorkItem, cfg: ExportConfig) -> None:
        export_one(cfg.format, item.inputs[0], item.outputs[0])
