"""``forcekit demo``: run every stage that exists, end to end, and say where
each output is.

It grows with the toolkit. Today: the body model (stand-in unless
``FORCEKIT_BODY_MODELS`` has SMPL files), its rest mesh, the ``body pose``
stage run twice (the second run skips up-to-date work), and, when
``--release`` points at the FORCE release (or its sample): the import of a
few sequences with every label, splits, AMASS / USD / BVH exports, plots and
a rendered video, and the benchmark's two reference methods scored on
both protocols with a report.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.atomic_io import atomic_save_npz
from core.body import load_body_model
from core.config import option
from core.errors import ConfigError
from forcekit.cli import Command
from forcekit.commands.body import BodyMeshConfig, body_info, run_mesh
from forcekit.runner import run_stage
from processing.motion_joints import BodyPoseConfig, BodyPoseStage
from schemas import processed, validate_path


@dataclass
class DemoConfig:
    """Configuration of ``forcekit demo``."""

    out: Path = option(Path("demo_out"), "folder for every output of the demo")
    release: Path | None = option(None, "a FORCE release folder (with force_npz/) to take "
                                  "motion from; without it a motion is synthesised")
    sequences: int = option(4, "how many release sequences to import")


def _synthetic_motion(path: Path, frames: int = 120, fps: float = 30.0) -> Path:
    """A swinging-arms, bending-knees motion in the FORCE layout (for demos without data)."""
    t = np.arange(frames) / fps
    pose = np.zeros((frames, 156))
    pose[:, 16 * 3 + 2] = -1.2 + 0.4 * np.sin(2 * np.pi * t)   # left shoulder down and up
    pose[:, 17 * 3 + 2] = 1.2 - 0.4 * np.sin(2 * np.pi * t)    # right shoulder
    pose[:, 4 * 3] = 0.6 * (1 - np.cos(2 * np.pi * 0.5 * t))   # left knee bends
    trans = np.stack([0.3 * t, np.full(frames, 0.97), np.zeros(frames)], axis=1)
    atomic_save_npz(path, {"smpl_pose": pose.astype(np.float32),
                           "smpl_trans": trans.astype(np.float32),
                           "obj_pose": np.zeros((frames, 3), np.float32),
                           "obj_trans": np.zeros((frames, 3), np.float32)})
    return path


def _processed_from(body_npz: Path, motion_npz: Path, out: Path, model_id: str) -> Path:
    """A processed-sequence NPZ with the motion's body and object and neutral labels."""
    z, b = np.load(motion_npz), np.load(body_npz)
    t = z["smpl_pose"].shape[0]
    actions = np.zeros((t, 5), np.float32)
    actions[:, 0] = 1.0
    return atomic_save_npz(out, {
        "schema_version": processed.VERSION, "sequence_id": motion_npz.stem,
        "fps": np.float64(b["fps"]), "body_model": model_id, "gender": "neutral",
        "betas": np.zeros(0, np.float32), "poses": z["smpl_pose"], "trans": z["smpl_trans"],
        "joints": b["body_joints"], "obj_id": "unknown", "obj_rot": z["obj_pose"],
        "obj_trans": z["obj_trans"], "contacts": np.zeros((t, 2), bool),
        "contact_points": np.full((t, 2, 3), np.nan, np.float32), "actions": actions,
        "human_force": np.zeros((t, 3), np.float32), "resistance": np.zeros(t, np.float32),
        "added_mass_kg": np.float64(0.0), "outcome": "success", "hand_mode": "none",
        "world_frame": "source frame (not yet gravity-aligned: the FORCE import does that)",
        "world_from_source": np.eye(4), "provenance": json.dumps({"made_by": "forcekit demo"}),
    })


def run_demo(cfg: DemoConfig) -> int:
    out = Path(cfg.out)
    t0 = time.perf_counter()
    steps: list[tuple[str, str]] = []

    info = body_info()
    print(f"[1/5] body model: {info['id']} ({info['kind']}), {info['joints']} joints, "
          f"height {info['height_m']:.3f} m, mass {info['mass_kg']:.1f} kg")
    steps.append(("body model", info["source"]))

    mesh = out / "body" / f"{info['name']}_rest.ply"
    run_mesh(BodyMeshConfig(out=mesh))
    steps.append(("rest mesh", str(mesh)))

    motion_dir = out / "motion"
    motion_dir.mkdir(parents=True, exist_ok=True)
    if cfg.release is not None:
        src = Path(cfg.release) / "force_npz"
        files = sorted(src.glob("*.npz"), key=lambda p: p.stat().st_size)[: cfg.sequences]
        if not files:
            raise ConfigError(f"{src}: no FORCE motion files (expected force_npz/*.npz)")
        for f in files:
            link = motion_dir / f.name
            if not link.exists():
                link.symlink_to(f.resolve())
        print(f"[2/5] motion: {len(files)} FORCE release sequence(s) from {src}")
    else:
        _synthetic_motion(motion_dir / "synthetic_walk.npz")
        print("[2/5] motion: no --release given, synthesised one motion in FORCE layout")
    steps.append(("motion", str(motion_dir)))

    pose_cfg = BodyPoseConfig(motion=motion_dir, out=out / "body_pose", progress=False)
    first = run_stage(BodyPoseStage(), pose_cfg, progress=False)
    second = run_stage(BodyPoseStage(), pose_cfg, progress=False)
    print(f"[3/5] body pose stage: {first.summary()}")
    print(f"      rerun:           {second.summary()}")
    steps.append(("joints + centre of mass", str(pose_cfg.out)))

    if cfg.release is None:
        model = load_body_model()
        proc_dir = out / "processed"
        made = [_processed_from(it.outputs[0], it.inputs[0], proc_dir / f"{it.id}.npz",
                                model.id) for it in BodyPoseStage().plan(pose_cfg)]
        bad = [e for p in made for e in validate_path(p)[1]]
        print(f"[4/5] processed-sequence NPZ written and validated: {len(made) - len(bad)}/"
              f"{len(made)} valid (neutral labels; the FORCE import needs --release)")
        steps.append(("processed sequences (neutral labels)", str(proc_dir)))
        ok = not bad
    else:
        ok = _force_pipeline(cfg, [f.stem for f in files], out, steps)
    print(f"[5/5] done in {time.perf_counter() - t0:.1f} s. Outputs:")
    for what, where in steps:
        print(f"      {what:<38} {where}")
    print("      Not in the demo yet (later issues): procedural motion and MKV in the "
          "simulator, calibration, sync, tracking, augmentation, trained baselines, the server.")
    return 0 if ok else 1


def _force_pipeline(cfg: DemoConfig, names: list[str], out: Path,
                    steps: list[tuple[str, str]]) -> bool:
    """Import, split, export, plot and render a few release sequences."""
    from forcekit.commands.import_force import import_force
    from processing.export_stage import ExportConfig, ExportStage
    from processing.import_force import ImportForceConfig
    from processing.plots import com_table, plot_com_vs_resistance, plot_timeline
    from processing.render import RenderConfig, render_sequence
    from processing.sequence import load_sequence
    from processing.splits import SplitsConfig, run_splits

    data = out / "force"
    res = import_force(ImportForceConfig(release=Path(cfg.release), out=data, only=names,
                                         workers=2, progress=False))
    print(f"[4/5] FORCE import: {res['assemble'].summary()}; "
          f"{len(res['plan'].index.annotated_without_npz)} annotated sequences lack an npz")
    steps += [("processed dataset", str(data)), ("import report", str(res["report"]))]
    sp = run_splits(SplitsConfig(data=data, test_fraction=0.25, val_fraction=0.25))
    print("      splits: " + ", ".join(f"{k} {len(v)}" for k, v in sp["splits"].items()))
    steps += [("splits + archives", str(data / "splits.json")),
              ("manifest", str(sp["manifest"]))]
    first = res["assemble"].outputs[0]
    for fmt in ("amass", "usd", "bvh"):
        run_stage(ExportStage(), ExportConfig(format=fmt, data=first, progress=False),
                  progress=False)
    steps.append(("exports (AMASS, USD, BVH)", str(data / "exports")))
    plots = data / "reports" / "plots"
    plot_timeline(load_sequence(first), plots / f"{first.stem}_timeline.png")
    plot_com_vs_resistance(com_table(res["assemble"].outputs), plots / "com_vs_resistance.png")
    steps.append(("plots", str(plots)))
    video, sheet = render_sequence(load_sequence(first), RenderConfig(
        sequence=first, out=out / "render" / f"{first.stem}.mp4", stride=4, width=320,
        height=240))
    steps += [("video", str(video)), ("contact sheet", str(sheet))]
    print("      exports, plots and a rendered video written")
    _benchmark(data, out, steps)
    from capture.sim.session import SimConfig, simulate

    session = simulate(SimConfig(out=out / "sim_session", motion=[first], seconds=1.0,
                                 scale=0.5, calibration_poses=20, seed=0))
    errors = validate_path(session)[1]
    print(f"      simulated session (replay of {first.stem}): "
          f"{'valid' if not errors else errors[0].message()}")
    steps.append(("simulated raw session", str(session)))
    return not res["failures"]


def _benchmark(data: Path, out: Path, steps: list[tuple[str, str]]) -> None:
    """Score the two reference methods on the test split and the online trials."""
    from benchmark.controller import (
        ConstantVelocity,
        GroundTruthReplay,
        offline_episode,
        online_episode,
        run_protocol,
    )
    from benchmark.data import Dataset
    from benchmark.report import write_reports
    from benchmark.scoring import online_trials, score

    ds = Dataset(data)
    bench = out / "benchmark"
    scores = []
    trials = [online_episode(t) for t in online_trials(ds).trials]
    for ctl in (GroundTruthReplay(ds), ConstantVelocity()):
        for protocol, eps in (("offline", [offline_episode(s) for s in ds.sequences("test")]),
                              ("online", trials)):
            slug = ctl.name.replace(" ", "-")
            sub = atomic_save_npz(bench / f"{slug}_{protocol}.npz",
                                  run_protocol(ctl, eps, protocol))
            scores.append(score(sub, data))
    paths = write_reports(scores, bench)
    for s in scores:
        main = (f"MPJPE {s['mpjpe_cm']:.1f} cm" if s["protocol"] == "offline"
                else f"success {s['success_rate_pct']:.0f} %")
        print(f"      {s['method']:<20} {s['protocol']:<7} {main}")
    steps += [("benchmark submissions + scores", str(bench)),
              ("benchmark report", str(paths["markdown"]))]


COMMANDS = [Command(("demo",), DemoConfig, run_demo,
                    "run every stage that exists on a small example and say where outputs are")]
