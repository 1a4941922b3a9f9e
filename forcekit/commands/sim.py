"""``forcekit sim``: write a simulated raw session (the parts of the simulator that exist)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import schemas
from capture.sim.session import SimConfig, simulate
from core.config import option
from core.errors import ConfigError
from forcekit.cli import Command


@dataclass
class SimCommandConfig:
    """Configuration of ``forcekit sim``."""

    out: Path = option(help="session folder to write")
    motion: Path = option(help="processed sequence(s) to replay: a sequence .npz or a "
                          "processed dataset folder (e.g. from import-force)")
    takes: int = option(2, "how many takes (sequences replayed, in name order)")
    seconds: float = option(2.0, "length of each take (s)")
    scale: float = option(0.5, "image resolution relative to the Azure Kinect modes")
    cameras: int = option(4, "RGB-D cameras around the capture area")
    calibration_poses: int = option(20, "ChArUco board poses")
    seed: int = option(0, "seed of everything random (same seed: identical files)")


def run(cfg: SimCommandConfig) -> int:
    src = Path(cfg.motion)
    files = [src] if src.is_file() else sorted((src / "sequences").glob("*.npz"))
    if not files:
        raise ConfigError(f"{src}: no processed sequences to replay")
    root = simulate(SimConfig(out=cfg.out, motion=files[: cfg.takes], seconds=cfg.seconds,
                              scale=cfg.scale, cameras=cfg.cameras,
                              calibration_poses=cfg.calibration_poses, seed=cfg.seed))
    kind, errors = schemas.validate_path(root)
    print(f"wrote {root}: {min(cfg.takes, len(files))} take(s), {cfg.cameras} cameras; "
          f"{'valid ' + kind if not errors else str(len(errors)) + ' schema problem(s)'}")
    return 1 if errors else 0


COMMANDS = [Command(("sim",), SimCommandConfig, run,
                    "simulated raw session: rig, ChArUco captures, backgrounds, RGB-D takes "
                    "replaying processed sequences, ground truth")]
