"""``forcekit plot`` and ``forcekit render``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from core.atomic_io import atomic_write_json
from core.config import option
from core.errors import ConfigError
from forcekit.cli import Command
from processing import dataset
from processing.plots import com_table, plot_com_vs_resistance, plot_timeline
from processing.render import RenderConfig, render_sequence
from processing.sequence import load_sequence


@dataclass
class PlotConfig:
    """Configuration of ``forcekit plot``."""

    path: Path = option(help="a processed sequence .npz, or a dataset folder", positional=True)
    out: Path | None = option(None, "output folder (default: <dataset>/reports/plots)")
    timelines: bool = option(True, "for a dataset: also one timeline per sequence")


def run_plot(cfg: PlotConfig) -> int:
    src = Path(cfg.path)
    if src.is_file():
        out = Path(cfg.out or src.parent.parent / dataset.REPORTS / "plots")
        print(f"wrote {plot_timeline(load_sequence(src), out / f'{src.stem}_timeline.png')}")
        return 0
    paths = dataset.sequence_paths(src)
    if not paths:
        raise ConfigError(f"{src}: not a processed sequence or a dataset folder with sequences/")
    out = Path(cfg.out or src / dataset.REPORTS / "plots")
    if cfg.timelines:
        for p in paths:
            plot_timeline(load_sequence(p), out / f"{p.stem}_timeline.png")
        print(f"wrote {len(paths)} timelines to {out}")
    rows = com_table(paths)
    atomic_write_json(out / "com_vs_resistance.json", rows)
    print(f"wrote {plot_com_vs_resistance(rows, out / 'com_vs_resistance.png')} "
          f"({len(rows)} sequences; numbers in com_vs_resistance.json)")
    return 0


def run_render(cfg: RenderConfig) -> int:
    video, sheet = render_sequence(load_sequence(cfg.sequence), cfg)
    print(f"wrote {video} and {sheet}")
    return 0


COMMANDS = [
    Command(("plot",), PlotConfig, run_plot,
            "timeline of force / contacts / actions; dataset CoM shift against resistance"),
    Command(("render",), RenderConfig, run_render,
            "headless MP4 of body, object, force arrow and contacts, plus a PNG contact sheet"),
]
