"""Stage ``augment``: every sequence of a processed dataset with ``variants`` library
shapes, into a new processed dataset (sequences, object meshes and table, records).

Output folder: ``sequences/<source>~<shape>.npz`` (and, with ``include_source``, the
source sequences), ``objects/`` (the source objects and one aligned mesh per variant,
with ``objects.json``), ``shapes/`` (the library and its ``catalogue.json``) and
``augmentation.json`` (every variant's record: replay one with ``--replay``).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

from augmentation.ik import IKConfig
from augmentation.shapes import CATEGORIES
from core.atomic_io import atomic_path, atomic_save_npz, atomic_write_json
from core.config import RunOptions, option, run_options
from core.errors import ConfigError, SchemaError
from core.hashing import sha256_file
from core.stage import WorkItem

RECORDS = "augmentation.json"


@dataclass
class AugmentConfig:
    """Configuration of ``forcekit augment``."""

    input: Path = option(help="processed dataset folder to augment", flag="--in")
    out: Path = option(help="output dataset folder")
    variants: int = option(10, "new objects per sequence")
    seed: int = option(0, "seed of the shape choice and of the procedural shapes")
    library: Path | None = option(None, "folder of user meshes (OBJ, PLY, STL, GLB/glTF; a "
                                  "ShapeNet-style tree works) to add to the library")
    categories: list[str] | None = option(None, "procedural categories (default: all of "
                                          + ", ".join(CATEGORIES) + ")")
    per_category: int = option(3, "procedural shapes per category")
    scale: Literal["axis", "uniform"] = option("axis", "fit the new object to the source's "
                                               "bounding box per axis, or uniformly inside it")
    clearance_mm: float = option(5.0, "largest gap kept between hand and new surface (mm)")
    ramp_s: float = option(0.3, "IK corrections fade in and out over this time (s)")
    max_faces: int = option(3000, "face budget of library meshes")
    only: list[str] | None = option(None, "augment only these sequences")
    include_source: bool = option(True, "copy the source sequences into the output too")
    replay: Path | None = option(None, "an augmentation.json (or one variant's record): "
                                 "rebuild exactly those variants")
    ik: IKConfig = option(default_factory=IKConfig, help="inverse kinematics")
    run: RunOptions = run_options()


def _records(path: Path) -> list[dict]:
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SchemaError(path, None, "an augmentation.json or variant record", str(exc)) from exc
    recs = doc.get("variants", [doc]) if isinstance(doc, dict) else doc
    for i, r in enumerate(recs):
        if not isinstance(r, dict) or "variant_id" not in r:
            raise SchemaError(path, f"variants[{i}]", "a variant record with 'variant_id'",
                              type(r).__name__)
    return recs


class AugmentStage:
    name = "augment"
    version = "1"

    def plan(self, cfg: AugmentConfig) -> list[WorkItem]:
        from augmentation.augment import choose_shapes, variant_id
        from augmentation.library import build_library
        from processing import dataset

        src_root, out = Path(cfg.input), Path(cfg.out)
        if src_root.resolve() == out.resolve():
            raise ConfigError("--out must differ from --in (the source stays as it is)")
        paths = dataset.sequence_paths(src_root)
        if cfg.only is not None:
            paths = [p for p in paths if p.stem in cfg.only]
        if not paths:
            raise ConfigError(f"{src_root}: no processed sequences to augment")
        cats = tuple(cfg.categories or CATEGORIES)
        bad = [c for c in cats if c not in CATEGORIES]
        if bad:
            raise ConfigError(f"categories {bad}: expected some of {', '.join(CATEGORIES)}")
        if cfg.variants < 1:
            raise ConfigError(f"--variants {cfg.variants}: expected at least 1")
        library = build_library(out / "shapes", cats, cfg.per_category, cfg.seed, cfg.library,
                                cfg.max_faces, progress=cfg.run.progress)
        if not library.usable:
            raise ConfigError(f"{out / 'shapes'}: no usable shape in the library")
        replay = _records(cfg.replay) if cfg.replay is not None else None
        items = []
        for p in paths:
            if replay is not None:
                recs = [r for r in replay if r["source"] == p.stem]
                if not recs:
                    continue
                shape_ids = [r["shape_id"] for r in recs]
            else:
                recs = None
                shape_ids = choose_shapes(p.stem, [e.id for e in library.usable],
                                          cfg.variants, cfg.seed)
            names = [variant_id(p.stem, s) for s in shape_ids]
            outputs = [out / "sequences" / f"{n}.npz" for n in names]
            outputs += [out / "objects" / f"{n}.ply" for n in names]
            outputs.append(out / "records" / f"{p.stem}.json")
            if cfg.include_source:
                outputs.append(out / "sequences" / p.name)
            inputs = [p, src_root / dataset.OBJECTS / "objects.json"]
            inputs += [library.root / library.by_id(s).mesh for s in shape_ids]
            items.append(WorkItem(f"augment-{p.stem}", inputs, outputs,
                                  {"shapes": shape_ids, "records": recs}))
        if not items:
            raise ConfigError(f"{cfg.replay}: no record matches a sequence of {src_root}")
        return items

    def process(self, item: WorkItem, cfg: AugmentConfig) -> None:
        import trimesh

        from augmentation.augment import Variant, augment_sequence, variant_id
        from augmentation.library import load_catalogue
        from processing.sequence import body_model_for
        from schemas.processed import CONTRACT, ProcessedSequence

        src_path = item.inputs[0]
        seq = ProcessedSequence.load(src_path)
        out = Path(cfg.out)
        src_mesh = _source_mesh(Path(cfg.input), str(seq["obj_id"]))
        model = body_model_for(seq)
        library = load_catalogue(out / "shapes")
        src_sha = sha256_file(src_path)
        done = []
        for k, shape_id in enumerate(item.params["shapes"]):
            entry = library.by_id(shape_id)
            rec = (item.params["records"] or [None] * len(item.params["shapes"]))[k]
            if rec is not None:
                if rec["source_sha256"] != src_sha:
                    raise SchemaError(src_path, "source_sha256", rec["source_sha256"][:12]
                                      + "... (the file the variant was made from)",
                                      src_sha[:12] + "...")
                if rec["shape_mesh_sha256"] != entry.mesh_sha256:
                    raise SchemaError(library.root / entry.mesh, "shape_mesh_sha256",
                                      rec["shape_mesh_sha256"][:12] + "...",
                                      entry.mesh_sha256[:12] + "...")
                fields = {k_: v for k_, v in rec.items() if k_ != "results"}
                variant = Variant(**fields)
            else:
                variant = Variant(variant_id(seq.name, shape_id), seq.name, src_sha, shape_id,
                                  entry.category, entry.source, entry.mesh_sha256, cfg.scale,
                                  [], cfg.clearance_mm, cfg.ramp_s, asdict(cfg.ik), cfg.seed,
                                  str(seq["obj_id"]))
            v, f = library.mesh(entry)
            arrays, mesh, variant = augment_sequence(dict(seq.data), model, src_mesh, v, f,
                                                     variant)
            errors = CONTRACT.validate(arrays, variant.variant_id)
            if errors:
                raise errors[0]
            atomic_save_npz(out / "sequences" / f"{variant.variant_id}.npz", arrays)
            with atomic_path(out / "objects" / f"{variant.object_name}.ply") as tmp:
                trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(tmp)
            done.append(asdict(variant))
        if cfg.include_source:
            dst = out / "sequences" / src_path.name
            with atomic_path(dst) as tmp:
                shutil.copyfile(src_path, tmp)
        atomic_write_json(out / "records" / f"{seq.name}.json", {"variants": done})


def _source_mesh(root: Path, obj: str):
    from core.mesh import ObjectMesh

    return ObjectMesh.load(root / "objects" / f"{obj}.ply", obj)


def finalize(cfg: AugmentConfig) -> dict:
    """Merge the per-sequence records into ``augmentation.json`` and write the output's
    object table (the source objects plus one row per variant), then its manifest."""
    from processing import dataset
    from processing.objects import TABLE_VERSION

    src_root, out = Path(cfg.input), Path(cfg.out)
    table = json.loads((src_root / dataset.OBJECTS / "objects.json").read_text())
    by_name = {o["name"]: o for o in table["objects"]}
    rows = [dict(o) for o in table["objects"]]
    for o in rows:
        src = src_root / dataset.OBJECTS / f"{o['name']}.ply"
        if src.is_file():
            dst = out / dataset.OBJECTS / src.name
            with atomic_path(dst) as tmp:
                shutil.copyfile(src, tmp)
    variants = []
    for p in sorted((out / "records").glob("*.json")):
        variants += json.loads(p.read_text())["variants"]
    next_index = 1 + max([int(o["index"]) for o in rows] + [999])
    for v in sorted(variants, key=lambda r: r["variant_id"]):
        seq_obj = by_name.get(v["source_object"])
        rows.append({"index": next_index, "name": v["variant_id"], "mesh": f"{v['variant_id']}.ply",
                     "centred_mesh": f"{v['variant_id']}.ply", "category": v["shape_category"],
                     "action": seq_obj["action"] if seq_obj else "carry",
                     "own_mass_kg": seq_obj["own_mass_kg"] if seq_obj else 0.0,
                     "augmented_from": seq_obj["name"] if seq_obj else None})
        next_index += 1
    atomic_write_json(out / dataset.OBJECTS / "objects.json",
                      {**table, "schema_version": TABLE_VERSION, "objects": rows})
    atomic_write_json(out / RECORDS, {"schema_version": "forcekit.augmentation/1",
                                      "source": str(src_root), "variants": variants})
    for f in ("splits.json",):
        (out / f).unlink(missing_ok=True)  # the sources' splits do not cover the variants
    manifest = dataset.write_manifest(out)
    return {"variants": variants, "objects": len(rows), "manifest": manifest}

