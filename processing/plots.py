"""Plots: a per-sequence timeline of the labels, and the FORCE paper's dataset
analysis of horizontal centre-of-mass shift against resistance.

Centre-of-mass shift (cm): on every interaction frame, the horizontal offset
of the whole-body centre of mass (de Leva segments, ``extra/com``) from the
midpoint of the ankles, projected on the horizontal direction from the
pelvis to the object; positive is a lean towards the object. Each sequence
contributes its mean over interaction frames (carry / push / pull channel
above 0.5; for failed attempts, which never move the object, the contact frames).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.atomic_io import atomic_write_bytes
from core.optional import require
from processing.kinematics import horizontal
from processing.sequence import Sequence, load_sequence
from schemas.processed import ACTION_NAMES

ACTION_COLOURS = ("#9e9e9e", "#4caf50", "#2196f3", "#ff9800", "#e91e63")


def pyplot():
    """matplotlib.pyplot on the headless Agg backend."""
    mpl = require("matplotlib", "plots")
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, out: Path) -> Path:
    """Write ``fig`` atomically (format from the suffix) and close it."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format=out.suffix.lstrip(".") or "png", dpi=110, bbox_inches="tight")
    pyplot().close(fig)
    return atomic_write_bytes(out, buf.getvalue())


def plot_timeline(seq: Sequence, out: str | Path) -> Path:
    """Force, resistance, contacts and action channels over time (PNG/SVG/PDF)."""
    plt = pyplot()
    t = np.arange(seq.frames) / seq.fps
    fig, axes = plt.subplots(3, 1, figsize=(10, 6.5), sharex=True,
                             gridspec_kw={"height_ratios": [2.2, 0.8, 1.4]})
    f = np.linalg.norm(seq["human_force"], axis=1)
    axes[0].plot(t, f, color="#d32f2f", label="|human force|")
    axes[0].plot(t, seq["resistance"], color="#455a64", ls="--", label="resistance")
    axes[0].set_ylabel("N")
    axes[0].legend(loc="upper right")
    axes[0].set_title(f"{seq.name}: {seq['obj_id']} + {float(seq['added_mass_kg']):g} kg, "
                      f"{seq['outcome']}, hands {seq['hand_mode']}")
    c = seq["contacts"]
    axes[1].fill_between(t, 1.1, 1.9, where=c[:, 0], color="#1976d2", step="mid", label="left")
    axes[1].fill_between(t, 0.1, 0.9, where=c[:, 1], color="#388e3c", step="mid", label="right")
    axes[1].set_yticks([0.5, 1.5], ["right", "left"])
    axes[1].set_ylim(0, 2)
    axes[1].set_ylabel("contact")
    axes[2].stackplot(t, seq["actions"].T, labels=ACTION_NAMES, colors=ACTION_COLOURS)
    axes[2].set_ylim(0, 1)
    axes[2].set_ylabel("action")
    axes[2].set_xlabel("time (s)")
    axes[2].legend(loc="upper right", ncol=5, fontsize=8)
    return save_figure(fig, Path(out))


def com_shift(seq: Sequence) -> float | None:
    """Mean horizontal CoM shift towards the object (m) over interaction frames."""
    if "extra/com" not in seq.data:
        return None
    active = seq["actions"][:, 2:].sum(axis=1) > 0.5
    if not active.any():  # a failed attempt never moves the object: use its contact frames
        active = seq["contacts"].any(axis=1)
    if not active.any():
        return None
    com = seq["extra/com"][active].astype(np.float64)
    j = seq["joints"][active].astype(np.float64)
    base = 0.5 * (j[:, 7] + j[:, 8])
    u = horizontal(seq["obj_trans"][active] - j[:, 0])
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
    return float(np.mean(np.einsum("ti,ti->t", horizontal(com - base), u)))


def com_table(paths: list[Path]) -> list[dict]:
    """Per sequence: resistance (N), CoM shift (m), action class, outcome."""
    rows = []
    for p in paths:
        seq = load_sequence(p)
        shift = com_shift(seq)
        if shift is None:
            continue
        act = seq["actions"][:, 2:].sum(axis=0)
        action = ACTION_NAMES[2 + int(np.argmax(act))]
        if act.max() < 1e-3:  # never moved: carry if the force points up, else push
            action = "carry" if abs(seq["human_force"][:, 1]).max() > 0 else "push"
        rows.append({"sequence": seq.name, "resistance_N": float(seq["resistance"].max()),
                     "com_shift_m": shift, "action": action,
                     "outcome": str(seq["outcome"])})
    return rows


def plot_com_vs_resistance(rows: list[dict], out: str | Path) -> Path:
    """Scatter of CoM shift (cm) against resistance (N) per action, with least-squares
    lines and Pearson r in the legend."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 5))
    for action, colour in zip(ACTION_NAMES[2:], ACTION_COLOURS[2:], strict=True):
        sel = [r for r in rows if r["action"] == action]
        if not sel:
            continue
        x = np.array([r["resistance_N"] for r in sel])
        y = 100 * np.array([r["com_shift_m"] for r in sel])
        label = f"{action} (n={len(sel)})"
        if len(sel) >= 3 and np.ptp(x) > 0:
            k, b = np.polyfit(x, y, 1)
            r = np.corrcoef(x, y)[0, 1]
            xs = np.linspace(x.min(), x.max(), 10)
            ax.plot(xs, k * xs + b, color=colour, lw=1)
            label += f", r = {r:.2f}"
        failed = np.array([r["outcome"] == "failed" for r in sel])
        ax.scatter(x[~failed], y[~failed], color=colour, label=label)
        if failed.any():
            ax.scatter(x[failed], y[failed], color=colour, marker="x")
    ax.axhline(0, color="#bdbdbd", lw=0.8)
    ax.set_xlabel("resistance (N)")
    ax.set_ylabel("horizontal CoM shift towards the object (cm)")
    ax.set_title("Centre-of-mass shift against resistance (x: failed attempts)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    return save_figure(fig, Path(out))
