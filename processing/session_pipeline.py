"""A raw session to processed sequences as library code: calibrate, sync, then the
four tracking stages (:func:`process_session`). Every step is a stage, so a second
call skips what is up to date and an interrupted one resumes. ``forcekit demo`` runs
it on its simulated session; a dataset builder's script can call it the same way."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

from capture.calibration.stage import CalibrateConfig, run_calibration
from capture.sync import SyncConfig, run_sync
from core.config import RunOptions
from processing.tracking.pipeline import TrackConfig, run_track


def process_session(session: Path, *, calibrate: CalibrateConfig | None = None,
                    sync: SyncConfig | None = None, track: TrackConfig | None = None,
                    run: RunOptions | None = None, on_step=None) -> dict:
    """Calibrate, sync and track ``session`` (each config's ``session`` is set to it; the
    defaults are those of the CLI commands). ``run`` replaces every step's run options
    when given. ``on_step(name, result)`` is called after each of ``calibrate``, ``sync``
    and ``track``. Returns {"calibrate": run_calibration's result, "sync": run_sync's,
    "track": run_track's, "seconds": {step: wall seconds}}."""
    session = Path(session)
    steps = [("calibrate", run_calibration, calibrate or CalibrateConfig(session=session)),
             ("sync", run_sync, sync or SyncConfig(session=session)),
             ("track", run_track, track or TrackConfig(session=session))]
    out: dict = {"seconds": {}}
    for name, step, cfg in steps:
        cfg = replace(cfg, session=session, **({"run": run} if run is not None else {}))
        t0 = time.perf_counter()
        out[name] = step(cfg)
        out["seconds"][name] = round(time.perf_counter() - t0, 3)
        if on_step:
            on_step(name, out[name])
    return out
