"""Stage ``body pose``: joints and centre of mass of SMPL-family motion files.

Reads FORCE-release motion (``smpl_pose`` (T, 156), ``smpl_trans`` (T, 3))
or AMASS-style motion (``poses`` (T, 156|72|66), ``trans`` (T, 3), optional
``betas``, ``mocap_framerate``), poses the body model and writes, per file,
``<out>/<name>.body.npz`` with

- ``joints`` (T, J, 3) float32, metres, the source's world frame: every joint;
- ``body_joints`` (T, 22, 3) float32: the 22 SMPL body joints;
- ``com`` (T, 3) float32, metres: whole-body centre of mass (de Leva 1996);
- ``fps`` (), ``body_model`` (name@hash), ``source`` and ``provenance`` (JSON).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from core.atomic_io import atomic_save_npz
from core.body import load_body_model
from core.body.skeleton import NUM_BODY_JOINTS
from core.config import RunOptions, option, run_options
from core.errors import ConfigError, SchemaError
from core.hashing import sha256_file
from core.provenance import code_version
from core.stage import WorkItem

OUTPUT_SUFFIX = ".body.npz"
CHUNK_FRAMES = 256


@dataclass
class Motion:
    """Body-model parameters of one motion file.

    poses : (T, 3 J') float64 axis-angle radians; trans : (T, 3) metres;
    betas : (S,) or None; fps : frames per second
    """

    poses: np.ndarray
    trans: np.ndarray
    betas: np.ndarray | None
    fps: float


def read_motion(path: Path, default_fps: float = 60.0) -> Motion:
    """Read a FORCE-release or AMASS-style motion ``.npz``."""
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise SchemaError(path, None, "a motion .npz", f"unreadable data ({exc})") from exc
    with z:
        keys = set(z.files)
        if {"smpl_pose", "smpl_trans"} <= keys:
            pk, tk, fps, betas = "smpl_pose", "smpl_trans", default_fps, None
        elif {"poses", "trans"} <= keys:
            pk, tk = "poses", "trans"
            fps = float(z["mocap_framerate"]) if "mocap_framerate" in keys else default_fps
            betas = np.asarray(z["betas"], dtype=np.float64) if "betas" in keys else None
        else:
            raise SchemaError(path, "smpl_pose/smpl_trans or poses/trans",
                              "FORCE-release or AMASS motion keys", f"keys {sorted(keys)}")
        poses = np.asarray(z[pk], dtype=np.float64)
        trans = np.asarray(z[tk], dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] not in (66, 72, 156):
        raise SchemaError(path, pk, "shape (T, 66|72|156)", f"shape {poses.shape}")
    if trans.shape != (poses.shape[0], 3):
        raise SchemaError(path, tk, f"shape ({poses.shape[0]}, 3)", f"shape {trans.shape}")
    bad = ~np.isfinite(poses).all(axis=1) | ~np.isfinite(trans).all(axis=1)
    if bad.any():
        raise SchemaError(path, pk, "finite values", "NaN or inf", frame=int(np.argmax(bad)))
    return Motion(poses, trans, betas, fps)


@dataclass
class BodyPoseConfig:
    """Configuration of ``forcekit body pose``."""

    motion: Path = option(help="a motion .npz (FORCE release or AMASS layout) or a folder of them",
                          positional=True)
    out: Path = option(Path("body_out"), "output folder")
    model: Literal["auto", "smplh", "smpl", "standin"] = option(
        "auto", "body model: auto = SMPL-H or SMPL from FORCEKIT_BODY_MODELS, else the stand-in")
    gender: Literal["neutral", "male", "female"] = option("neutral", "body model gender")
    fps: float = option(60.0, "frame rate of files that do not store one (FORCE: 60 Hz)")
    run: RunOptions = run_options()


class BodyPoseStage:
    """Pose the body model over every frame of each motion file."""

    name = "body-pose"
    version = "1"

    def plan(self, config: BodyPoseConfig) -> list[WorkItem]:
        src = Path(config.motion)
        if src.is_dir():
            files = sorted(p for p in src.glob("*.npz") if not p.name.endswith(OUTPUT_SUFFIX))
            if not files:
                raise ConfigError(f"{src}: no .npz motion files in the folder")
        elif src.is_file():
            files = [src]
        else:
            raise ConfigError(f"{src}: no such motion file or folder")
        out = Path(config.out)
        return [WorkItem(p.stem, [p], [out / f"{p.stem}{OUTPUT_SUFFIX}"]) for p in files]

    def process(self, item: WorkItem, config: BodyPoseConfig) -> None:
        model = load_body_model(config.model, config.gender)
        motion = read_motion(item.inputs[0], config.fps)
        betas = None
        if motion.betas is not None and model.kind != "standin":
            betas = motion.betas[: model.num_betas]
        joints, com = [], []
        for _, out in model.forward_chunks(motion.poses, betas, motion.trans, CHUNK_FRAMES):
            joints.append(out.joints)
            com.append(model.center_of_mass(out))
        joints = np.concatenate(joints).astype(np.float32)
        provenance = {
            "stage": self.name, "stage_version": self.version, "code_version": code_version(),
            "inputs": {str(item.inputs[0]): sha256_file(item.inputs[0])},
            "body_model": model.id, "body_model_source": model.source,
        }
        atomic_save_npz(item.outputs[0], {
            "joints": joints,
            "body_joints": joints[:, :NUM_BODY_JOINTS],
            "com": np.concatenate(com).astype(np.float32),
            "fps": np.float64(motion.fps),
            "body_model": model.id,
            "source": str(item.inputs[0]),
            "provenance": json.dumps(provenance, sort_keys=True),
        })
