"""A picture of a calibrated rig: camera frusta and board views over the floor."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from capture.calibration.board import Board
from capture.camera_model import pose_from_json
from core.atomic_io import atomic_path
from core.optional import require


def plot_rig(rig: dict, board_poses: dict[str, np.ndarray], board: Board, out: Path,
             frustum_m: float = 0.4) -> Path:
    """Top and side views (world: metres, +y up) of every camera's colour frustum and
    the board's positions; returns the PNG path."""
    mpl = require("matplotlib", "plotting the rig")
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
    views = (("top view (x, z)", 0, 2), ("side view (x, y)", 0, 1))
    w, h = board.squares[0] * board.square_m, board.squares[1] * board.square_m
    outline = np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0], [0, 0, 0.0]])
    for ax, (title, a, b) in zip(axes, views, strict=True):
        placed: list[np.ndarray] = []  # label anchors of this view
        ax.axhline(0.0, color="#999999", lw=0.8) if b == 1 else None
        for pose in board_poses.values():
            p = outline @ pose[:3, :3].T + pose[:3, 3]
            ax.plot(p[:, a], p[:, b], color="#c49a00", lw=0.6, alpha=0.6)
        for cam in rig["cameras"]:
            m = pose_from_json(cam["world_from_camera"])
            c = cam["color"]
            corners = np.array([[(u - c["cx"]) / c["fx"], (v - c["cy"]) / c["fy"], 1.0]
                                for u, v in ((0, 0), (c["width"], 0), (c["width"], c["height"]),
                                             (0, c["height"]))]) * frustum_m
            world = corners @ m[:3, :3].T + m[:3, 3]
            o = m[:3, 3]
            for p in world:
                ax.plot([o[a], p[a]], [o[b], p[b]], color="#1f77b4", lw=0.8)
            ring = np.vstack([world, world[:1]])
            ax.plot(ring[:, a], ring[:, b], color="#1f77b4", lw=0.8)
            # cameras that line up in this view (front and back ones in the side view)
            # get their labels stacked, not printed over each other
            near = sum(np.linalg.norm(q - o[[a, b]]) < 0.35 for q in placed)
            placed.append(o[[a, b]])
            ax.annotate(cam["serial"][-4:], (o[a], o[b]), xytext=(3, 3 + 11 * near),
                        textcoords="offset points", fontsize=8)
        ax.set_title(title)
        ax.set_aspect("equal")
        ax.set_xlabel(["x", "y", "z"][a] + " (m)")
        ax.set_ylabel(["x", "y", "z"][b] + " (m)")
        ax.grid(alpha=0.3)
    fig.suptitle(f"{len(rig['cameras'])} cameras, {len(board_poses)} board views")
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return Path(out)
