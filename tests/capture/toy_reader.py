"""A toy reader, one module registered on import: what a new format's reader needs
(the registry test adds it and expects it in ``forcekit inspect`` with no other
file touched)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from capture.readers.registry import Reader, register
from core.errors import SchemaError


class ToyReader(Reader):
    name = "toy"
    description = "toy pressure mat: one row of cell pressures (kPa) per frame"
    suffixes = (".toy",)
    stream_kind = "toy_mat"

    def open(self, path: Path) -> np.ndarray:
        rows = [line.split() for line in Path(path).read_text().splitlines() if line.strip()]
        if not rows or len({len(r) for r in rows}) != 1:
            raise SchemaError(path, None, "rows of equal length", f"{len(rows)} ragged rows")
        return np.array(rows, dtype=float)

    def inspect(self, path: Path) -> dict:
        v = self.open(path)
        return {"format": "toy_mat", "path": str(path), "frames": int(v.shape[0]),
                "cells": int(v.shape[1]), "peak_kpa": float(v.max())}


register(ToyReader())
