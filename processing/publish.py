"""A processed dataset made ready to share, as library code (:func:`publish_dataset`):
splits with archives and the manifest, the first sequence exported to AMASS, USD and
BVH, the timeline and centre-of-mass plots, and a rendered video with its contact
sheet. Splits and exports are stages (skipped while up to date)."""

from __future__ import annotations

from pathlib import Path

from core.config import RunOptions
from core.errors import ConfigError
from core.runner import run_stage


def publish_dataset(data: Path, render_dir: Path, *, test_fraction: float = 0.25,
                    val_fraction: float = 0.25, formats: tuple[str, ...] = ("amass", "usd",
                                                                              "gltf", "bvh"),
                    render_stride: int = 4, render_size: tuple[int, int] = (320, 240)) -> dict:
    """Split ``data`` (a processed dataset folder), export its first sequence in
    ``formats``, plot and render it (``render_size`` width x height, every
    ``render_stride``-th frame, into ``render_dir``). Returns {"splits": run_splits'
    result, "exports": folder, "plots": folder, "video": path, "contact_sheet": path}."""
    from processing.export_stage import ExportConfig, ExportStage
    from processing.plots import com_table, plot_com_vs_resistance, plot_timeline
    from processing.render import RenderConfig, render_sequence
    from processing.sequence import load_sequence
    from processing.splits import SplitsConfig, run_splits

    data = Path(data)
    seqs = sorted((data / "sequences").glob("*.npz"))
    if not seqs:
        raise ConfigError(f"{data}: no processed sequences in {data / 'sequences'}")
    sp = run_splits(SplitsConfig(data=data, test_fraction=test_fraction,
                                 val_fraction=val_fraction))
    first = seqs[0]
    for fmt in formats:
        run_stage(ExportStage(), ExportConfig(format=fmt, data=first,
                                              run=RunOptions(progress=False)))
    plots = data / "reports" / "plots"
    plot_timeline(load_sequence(first), plots / f"{first.stem}_timeline.png")
    plot_com_vs_resistance(com_table(seqs), plots / "com_vs_resistance.png")
    video, sheet = render_sequence(load_sequence(first), RenderConfig(
        sequence=first, out=Path(render_dir) / f"{first.stem}.mp4", stride=render_stride,
        width=render_size[0], height=render_size[1], progress=False))
    return {"splits": sp, "exports": data / "exports", "plots": plots, "video": video,
            "contact_sheet": sheet}
