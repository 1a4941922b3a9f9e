"""``forcekit body info | mesh | pose``: the body model in use."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from core.atomic_io import atomic_write_bytes
from core.body import load_body_model
from core.config import option
from core.optional import require
from core.runner import run_stage
from forcekit.cli import Command
from processing.motion_joints import BodyPoseConfig, BodyPoseStage

Kind = Literal["auto", "smplh", "smpl", "standin"]
Gender = Literal["neutral", "male", "female"]


@dataclass
class BodyInfoConfig:
    """Configuration of ``forcekit body info``."""

    model: Kind = option("auto", "body model: auto = SMPL-H or SMPL from "
                         "FORCEKIT_BODY_MODELS, else the stand-in")
    gender: Gender = option("neutral", "body model gender")
    json: bool = option(False, "print JSON instead of text")


def body_info(model_kind: str = "auto", gender: str = "neutral") -> dict:
    """Facts about the body model in use (what ``forcekit body info`` prints)."""
    model = load_body_model(model_kind, gender)
    mass = model.mass_kg()
    fractions = model.segment_mass_fractions()
    return {
        "name": model.name,
        "kind": model.kind,
        "gender": model.gender,
        "source": model.source,
        "hash": model.hash,
        "id": model.id,
        "joints": model.num_joints,
        "vertices": model.num_vertices,
        "faces": int(model.faces.shape[0]),
        "shape_components": model.num_betas,
        "pose_blend_shapes": model.posedirs is not None,
        "height_m": round(model.rest_height(), 4),
        "volume_m3": round(model.volume(), 5),
        "mass_kg": round(mass, 2),
        "mass_split": {k: {"fraction": round(v, 4), "kg": round(v * mass, 2)}
                       for k, v in fractions.items()},
        "mass_table": "de Leva (1996), J. Biomech. 29(9):1223-1230, males",
    }


def run_info(cfg: BodyInfoConfig) -> int:
    info = body_info(cfg.model, cfg.gender)
    if cfg.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"body model   {info['name']} ({info['kind']}, {info['gender']})")
    print(f"source       {info['source']}")
    print(f"id           {info['id']}")
    print(f"joints       {info['joints']}   vertices {info['vertices']}   faces "
          f"{info['faces']}   shape components {info['shape_components']}   pose blend shapes "
          f"{'yes' if info['pose_blend_shapes'] else 'no'}")
    print(f"height       {info['height_m']:.3f} m   volume {info['volume_m3']:.4f} m^3   "
          f"mass {info['mass_kg']:.1f} kg (at 1010 kg/m^3)")
    print(f"mass split   ({info['mass_table']})")
    for name, row in info["mass_split"].items():
        print(f"  {name:<18} {100 * row['fraction']:5.2f} %  {row['kg']:6.2f} kg")
    return 0


@dataclass
class BodyMeshConfig:
    """Configuration of ``forcekit body mesh``."""

    out: Path = option(help="output mesh file (.ply, .obj, .stl or .glb)", positional=True)
    model: Kind = option("auto", "body model")
    gender: Gender = option("neutral", "body model gender")


def run_mesh(cfg: BodyMeshConfig) -> int:
    trimesh = require("trimesh", "writing meshes")
    model = load_body_model(cfg.model, cfg.gender)
    mesh = trimesh.Trimesh(model.v_template, model.faces, process=False)
    suffix = Path(cfg.out).suffix.lstrip(".").lower()
    atomic_write_bytes(cfg.out, mesh.export(file_type=suffix))
    print(f"wrote {cfg.out}: rest mesh of {model.id}, {model.num_vertices} vertices")
    return 0


def run_pose(cfg: BodyPoseConfig) -> int:
    report = run_stage(BodyPoseStage(), cfg)
    print(report.summary())
    print(f"outputs in {cfg.out}")
    return 0


COMMANDS = [
    Command(("body", "info"), BodyInfoConfig, run_info,
            "print the body model in use: joints, height, mass split, hash"),
    Command(("body", "mesh"), BodyMeshConfig, run_mesh, "write the body model's rest mesh"),
    Command(("body", "pose"), BodyPoseConfig, run_pose,
            "joints and centre of mass of SMPL-family motion files (FORCE or AMASS layout)"),
]
