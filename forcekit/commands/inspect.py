"""``forcekit inspect``: what the readers see in a recording."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from capture.inspect import describe, formats, inspect_path
from core.config import option
from forcekit.cli import Command


@dataclass
class InspectConfig:
    """Configuration of ``forcekit inspect``."""

    path: Path = option(help="a file of a format below (Azure Kinect .mkv, Xsens .mvnx, "
                        ".bvh, OpenCV .yml, ...) or a take folder", positional=True)
    json: bool = option(False, "print one JSON object")


def run(cfg: InspectConfig) -> int:
    summary = inspect_path(cfg.path)
    print(json.dumps(summary, indent=2) if cfg.json else describe(summary))
    return 0


COMMANDS = [Command(("inspect",), InspectConfig, run,
                    "what the readers see in a recording: format, streams, frame counts, "
                    "rates, time spans, modes, intrinsics",
                    epilog=lambda: "formats (capture/readers/registry.py):\n  "
                    + formats().replace("\n", "\n  "))]
