"""Where the time goes: one stage under ``cProfile`` on a prepared workload.

``make profile STAGE=import-force`` (or ``python -m tests.perf.profile import-force``)
builds the stage's input once (cached under ``<out>/inputs``), runs the stage in this
process (one worker, so the profile sees the work) and writes

- ``<out>/<stage>.prof``: the raw profile (``python -m pstats``, snakeviz, ...);
- ``<out>/<stage>.txt``: the 40 most expensive functions by own time and by
  cumulative time, and the own time grouped by package (numpy, open3d, forcekit's
  packages, imports, ...), which is the table ``docs/perf-summary.md`` quotes.

Stages: import-force (4 FORCE-sample sequences, 3,865 frames), sim (2 takes x 5 s,
4 cameras, ``--scale 0.5``), track and its four stages (one 5 s take of that session,
calibrated and synced first), score (30 x 1000 frames from 6 contact-heavy sample
sequences, warm: the ground truth's figures cached as on a server). Any other
``forcekit`` command line can be profiled as is: ``make profile ARGS='score sub.npz
--data d'``.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

SAMPLE_SEQUENCES = ["0630_19-1", "0630_76-2", "260923_10_1_1", "040723_10_3_1"]
TRACK_STAGES = ("track-objects", "fit-bodies", "fuse-imu", "label")


def _sample() -> Path:
    from tests.conftest import FORCE_SAMPLE

    if not (FORCE_SAMPLE / "force_npz").is_dir():
        raise SystemExit(f"profile: the FORCE sample is not at {FORCE_SAMPLE} "
                         "(set FORCEKIT_FORCE_SAMPLE)")
    return FORCE_SAMPLE


def _import_force(inputs: Path, out: Path) -> list[str]:
    return ["import-force", "--release", str(_sample()), "--out", str(out / "import_out"),
            "--model", "standin", "--only", *SAMPLE_SEQUENCES, "--workers", "1", "--rerun",
            "--no-progress"]


def _sim(inputs: Path, out: Path) -> list[str]:
    target = out / "sim_out"
    shutil.rmtree(target, ignore_errors=True)
    return ["sim", "--out", str(target), "--takes", "2", "--seconds", "5", "--scale", "0.5",
            "--seed", "0"]


def _tracking_session(inputs: Path) -> Path:
    """One 5 s take, 4 cameras, calibrated and synced (built once)."""
    session = inputs / "session"
    if not (session / "synced" / "sync.json").is_file():
        from capture.calibration.stage import CalibrateConfig, run_calibration
        from capture.sim.session import SimConfig, simulate
        from capture.sync import SyncConfig, run_sync

        shutil.rmtree(session, ignore_errors=True)
        simulate(SimConfig(out=session, takes=1, seconds=5.0, scale=0.5, cameras=4, seed=0))
        run_calibration(CalibrateConfig(session=session, plot=False))
        run_sync(SyncConfig(session=session))
    return session


def _track(stage: str) -> Callable[[Path, Path], list[str]]:
    def build(inputs: Path, out: Path) -> list[str]:
        session = _tracking_session(inputs)
        if stage != "track":  # the stages before it, outside the profile
            from forcekit.cli import main

            for before in TRACK_STAGES[:TRACK_STAGES.index(stage)]:
                main([before, "--session", str(session), "--no-progress"])
        return [stage, "--session", str(session), "--force", "--no-progress", "--workers", "1"]
    return build


def _score(inputs: Path, out: Path) -> list[str]:
    data, sub = inputs / "score_data", inputs / "score_sub.npz"
    if not sub.is_file():
        import numpy as np

        from benchmark.controller import GroundTruthReplay, offline_episode, run_protocol
        from benchmark.data import Dataset
        from benchmark.scoring import score
        from core.atomic_io import atomic_save_npz
        from tests.perf.bench_scoring import SOURCES, _crop_dataset, _source_dataset

        _sample()
        source = _source_dataset(inputs)
        shutil.rmtree(data, ignore_errors=True)
        _crop_dataset(source, data, SOURCES)
        ds = Dataset(data)
        arrays = run_protocol(GroundTruthReplay(ds),
                              [offline_episode(s) for s in ds.sequences("test")], "offline")
        rng = np.random.default_rng(0)
        for k in [k for k in arrays if k.endswith(("/joints", "/poses"))]:
            arrays[k] = (arrays[k] + rng.normal(scale=0.01, size=arrays[k].shape)
                         ).astype(np.float32)
        atomic_save_npz(sub, arrays)
        score(sub, data)  # the ground truth's figures cached, as a server has them
    return ["score", str(sub), "--data", str(data), "--json", str(out / "score_out.json")]


STAGES: dict[str, Callable[[Path, Path], list[str]]] = {
    "import-force": _import_force, "sim": _sim, "score": _score,
    "track": _track("track"), **{s: _track(s) for s in TRACK_STAGES},
}


def _group(filename: str) -> str:
    """A package name for a profiled function's file."""
    if filename.startswith("<frozen"):
        return "imports"
    parts = Path(filename).parts
    if "site-packages" in parts:
        return parts[parts.index("site-packages") + 1].split(".")[0]
    root = Path(__file__).resolve().parents[2]
    try:
        return Path(filename).resolve().relative_to(root).parts[0]
    except ValueError:
        return "python stdlib"


IO_CALLS = ("fsync", "posix.write", "posix.read", "'read' of '_io", "'write' of '_io",
            "zlib", "posix.stat", "posix.open", "posix.replace", "posix.rename")


def by_package(stats: pstats.Stats) -> list[tuple[str, float]]:
    """Own time summed per package, largest first. A C function (file ``~``: numpy's
    ufuncs, open3d's calls, ...) counts for the packages of the Python code that
    called it, in proportion to its calls' time; file IO (fsync, reads, writes,
    zlib) and imports are groups of their own."""
    totals: dict[str, float] = {}
    for (filename, _, name), (_, _, tottime, _, callers) in stats.stats.items():
        if filename != "~":
            group = _group(filename)
            totals[group] = totals.get(group, 0.0) + tottime
            continue
        if any(k in name for k in IO_CALLS):
            totals["file IO"] = totals.get("file IO", 0.0) + tottime
            continue
        if "exec" in name or "_imp." in name or "marshal" in name:
            totals["imports"] = totals.get("imports", 0.0) + tottime
            continue
        spent = {c: v[2] for c, v in callers.items()}
        whole = sum(spent.values())
        for caller, t in spent.items():
            group = _group(caller[0]) if caller[0] != "~" else "C builtins"
            share = tottime * (t / whole if whole > 0 else 1.0 / len(spent))
            totals[group] = totals.get(group, 0.0) + share
        if not spent:
            totals["C builtins"] = totals.get("C builtins", 0.0) + tottime
    return sorted(totals.items(), key=lambda kv: -kv[1])


def profile(argv: list[str], out: Path, name: str) -> dict:
    """Run ``forcekit argv`` under cProfile; write ``name``.prof / .txt in ``out``."""
    from forcekit.cli import main

    out.mkdir(parents=True, exist_ok=True)
    prof = cProfile.Profile()
    start = time.perf_counter()
    prof.enable()
    try:
        code = main(argv)
    finally:
        prof.disable()
    wall = time.perf_counter() - start
    prof.dump_stats(out / f"{name}.prof")
    stats = pstats.Stats(prof)
    text = io.StringIO()
    text.write(f"forcekit {' '.join(argv)}\nwall {wall:.2f} s, exit {code}, "
               f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}\n\n")
    text.write("own time by package\n")
    for group, seconds in by_package(stats):
        if seconds >= 0.01:
            text.write(f"  {seconds:8.2f} s  {100 * seconds / wall:5.1f} %  {group}\n")
    for key in ("tottime", "cumulative"):
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats(key).print_stats(40)
        text.write(f"\nby {key}\n" + buf.getvalue().split("\n", 4)[-1])
    (out / f"{name}.txt").write_text(text.getvalue())
    return {"stage": name, "wall_s": round(wall, 2), "exit": code,
            "packages": by_package(stats)[:8]}


def main(args: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.perf.profile",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("stage", nargs="?", help=f"one of: {', '.join(STAGES)}")
    parser.add_argument("--args", default="", help="profile this forcekit command line instead")
    parser.add_argument("--out", type=Path, default=Path("perf_out/profile"))
    ns = parser.parse_args(args)
    os.environ.setdefault("FORCEKIT_CACHE", str(ns.out / "cache"))
    if ns.args:
        import shlex

        argv, name = shlex.split(ns.args), "command"
    elif ns.stage in STAGES:
        print(f"profile: preparing the input of {ns.stage} (cached in {ns.out / 'inputs'})",
              file=sys.stderr)
        argv, name = STAGES[ns.stage](ns.out / "inputs", ns.out), ns.stage
    else:
        parser.error(f"stage {ns.stage!r}: expected one of {', '.join(STAGES)} (or --args)")
    from core.body.loaders import load_body_model

    load_body_model("standin")  # built once into the cache, outside the profile
    res = profile(argv, ns.out, name)
    print((ns.out / f"{name}.txt").read_text().split("\nby tottime", 1)[0])
    print(f"wrote {ns.out / (name + '.prof')} and {ns.out / (name + '.txt')}", file=sys.stderr)
    return int(res["exit"] or 0)


if __name__ == "__main__":
    sys.exit(main())
