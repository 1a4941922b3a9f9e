"""Per-sequence (offline) or per-trial (online) scoring rows as columns, which every
metric of :mod:`benchmark.registry` aggregates, for the whole set or for a
bootstrap resample of it (an index array that may repeat rows)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Table:
    """rows : one dict per sequence or trial (numbers, bools, strings or None);
    motions : named sets of canonical motions for the diversity (APD) figures:
    name -> (pair distances (N, N) metres, groups (N,) action labels); the set
    ``"pred"`` is aligned with ``rows``, others (the data's own) need not be."""

    rows: list[dict]
    motions: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    _cols: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def all(self) -> np.ndarray:
        return np.arange(len(self.rows))

    def col(self, key: str) -> np.ndarray:
        """(N,) float64 column; None / missing -> NaN, bools -> 0 / 1."""
        if key not in self._cols:
            vals = [r.get(key) for r in self.rows]
            self._cols[key] = np.array([np.nan if v is None else float(v) for v in vals],
                                       dtype=np.float64)
        return self._cols[key]

    def labels(self, key: str) -> np.ndarray:
        """(N,) str column."""
        return np.array([str(r.get(key)) for r in self.rows])


def finite_mean(x: np.ndarray) -> np.ndarray:
    """Mean over the last axis of the finite entries; NaN where there are none.
    x : (..., N) -> (...)."""
    ok = np.isfinite(x)
    n = ok.sum(axis=-1)
    total = np.where(ok, x, 0.0).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, total / np.maximum(n, 1), np.nan)


def ratio(num: np.ndarray, den: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """``scale * sum(num) / sum(den)`` over the last axis, where both are finite; NaN
    if the denominator sums to 0. num, den : (..., N) -> (...)."""
    ok = np.isfinite(num) & np.isfinite(den)
    n = np.where(ok, num, 0.0).sum(axis=-1)
    d = np.where(ok, den, 0.0).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(d > 0, scale * n / np.where(d > 0, d, 1.0), np.nan)


def correlation(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Pearson r over the last axis of the entries where both are finite; NaN for
    fewer than 3 such entries or no spread. x, y : (..., N) -> (...)."""
    ok = np.isfinite(x) & np.isfinite(y)
    n = ok.sum(axis=-1)
    xs, ys = np.where(ok, x, 0.0), np.where(ok, y, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mx = xs.sum(-1) / np.maximum(n, 1)
        my = ys.sum(-1) / np.maximum(n, 1)
        dx = np.where(ok, x - mx[..., None], 0.0)
        dy = np.where(ok, y - my[..., None], 0.0)
        sxx, syy, sxy = (dx * dx).sum(-1), (dy * dy).sum(-1), (dx * dy).sum(-1)
        spread = (sxx > 1e-24 * np.maximum(1.0, mx ** 2)) & (syy > 1e-24 * np.maximum(1.0, my ** 2))
        return np.where((n >= 3) & spread, sxy / np.sqrt(sxx * syy), np.nan)
