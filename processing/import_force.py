"""``forcekit import-force``: the public FORCE release -> a processed dataset folder.

Two stages run through the stage runner (resumable, parallel):

1. ``force-analyse`` per sequence: read the npz and its annotation, pose the
   body model, detect the up axis and floor and move everything into the
   world frame (+y up, floor y = 0), label contacts, actions, forces and
   resistance (:mod:`processing.contacts`, :mod:`processing.actions`,
   :mod:`processing.forces`);
2. ``force-assemble`` per sequence: give failed attempts the largest force
   observed for their action class over the dataset, check the result
   against ``schemas.processed`` in memory and write ``sequences/<name>.npz``.

Then the object meshes and table, ``reports/import.json`` and
``manifest.json`` are written. Annotated sequences without an npz, npz files
without an annotation and sequences whose object has no mesh are reported,
not fatal; malformed input stops the import with an error naming the file,
sequence and frame.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from core.atomic_io import atomic_save_npz, atomic_write_bytes, atomic_write_json
from core.body import BodyModel, BodyOutput, load_body_model
from core.config import RunOptions, option, run_options
from core.errors import SchemaError, StageError
from core.hashing import sha256_file
from core.optional import require
from core.provenance import code_version
from core.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from core.stage import STAMP_DIR, WorkItem
from processing import dataset
from processing.actions import ActionConfig
from processing.contacts import ContactConfig, hand_vertex_ids
from processing.force_release import (
    Annotation,
    ReleaseIndex,
    read_betas,
    read_sequence,
    scan_release,
    smpl_trans_from_pelvis,
)
from processing.forces import ForceConfig, failed_force
from processing.labels import label_interaction
from processing.objects import ObjectMesh, ObjectTable, load_object_table
from processing.world_frame import align_to_floor, detect_up_axis, still_frames
from schemas import processed

log = logging.getLogger(__name__)

ANALYSIS_SUFFIX = ".analysis.npz"
CHUNK = 256


@dataclass
class ImportForceConfig:
    """Configuration of ``forcekit import-force``."""

    release: Path = option(help="FORCE release folder (force_npz/, annotations_final/, assets/)")
    out: Path = option(help="processed dataset folder to write")
    fps: float = option(60.0, "frame rate of the release (not stored in it)")
    objects: Path | None = option(None, "object table JSON overriding the shipped FORCE "
                                  "defaults (processing/data/force_objects.json)")
    model: Literal["auto", "smplh", "smpl", "standin"] = option(
        "auto", "body model: auto = SMPL-H from FORCEKIT_BODY_MODELS (with assets/betas.pkl), "
        "else the stand-in")
    only: list[str] | None = option(None, "import only these sequences")
    contact: ContactConfig = option(default_factory=ContactConfig, help="hand contact")
    action: ActionConfig = option(default_factory=ActionConfig, help="action labels")
    force: ForceConfig = option(default_factory=ForceConfig, help="human force")
    run: RunOptions = run_options(workers=0)


@dataclass
class ImportPlan:
    """What the import will do (from the release index and the object table)."""

    index: ReleaseIndex
    table: ObjectTable
    sequences: list[str]
    skipped: dict[str, str] = field(default_factory=dict)


def plan_import(cfg: ImportForceConfig) -> ImportPlan:
    """Index the release and check every annotation and npz it will use (keys,
    shapes, lengths, finite values, object indices); nothing is written, so bad
    input stops the import before any output exists."""
    index = scan_release(cfg.release)
    table = load_object_table(cfg.objects)
    names = index.matched if cfg.only is None else [n for n in index.matched if n in cfg.only]
    if cfg.only is not None:
        unknown = sorted(set(cfg.only) - set(index.matched))
        if unknown:
            raise SchemaError(cfg.release, "--only", "sequences with an npz and an annotation",
                              ", ".join(unknown))
    plan = ImportPlan(index, table, [])
    objs_file = Path(cfg.release) / "annotations_final" / "objs.txt"
    for name in names:
        ann = index.annotations[name]
        info = table.by_index(ann.object_index, str(objs_file),
                              f"line {ann.line} (sequence {name})")
        if info.mesh is None:
            plan.skipped[name] = f"object {info.name} (index {ann.object_index}) has no mesh"
            continue
        if not (Path(cfg.release) / "assets" / info.mesh).is_file():
            raise SchemaError(Path(cfg.release) / "assets" / info.mesh, None,
                              f"the mesh of object {info.name}", "no such file")
        read_sequence(index.npz[name])  # bad arrays stop the import before anything is written
        plan.sequences.append(name)
    return plan


def resolve_body_model(cfg: ImportForceConfig) -> tuple[BodyModel, np.ndarray | None]:
    """The body model of the import and the subject's betas (None for the stand-in,
    whose shape space is not SMPL's): SMPL-H with ``assets/betas.pkl`` when found."""
    model = load_body_model(cfg.model, "neutral")
    if model.kind == "standin":
        return model, None
    betas_path = Path(cfg.release) / "assets" / "betas.pkl"
    betas, gender = read_betas(betas_path)
    if model.gender != gender and cfg.model == "auto":
        model = load_body_model(cfg.model, gender)
    return model, betas[: model.num_betas]


class AnalyseStage:
    """Per sequence: world frame, contacts, actions, forces (all but failed forces)."""

    name = "force-analyse"
    version = "1"

    def __init__(self, import_plan: ImportPlan, model_id: str):
        self.import_plan = import_plan
        self.model_id = model_id

    def plan(self, cfg: ImportForceConfig) -> list[WorkItem]:
        work = Path(cfg.out) / STAMP_DIR / "work"
        items = []
        for name in self.import_plan.sequences:
            ann = self.import_plan.index.annotations[name]
            info = self.import_plan.table.by_index(ann.object_index)
            inputs = [self.import_plan.index.npz[name], Path(cfg.release) / "assets" / info.mesh]
            items.append(WorkItem(name, inputs, [work / f"{name}{ANALYSIS_SUFFIX}"],
                                  {"annotation": asdict(ann), "object": asdict(info),
                                   "body_model": self.model_id}))
        return items

    def process(self, item: WorkItem, cfg: ImportForceConfig) -> None:
        analyse_sequence(item, cfg)


def analyse_sequence(item: WorkItem, cfg: ImportForceConfig) -> None:
    """Stage 1 for one sequence (see the module docstring)."""
    ann = Annotation(**item.params["annotation"])
    info = item.params["object"]
    seq = read_sequence(item.inputs[0])
    mesh = ObjectMesh.load(item.inputs[1], info["name"])
    model, betas = resolve_body_model(cfg)
    rest_v, rest_j = model.shaped(np.zeros((1, 0)) if betas is None else betas[None])
    j0 = rest_j[0, 0]
    trans = smpl_trans_from_pelvis(seq.pelvis, j0)
    hands = hand_vertex_ids(model, cfg.contact.hand_vertices)
    t = seq.frames
    joints = np.zeros((t, model.num_joints, 3))
    com = np.zeros((t, 3))
    hand_v = {k: np.zeros((t, len(v), 3)) for k, v in hands.items()}
    # Only what the labels need is skinned (the hands' vertices, then one coordinate of
    # every vertex for the lowest skin point): exactly what posing the whole mesh gives.
    chunks = [slice(s, s + CHUNK) for s in range(0, t, CHUNK)]
    kins = []
    for sl in chunks:
        kin = model.kinematics(seq.poses[sl], betas, trans[sl])
        kins.append(kin)
        out = BodyOutput(None, kin.transforms[..., :3, 3], kin.transforms, kin.rest_joints,
                         kin.rest_vertices)
        joints[sl] = out.joints
        com[sl] = model.center_of_mass(out)
        for k, ids in hands.items():
            hand_v[k][sl] = model.skin_vertices(kin, ids)
    up = detect_up_axis(joints[:, 15], joints[:, 0])
    axis = "xyz".index(up[1])
    lowest = np.zeros(t)
    for sl, kin in zip(chunks, kins, strict=True):
        height = model.skin_coordinate(kin, axis)
        lowest[sl] = height.min(axis=1) if up[0] == "+" else -height.max(axis=1)
    align = align_to_floor(up, lowest, still_frames(joints[:, 0], up, cfg.fps))
    # Everything into the world frame.
    joints, com = align.points(joints), align.points(com)
    hand_v = {k: align.points(v) for k, v in hand_v.items()}
    obj_rot_m = align.rotations(axis_angle_to_matrix(seq.obj_rot))
    obj_trans = align.points(seq.obj_trans)
    poses = seq.poses.copy()
    poses[:, :3] = matrix_to_axis_angle(align.rotations(axis_angle_to_matrix(seq.poses[:, :3])))
    trans_w = align.points(seq.pelvis) - j0
    lowest_w = lowest - align.floor_height
    # Labels.
    mass = info["own_mass_kg"] + ann.added_mass_kg
    lab = label_interaction(hand_v, joints[:, 0], obj_rot_m, obj_trans, mesh, info["action"],
                            mass, cfg.fps, cfg.contact, cfg.action, cfg.force)
    atomic_save_npz(item.outputs[0], {  # a work file, read once: stored, not deflated
        "poses": poses.astype(np.float32), "trans": trans_w.astype(np.float32),
        "betas": np.zeros(0, np.float32) if betas is None else betas.astype(np.float32),
        "joints": joints[:, :22].astype(np.float32), "com": com.astype(np.float32),
        "lowest": lowest_w.astype(np.float32),
        "obj_rot": matrix_to_axis_angle(obj_rot_m).astype(np.float32),
        "obj_trans": obj_trans.astype(np.float32), "contacts": lab.contacts,
        "contact_points": lab.contact_points.astype(np.float32),
        "hand_dist": lab.hand_dist.astype(np.float32), "actions": lab.actions,
        "labels": lab.labels.astype(np.int8), "force": lab.force.astype(np.float32),
        "resistance": lab.resistance.astype(np.float32), "moving": lab.moving,
        "fail_dir": lab.fail_dir.astype(np.float32), "world_from_source": align.matrix,
        "up_axis": up, "floor_height": np.float64(align.floor_height),
        "mass_kg": np.float64(mass), "body_model": model.id, "gender": model.gender,
        "action_class": info["action"],
    }, compress=False)


class AssembleStage:
    """Per sequence: failed forces from the class maxima, validate, write the NPZ."""

    name = "force-assemble"
    version = "1"

    def __init__(self, analyses: dict[str, Path], plan: ImportPlan, class_max: dict[str, float]):
        self.analyses = analyses
        self.import_plan = plan
        self.class_max = class_max

    def plan(self, cfg: ImportForceConfig) -> list[WorkItem]:
        items = []
        for name, path in sorted(self.analyses.items()):
            ann = self.import_plan.index.annotations[name]
            info = self.import_plan.table.by_index(ann.object_index)
            params = {"annotation": asdict(ann), "object": asdict(info)}
            if ann.outcome == "failed":
                params["class_max_N"] = self.class_max.get(info.action)
            items.append(WorkItem(name, [path, self.import_plan.index.npz[name]],
                                  [Path(cfg.out) / dataset.SEQUENCES / f"{name}.npz"], params))
        return items

    def process(self, item: WorkItem, cfg: ImportForceConfig) -> None:
        assemble_sequence(item, cfg)


def assemble_sequence(item: WorkItem, cfg: ImportForceConfig) -> None:
    ann = Annotation(**item.params["annotation"])
    info = item.params["object"]
    with np.load(item.inputs[0], allow_pickle=False) as z:
        a = {k: z[k] for k in z.files}
    force = a["force"]
    if ann.outcome == "failed":
        peak = item.params.get("class_max_N")
        if peak is None:  # no successful attempt of this class in the data: use the resistance
            peak = float(a["resistance"].max())
        force = failed_force(a["contacts"].any(axis=1), a["fail_dir"], peak).astype(np.float32)
    provenance = {
        "importer": "forcekit import-force", "code_version": code_version(),
        "source": str(item.inputs[1]), "source_sha256": sha256_file(item.inputs[1]),
        "annotation_line": ann.line, "annotation_direction": ann.direction,
        "object": info, "mass_kg": float(a["mass_kg"]), "up_axis": str(a["up_axis"]),
        "floor_height_m": float(a["floor_height"]),
        "fps_assumed": cfg.fps, "translation_convention": "release smpl_trans = pelvis joint",
        "config": {"contact": asdict(cfg.contact), "action": asdict(cfg.action),
                   "force": asdict(cfg.force)},
    }
    if ann.outcome == "failed":
        provenance["failed_force_N"] = float(np.linalg.norm(force, axis=1).max())
    out = {
        "schema_version": processed.VERSION, "sequence_id": item.id, "fps": np.float64(cfg.fps),
        "body_model": str(a["body_model"]), "gender": str(a["gender"]), "betas": a["betas"],
        "poses": a["poses"], "trans": a["trans"], "joints": a["joints"],
        "obj_id": info["name"], "obj_rot": a["obj_rot"], "obj_trans": a["obj_trans"],
        "contacts": a["contacts"], "contact_points": a["contact_points"],
        "actions": a["actions"], "human_force": force, "resistance": a["resistance"],
        "added_mass_kg": np.float64(ann.added_mass_kg), "outcome": ann.outcome,
        "hand_mode": ann.hand_mode, "world_frame": processed.WORLD_FRAME,
        "world_from_source": a["world_from_source"],
        "provenance": json.dumps(provenance, sort_keys=True),
        "extra/com": a["com"], "extra/lowest_skin_height": a["lowest"],
        "extra/hand_distance": a["hand_dist"],
    }
    errors = processed.CONTRACT.validate(out, str(item.outputs[0]))
    if errors:
        raise errors[0]
    atomic_save_npz(item.outputs[0], out)


def class_maxima(analyses: dict[str, Path], plan: ImportPlan) -> dict[str, float]:
    """Largest force magnitude (N) per action class over the attempts that did not fail."""
    out: dict[str, float] = {}
    for name, path in analyses.items():
        ann = plan.index.annotations[name]
        if ann.outcome == "failed":
            continue
        action = plan.table.by_index(ann.object_index).action
        with np.load(path, allow_pickle=False) as z:
            peak = float(np.linalg.norm(z["force"], axis=1).max())
        out[action] = max(out.get(action, 0.0), peak)
    return out


def write_objects(plan: ImportPlan, cfg: ImportForceConfig) -> list[Path]:
    """Centred meshes (PLY) and the object table under ``<out>/objects/``."""
    trimesh = require("trimesh", "writing object meshes")
    folder = Path(cfg.out) / dataset.OBJECTS
    used = {plan.index.annotations[n].object_index for n in plan.sequences}
    written = []
    for info in plan.table.objects:
        if info.index not in used or info.mesh is None:
            continue
        mesh = ObjectMesh.load(Path(cfg.release) / "assets" / info.mesh, info.name)
        data = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(file_type="ply")
        written.append(atomic_write_bytes(folder / f"{info.name}.ply", data))
    table = plan.table.to_json()
    names = {p.stem for p in written}
    for row in table["objects"]:
        row["centred_mesh"] = f"{row['name']}.ply" if row["name"] in names else None
    written.append(atomic_write_json(folder / dataset.OBJECT_TABLE_FILE, table))
    return written


def sequence_report(path: Path) -> dict:
    """Per-sequence figures of the import report."""
    with np.load(path, allow_pickle=False) as z:
        t = int(z["joints"].shape[0])
        fps = float(z["fps"])
        contacts = z["contacts"]
        force = np.linalg.norm(z["human_force"], axis=1)
        lowest = z["extra/lowest_skin_height"]
        prov = json.loads(str(z["provenance"]))
        warnings = []
        if str(z["outcome"]) != "failed" and not contacts.any():
            warnings.append("no hand contact detected in an attempt that did not fail")
        rest = float(np.percentile(z["obj_trans"][:, 1], 5))
        return {
            "frames": t, "duration_s": round(t / fps, 3), "object": str(z["obj_id"]),
            "added_mass_kg": float(z["added_mass_kg"]), "outcome": str(z["outcome"]),
            "hand_mode": str(z["hand_mode"]),
            "contact_fraction": round(float(contacts.any(axis=1).mean()), 4),
            "peak_force_N": round(float(force.max()), 2),
            "resistance_N": round(float(z["resistance"].max()), 2),
            "up_axis": prov["up_axis"], "floor_height_source_m": round(prov["floor_height_m"], 4),
            "median_lowest_skin_m": round(float(np.median(lowest)), 4),
            "object_rest_height_m": round(rest, 4),
            "warnings": warnings,
        }


def write_report(plan: ImportPlan, cfg: ImportForceConfig, class_max: dict[str, float],
                 failures: dict[str, str]) -> Path:
    """``reports/import.json``."""
    out = Path(cfg.out)
    seqs = {}
    for p in dataset.sequence_paths(out):
        if p.stem in plan.sequences:
            seqs[p.stem] = sequence_report(p)
    doc = {
        "release": str(cfg.release), "code_version": code_version(), "fps": cfg.fps,
        "imported": len(seqs), "annotated": len(plan.index.annotations),
        "npz_files": len(plan.index.npz),
        "annotated_without_npz": plan.index.annotated_without_npz,
        "npz_without_annotation": plan.index.npz_without_annotation,
        "skipped": plan.skipped, "failed": failures, "warnings": plan.index.warnings,
        "class_max_force_N": {k: round(v, 2) for k, v in class_max.items()},
        "sequences": seqs,
    }
    for w in plan.index.warnings:
        log.warning("import-force: %s", w)
    for name, row in seqs.items():
        for w in row["warnings"]:
            log.warning("import-force: %s: %s", name, w)
    return atomic_write_json(out / dataset.REPORTS / "import.json", doc)


def import_force(cfg: ImportForceConfig) -> dict:
    """Run the whole import (analyse every sequence, then assemble with the class
    maxima, objects, report and manifest) through the stage runner; returns a summary
    (the plan, both stages' reports, failures, paths, class maxima)."""
    from core.runner import run_stage
    from processing import dataset
    plan = plan_import(cfg)
    model, _ = resolve_body_model(cfg)
    failures: dict[str, str] = {}
    try:
        first = run_stage(AnalyseStage(plan, model.id), cfg)
    except StageError as err:
        first = err.report
        failures.update(first.failed)
    analyses = {Path(p).name[: -len(".analysis.npz")]: Path(p) for p in first.outputs}
    class_max = class_maxima(analyses, plan)
    try:
        second = run_stage(AssembleStage(analyses, plan, class_max), cfg)
    except StageError as err:
        second = err.report
        failures.update(second.failed)
    write_objects(plan, cfg)
    report = write_report(plan, cfg, class_max, failures)
    manifest = dataset.write_manifest(cfg.out)
    return {"plan": plan, "analyse": first, "assemble": second, "failures": failures,
            "report": report, "manifest": manifest, "class_max": class_max}
