"""Per-sequence (offline) or per-trial (online) scoring rows as columns, which every
metric of :mod:`benchmark.registry` aggregates, for the whole set or for a
bootstrap resample of it (an index array that may repeat rows)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.atomic_io import atomic_save_npz
from core.errors import SchemaError

ROWS_FORMAT = "forcekit-scoring-rows/1"
"""``format`` of a saved table (:func:`save_table`)"""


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


def _plain(v):
    """A row value as JSON: numpy scalars as Python numbers; NaN as None."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


def save_table(table: Table, path: str | Path, meta: dict[str, str]) -> Path:
    """Write a scored submission's rows (and its motions' pair distances) to ``path``
    (.npz, atomically), so that it can be paired with another submission later
    without the first one (:func:`benchmark.scoring.compare` reads either).

    meta : str -> str, at least ``protocol``, ``split``, ``method``,
    ``targets_sha256`` (the ground truth it was scored on) and ``metrics_version``;
    stored as ``meta/<key>``. Rows are JSON (``rows``); the motions aligned with the
    rows (one per row: the submission's, which the metrics pair) as
    ``motions/<name>/dist`` (N, N) float64 m and ``motions/<name>/groups`` (N,) str. A
    set of another size is the data's own (online: every train sequence, 278 for the
    full release) and is left out: it is the same for every submission and only
    summaries read it."""
    arrays = {"format": ROWS_FORMAT,
              "rows": json.dumps([{k: _plain(v) for k, v in r.items()} for r in table.rows])}
    arrays.update({f"meta/{k}": str(v) for k, v in meta.items()})
    for name, (dist, groups) in table.motions.items():
        if len(groups) != len(table.rows):
            continue
        arrays[f"motions/{name}/dist"] = np.asarray(dist, dtype=np.float64)
        arrays[f"motions/{name}/groups"] = np.asarray(groups).astype(str)
    return atomic_save_npz(path, arrays)


def is_table_file(path: str | Path) -> bool:
    """Whether ``path`` is an .npz written by :func:`save_table` (not a submission)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return "format" in z.files and str(z["format"]).startswith("forcekit-scoring-rows/")
    except (OSError, ValueError):
        return False


def load_table(path: str | Path) -> tuple[Table, dict[str, str]]:
    """(the Table, its meta) from a file of :func:`save_table`; a SchemaError names
    the key that is missing or malformed."""
    path = Path(path)
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise SchemaError(path, None, "an .npz of scoring rows", f"unreadable: {err}") from err
    with z:
        fmt = str(z["format"]) if "format" in z.files else None
        if fmt != ROWS_FORMAT:
            raise SchemaError(path, "format", ROWS_FORMAT, repr(fmt))
        try:
            rows = json.loads(str(z["rows"])) if "rows" in z.files else None
        except ValueError as err:
            raise SchemaError(path, "rows", "a JSON list of row objects", str(err)) from err
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise SchemaError(path, "rows", "a JSON list of row objects", type(rows).__name__)
        meta = {k[5:]: str(z[k]) for k in z.files if k.startswith("meta/")}
        motions = {}
        for k in z.files:
            if k.startswith("motions/") and k.endswith("/dist"):
                name = k[len("motions/"):-len("/dist")]
                dist = np.asarray(z[k], dtype=np.float64)
                gk = f"motions/{name}/groups"
                if gk not in z.files:
                    raise SchemaError(path, gk, "the motions' action labels", "missing")
                groups = np.asarray(z[gk]).astype(str)
                if dist.ndim != 2 or dist.shape != (len(groups), len(groups)):
                    raise SchemaError(path, k, f"({len(groups)}, {len(groups)}) distances",
                                      str(dist.shape))
                motions[name] = (dist, groups)
    return Table(rows, motions), meta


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
