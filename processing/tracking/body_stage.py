"""``forcekit fit-bodies``, ``forcekit fuse-imu``, ``forcekit label`` and ``forcekit track``.

Per take of a calibrated, synced session (``track-objects`` first), outputs under
``<session>/tracked/<take>/``:

- ``body_fit.npz`` (fit-bodies): the frames where the suit recorded
  (``frames``, ``device_time_us``), the fitted ``poses`` (T, 66), ``trans``,
  ``joints`` (T, 22, 3), ``betas``, ``heading_rad`` and per frame
  ``residual_m``, ``points``, ``imu_error_deg``;
- ``fused.npz`` (fuse-imu): the fused ``poses``, ``trans``, ``joints`` and the
  corrections it made;

and (label) ``<session>/processed/``, a processed dataset: ``sequences/<take>.npz``
(the processed schema, labels from :mod:`processing.labels`, plus
``extra/quality/*`` per frame: fit residual, object fitness, IMU vs fit
orientation error, sync residual, valid), ``objects/``, ``reports/tracking.json``
and ``reports/tracking.png``.

A take whose output is newer than its inputs is skipped (``--force`` reruns
it); every file is written atomically, so a killed stage resumes where it
stopped and gives what an uninterrupted run gives.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from capture.readers.mvnx import WORLD_FROM_MVN, read_mvnx
from core.atomic_io import atomic_save_npz, atomic_write_bytes, atomic_write_json
from core.body import BodyModel, load_body_model
from core.config import option
from core.errors import CaptureError
from core.provenance import code_version
from core.rotations import matrix_to_axis_angle
from processing import dataset
from processing.actions import ActionConfig
from processing.contacts import ContactConfig
from processing.forces import ForceConfig, failed_force
from processing.labels import label_interaction
from processing.tracking import imu_body
from processing.tracking.body_fit import BodyFitConfig, fit_bodies, human_points
from processing.tracking.fusion import FusionConfig, fuse
from processing.tracking.segment import fused_clouds, load_rig
from processing.tracking.stage import TrackObjectsConfig, object_mesh, run_track_objects
from schemas import processed

FPS = 30.0


@dataclass
class Take:
    """A take of a session: its id, folder, take.json, and the tracked folder."""

    id: str
    dir: Path
    doc: dict
    out: Path

    def mvnx(self) -> Path:
        s = [s for s in self.doc["streams"] if s["kind"] == "mvnx"]
        if not s:
            raise CaptureError("body tracking", "the take has no MVNX stream", file=self.dir)
        return self.dir / s[0]["path"]


def _takes(session: Path, out: Path | None) -> tuple[dict, list[Take]]:
    doc = json.loads((session / "session.json").read_text())
    root = Path(out) if out else session / "tracked"
    return doc, [Take(t["take_id"], session / t["path"],
                      json.loads((session / t["path"] / "take.json").read_text()),
                      root / t["take_id"]) for t in doc["takes"]]


def _up_to_date(target: Path, inputs: list[Path], force: bool) -> bool:
    return not force and target.is_file() and \
        target.stat().st_mtime >= max(p.stat().st_mtime for p in inputs)


def _need(path: Path, stage: str) -> Path:
    if not path.is_file():
        raise CaptureError(stage, f"missing input; run the stage that writes {path.name} "
                           "first", file=path)
    return path


def _model(name: str) -> BodyModel:
    return load_body_model(name, "neutral")


def suit_on_joints(session: Path, take: Take) -> dict[str, np.ndarray]:
    """The suit's data on the SMPL joints at the Kinect frames: ``rot`` (T, 22, 3, 3)
    and ``pos`` (T, 22, 3) in the suit's world (y up), ``valid`` (T,)."""
    path = _need(session / "synced" / take.id / "suit_on_kinect.npz", "body tracking")
    with np.load(path, allow_pickle=False) as z:
        idx = imu_body.segment_indices(z["segments"], path)
        orient, pos, valid = z["mvn/orientation"], z["mvn/position"], z["valid"]
    rec = read_mvnx(take.mvnx())
    tpose = rec.calibration.get("tpose", {}).get("orientation")
    if tpose is None:
        raise CaptureError("body tracking", "the MVNX has no tpose calibration frame, which "
                           "the per-segment alignment needs", file=take.mvnx())
    align = imu_body.segment_alignment(tpose, idx)
    return {"rot": imu_body.joint_rotations(orient, idx, align),
            "pos": pos[:, idx] @ WORLD_FROM_MVN.T, "valid": valid.astype(bool)}


# ---------------------------------------------------------------- fit-bodies
@dataclass
class FitBodiesConfig:
    """Configuration of ``forcekit fit-bodies``."""

    session: Path = option(help="raw session folder, calibrated, synced, objects tracked")
    out: Path | None = option(None, "tracked folder (default <session>/tracked)")
    model: str = option("standin", "body model: standin, smpl, smplh (FORCEKIT_BODY_MODELS)")
    voxel_m: float = option(0.01, "voxel size of the fused clouds (m)")
    fit: BodyFitConfig = option(default_factory=BodyFitConfig, help="body fitting")
    force: bool = option(False, "rerun takes whose output is up to date")


def run_fit_bodies(cfg: FitBodiesConfig) -> dict:
    session = Path(cfg.session)
    doc, takes = _takes(session, cfg.out)
    rig = load_rig(session)
    background = session / doc.get("background", "background")
    model = _model(cfg.model)
    summary = {}
    for take in takes:
        obj = _need(take.out / "object_track.npz", "fit-bodies")
        sync = _need(session / "synced" / take.id / "suit_on_kinect.npz", "fit-bodies")
        target = take.out / "body_fit.npz"
        if _up_to_date(target, [obj, sync, session / "calibrated" / "rig.json"], cfg.force):
            summary[take.id] = {"skipped": "up to date"}
            continue
        t0 = time.perf_counter()
        suit = suit_on_joints(session, take)
        frames = np.flatnonzero(suit["valid"])
        if len(frames) < 10:
            raise CaptureError("fit-bodies", f"the suit covers {len(frames)} camera frames",
                               file=sync)
        with np.load(obj, allow_pickle=False) as z:
            poses_obj, stamps = z["world_from_object"], z["device_time_us"]
        mesh = object_mesh(session, doc, take.doc["object_id"])
        keep = set(frames.tolist())
        clouds = [human_points(p, poses_obj[k], mesh, cfg.fit.object_margin_m)
                  for k, _, p in fused_clouds(take.dir, rig, background, cfg.voxel_m)
                  if k in keep]
        t1 = time.perf_counter()
        fit = fit_bodies(clouds, model, cfg.fit, suit["rot"][frames],
                         np.ones(len(frames), bool), suit["pos"][frames])
        t2 = time.perf_counter()
        joints = model.forward(fit.poses, fit.betas, fit.trans).joints[:, :22]
        atomic_save_npz(target, {
            "frames": frames, "device_time_us": stamps[frames], "poses": fit.poses,
            "trans": fit.trans, "joints": joints, "betas": fit.betas,
            "heading_rad": np.float64(fit.heading_rad), "residual_m": fit.residual_m,
            "points": fit.points, "imu_error_deg": fit.imu_error_deg,
            "body_model": model.id})
        n = len(frames)
        summary[take.id] = {"frames": n, "median_residual_m": round(float(
            np.nanmedian(fit.residual_m)), 4), "mean_imu_error_deg": round(float(
                np.nanmean(fit.imu_error_deg)), 3),
            "segmentation_fps": round(n / (t1 - t0), 2), "fitting_fps": round(n / (t2 - t1), 2)}
    return {"summary": summary}


# ---------------------------------------------------------------- fuse-imu
@dataclass
class FuseConfig:
    """Configuration of ``forcekit fuse-imu``."""

    session: Path = option(help="raw session folder with body fits")
    out: Path | None = option(None, "tracked folder (default <session>/tracked)")
    model: str = option("standin", "body model (as fit-bodies)")
    fusion: FusionConfig = option(default_factory=FusionConfig, help="IMU fusion")
    force: bool = option(False, "rerun takes whose output is up to date")


def run_fuse(cfg: FuseConfig) -> dict:
    session = Path(cfg.session)
    _, takes = _takes(session, cfg.out)
    model = _model(cfg.model)
    summary = {}
    for take in takes:
        src = _need(take.out / "body_fit.npz", "fuse-imu")
        target = take.out / "fused.npz"
        if _up_to_date(target, [src], cfg.force):
            summary[take.id] = {"skipped": "up to date"}
            continue
        t0 = time.perf_counter()
        with np.load(src, allow_pickle=False) as z:
            fit = {k: z[k] for k in z.files}
        suit = suit_on_joints(session, take)
        f = fit["frames"]
        fu = fuse(model, fit["betas"], float(fit["heading_rad"]), suit["rot"][f],
                  suit["pos"][f, 0], fit["joints"], np.isfinite(fit["residual_m"]).astype(float),
                  cfg.fusion)
        joints = model.forward(fu.poses, fit["betas"], fu.trans).joints[:, :22]
        atomic_save_npz(target, {
            "frames": f, "device_time_us": fit["device_time_us"], "poses": fu.poses,
            "trans": fu.trans, "joints": joints, "betas": fit["betas"],
            "translation_correction_m": fu.translation_correction_m,
            "heading_correction_deg": fu.heading_correction_deg,
            "joint_correction_deg": fu.joint_correction_deg,
            "fit_distance_m": fu.fit_distance_m, "body_model": model.id})
        summary[take.id] = {"frames": len(f), "mean_fit_distance_m": round(float(
            fu.fit_distance_m.mean()), 4), "max_joint_correction_deg": round(float(
                fu.joint_correction_deg.max()), 3),
            "fusion_fps": round(len(f) / (time.perf_counter() - t0), 2)}
    return {"summary": summary}


# ---------------------------------------------------------------- label
@dataclass
class LabelConfig:
    """Configuration of ``forcekit label``."""

    session: Path = option(help="raw session folder with fused bodies and object tracks")
    out: Path | None = option(None, "processed dataset folder (default <session>/processed)")
    tracked: Path | None = option(None, "tracked folder (default <session>/tracked)")
    model: str = option("standin", "body model (as fit-bodies)")
    contact: ContactConfig = option(default_factory=ContactConfig, help="hand contact")
    action: ActionConfig = option(default_factory=ActionConfig, help="action labels")
    force_labels: ForceConfig = option(default_factory=ForceConfig, help="human force")
    min_fitness: float = option(0.3, "object fitness below this makes a frame invalid")
    max_residual_m: float = option(0.04, "fit residual above this makes a frame invalid")
    force: bool = option(False, "rerun takes whose output is up to date")


def _objects_table(session: Path, doc: dict) -> dict[str, dict]:
    path = session / doc.get("objects", "objects") / "objects.json"
    return {o["name"]: o for o in json.loads(path.read_text())["objects"]}


def _label_take(session: Path, doc: dict, take: Take, model: BodyModel, cfg: LabelConfig,
                table: dict) -> dict:
    fused = dict(np.load(_need(take.out / "fused.npz", "label"), allow_pickle=False))
    fit = dict(np.load(_need(take.out / "body_fit.npz", "label"), allow_pickle=False))
    obj = dict(np.load(_need(take.out / "object_track.npz", "label"), allow_pickle=False))
    f = fused["frames"]
    info = table.get(take.doc["object_id"])
    if info is None or "action" not in info:
        raise CaptureError("label", f"object '{take.doc['object_id']}' has no row with an "
                           "action class in the object table", file=session / "objects")
    mesh = object_mesh(session, doc, take.doc["object_id"])
    wfo = obj["world_from_object"][f]
    ok = np.isfinite(wfo).all(axis=(1, 2))
    if not ok.any():
        raise CaptureError("label", "the object was never tracked", file=take.out)
    # frames where the object was lost keep the nearest tracked pose
    idx = np.flatnonzero(ok)
    wfo = wfo[idx[np.abs(np.arange(len(f))[:, None] - idx[None]).argmin(axis=1)]]
    obj_rot, obj_trans = wfo[:, :3, :3], wfo[:, :3, 3]
    out = model.forward(fused["poses"], fused["betas"], fused["trans"])
    hands = model.hand_vertex_ids(cfg.contact.hand_vertices)
    hand_v = {k: out.vertices[:, v] for k, v in hands.items()}
    mass = float(info.get("own_mass_kg", 0.0)) + float(take.doc.get("added_mass_kg", 0.0))
    fcfg = ForceConfig(**{**asdict(cfg.force_labels),
                          **({"eta": float(take.doc["friction"])} if "friction" in take.doc
                             else {})})
    lab = label_interaction(hand_v, out.joints[:, 0], obj_rot, obj_trans, mesh,
                            info["action"], mass, FPS, cfg.contact, cfg.action, fcfg)
    moved = float(np.linalg.norm(obj_trans - obj_trans[:1], axis=1).max())
    outcome = "failed" if moved < 0.05 and lab.contacts.any() else "success"
    share = lab.contacts.mean(axis=0)
    hand_mode = ("none" if share.max() == 0 else "both" if share.min() > 0.5 * share.max()
                 else "left" if share[0] > share[1] else "right")
    sync = json.loads((session / "synced" / "sync.json").read_text())
    sres = next((t["residual_ms"] for t in sync["takes"] if t["take_id"] == take.id), np.nan)
    fitness = obj["fitness"][f]
    orient_err = fit["imu_error_deg"]
    valid = ok & (fitness >= cfg.min_fitness) & (fit["residual_m"] <= cfg.max_residual_m)
    return {"fused": fused, "fit": fit, "lab": lab, "info": info, "mass": mass,
            "added_mass_kg": float(take.doc.get("added_mass_kg", 0.0)),
            "outcome": outcome, "hand_mode": hand_mode, "obj_rot": obj_rot,
            "obj_trans": obj_trans, "joints": out.joints[:, :22], "fcfg": fcfg,
            "quality": {"fit_residual_m": fit["residual_m"], "object_fitness": fitness,
                        "imu_orientation_error_deg": orient_err,
                        "fused_to_fit_m": fused["fit_distance_m"],
                        "sync_residual_ms": np.full(len(f), float(sres)), "valid": valid}}


def run_label(cfg: LabelConfig) -> dict:
    session = Path(cfg.session)
    doc, takes = _takes(session, cfg.tracked)
    root = Path(cfg.out) if cfg.out else session / "processed"
    model = _model(cfg.model)
    table = _objects_table(session, doc)
    todo, summary, labelled = {}, {}, {}
    for take in takes:
        target = root / dataset.SEQUENCES / f"{take.id}.npz"
        inputs = [_need(take.out / n, "label") for n in
                  ("fused.npz", "body_fit.npz", "object_track.npz")]
        # every take is labelled (a second or so each): failed attempts take the largest
        # force of their class over the whole session, resumed or not
        labelled[take.id] = _label_take(session, doc, take, model, cfg, table)
        if _up_to_date(target, inputs, cfg.force):
            summary[take.id] = {"skipped": "up to date"}
        else:
            todo[take.id] = labelled[take.id]
    class_max: dict[str, float] = {}
    for r in labelled.values():
        if r["outcome"] != "failed":
            a = r["info"]["action"]
            class_max[a] = max(class_max.get(a, 0.0),
                               float(np.linalg.norm(r["lab"].force, axis=1).max()))
    for tid, r in todo.items():
        lab, fused = r["lab"], r["fused"]
        force = lab.force
        if r["outcome"] == "failed":
            peak = class_max.get(r["info"]["action"], float(lab.resistance.max()))
            force = failed_force(lab.contacts.any(axis=1), lab.fail_dir, peak)
        prov = {"producer": "forcekit track", "code_version": code_version(),
                "session": str(session), "take": tid, "mass_kg": r["mass"],
                "object": r["info"], "config": {"contact": asdict(cfg.contact),
                                                "action": asdict(cfg.action),
                                                "force": asdict(r["fcfg"])}}
        seq = {
            "schema_version": processed.VERSION, "sequence_id": tid, "fps": np.float64(FPS),
            "body_model": str(fused["body_model"]), "gender": "neutral",
            "betas": fused["betas"].astype(np.float32),
            "poses": fused["poses"].astype(np.float32),
            "trans": fused["trans"].astype(np.float32),
            "joints": r["joints"].astype(np.float32), "obj_id": r["info"]["name"],
            "obj_rot": matrix_to_axis_angle(r["obj_rot"]).astype(np.float32),
            "obj_trans": r["obj_trans"].astype(np.float32), "contacts": lab.contacts,
            "contact_points": lab.contact_points.astype(np.float32),
            "actions": lab.actions, "human_force": force.astype(np.float32),
            "resistance": lab.resistance.astype(np.float32),
            "added_mass_kg": np.float64(r["added_mass_kg"]), "outcome": r["outcome"],
            "hand_mode": r["hand_mode"], "world_frame": processed.WORLD_FRAME,
            "world_from_source": np.eye(4), "provenance": json.dumps(prov, sort_keys=True),
            "extra/device_time_us": fused["device_time_us"],
            "extra/hand_distance": lab.hand_dist.astype(np.float32),
            **{f"extra/quality/{k}": np.asarray(v) for k, v in r["quality"].items()},
        }
        target = root / dataset.SEQUENCES / f"{tid}.npz"
        errors = processed.CONTRACT.validate(seq, str(target))
        if errors:
            raise errors[0]
        atomic_save_npz(target, seq)
        q = r["quality"]
        summary[tid] = {"frames": len(lab.contacts), "valid": int(q["valid"].sum()),
                        "outcome": r["outcome"], "hand_mode": r["hand_mode"],
                        "contact_fraction": round(float(lab.contacts.any(1).mean()), 4),
                        "peak_force_N": round(float(np.linalg.norm(force, axis=1).max()), 2),
                        "median_fit_residual_m": round(float(np.nanmedian(
                            q["fit_residual_m"])), 4),
                        "mean_object_fitness": round(float(np.mean(q["object_fitness"])), 4),
                        "mean_imu_orientation_error_deg": round(float(np.nanmean(
                            q["imu_orientation_error_deg"])), 3)}
    _write_objects(session, doc, root, table)
    report = atomic_write_json(root / dataset.REPORTS / "tracking.json",
                               {"session": str(session), "code_version": code_version(),
                                "takes": summary})
    plot = plot_quality(dataset.sequence_paths(root), root / dataset.REPORTS / "tracking.png")
    dataset.write_manifest(root)
    return {"summary": summary, "report": report, "plot": plot, "out": root}


def _write_objects(session: Path, doc: dict, root: Path, table: dict) -> None:
    folder = session / doc.get("objects", "objects")
    rows = []
    for name, row in sorted(table.items()):
        mesh = folder / row.get("mesh", f"{name}.ply")
        if mesh.is_file():
            atomic_write_bytes(root / dataset.OBJECTS / mesh.name, mesh.read_bytes())
        rows.append({**row, "centred_mesh": mesh.name})
    atomic_write_json(root / dataset.OBJECTS / dataset.OBJECT_TABLE_FILE,
                      {"schema_version": "forcekit.objects/1", "objects": rows})


def plot_quality(paths: list[Path], out: Path) -> Path | None:
    """Per take: fit residual, object fitness and IMU orientation error over time."""
    if not paths:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for p in paths:
        with np.load(p, allow_pickle=False) as z:
            t = np.arange(len(z["joints"])) / float(z["fps"])
            axes[0].plot(t, 100 * z["extra/quality/fit_residual_m"], label=p.stem)
            axes[1].plot(t, z["extra/quality/object_fitness"])
            axes[2].plot(t, z["extra/quality/imu_orientation_error_deg"])
    axes[0].set_ylabel("fit residual (cm)")
    axes[1].set_ylabel("object fitness")
    axes[2].set_ylabel("IMU vs fit (deg)")
    axes[2].set_xlabel("time (s)")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return atomic_write_bytes(out, buf.getvalue())


# ---------------------------------------------------------------- track
@dataclass
class TrackConfig:
    """Configuration of ``forcekit track``: track-objects, fit-bodies, fuse-imu, label."""

    session: Path = option(help="raw session folder, calibrated and synced")
    model: str = option("standin", "body model: standin, smpl, smplh")
    fit: BodyFitConfig = option(default_factory=BodyFitConfig, help="body fitting")
    fusion: FusionConfig = option(default_factory=FusionConfig, help="IMU fusion")
    force: bool = option(False, "rerun every stage even when up to date")


def run_track(cfg: TrackConfig) -> dict:
    out, times = {}, {}
    steps = [
        ("track-objects", lambda: run_track_objects(TrackObjectsConfig(
            session=cfg.session, force=cfg.force))),
        ("fit-bodies", lambda: run_fit_bodies(FitBodiesConfig(
            session=cfg.session, model=cfg.model, fit=cfg.fit, force=cfg.force))),
        ("fuse-imu", lambda: run_fuse(FuseConfig(session=cfg.session, model=cfg.model,
                                                 fusion=cfg.fusion, force=cfg.force))),
        ("label", lambda: run_label(LabelConfig(session=cfg.session, model=cfg.model,
                                                force=cfg.force))),
    ]
    for name, step in steps:
        t0 = time.perf_counter()
        out[name] = step()
        times[name] = round(time.perf_counter() - t0, 3)
    out["seconds"] = times
    return out
