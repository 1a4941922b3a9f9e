"""The whole FORCE release through ``forcekit import-force`` (import + labelling), as a
dataset builder runs it: one process, ``--workers`` at its default (one per CPU),
start-up included. Reports the wall time, frames per second, the time scaled to the
public release's 467k frames (target: under 2 minutes on 2 cores), and the peak
resident memory of the whole process tree (the CLI and its workers together, sampled
every 0.1 s; target: under 2 GiB).

Uses ``../shared/data/force_release`` (338 of the release's 398 sequences); without it,
the sample (24 sequences) and says so."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tests.conftest import FORCE_SAMPLE

RELEASE = Path(os.environ.get("FORCEKIT_FORCE_RELEASE", FORCE_SAMPLE.parent / "force_release"))
PUBLIC_RELEASE_FRAMES = 467_000
"""Frames of the public release's 398 sequences (the issue's figure)."""


def tree_rss(proc) -> int:
    """Resident bytes of a psutil process and all its descendants."""
    import psutil

    total = 0
    for p in [proc, *proc.children(recursive=True)]:
        try:
            total += p.memory_info().rss
        except psutil.Error:
            pass
    return total


def run_sampled(cmd: list[str], interval: float = 0.1) -> tuple[float, int]:
    """Run ``cmd``; (wall seconds, peak resident bytes of its process tree)."""
    import psutil

    start = time.perf_counter()
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    proc, peak = psutil.Process(child.pid), 0
    while child.poll() is None:
        peak = max(peak, tree_rss(proc))
        time.sleep(interval)
    if child.returncode:
        raise RuntimeError(f"{' '.join(cmd)} exited {child.returncode}")
    return time.perf_counter() - start, peak


def run():
    os.environ.setdefault("FORCEKIT_CACHE", tempfile.mkdtemp())
    from core.body.loaders import load_body_model

    load_body_model("standin")  # built once into the cache, not timed
    release = RELEASE if (RELEASE / "force_npz").is_dir() else FORCE_SAMPLE
    out = Path(tempfile.mkdtemp()) / "data"
    seconds, peak = run_sampled([sys.executable, "-m", "forcekit", "import-force",
                                 "--release", str(release), "--out", str(out),
                                 "--model", "standin", "--no-progress"])
    seqs = sorted((out / "sequences").glob("*.npz"))
    frames = 0
    for p in seqs:
        with np.load(p, allow_pickle=False) as z:
            frames += z["joints"].shape[0]
    cpus = os.cpu_count()
    what = "FORCE release" if release == RELEASE else "FORCE sample (the release is absent)"
    return [
        {"figure": f"import + labelling of the {what}: {len(seqs)} sequences, {frames} frames "
                   f"(forcekit import-force, default --workers = {cpus} CPUs, start-up "
                   "included)", "value": round(seconds, 1), "unit": "s"},
        {"figure": "that import: frames per second", "value": round(frames / seconds),
         "unit": "frames/s"},
        {"figure": f"that rate over the public release's {PUBLIC_RELEASE_FRAMES} frames "
                   "(398 sequences)", "value": round(PUBLIC_RELEASE_FRAMES / frames * seconds, 1),
         "unit": "s", "target": "< 120 s"},
        {"figure": "that import: peak resident memory of the process tree (CLI + workers)",
         "value": round(peak / 2**20), "unit": "MiB", "target": "< 2048 MiB"},
    ]
