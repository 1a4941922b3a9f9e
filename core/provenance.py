"""What produced an output: code version, inputs' hashes, configuration."""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path


@functools.cache
def code_version() -> str:
    """``forcekit <version>`` plus the git commit (and ``-dirty``) when run from a checkout."""
    try:
        version = metadata.version("forcekit")
    except metadata.PackageNotFoundError:
        version = "0+unknown"
    root = Path(__file__).resolve().parent.parent
    if (root / ".git").exists():
        try:
            commit = subprocess.run(
                ["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"],
                check=True, capture_output=True, text=True, timeout=10,
            ).stdout.strip()
            dirty = subprocess.run(
                ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                check=True, capture_output=True, text=True, timeout=10,
            ).stdout.strip()
            return f"forcekit {version} ({commit}{'-dirty' if dirty else ''})"
        except (OSError, subprocess.SubprocessError):
            pass
    return f"forcekit {version}"


def machine_info() -> dict[str, str]:
    """Python, platform and processor, for benchmark and provenance records."""
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpus": str(os.cpu_count()),
    }
