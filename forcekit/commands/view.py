"""``forcekit view``: look at processed sequences, datasets and submissions in a browser."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from core.config import option
from core.errors import ConfigError
from forcekit.cli import Command

ROW_FIGURES = ("mpjpe_cm", "mpjpe_root_relative_cm", "foot_slide_cm", "non_collision_pct",
               "penetration_cm", "jerk_m_s3", "contact_tp", "contact_fp", "contact_fn")


@dataclass
class ViewConfig:
    """Configuration of ``forcekit view``."""

    path: Path = option(help="a processed sequence .npz, a processed dataset folder, a "
                             "captured session folder (tracked: its takes), or (with "
                             "--compare) a submission .npz", positional=True)
    compare: Path | None = option(None, "processed dataset to compare a submission with "
                                        "(its ground truth)")
    split: str = option("test", "the split the submission was made for (--compare: its "
                                "per-sequence scores)")
    sequence: str | None = option(None, "the sequence to open first")
    port: int = option(8080, "port of the viewer's web page")
    host: str = option("127.0.0.1", "address to listen on (0.0.0.0: every interface)")
    seconds: float = option(0.0, "stop after this many seconds (0: run until Ctrl-C)")


def _scores(cfg: ViewConfig) -> dict[str, dict]:
    """Each sequence's row of the submission's scores (shown beside it)."""
    from benchmark.scoring import score_table

    _, table = score_table(cfg.path, cfg.compare, cfg.split)
    return {r["sequence"]: {k: r[k] for k in ROW_FIGURES if r.get(k) is not None}
            for r in table.rows}


def run(cfg: ViewConfig) -> int:
    from processing.viewer.app import Viewer
    from processing.viewer.session import session_source
    from processing.viewer.sources import comparison_source, sequence_source

    if not 0 < cfg.port < 65536:
        raise ConfigError(f"--port {cfg.port}: expected 1 to 65535")
    if cfg.compare is not None:
        names, load = comparison_source(cfg.path, cfg.compare, _scores(cfg))
    elif (Path(cfg.path) / "session.json").is_file():
        names, load = session_source(cfg.path)
    else:
        names, load = sequence_source(cfg.path)
    if cfg.sequence is not None:
        if cfg.sequence not in names:
            raise ConfigError(f"--sequence {cfg.sequence}: not among the {len(names)} "
                              f"sequences of {cfg.path}")
        names = [cfg.sequence] + [n for n in names if n != cfg.sequence]
    viewer = Viewer(names, load, cfg.host, cfg.port)
    print(f"forcekit view: {len(names)} sequence(s) at http://{cfg.host}:{cfg.port} "
          "(Ctrl-C stops)", flush=True)
    try:
        end = time.monotonic() + cfg.seconds if cfg.seconds > 0 else None
        while end is None or time.monotonic() < end:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.close()
    return 0


COMMANDS = [Command(("view",), ViewConfig, run,
                    "look at sequences, datasets and submissions in a browser (viser)")]
