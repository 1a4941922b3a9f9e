"""The baselines' figures: a method's learning curve, and the FORCE paper's Figure 5
(the centre of mass's lean against the load against resistance, a method beside the
data)."""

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


def plot_com_resistance(series: dict, out: str | Path) -> Path:
    """The paper's Figure 5, one panel per action: per sequence or trial whose object
    moved, the lean against the load (cm) against the resistance (N), one colour per
    series with its least-squares line; the legend gives the Pearson r on the same
    object (:func:`baselines.com_response.response`).

    series : label -> :class:`baselines.com_response.Series`
    """
    from baselines.com_response import ACTIONS, response

    plt = _pyplot()
    fig, axes = plt.subplots(1, len(ACTIONS), figsize=(13.5, 4.2))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for (label, s), colour in zip(series.items(), colours, strict=False):
        resp = response(s)
        for ax, act in zip(axes, ACTIONS, strict=True):
            res, lean = np.asarray(s.resistance, float), 100 * np.asarray(s.lean, float)
            ok = (np.asarray(s.action).astype(str) == act) & np.asarray(s.moved, bool) \
                & np.isfinite(res) & np.isfinite(lean)
            x, y = res[ok], lean[ok]
            if not len(x):
                continue
            r = resp[act]["r"]
            jitter = (np.random.default_rng(0).uniform(-1, 1, len(x)) * 0.01
                      * max(np.ptp(x), 1.0))  # repeated resistances stay visible
            ax.scatter(x + jitter, y, s=12, alpha=0.5, color=colour,
                       label=f"{label} (n={len(x)}, r={'–' if r is None else f'{r:.2f}'})")
            if len(x) > 1 and np.ptp(x) > 0:
                k, b = np.polyfit(x, y, 1)
                xs = np.linspace(x.min(), x.max(), 2)
                ax.plot(xs, k * xs + b, color=colour, lw=1.5)
    for ax, act in zip(axes, ACTIONS, strict=True):
        ax.set_title(act, fontsize=10)
        ax.set_xlabel("resistance (N)")
        ax.grid(alpha=0.3)
        if ax.has_data():
            ax.legend(fontsize=7, loc="best")
    axes[0].set_ylabel("CoM lean against the load (cm)")
    fig.suptitle("Centre-of-mass lean against resistance, objects that moved (FORCE paper, "
                 "Fig. 5; r on the same object)", fontsize=11)
    return _save(fig, out)


def pearson(a: np.ndarray, b: np.ndarray) -> float | None:
    """Pearson r of two (N,) arrays over the finite pairs (benchmark.table.correlation);
    None with fewer than 3 of them or no spread."""
    from benchmark.table import correlation

    r = float(correlation(np.asarray(a, float), np.asarray(b, float)))
    return None if np.isnan(r) else r
