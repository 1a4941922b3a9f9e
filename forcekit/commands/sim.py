"""``forcekit sim``: write a simulated raw session with its ground truth."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from core.config import option
from forcekit.cli import Command


@dataclass
class SimCommandConfig:
    """Configuration of ``forcekit sim``."""

    out: Path = option(help="session folder to write")
    motion: str = option("procedural", "what the takes show: 'procedural' (walk to an "
                         "object, grasp, carry / push / pull it, or give up when it is too "
                         "heavy) or 'force:PATH' to replay processed sequences (a sequence "
                         ".npz or a processed dataset folder, e.g. from import-force)")
    takes: int = option(2, "how many takes")
    seconds: float = option(6.0, "length of each take (s; procedural takes need 5 or more)")
    scale: float = option(0.5, "image resolution relative to the Azure Kinect modes")
    cameras: int = option(4, "RGB-D cameras around the capture area")
    calibration_poses: int = option(20, "ChArUco board poses")
    mkv: bool = option(True, "also write each camera's take as an Azure-Kinect-style MKV")
    suit_drop_rate: float = option(0.0, "share of Xsens frames dropped (0-1)")
    flying_pixels: float = option(0.0, "share of depth-edge pixels kept as mixed 'flying' "
                                  "returns instead of invalid (0-1)")
    heading_drift_deg_per_min: float = option(1.0, "the suit's magnetic heading drift "
                                              "(deg/min; 0: none)")
    body: str = option("mismatch", "the person the cameras see: 'mismatch' (other "
                       "proportions, clothing, shoes, closed hands than the fitting model: "
                       "what evaluation uses) or 'model' (the stand-in the fitter fits)")
    fps: float = option(30.0, "the cameras' frame rate: 30, 15 or 5 (the Azure Kinect's "
                        "modes)")
    replay_from: str = option("start", "where a replayed sequence's window begins: "
                              "'start' (its first frame) or 'contact' (1 s before the "
                              "first hand contact)")
    workers: int = option(0, "processes rendering the takes' camera frames (0: one per "
                          "CPU, at most one per camera; the files are the same whatever "
                          "the number)")
    seed: int = option(0, "seed of everything random (same seed: identical files)")


def run(cfg: SimCommandConfig) -> int:
    import schemas
    from capture.sim.session import SimConfig, simulate

    root = simulate(SimConfig(out=cfg.out, motion=cfg.motion, takes=cfg.takes,
                              seconds=cfg.seconds, scale=cfg.scale, cameras=cfg.cameras,
                              fps=cfg.fps,
                              calibration_poses=cfg.calibration_poses, mkv=cfg.mkv,
                              suit_drop_rate=cfg.suit_drop_rate,
                              flying_pixels=cfg.flying_pixels,
                              heading_drift_deg_per_min=cfg.heading_drift_deg_per_min,
                              body=cfg.body, replay_from=cfg.replay_from,
                              workers=cfg.workers, seed=cfg.seed))
    kind, errors = schemas.validate_path(root)
    truth = json.loads((root / "ground_truth" / "truth.json").read_text())
    for t in truth["takes"]:
        print(f"  {t['take_id']}: {t['motion']}, {t['frames']} frames, {t['outcome']}")
    print(f"wrote {root}: {len(truth['takes'])} take(s), {cfg.cameras} cameras; "
          f"{'valid ' + kind if not errors else str(len(errors)) + ' schema problem(s)'}")
    for e in errors[:10]:
        print(f"  {e.message()}")
    return 1 if errors else 0


COMMANDS = [Command(("sim",), SimCommandConfig, run,
                    "simulated raw session: rig, ChArUco captures, backgrounds, object "
                    "templates, RGB-D takes (images + MKV), Xsens MVNX, ground truth")]
