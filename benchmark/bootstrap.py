"""95 % bootstrap intervals of every metric, and paired differences between two
submissions scored on the same sequences or trials.

Rows (test sequences offline, trials online) are resampled with replacement
``resamples`` times (1,000) from a seeded generator; each metric is recomputed on
every resample and the interval is the 2.5th to 97.5th percentile of the
recomputed values (resamples where the metric is undefined are left out). A
paired comparison resamples the same rows for both submissions and takes the
difference of their figures, so the variation between sequences that both share
cancels.
"""

from __future__ import annotations

import numpy as np

from benchmark.registry import Metric
from benchmark.table import Table
from core.errors import ConfigError

RESAMPLES = 1000
SEED = 0


def resample_indices(n: int, resamples: int = RESAMPLES, seed: int = SEED) -> np.ndarray:
    """(resamples, n) int row indices drawn with replacement."""
    return np.random.default_rng(seed).integers(0, n, size=(resamples, n))


def _interval(values: np.ndarray) -> list[float] | None:
    v = values[np.isfinite(values)]
    if v.size < 2:
        return None
    lo, hi = np.percentile(v, [2.5, 97.5])
    return [float(lo), float(hi)]


def intervals(table: Table, metrics: tuple[Metric, ...], resamples: int = RESAMPLES,
              seed: int = SEED) -> dict[str, list[float] | None]:
    """``{key: [low, high]}`` 95 % intervals of each metric over resampled rows."""
    if len(table) == 0:
        return {m.key: None for m in metrics}
    idx = resample_indices(len(table), resamples, seed)
    return {m.key: _interval(m.batch(table, idx)) for m in metrics}


def paired(a: Table, b: Table, metrics: tuple[Metric, ...], resamples: int = RESAMPLES,
           seed: int = SEED) -> dict[str, dict]:
    """Per metric: A's and B's figures, their difference (A - B) and its 95 % interval.

    ``a`` and ``b`` must hold the same rows in the same order (one per sequence or
    trial)."""
    if len(a) != len(b):
        raise ConfigError(f"a paired comparison needs the same rows: {len(a)} vs {len(b)}")
    idx = resample_indices(len(a), resamples, seed)
    out = {}
    for m in metrics:
        va, vb = m.compute(a), m.compute(b)
        out[m.key] = {"a": va, "b": vb,
                      "difference": None if va is None or vb is None else va - vb,
                      "ci95": _interval(m.batch(a, idx) - m.batch(b, idx))}
    return out
