"""Stages ``fit-bodies``, ``fuse-imu`` and ``label`` (after ``track-objects``).

Per take of a calibrated, synced session, under ``<tracked>/<take>/``:

- ``body_fit.npz`` (fit-bodies): the frames where the suit recorded
  (``frames``, ``device_time_us``), the fitted ``poses`` (T, 66), ``trans``,
  ``joints`` (T, 22, 3), ``betas``, ``heading_rad``, per frame ``residual_m``,
  ``points``, ``imu_error_deg``, and the suit's data on those frames
  (``suit_rot`` (T, 22, 3, 3), ``suit_pelvis`` (T, 3), suit world);
- ``fused.npz`` (fuse-imu): the fused ``poses``, ``trans``, ``joints`` and the
  corrections it made;

and (label) a processed dataset, by default ``<session>/processed/``:
``sequences/<take>.npz`` (the processed schema, labels from
:mod:`processing.labels`, plus ``extra/quality/*`` per frame: fit residual,
object fitness, IMU vs fit orientation error, fused-to-fit distance, sync
residual, valid), ``objects/``, ``reports/tracking.json`` and
``reports/tracking.png``, and the manifest.

:mod:`core.runner` runs them: a take is skipped when its inputs, the
configuration and the stage are unchanged, every file is written atomically,
and a killed run resumes where it stopped with what an uninterrupted run gives.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from capture.readers.mvnx import WORLD_FROM_MVN, read_mvnx
from core.atomic_io import atomic_save_npz, atomic_write_bytes, atomic_write_json
from core.body import BodyModel, load_body_model
from core.body.hand_pose import (
    HAND_JOINTS,
    MAX_FLEXION_RAD,
    RELAXED_FLEXION_RAD,
    relaxed_hand_pose,
    with_hands,
)
from core.body.skeleton import NUM_BODY_JOINTS
from core.config import RunOptions, option, run_options
from core.errors import CaptureError, ConfigError, SchemaError
from core.provenance import code_version
from core.rotations import matrix_to_axis_angle
from core.stage import WorkItem
from processing import dataset
from processing.actions import ActionConfig
from processing.contacts import ContactConfig
from processing.forces import ForceConfig, failed_force
from processing.labels import label_interaction
from processing.plots import pyplot, save_figure
from processing.tracking import imu_body
from processing.tracking.body_fit import BodyFitConfig, fit_bodies, human_points
from processing.tracking.fusion import FusionConfig, fuse
from processing.tracking.pose_gaps import fill_lost_poses
from processing.tracking.stage import CLOUDS, OBJECT_TRACK, read_clouds
from processing.tracking.takes import (
    SUMMARY_KEY,
    Take,
    object_mesh,
    object_table,
    objects_folder,
    session_takes,
)
from schemas import processed

BODY_FIT = "body_fit.npz"
FUSED = "fused.npz"
LABEL_SUMMARY = "extra/tracking_summary"
"""Key of the per-take JSON summary in a tracked processed sequence."""


def _model(name: str) -> BodyModel:
    return load_body_model(name, "neutral")


def _load(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def suit_on_joints(session: Path, take: Take) -> dict[str, np.ndarray]:
    """The suit's data on the SMPL joints at the Kinect frames: ``rot`` (T, 22, 3, 3)
    and ``pos`` (T, 22, 3) in the suit's world (y up), ``valid`` (T,)."""
    path = Path(session) / "synced" / take.id / "suit_on_kinect.npz"
    z = _load(path)
    idx = imu_body.segment_indices(z["segments"], path)
    tpose = read_mvnx(take.mvnx()).calibration.get("tpose", {}).get("orientation")
    if tpose is None:
        raise CaptureError("body tracking", "the MVNX has no tpose calibration frame, which "
                           "the per-segment alignment needs", file=take.mvnx())
    align = imu_body.segment_alignment(tpose, idx)
    return {"rot": imu_body.joint_rotations(z["mvn/orientation"], idx, align),
            "pos": z["mvn/position"][:, idx] @ WORLD_FROM_MVN.T,
            "valid": z["valid"].astype(bool)}


def _item(take: Take, inputs: list[Path], output: Path) -> WorkItem:
    return WorkItem(take.id, inputs, [output],
                    {"take_dir": str(take.dir), "take_out": str(take.out)})


def _take(item: WorkItem) -> Take:
    tdir = Path(item.params["take_dir"])
    return Take(item.id, tdir, json.loads((tdir / "take.json").read_text()),
                Path(item.params["take_out"]))


# ---------------------------------------------------------------- fit-bodies
@dataclass
class FitBodiesConfig:
    """Configuration of ``forcekit fit-bodies``."""

    session: Path = option(help="raw session folder, calibrated, synced, objects tracked")
    out: Path | None = option(None, "tracked folder (default <session>/tracked)")
    model: str = option("standin", "body model: standin, smpl, smplh (FORCEKIT_BODY_MODELS)")
    fit: BodyFitConfig = option(default_factory=BodyFitConfig, help="body fitting")
    run: RunOptions = run_options(workers=0)


class FitBodiesStage:
    # Ray: one CPU, and a GPU on clusters that have one (the fit runs on torch's CPU today)
    resources = {"num_cpus": 1, "gpu_if_present": True}

    name = "fit-bodies"
    version = "1"

    def plan(self, cfg: FitBodiesConfig) -> list[WorkItem]:
        session = Path(cfg.session)
        return [_item(t, [t.out / OBJECT_TRACK, t.out / CLOUDS,
                          session / "synced" / t.id / "suit_on_kinect.npz", t.mvnx()],
                      t.out / BODY_FIT) for t in session_takes(session, cfg.out)]

    def process(self, item: WorkItem, cfg: FitBodiesConfig) -> None:
        session = Path(cfg.session)
        take = _take(item)
        model = _model(cfg.model)
        suit = suit_on_joints(session, take)
        frames = np.flatnonzero(suit["valid"])
        if len(frames) < 10:
            raise CaptureError("fit-bodies", f"the suit covers {len(frames)} camera frames "
                               "(at least 10 needed)", file=item.inputs[2])
        obj = _load(item.inputs[0])
        clouds = read_clouds(item.inputs[1])
        mesh = object_mesh(session, take.doc["object_id"])
        human = [human_points(clouds[k], obj["world_from_object"][k], mesh,
                              cfg.fit.object_margin_m) for k in frames]
        fit = fit_bodies(human, model, cfg.fit, suit["rot"][frames],
                         np.ones(len(frames), bool), suit["pos"][frames])
        joints = model.forward(fit.poses, fit.betas, fit.trans).joints[:, :22]
        summary = {"frames": len(frames),
                   "median_residual_m": round(float(np.nanmedian(fit.residual_m)), 4),
                   "mean_imu_error_deg": round(float(np.nanmean(fit.imu_error_deg)), 3)}
        atomic_save_npz(item.outputs[0], {
            "frames": frames, "device_time_us": obj["device_time_us"][frames],
            "poses": fit.poses, "trans": fit.trans, "joints": joints, "betas": fit.betas,
            "heading_rad": np.float64(fit.heading_rad), "residual_m": fit.residual_m,
            "points": fit.points, "imu_error_deg": fit.imu_error_deg,
            "suit_rot": suit["rot"][frames], "suit_pelvis": suit["pos"][frames, 0],
            "body_model": model.id, SUMMARY_KEY: json.dumps(summary)})


# ---------------------------------------------------------------- fuse-imu
@dataclass
class FuseConfig:
    """Configuration of ``forcekit fuse-imu``."""

    session: Path = option(help="raw session folder with body fits")
    out: Path | None = option(None, "tracked folder (default <session>/tracked)")
    model: str = option("standin", "body model (as fit-bodies)")
    fusion: FusionConfig = option(default_factory=FusionConfig, help="IMU fusion")
    run: RunOptions = run_options()


class FuseStage:
    name = "fuse-imu"
    version = "1"

    def plan(self, cfg: FuseConfig) -> list[WorkItem]:
        return [_item(t, [t.out / BODY_FIT], t.out / FUSED)
                for t in session_takes(Path(cfg.session), cfg.out)]

    def process(self, item: WorkItem, cfg: FuseConfig) -> None:
        model = _model(cfg.model)
        fit = _load(item.inputs[0])
        fu = fuse(model, fit["betas"], float(fit["heading_rad"]), fit["suit_rot"],
                  fit["suit_pelvis"], fit["joints"],
                  np.isfinite(fit["residual_m"]).astype(float), cfg.fusion)
        joints = model.forward(fu.poses, fit["betas"], fu.trans).joints[:, :22]
        summary = {"frames": len(fit["frames"]),
                   "mean_fit_distance_m": round(float(fu.fit_distance_m.mean()), 4),
                   "max_joint_correction_deg": round(float(fu.joint_correction_deg.max()), 3)}
        atomic_save_npz(item.outputs[0], {
            "frames": fit["frames"], "device_time_us": fit["device_time_us"],
            "poses": fu.poses, "trans": fu.trans, "joints": joints, "betas": fit["betas"],
            "translation_correction_m": fu.translation_correction_m,
            "heading_correction_deg": fu.heading_correction_deg,
            "joint_correction_deg": fu.joint_correction_deg,
            "fit_distance_m": fu.fit_distance_m, "body_model": model.id,
            SUMMARY_KEY: json.dumps(summary)})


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
    moved_m: float = option(0.05, "an object that never moves this far: a failed attempt")
    finger_flexion_rad: float = option(
        RELAXED_FLEXION_RAD, "the fingers the rig does not see rest flexed by this much at "
        "each joint (rad; 0: flat hands); sets the sequences' SMPL-H hand pose and so the "
        "contacts (core/body/hand_pose.py)")
    run: RunOptions = run_options()


def processed_root(cfg: LabelConfig) -> Path:
    return Path(cfg.out) if cfg.out else Path(cfg.session) / "processed"


def attempt_failed(object_track: dict, moved_m: float) -> bool:
    """Whether the tracked object never moved ``moved_m`` from where it was found."""
    t = object_track["world_from_object"][:, :3, 3]
    t = t[np.isfinite(t).all(axis=1)]
    return bool(len(t)) and float(np.linalg.norm(t - t[:1], axis=1).max()) < moved_m


def object_row(session: Path, take: Take) -> dict:
    """The take's object in the session's table; it must have an action class."""
    info = object_table(session).get(take.doc["object_id"])
    if info is None or info.get("action") not in ("carry", "push_pull"):
        raise CaptureError("label", f"take {take.id}: object '{take.doc['object_id']}' needs "
                           "a row with 'action' carry or push_pull in the object table",
                           file=objects_folder(session) / "objects.json")
    return info


def body_poses(poses: np.ndarray, model: BodyModel, finger_flexion_rad: float) -> np.ndarray:
    """The fused body poses (T, 66) axis-angle radians with the resting hand of
    :mod:`core.body.hand_pose` appended, (T, 156), for a model with SMPL-H hands; as
    they are for a model without."""
    if model.num_joints < NUM_BODY_JOINTS + HAND_JOINTS:
        return poses
    return with_hands(poses, relaxed_hand_pose(finger_flexion_rad))


def tracked_object_poses(obj: dict, frames: np.ndarray, path: Path | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The object's poses on the fused ``frames`` (T,) of its track ``obj`` (the
    object-track file's arrays): (T, 4, 4) world_from_object, metres, world (y up), and
    (T,) bool, the frames the tracker marked valid. The others hold the tracker's
    prediction (or a wrong pose a backward pass dropped), not a pose of the object: they
    are interpolated inside a gap and hold the nearest tracked pose at the ends
    (:func:`~processing.tracking.pose_gaps.fill_lost_poses`). Where no frame is valid the
    poses come back as they are. ``path`` names the file in errors: valid flags that
    are not one per pose are a :class:`SchemaError`."""
    n, flags = len(obj["world_from_object"]), len(obj["valid"])
    if flags != n:
        raise SchemaError(path, "valid", f"{n} flags (one per pose in world_from_object)",
                          f"{flags}")
    wfo = np.asarray(obj["world_from_object"], dtype=np.float64)[frames]
    ok = np.isfinite(wfo).all(axis=(1, 2)) & np.asarray(obj["valid"], bool)[frames]
    return (fill_lost_poses(wfo, ok) if ok.any() else wfo), ok


def label_take(session: Path, take: Take, model: BodyModel, cfg: LabelConfig) -> dict:
    """Labels and quality record of one take (before the failed-attempt force)."""
    fused = _load(take.out / FUSED)
    fit = _load(take.out / BODY_FIT)
    obj = _load(take.out / OBJECT_TRACK)
    f = fused["frames"]
    info = object_row(session, take)
    wfo, ok = tracked_object_poses(obj, f, take.out / OBJECT_TRACK)
    if not ok.any():
        raise CaptureError("label", "the object was never tracked", file=take.out / OBJECT_TRACK)
    obj_rot, obj_trans = wfo[:, :3, :3], wfo[:, :3, 3]
    poses = body_poses(fused["poses"], model, cfg.finger_flexion_rad)
    out = model.forward(poses, fused["betas"], fused["trans"])
    hands = model.hand_vertex_ids(cfg.contact.hand_vertices)
    hand_v = {k: out.vertices[:, v] for k, v in hands.items()}
    added = float(take.doc.get("added_mass_kg", 0.0))
    mass = float(info.get("own_mass_kg", 0.0)) + added
    fcfg = cfg.force_labels
    if "friction" in take.doc:  # measured on the rig: replaces FORCE's convention
        fcfg = ForceConfig(**{**asdict(fcfg), "eta": float(take.doc["friction"])})
    lab = label_interaction(hand_v, out.joints[:, 0], obj_rot, obj_trans,
                            object_mesh(session, take.doc["object_id"]), info["action"], mass,
                            take.fps(), cfg.contact, cfg.action, fcfg)
    share = lab.contacts.mean(axis=0)
    hand_mode = ("none" if share.max() == 0 else "both" if share.min() > 0.5 * share.max()
                 else "left" if share[0] > share[1] else "right")
    sync = json.loads((session / "synced" / "sync.json").read_text())
    sres = next((t["residual_ms"] for t in sync["takes"] if t["take_id"] == take.id), np.nan)
    fitness = obj["fitness"][f]
    valid = ok & (fitness >= cfg.min_fitness) & (fit["residual_m"] <= cfg.max_residual_m)
    return {"fps": take.fps(), "fused": fused, "lab": lab, "info": info, "mass": mass,
            "added_mass_kg": added,
            "outcome": "failed" if attempt_failed(obj, cfg.moved_m) else "success",
            "hand_mode": hand_mode, "obj_rot": obj_rot, "obj_trans": obj_trans,
            "joints": out.joints[:, :22], "poses": poses, "fcfg": fcfg,
            "quality": {"fit_residual_m": fit["residual_m"], "object_fitness": fitness,
                        "imu_orientation_error_deg": fit["imu_error_deg"],
                        "fused_to_fit_m": fused["fit_distance_m"],
                        "sync_residual_ms": np.full(len(f), float(sres)), "valid": valid}}


def class_maxima(cfg: LabelConfig) -> dict[str, float]:
    """Largest force magnitude (N) per action class over the session's attempts that did
    not fail, for the classes that have a failed attempt (they take it as their force)."""
    session = Path(cfg.session)
    takes = session_takes(session, cfg.tracked)
    action_of = {t.id: object_row(session, t)["action"] for t in takes}
    failed = {t.id: attempt_failed(_load(t.out / OBJECT_TRACK), cfg.moved_m) for t in takes}
    needed = {action_of[t.id] for t in takes if failed[t.id]}
    out: dict[str, float] = {}
    model = _model(cfg.model) if needed else None
    for t in takes:
        action = action_of[t.id]
        if action in needed and not failed[t.id]:
            force = label_take(session, t, model, cfg)["lab"].force
            out[action] = max(out.get(action, 0.0), float(np.linalg.norm(force, axis=1).max()))
    return out


class LabelStage:
    name = "label"
    version = "3"
    """2: the bodies' fingers rest flexed (LabelConfig.finger_flexion_rad), not flat;
    contact runs shorter than a duration (ContactConfig.min_s), not a frame count.
    3: the frames the object tracker marked invalid are interpolated inside a gap
    (:func:`tracked_object_poses`), not given the tracker's prediction there"""

    def __init__(self, class_max: dict[str, float]):
        self.class_max = class_max

    def plan(self, cfg: LabelConfig) -> list[WorkItem]:
        if not 0.0 <= cfg.finger_flexion_rad <= MAX_FLEXION_RAD:
            raise ConfigError(f"--finger-flexion-rad {cfg.finger_flexion_rad}: expected 0 "
                              f"(flat hands) to {MAX_FLEXION_RAD} rad (a fist) per joint")
        session = Path(cfg.session)
        items = []
        for t in session_takes(session, cfg.tracked):
            item = _item(t, [t.out / FUSED, t.out / BODY_FIT, t.out / OBJECT_TRACK,
                             session / "synced" / "sync.json", t.dir / "take.json"],
                         processed_root(cfg) / dataset.SEQUENCES / f"{t.id}.npz")
            item.params["class_max_N"] = self.class_max.get(object_row(session, t)["action"])
            items.append(item)
        return items

    def process(self, item: WorkItem, cfg: LabelConfig) -> None:
        session = Path(cfg.session)
        r = label_take(session, _take(item), _model(cfg.model), cfg)
        lab, fused = r["lab"], r["fused"]
        force = lab.force
        if r["outcome"] == "failed":
            peak = item.params.get("class_max_N") or float(lab.resistance.max())
            force = failed_force(lab.contacts.any(axis=1), lab.fail_dir, peak)
        q = r["quality"]
        summary = {"frames": len(lab.contacts), "valid": int(q["valid"].sum()),
                   "outcome": r["outcome"], "hand_mode": r["hand_mode"],
                   "contact_fraction": round(float(lab.contacts.any(1).mean()), 4),
                   "peak_force_N": round(float(np.linalg.norm(force, axis=1).max()), 2),
                   "median_fit_residual_m": round(float(np.nanmedian(q["fit_residual_m"])), 4),
                   "mean_object_fitness": round(float(np.mean(q["object_fitness"])), 4),
                   "mean_imu_orientation_error_deg": round(float(np.nanmean(
                       q["imu_orientation_error_deg"])), 3)}
        prov = {"producer": "forcekit track", "code_version": code_version(),
                "session": str(session), "take": item.id, "mass_kg": r["mass"],
                "object": r["info"], "config": {"contact": asdict(cfg.contact),
                                                "action": asdict(cfg.action),
                                                "force": asdict(r["fcfg"])}}
        seq = {
            "schema_version": processed.VERSION, "sequence_id": item.id,
            "fps": np.float64(r["fps"]), "body_model": str(fused["body_model"]),
            "gender": "neutral", "betas": fused["betas"].astype(np.float32),
            "poses": r["poses"].astype(np.float32),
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
            **{f"extra/quality/{k}": np.asarray(v) for k, v in q.items()},
            LABEL_SUMMARY: json.dumps(summary),
        }
        errors = processed.CONTRACT.validate(seq, str(item.outputs[0]))
        if errors:
            raise errors[0]
        atomic_save_npz(item.outputs[0], seq)


def finish_labels(cfg: LabelConfig, summary: dict[str, dict]) -> dict[str, Path | None]:
    """The processed dataset's objects, report, quality plot and manifest."""
    session, root = Path(cfg.session), processed_root(cfg)
    _write_objects(session, root)
    report = atomic_write_json(root / dataset.REPORTS / "tracking.json",
                               {"session": str(session), "code_version": code_version(),
                                "takes": summary})
    plot = plot_quality(dataset.sequence_paths(root), root / dataset.REPORTS / "tracking.png")
    dataset.write_manifest(root)
    return {"tracking_report": report, "plot": plot, "out": root}


def _write_objects(session: Path, root: Path) -> None:
    folder = objects_folder(session)
    rows = []
    for name, row in sorted(object_table(session).items()):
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
    plt = pyplot()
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
    fig.suptitle(f"Tracking quality per take ({len(paths)} takes)")
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    return save_figure(fig, out)
