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


def finite_mean(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else None


def ratio(num: np.ndarray, den: np.ndarray, scale: float = 1.0) -> float | None:
    """``scale * sum(num) / sum(den)`` over rows where both are finite; None if 0 / 0."""
    ok = np.isfinite(num) & np.isfinite(den)
    d = den[ok].sum()
    return float(scale * num[ok].sum() / d) if d > 0 else None
