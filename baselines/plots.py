"""The baselines' figures: a method's learning curve, and the FORCE paper's Figure 5
(horizontal centre-of-mass shift against resistance, a method beside the data)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from core.atomic_io import atomic_write_bytes
from core.optional import require


def _pyplot():
    mpl = require("matplotlib", "plots")
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return atomic_write_bytes(Path(out), buf.getvalue())


def plot_curve(curve: dict, title: str, out: str | Path) -> Path:
    """Train and validation loss (log scale) against training frames seen.

    curve : {"frames": [...], "train": [...], "val": [... or None]} as recorded by
    :func:`baselines.common.trainer.train_motion`.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    frames = np.asarray(curve["frames"], float)
    ax.plot(frames, curve["train"], "o-", ms=3, label="train (batches since last point)")
    val = [np.nan if v is None else v for v in curve.get("val", [])]
    if val and np.isfinite(val).any():
        ax.plot(frames, val, "s-", ms=3, label="validation split")
    ax.set_yscale("log")
    ax.set_xlabel("training frames seen")
    ax.set_ylabel("loss (normalised units)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return _save(fig, out)


def plot_com_resistance(series: dict[str, tuple[np.ndarray, np.ndarray]],
                        out: str | Path) -> Path:
    """The paper's Figure 5: per sequence or trial, the mean horizontal CoM shift (cm,
    towards the object) against the resistance (N), one colour per series with its
    least-squares line and Pearson r in the legend.

    series : label -> (resistance (N,) newtons, shift (N,) metres)
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for (label, (res, shift)), colour in zip(series.items(), plt.rcParams[
            "axes.prop_cycle"].by_key()["color"], strict=False):
        res, shift = np.asarray(res, float), 100 * np.asarray(shift, float)
        ok = np.isfinite(res) & np.isfinite(shift)
        res, shift = res[ok], shift[ok]
        r = pearson(res, shift)
        ax.scatter(res, shift, s=14, alpha=0.6, color=colour,
                   label=f"{label} (n={len(res)}, r={'–' if r is None else f'{r:.2f}'})")
        if len(res) > 1 and np.ptp(res) > 0:
            k, b = np.polyfit(res, shift, 1)
            xs = np.linspace(res.min(), res.max(), 2)
            ax.plot(xs, k * xs + b, color=colour, lw=1.5)
    ax.set_xlabel("resistance (N)")
    ax.set_ylabel("horizontal CoM shift towards the object (cm)")
    ax.set_title("Centre-of-mass shift against resistance (FORCE paper, Fig. 5)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _save(fig, out)


def pearson(a: np.ndarray, b: np.ndarray) -> float | None:
    """Pearson r of two (N,) arrays over the finite pairs (benchmark.table.correlation);
    None with fewer than 3 of them or no spread."""
    from benchmark.table import correlation

    r = float(correlation(np.asarray(a, float), np.asarray(b, float)))
    return None if np.isnan(r) else r
