"""What a path opens in the viewer: the names to pick from and how to load each."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from core.errors import ConfigError
from processing import dataset
from processing.sequence import load_sequence
from processing.viewer.scene import Scene, comparison_scene, sequence_scene
from schemas import submission

Source = tuple[list[str], Callable[[str], Scene]]


def sequence_source(path: str | Path) -> Source:
    """A processed sequence (.npz) or a processed dataset folder (every sequence)."""
    path = Path(path)
    if path.is_file():
        files = {path.stem: path}
    elif path.is_dir():
        files = {p.stem: p for p in dataset.sequence_paths(path)}
    else:
        raise ConfigError(f"{path}: no such file or folder (expected a processed sequence "
                          ".npz or a processed dataset folder)")
    if not files:
        raise ConfigError(f"{path}: no processed sequences in sequences/")
    return sorted(files), lambda name: sequence_scene(load_sequence(files[name]))


def _best_sample(arr: np.ndarray | None, ndim: int, index: int) -> np.ndarray | None:
    if arr is None:
        return None
    a = np.asarray(arr, dtype=np.float64)
    return a[index] if a.ndim == ndim + 1 else a


def comparison_source(sub_path: str | Path, gt_root: str | Path,
                      metrics: dict[str, dict] | None = None) -> Source:
    """A submission (.npz) beside the ground truth in the processed dataset ``gt_root``:
    the sequences both hold, the best sample of each (lowest MPJPE); ``metrics``: per
    sequence, the figures the side panel lists."""
    data, errors = submission.CONTRACT.load(sub_path)
    if errors:
        raise errors[0]
    gt_files = {p.stem: p for p in dataset.sequence_paths(gt_root)}
    names = sorted({k.split("/")[0] for k in data if k.endswith("/joints")} & set(gt_files))
    if not names:
        raise ConfigError(f"{sub_path}: no sequence of {gt_root} in this submission (expected "
                          "'<sequence>/joints' keys for sequences under sequences/)")

    def load(name: str) -> Scene:
        seq = load_sequence(gt_files[name])
        pred = np.asarray(data[f"{name}/joints"], dtype=np.float64)
        pred = pred[None] if pred.ndim == 3 else pred
        gt = np.asarray(seq["joints"], np.float64)
        best = int(np.argmin(np.linalg.norm(pred - gt, axis=-1).mean(axis=(1, 2))))
        return comparison_scene(seq, pred[best], _best_sample(data.get(f"{name}/poses"), 2, best),
                                _best_sample(data.get(f"{name}/trans"), 2, best),
                                (metrics or {}).get(name))

    return names, load
