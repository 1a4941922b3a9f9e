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


def cpu_model(cpuinfo: str | None = None) -> tuple[str, str]:
    """The processor's model name and its widest x86 vector extension (``avx512``,
    ``avx2``, ``sse4_2`` or ``""``) from ``/proc/cpuinfo`` (its text, or read here; empty
    strings where it is not available). Hosts of one kind differ: the same tracking code
    ran 2.2x faster on an AVX-512 host than on an AVX2 one."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text(errors="replace")
        except OSError:
            return platform.processor(), ""
    model, flags = platform.processor(), set()
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name" and value.strip():
            model = value.strip()
        elif key.strip() == "flags":
            flags = set(value.split())
            break
    simd = next((name for name, flag in (("avx512", "avx512f"), ("avx2", "avx2"),
                                         ("sse4_2", "sse4_2")) if flag in flags), "")
    return model, simd


def machine_info() -> dict[str, str]:
    """Python, platform, processor (model and vector extension) and the 1-minute load,
    for benchmark and provenance records."""
    model, simd = cpu_model()
    try:
        load = f"{os.getloadavg()[0]:.2f}"
    except OSError:
        load = ""
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpus": str(os.cpu_count()),
        "cpu_model": model,
        "simd": simd,
        "load_1min": load,
    }
