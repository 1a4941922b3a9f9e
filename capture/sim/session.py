"""Writing a simulated raw session (``schemas/raw_session.py`` layout).

What exists so far (the rest of the simulator is still to come, see
``capture/sim/__init__.py``): the rig, ChArUco calibration captures seen by
several cameras at once, empty-room depth backgrounds, and takes that replay
a processed sequence (body and object motion, e.g. from the FORCE import) as
hardware-synced 30 fps RGB-D image sequences (16-bit PNG depth, JPEG colour
shaded from the same scene through the colour lens) with per-frame device
timestamps plus the Xsens suit's MVNX on its own drifting clock;
``ground_truth/`` holds the cameras, the suit's clock and each take's source.

Everything is seeded: the same seed and inputs give byte-identical files
(PNG encoding is deterministic; timestamps are integers).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.sim import charuco, xsens
from capture.sim.cameras import SimCamera, lab_rig, rig_document
from capture.sim.depth import DepthNoise, Scene, render_color, render_depth
from capture.sim.xsens import SuitClock
from core.atomic_io import atomic_write_bytes, atomic_write_json, atomic_write_text
from core.body import BodyModel
from core.body.loaders import load_body_model_by_id
from core.mesh import ObjectMesh
from core.optional import require
from core.rotations import axis_angle_to_matrix

FPS = 30.0
EPOCH_MS = 1_700_000_000_000
"""Absolute time of the session's clock zero (the MVNX ``ms`` attribute), fixed for
byte-identical output."""
FLOOR = (np.array([[-6, 0, -6], [6, 0, -6], [6, 0, 6], [-6, 0, 6.0]]),
         np.array([[0, 2, 1], [0, 3, 2]]))


@dataclass
class SimConfig:
    """What to simulate."""

    out: Path
    motion: list[Path]            # processed sequences to replay, one take each
    seconds: float = 2.0
    scale: float = 0.5
    cameras: int = 4
    calibration_poses: int = 20
    background_frames: int = 3
    seed: int = 0


def _image(path: Path, img: np.ndarray, params: tuple[int, ...] = ()) -> None:
    """Encode ``img`` (OpenCV channel order) by ``path``'s suffix and write it atomically."""
    cv2 = require("cv2", "writing images", "opencv-contrib-python-headless")
    ok, buf = cv2.imencode(path.suffix, img, list(params))
    if not ok:
        raise OSError(f"could not encode {path}")
    atomic_write_bytes(path, buf.tobytes())


def _png(path: Path, img: np.ndarray) -> None:
    _image(path, img)


def _jpeg(path: Path, rgb: np.ndarray) -> None:
    cv2 = require("cv2", "writing images", "opencv-contrib-python-headless")
    _image(path, rgb[..., ::-1], (cv2.IMWRITE_JPEG_QUALITY, 90))


def write_calibration(root: Path, cams: list[SimCamera], cfg: SimConfig) -> list[np.ndarray]:
    poses = charuco.board_poses(cfg.calibration_poses, cfg.seed,
                                np.array([c.world_from_color[:3, 3] for c in cams]))
    for c in cams:
        for i, pose in enumerate(poses):
            img, _ = charuco.render_board(c, pose)
            _png(root / "calibration" / c.serial / f"{i:06d}.png", img[..., ::-1])
    return poses


def write_background(root: Path, cams: list[SimCamera], cfg: SimConfig) -> None:
    rng = np.random.default_rng(cfg.seed + 1)
    for c in cams:
        for i in range(cfg.background_frames):
            depth, _ = render_depth(c.depth, c.world_from_depth, [FLOOR], rng)
            _png(root / "background" / c.serial / "depth" / f"{i:06d}.png", depth)


def take_frames(seq: dict, frames: int) -> np.ndarray:
    """(frames,) source frame of each 30 fps take frame (nearest, clamped to the end)."""
    return np.minimum((np.arange(frames) * float(seq["fps"]) / FPS).round().astype(int),
                      seq["poses"].shape[0] - 1)


def _replay_frames(seq: dict, model: BodyModel, mesh: ObjectMesh, idx: np.ndarray,
                   shift: np.ndarray):
    """World meshes per take frame (source frames ``idx``, moved by ``shift``)."""
    betas = np.asarray(seq["betas"], np.float64)
    out = model.forward(np.asarray(seq["poses"], np.float64)[idx],
                        betas if betas.size else None,
                        np.asarray(seq["trans"], np.float64)[idx] + shift)
    rot = axis_angle_to_matrix(np.asarray(seq["obj_rot"], np.float64)[idx])
    for k in range(idx.size):
        obj_v = mesh.vertices @ rot[k].T + seq["obj_trans"][idx[k]] + shift
        yield (out.vertices[k], model.faces), (obj_v, mesh.faces)


def replay_shift(seq: dict, idx: np.ndarray) -> np.ndarray:
    """(3,) horizontal shift (metres) that centres a replayed take on the capture area:
    the mean of its pelvis and object positions moves to the origin."""
    pts = np.concatenate([np.asarray(seq["joints"], np.float64)[idx, 0],
                          np.asarray(seq["obj_trans"], np.float64)[idx]])
    shift = -pts.mean(axis=0)
    shift[1] = 0.0
    return shift


def write_suit(take: Path, seq: dict, model: BodyModel, cfg: SimConfig, clock: SuitClock,
               rng: np.random.Generator, start_s: float, shift: np.ndarray) -> dict:
    """The take's MVNX: 60 ticks per second of the suit's own clock over the take."""
    frames = int(round(cfg.seconds * xsens.FPS))
    t_suit = clock.to_xsens(start_s) + np.arange(frames) / xsens.FPS
    t_kinect = (t_suit - clock.offset_s) / (1.0 + 1e-6 * clock.drift_ppm)
    src = np.minimum(((t_kinect - start_s) * float(seq["fps"])).round().astype(int),
                     seq["poses"].shape[0] - 1)
    src = np.maximum(src, 0)
    betas = np.asarray(seq["betas"], np.float64)
    kin = model.kinematics(np.asarray(seq["poses"], np.float64)[src],
                           betas if betas.size else None,
                           np.asarray(seq["trans"], np.float64)[src] + shift)
    data = xsens.suit_frames(kin.transforms[..., :3, 3], kin.transforms[..., :3, :3],
                             xsens.FPS, xsens.SuitNoise(), rng)
    keep = rng.random(frames) >= xsens.SuitNoise().drop_rate
    xsens.write_mvnx(take / "xsens" / "take.mvnx", data, t_suit, EPOCH_MS, keep)
    return {"frames": frames, "first_time_s": float(t_suit[0])}


def write_take(root: Path, take_id: str, cams: list[SimCamera], source: Path, cfg: SimConfig,
               rng: np.random.Generator, start_us: int, clock: SuitClock) -> dict:
    with np.load(source, allow_pickle=False) as z:
        seq = {k: z[k] for k in z.files}
    model = load_body_model_by_id(str(seq["body_model"]), str(seq["gender"]), source)
    mesh = ObjectMesh.load(source.parent.parent / "objects" / f"{seq['obj_id']}.ply")
    frames = int(round(cfg.seconds * FPS))
    idx = take_frames(seq, frames)
    shift = replay_shift(seq, idx)
    take = root / "takes" / take_id
    streams = []
    stamps = {c.serial: [] for c in cams}
    for k, (body, obj) in enumerate(_replay_frames(seq, model, mesh, idx, shift)):
        t_us = start_us + int(round(k * 1e6 / FPS))
        scene = Scene.of([FLOOR, body, obj])  # one scene per frame, cast by every camera
        for c in cams:
            depth, _ = render_depth(c.depth, c.world_from_depth, scene, rng, DepthNoise())
            base = take / "kinect" / c.serial
            _png(base / "depth" / f"{k:06d}.png", depth)
            _jpeg(base / "color" / f"{k:06d}.jpg",
                  render_color(c.color, c.world_from_color, scene, rng))
            stamps[c.serial].append(t_us)
    for c in cams:
        rows = "".join(f"{i},{t}\n" for i, t in enumerate(stamps[c.serial]))
        atomic_write_text(take / "kinect" / c.serial / "timestamps.csv",
                          "frame,device_time_us\n" + rows)
        streams.append({"kind": "rgbd", "serial": c.serial,
                        "color": f"kinect/{c.serial}/color", "depth": f"kinect/{c.serial}/depth",
                        "timestamps": f"kinect/{c.serial}/timestamps.csv", "frames": frames,
                        "fps": FPS})
    suit = write_suit(take, seq, model, cfg, clock, rng, start_us / 1e6, shift)
    streams.append({"kind": "mvnx", "path": "xsens/take.mvnx", "fps": xsens.FPS})
    atomic_write_json(take / "take.json", {
        "schema_version": "forcekit.take/1", "take_id": take_id, "object_id": str(seq["obj_id"]),
        "added_mass_kg": float(seq["added_mass_kg"]), "streams": streams,
        "notes": f"replay of {source.name}"})
    return {"take_id": take_id, "source": source.name, "frames": frames, "start_us": start_us,
            "source_frames": idx.tolist(), "world_shift_m": shift.tolist(),
            "suit": suit}


def simulate(cfg: SimConfig) -> Path:
    """Write the session folder ``cfg.out``; returns it."""
    root = Path(cfg.out)
    cams = lab_rig(cfg.cameras, scale=cfg.scale, seed=cfg.seed)
    atomic_write_json(root / "rig.json", rig_document(cams))
    poses = write_calibration(root, cams, cfg)
    write_background(root, cams, cfg)
    rng = np.random.default_rng(cfg.seed + 2)
    clock = SuitClock(offset_s=float(rng.uniform(-5.0, 5.0)),
                      drift_ppm=float(rng.uniform(-50.0, 50.0)))
    takes, truth = [], []
    for i, src in enumerate(cfg.motion):
        tid = f"take_{i:03d}"
        truth.append(write_take(root, tid, cams, Path(src), cfg, rng,
                                start_us=1_000_000 + i * 180_000_000, clock=clock))
        takes.append({"take_id": tid, "path": f"takes/{tid}"})
    atomic_write_json(root / "ground_truth" / "truth.json", {
        "cameras": [c.to_json() for c in cams],
        "board_poses": [p.tolist() for p in poses], "board": charuco.BoardSpec().to_json(),
        "takes": truth, "seed": cfg.seed,
        "suit_clock": {"offset_s": clock.offset_s, "drift_ppm": clock.drift_ppm,
                       "epoch_ms": EPOCH_MS,
                       "model": "t_xsens = offset_s + (1 + drift_ppm 1e-6) t_kinect"}})
    atomic_write_json(root / "session.json", {
        "schema_version": "forcekit.raw_session/1", "session_id": f"sim-{cfg.seed}",
        "source": "sim", "rig": "rig.json",
        "calibration": {"path": "calibration", "board": charuco.BoardSpec().to_json()},
        "background": "background", "takes": takes, "ground_truth": "ground_truth"})
    return root
