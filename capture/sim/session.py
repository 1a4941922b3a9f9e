"""Writing a simulated raw session (``schemas/raw_session.py`` layout).

``simulate`` writes what a real rig would: ``rig.json``; ChArUco calibration
captures seen by several cameras at once; empty-room depth backgrounds; the
object templates (``objects/objects.json`` + meshes); and per take the
hardware-synced RGB-D streams (30 fps; 15 or 5 with ``fps``, as the Azure
Kinect offers) of every camera, both as image
sequences (16-bit PNG depth in mm, JPEG colour shaded from the same scene,
``timestamps.csv`` of device microseconds) and as an Azure-Kinect-style MKV
(:mod:`capture.sim.mkv`), plus the Xsens suit's MVNX at 60 Hz on its own
drifting clock. Takes start minutes apart on the session's clock, as on a
capture day, so that the suit's clock drift is measurable.

``ground_truth/`` (no pipeline stage reads it) holds ``truth.json`` (cameras,
board poses, the suit's clock, per take its motion source, scenario, phases,
outcome) and a processed dataset of the takes: ``ground_truth/sequences/<take>.npz``
(the processed-sequence schema, sampled at the cameras' frame times: body
parameters and joints, object pose, contacts, forces, resistance, actions,
outcome) with ``ground_truth/objects/``.

What a take shows comes from :mod:`capture.sim.procedural` (the default) or
from a replayed processed sequence (``force:PATH``, :func:`capture.sim.motion.replay`).
Everything is seeded: the same seed and inputs give byte-identical files
(PNG, JPEG and the bit-exact Matroska muxer are deterministic; times are integers),
whatever the number of processes that render the camera frames (``workers``): each
camera frame draws its noise from a generator seeded by the take, the camera and the
frame.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from capture.sim import charuco, mkv, procedural, xsens
from capture.sim.cameras import SimCamera, lab_rig, rig_document
from capture.sim.depth import DepthNoise, Scene, render_color, render_depth
from capture.sim.motion import Motion, replay
from capture.sim.person import Person, make_person
from capture.sim.xsens import SuitClock
from core.atomic_io import (
    atomic_save_npz,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    flush_to_disk,
)
from core.body.loaders import load_body_model
from core.errors import ConfigError
from core.mesh import ObjectMesh
from core.optional import require
from core.provenance import code_version
from core.rotations import axis_angle_to_matrix
from schemas import processed

FPS_CHOICES = (5.0, 15.0, 30.0)
"""The Azure Kinect's frame rates."""
EPOCH_MS = 1_700_000_000_000
"""Absolute time of the session's clock zero (the MVNX ``ms`` attribute), fixed for
byte-identical output."""
INTRINSICS_DIR = "calibration_intrinsics"
"""Per-camera close-up board captures (intrinsics), beside the shared-view ``calibration/``."""
TAKE_SPACING_US = 300_000_000
"""Takes start five minutes apart on the session's clock (3 takes span 10 minutes)."""
SUIT_START_S = 1.5
"""The suit's recording of a take starts up to this long before or after the cameras'."""
FLOOR = (np.array([[-6, 0, -6], [6, 0, -6], [6, 0, 6], [-6, 0, 6.0]]),
         np.array([[0, 2, 1], [0, 3, 2]]))


@dataclass
class SimConfig:
    """What to simulate.

    motion : ``procedural`` (the default) or ``force:PATH`` with PATH a processed
        sequence ``.npz`` or a processed dataset folder (e.g. from ``import-force``),
        whose sequences are replayed in name order, one per take
    scenarios : explicit procedural scenarios (one per take; default: drawn from the seed)
    calibration_scale : resolution of the ChArUco captures relative to the Azure Kinect
        modes (default full resolution, as a rig records its calibration stills, whatever
        ``scale`` the takes use; the board's markers need it)
    suit_drop_rate, flying_pixels, heading_drift_deg_per_min : sensor artefacts, each
        switchable (0: off): dropped suit frames, the share of depth-edge pixels kept as
        mixed "flying" returns, the suit's magnetic heading drift; every noise model's
        settings are recorded in ``truth.json`` under ``sensors``
    body : ``mismatch`` (the default, what evaluation uses: a person with other
        proportions, clothing, shoes and closed hands, :mod:`capture.sim.person`;
        replayed motion keeps its proportions, whose contacts were measured on it) or
        ``model`` (render the stand-in the fitter fits: the optimistic case); what was
        drawn is recorded per take in ``truth.json`` under ``body``
    fps : the cameras' frame rate (30, 15 or 5, the Azure Kinect's modes); fewer frames
        for a quick session (``forcekit demo``)
    replay_from : where a replayed sequence's window begins: ``start`` (its first frame)
        or ``contact`` (1 s before the first hand contact), recorded per take as
        ``source_start_frame``
    workers : processes that render the takes' camera frames (0: one per CPU, at most
        one per camera; 1: this process). The files are the same whatever the number.
    """

    out: Path
    motion: str = "procedural"
    takes: int = 2
    seconds: float = 6.0
    scale: float = 0.5
    cameras: int = 4
    fps: float = 30.0
    calibration_poses: int = 20
    calibration_scale: float = 1.0
    intrinsics_poses: int = 15
    background_frames: int = 3
    seed: int = 0
    mkv: bool = True
    suit_drop_rate: float = 0.0
    flying_pixels: float = 0.0
    heading_drift_deg_per_min: float = 1.0
    body: str = "mismatch"
    replay_from: str = "start"
    workers: int = 0
    scenarios: list[procedural.Scenario] | None = field(default=None)


def motion_sources(cfg: SimConfig) -> list[Path] | list[procedural.Scenario]:
    """What each take shows: replayed sequence files or procedural scenarios."""
    if cfg.takes < 1:
        raise ConfigError(f"--takes must be at least 1, got {cfg.takes}")
    if str(cfg.motion).startswith("force:"):
        src = Path(str(cfg.motion)[len("force:"):])
        files = [src] if src.is_file() else sorted((src / "sequences").glob("*.npz"))
        if not files:
            raise ConfigError(f"{src}: no processed sequences to replay "
                              "(a sequence .npz or a folder with sequences/*.npz)")
        return files[: cfg.takes]
    if cfg.motion != "procedural":
        raise ConfigError(f"--motion must be 'procedural' or 'force:PATH', got {cfg.motion!r}")
    if cfg.scenarios is not None:
        return list(cfg.scenarios)
    return procedural.sample_scenarios(cfg.takes, np.random.default_rng([cfg.seed, 5]))


def _image(path: Path, img: np.ndarray, params: tuple[int, ...] = ()) -> bytes:
    """Encode ``img`` (OpenCV channel order) by ``path``'s suffix, write it atomically
    and return the encoded bytes. Not synced file by file: the take flushes its images
    once (:func:`core.atomic_io.flush_to_disk`) before it writes ``take.json``."""
    cv2 = require("cv2", "writing images", "opencv-contrib-python-headless")
    ok, buf = cv2.imencode(path.suffix, img, list(params))
    if not ok:
        raise OSError(f"could not encode {path}")
    data = buf.tobytes()
    atomic_write_bytes(path, data, durable=False)
    return data


def _png(path: Path, img: np.ndarray) -> bytes:
    return _image(path, img)


def _jpeg(path: Path, rgb: np.ndarray) -> bytes:
    cv2 = require("cv2", "writing images", "opencv-contrib-python-headless")
    return _image(path, rgb[..., ::-1], (cv2.IMWRITE_JPEG_QUALITY, 90))


def _camera_frame(c: SimCamera, scene: Scene, base: Path, k: int, rng: np.random.Generator,
                  noise: DepthNoise) -> tuple[np.ndarray, np.ndarray, bytes]:
    """Render camera ``c``'s frame ``k`` of ``scene``, write its depth PNG and colour JPEG
    under ``base``; returns the (H, W) uint16 depth (mm), the (H, W) uint16 IR and the
    JPEG bytes, for the MKV."""
    depth, _, ir = render_depth(c.depth, c.world_from_depth, scene, rng, noise, ir=True)
    _png(base / "depth" / f"{k:06d}.png", depth)
    jpeg = _jpeg(base / "color" / f"{k:06d}.jpg",
                 render_color(c.color, c.world_from_color, scene, rng))
    return depth, ir, jpeg


def _render_frame(jobs: list[tuple[SimCamera, Path, list[int]]],
                  meshes: list[tuple[np.ndarray, np.ndarray]], k: int, noise: DepthNoise,
                  threads: int) -> list[tuple[np.ndarray, np.ndarray, bytes]]:
    """Frame ``k`` of some cameras (``jobs``: camera, its image folder, its generator's
    seed): the scene built from ``meshes`` (world, metres) once, cast into by each."""
    scene = Scene.of(meshes, threads=threads)
    return [_camera_frame(c, scene, base, k, np.random.default_rng(seed), noise)
            for c, base, seed in jobs]


class _Inline(concurrent.futures.Executor):
    """An executor that runs each call at once, in this thread (one worker)."""

    def submit(self, fn, /, *args, **kwargs):
        future: concurrent.futures.Future = concurrent.futures.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:
            future.set_exception(exc)
        return future


def _render_pool(workers: int) -> concurrent.futures.Executor:
    """Processes that render camera frames (``workers``; 1, or inside a daemonic process,
    which may not start any: this thread). Spawned, not forked: the caller may already
    run open3d's and OpenCV's thread pools, which a forked child does not inherit in a
    usable state. As with any spawned pool, a script that simulates must guard its entry
    point (``if __name__ == "__main__":``)."""
    import multiprocessing

    if workers <= 1 or multiprocessing.current_process().daemon:
        return _Inline()

    return concurrent.futures.ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"))


def write_calibration(root: Path, cams: list[SimCamera], cfg: SimConfig
                      ) -> tuple[list[np.ndarray], dict]:
    """Write the ChArUco stills: the shared board poses seen by every camera and each
    camera's close-ups for its intrinsics. Returns the board poses (4, 4) and the
    close-up poses per camera serial."""
    poses = charuco.board_poses(cfg.calibration_poses, cfg.seed,
                                np.array([c.world_from_color[:3, 3] for c in cams]))
    if cfg.calibration_scale != cfg.scale:  # the same rig, captured at another resolution
        cams = lab_rig(cfg.cameras, scale=cfg.calibration_scale, seed=cfg.seed)
    rng = np.random.default_rng([cfg.seed, 7])
    closeups, stills = {}, []
    for c in cams:  # the poses first, in the seeded order; then the stills in parallel
        stills += [(c, pose, root / "calibration" / c.serial / f"{i:06d}.png")
                   for i, pose in enumerate(poses)]
        closeups[c.serial] = charuco.closeup_poses(c, cfg.intrinsics_poses, rng)
        stills += [(c, pose, root / INTRINSICS_DIR / c.serial / f"{i:06d}.png")
                   for i, pose in enumerate(closeups[c.serial])]

    def still(job) -> None:  # OpenCV's remap and encoder release the GIL
        c, pose, path = job
        _png(path, charuco.render_board(c, pose)[0][..., ::-1])

    with concurrent.futures.ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        list(pool.map(still, stills))
    return poses, closeups


def write_background(root: Path, cams: list[SimCamera], cfg: SimConfig) -> None:
    rng = np.random.default_rng(cfg.seed + 1)
    for c in cams:
        for i in range(cfg.background_frames):
            depth, _ = render_depth(c.depth, c.world_from_depth, [FLOOR], rng)
            _png(root / "background" / c.serial / "depth" / f"{i:06d}.png", depth)


def _ply(path: Path, mesh: ObjectMesh) -> None:
    trimesh = require("trimesh", "writing object meshes")
    data = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(file_type="ply")
    atomic_write_bytes(path, data)


BODIES = ("model", "mismatch")


def _motion(source, index: int, cfg: SimConfig, rng: np.random.Generator
            ) -> tuple[Motion, Person | None]:
    """The take's motion and, with ``body: mismatch``, the person the cameras see."""
    if cfg.body not in BODIES:
        raise ConfigError(f"--body {cfg.body!r}: expected one of {', '.join(BODIES)}")
    mismatch = cfg.body == "mismatch"
    if isinstance(source, procedural.Scenario):
        base = load_body_model("standin")
        person = make_person(base, rng) if mismatch else None
        m = procedural.generate(source, cfg.seconds, person.model if person else base, rng)
        m.meta["obj_id"] = f"{m.meta['obj_id']}_{index:03d}"
        m.mesh.name = m.meta["obj_id"]
        return m, person
    m = replay(Path(source), cfg.seconds, cfg.replay_from)
    return m, (make_person(m.model, rng, proportion=0.0) if mismatch else None)


def _object_row(motion: Motion, index: int) -> dict:
    obj_id = str(motion.meta["obj_id"])
    if "scenario" in motion.extra:
        sc = motion.extra["scenario"]
        return {"index": index, "name": obj_id, "mesh": f"{obj_id}.ply",
                "centred_mesh": f"{obj_id}.ply", "category": motion.extra["object_category"],
                "action": "carry" if sc["action"] == "carry" else "push_pull",
                "own_mass_kg": sc["own_mass_kg"]}
    row = {"index": index, "name": obj_id, "mesh": f"{obj_id}.ply",
           "centred_mesh": f"{obj_id}.ply", "category": "unknown", "action": "carry",
           "own_mass_kg": None}
    table = Path(motion.mesh.source).parent / "objects.json"
    if table.is_file():
        for r in json.loads(table.read_text()).get("objects", []):
            if r.get("name") == obj_id:
                row.update({k: r[k] for k in ("category", "action", "own_mass_kg") if k in r})
    return row


def _posed(motion: Motion, frames: dict, person: Person | None = None
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body surface (N, V, 3) the cameras see, body joints (N, 22, 3) and object
    vertices (N, O, 3), metres, world, of sampled frames; with a ``person``, its clothed
    surface over the motion's skeleton."""
    betas = motion.betas if motion.betas.size else None
    out = motion.model.forward(frames["poses"], betas, frames["trans"])
    surface = out.vertices if person is None else person.surface(frames["poses"], betas,
                                                                 frames["trans"])
    rot = axis_angle_to_matrix(frames["obj_rot"])
    obj = np.einsum("nij,vj->nvi", rot, motion.mesh.vertices) + frames["obj_trans"][:, None]
    return surface, out.body_joints, obj


def write_suit(take: Path, motion: Motion, cfg: SimConfig, clock: SuitClock,
               rng: np.random.Generator, start_s: float, frames: int) -> dict:
    """The take's MVNX: 60 ticks per second of the suit's own clock, for as long as the
    cameras record, started a random moment (up to :data:`SUIT_START_S`) before or after
    them, as an operator starting two recorders would."""
    ticks = int(round(frames / cfg.fps * xsens.FPS))
    delay = float(rng.uniform(-SUIT_START_S, SUIT_START_S))
    t_suit = clock.to_xsens(start_s + delay) + np.arange(ticks) / xsens.FPS
    t_take = (t_suit - clock.offset_s) / (1.0 + 1e-6 * clock.drift_ppm) - start_s
    sample = motion.sample(t_take)
    betas = motion.betas if motion.betas.size else None
    kin = motion.model.kinematics(sample["poses"], betas, sample["trans"])
    noise = suit_noise(cfg)
    data = xsens.suit_frames(kin.transforms[..., :3, 3], kin.transforms[..., :3, :3],
                             xsens.FPS, noise, rng)
    keep = rng.random(ticks) >= noise.drop_rate
    keep[0] = True
    xsens.write_mvnx(take / "xsens" / "take.mvnx", data, t_suit, EPOCH_MS, keep)
    return {"frames": ticks, "written_frames": int(keep.sum()),
            "dropped_frames": int((~keep).sum()), "first_time_s": float(t_suit[0]),
            "start_delay_s": delay}


def depth_noise(cfg: SimConfig) -> DepthNoise:
    """The Kinect depth noise of the session's takes."""
    return DepthNoise(flying_pixels=cfg.flying_pixels)


def suit_noise(cfg: SimConfig) -> xsens.SuitNoise:
    """The suit's IMU and fusion errors."""
    return xsens.SuitNoise(drop_rate=cfg.suit_drop_rate,
                           heading_drift_deg_per_min=cfg.heading_drift_deg_per_min)


def _friction(motion: Motion) -> dict:
    """The floor friction of a pushed or pulled object, as a rig operator measures it."""
    sc = motion.extra.get("scenario") or {}
    if sc.get("action") in ("push", "pull"):
        return {"friction": round(float(sc["friction"]), 4)}
    return {}


def write_ground_truth(root: Path, take_id: str, motion: Motion, frames: dict,
                       joints: np.ndarray, stamps_us: np.ndarray, cfg: SimConfig,
                       person: Person | None = None) -> Path:
    """The take's truth as a processed sequence at the cameras' frame times. With a
    ``person`` unlike the fitting model, ``joints`` are the person's skeleton (the
    truth) while ``body_model`` names the fitting model, which the person's ``poses``,
    ``betas`` and ``trans`` pose (a dataset of the truth then loads like any other);
    ``extra/person_model`` names the person's own skeleton (``truth.json``,
    ``takes[].body``, says how it was drawn)."""
    shift = np.asarray(motion.extra.get("world_shift_m", [0.0, 0.0, 0.0]))
    w = np.eye(4)
    w[:3, 3] = shift
    meta = motion.meta
    prov = {"made_by": "forcekit sim", "motion": motion.source, "seed": cfg.seed,
            "code_version": code_version(), "take_id": take_id}
    model_id = str(meta["body_model"])
    extra = {}
    if person is not None:
        model_id = person.settings["fitting_model"]
        extra["extra/person_model"] = person.settings["person_model"]
        prov["joints"] = "the rendered person's skeleton, unlike body_model's"
    return atomic_save_npz(root / "ground_truth" / "sequences" / f"{take_id}.npz", {
        "schema_version": processed.VERSION, "sequence_id": take_id, "fps": np.float64(cfg.fps),
        "body_model": model_id, "gender": str(meta["gender"]),
        "betas": motion.betas.astype(np.float32), "poses": frames["poses"].astype(np.float32),
        "trans": frames["trans"].astype(np.float32), "joints": joints.astype(np.float32),
        "obj_id": str(meta["obj_id"]), "obj_rot": frames["obj_rot"].astype(np.float32),
        "obj_trans": frames["obj_trans"].astype(np.float32),
        "contacts": frames["contacts"].astype(bool),
        "contact_points": frames["contact_points"].astype(np.float32),
        "actions": frames["actions"].astype(np.float32),
        "human_force": frames["human_force"].astype(np.float32),
        "resistance": frames["resistance"].astype(np.float32),
        "added_mass_kg": np.float64(meta["added_mass_kg"]), "outcome": str(meta["outcome"]),
        "hand_mode": str(meta["hand_mode"]), "world_frame": processed.WORLD_FRAME,
        "world_from_source": w, "provenance": json.dumps(prov, sort_keys=True),
        "extra/device_time_us": stamps_us.astype(np.int64), **extra,
    })


def write_take(root: Path, take_id: str, cams: list[SimCamera], motion: Motion,
               cfg: SimConfig, rng: np.random.Generator, start_us: int,
               clock: SuitClock, person: Person | None = None,
               pool: concurrent.futures.Executor | None = None, workers: int = 1) -> dict:
    """Write take ``take_id`` (images, MKVs, MVNX, take.json and its ground truth);
    ``pool`` renders the camera frames (:func:`_render_pool` with ``workers``; None:
    this thread)."""
    if pool is None:
        pool, workers = _Inline(), 1
    frames = min(int(round(cfg.seconds * cfg.fps)),
                 int(np.floor(motion.duration_s * cfg.fps)) + 1)
    t_take = np.arange(frames) / cfg.fps
    stamps = start_us + np.rint(t_take * 1e6).astype(np.int64)
    sample = motion.sample(t_take)
    body_v, joints, obj_v = _posed(motion, sample, person)
    take = root / "takes" / take_id
    writers = {}
    imu = {}
    frame_us = int(round(1e6 / cfg.fps))
    for i, c in enumerate(cams):
        if cfg.mkv:
            writers[c.serial] = mkv.KinectMkvWriter(
                take / "kinect" / f"{c.serial}.mkv", c, int(stamps[0]),
                "MASTER" if i == 0 else "SUBORDINATE", cfg.fps).__enter__()
            imu[c.serial] = mkv.imu_samples(c, int(stamps[0]), int(stamps[-1]) + frame_us, rng)
    # The cameras' frames are rendered, encoded and written by the render pool's workers,
    # each camera with a generator of its own, seeded by the take, the camera and the
    # frame, so that the files do not depend on the number of workers or their timing.
    # open3d's ray casts hold the GIL, so the workers are processes; each builds the
    # frame's scene for its share of the cameras. This process muxes the finished frames
    # into the MKVs in order, a few frames behind.
    take_seed = int(rng.integers(2**63))
    noise = depth_noise(cfg)
    groups = max(1, min(len(cams), workers))
    threads = 1 if groups > 1 else 0  # casts: one thread per worker, or open3d's default
    pending: list = []  # per queued frame: [(future, [(serial, stamp, imu chunk)])]

    def drain(keep: int) -> None:
        while len(pending) > keep:
            for future, rows in pending.pop(0):
                done = future.result()
                for (serial, stamp, chunk), (depth, ir, jpeg) in zip(rows, done, strict=True):
                    if cfg.mkv:
                        writers[serial].add(stamp, jpeg, depth, ir, chunk)

    try:
        for k in range(frames):
            meshes = [FLOOR, (body_v[k], motion.model.faces), (obj_v[k], motion.mesh.faces)]
            queued = []
            for g in range(groups):
                jobs, rows = [], []
                for j in range(g, len(cams), groups):
                    c = cams[j]
                    chunk = None
                    if cfg.mkv:
                        s = imu[c.serial]
                        t_ns = s["acc_timestamp_ns"].astype(np.int64)
                        chunk = s[(t_ns >= stamps[k] * 1000)
                                  & (t_ns < (stamps[k] + frame_us) * 1000)]
                    jobs.append((c, take / "kinect" / c.serial, [take_seed, j, k]))
                    rows.append((c.serial, int(stamps[k]), chunk))
                queued.append((pool.submit(_render_frame, jobs, meshes, k, noise, threads),
                               rows))
            pending.append(queued)
            drain(keep=2 * groups)  # frames in flight: the workers never wait for the muxer
        drain(keep=0)
    except BaseException as exc:
        for queued in pending:
            for future, _ in queued:
                future.cancel()
        concurrent.futures.wait([f for queued in pending for f, _ in queued])
        for w in writers.values():
            w.__exit__(type(exc), exc, exc.__traceback__)
        raise
    for w in writers.values():
        w.__exit__(None, None, None)
    streams = []
    for c in cams:
        rows = "".join(f"{i},{t}\n" for i, t in enumerate(stamps.tolist()))
        atomic_write_text(take / "kinect" / c.serial / "timestamps.csv",
                          "frame,device_time_us\n" + rows)
        streams.append({"kind": "rgbd", "serial": c.serial,
                        "color": f"kinect/{c.serial}/color", "depth": f"kinect/{c.serial}/depth",
                        "timestamps": f"kinect/{c.serial}/timestamps.csv", "frames": frames,
                        "fps": cfg.fps})
        if cfg.mkv:
            streams.append({"kind": "mkv", "serial": c.serial, "path": f"kinect/{c.serial}.mkv",
                            "fps": cfg.fps})
    suit = write_suit(take, motion, cfg, clock, rng, start_us / 1e6, frames)
    streams.append({"kind": "mvnx", "path": "xsens/take.mvnx", "fps": xsens.FPS})
    atomic_write_json(take / "take.json", {
        "schema_version": "forcekit.take/1", "take_id": take_id,
        "object_id": str(motion.meta["obj_id"]),
        "added_mass_kg": float(motion.meta["added_mass_kg"]), **_friction(motion),
        "streams": streams, "notes": motion.source})
    gt = write_ground_truth(root, take_id, motion, sample, joints, stamps, cfg, person)
    return {"take_id": take_id, "motion": motion.source, "frames": frames,
            "start_us": start_us, "outcome": str(motion.meta["outcome"]),
            "object_id": str(motion.meta["obj_id"]),
            "ground_truth": gt.relative_to(root).as_posix(), "suit": suit,
            "body": person.settings if person else {"body": "model"},
            **{k: v for k, v in motion.extra.items()}}


def simulate(cfg: SimConfig) -> Path:
    """Write the session folder ``cfg.out``; returns it."""
    root = Path(cfg.out)
    if float(cfg.fps) not in FPS_CHOICES:
        raise ConfigError(f"--fps {cfg.fps}: the Azure Kinect records at "
                          f"{', '.join(f'{f:g}' for f in FPS_CHOICES)} frames per second")
    sources = motion_sources(cfg)
    cams = lab_rig(cfg.cameras, scale=cfg.scale, seed=cfg.seed)
    if cfg.workers < 0:
        raise ConfigError(f"--workers must be 0 (one per CPU) or more, got {cfg.workers}")
    workers = max(1, min(cfg.workers or os.cpu_count() or 1, cfg.cameras))
    with _render_pool(workers) as pool:
        for _ in range(workers if workers > 1 else 0):  # start them while the stills render
            pool.submit(_warm_up)
        return _simulate(cfg, root, sources, cams, pool, workers)


def _warm_up() -> None:
    """Import what a render worker needs."""
    require("open3d", "rendering", "open3d-cpu")
    require("cv2", "writing images", "opencv-contrib-python-headless")


def _simulate(cfg: SimConfig, root: Path, sources: list, cams: list[SimCamera],
              pool: concurrent.futures.Executor, workers: int) -> Path:
    atomic_write_json(root / "rig.json", rig_document(cams, fps=cfg.fps))
    poses, closeups = write_calibration(root, cams, cfg)
    write_background(root, cams, cfg)
    rng = np.random.default_rng(cfg.seed + 2)
    clock = SuitClock(offset_s=float(rng.uniform(-5.0, 5.0)),
                      drift_ppm=float(rng.uniform(-50.0, 50.0)))
    takes, truth, objects = [], [], {}
    for i, src in enumerate(sources):
        tid = f"take_{i:03d}"
        motion, person = _motion(src, i, cfg, rng)
        obj_id = str(motion.meta["obj_id"])
        if obj_id not in objects:
            objects[obj_id] = _object_row(motion, len(objects))
            for folder in ("objects", "ground_truth/objects"):
                _ply(root / folder / f"{obj_id}.ply", motion.mesh)
        truth.append(write_take(root, tid, cams, motion, cfg, rng,
                                start_us=1_000_000 + i * TAKE_SPACING_US, clock=clock,
                                person=person, pool=pool, workers=workers))
        takes.append({"take_id": tid, "path": f"takes/{tid}"})
    table = {"schema_version": "forcekit.objects/1",
             "description": "Object templates of the simulated session: centred meshes "
                            "(object frame: bounding-box centre, +y up) and masses.",
             "objects": list(objects.values())}
    for folder in ("objects", "ground_truth/objects"):
        atomic_write_json(root / folder / "objects.json", table)
    atomic_write_json(root / "ground_truth" / "truth.json", {
        "cameras": [c.to_json() for c in cams],
        "board_poses": [p.tolist() for p in poses], "board": charuco.BoardSpec().to_json(),
        "intrinsics_board_poses": {k: [p.tolist() for p in v] for k, v in closeups.items()},
        "takes": truth, "seed": cfg.seed, "world_frame": processed.WORLD_FRAME,
        "sensors": {"depth_noise": dataclasses.asdict(depth_noise(cfg)),
                    "suit_noise": dataclasses.asdict(suit_noise(cfg))},
        "suit_clock": {"offset_s": clock.offset_s, "drift_ppm": clock.drift_ppm,
                       "epoch_ms": EPOCH_MS,
                       "model": "t_xsens = offset_s + (1 + drift_ppm 1e-6) t_kinect"}})
    flush_to_disk()  # the images were written unsynced: all on disk before the index
    atomic_write_json(root / "session.json", {
        "schema_version": "forcekit.raw_session/1", "session_id": f"sim-{cfg.seed}",
        "source": "sim", "rig": "rig.json",
        "calibration": {"path": "calibration", "intrinsics": INTRINSICS_DIR,
                        "board": charuco.BoardSpec().to_json()},
        "background": "background", "objects": "objects", "takes": takes,
        "ground_truth": "ground_truth"})
    return root
