"""Reading processed sequences back, with the body model that made them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.body import BodyModel
from core.body.loaders import load_body_model_by_id
from schemas import processed


@dataclass
class Sequence:
    """A processed sequence (arrays as stored; see ``schemas/processed.py``)."""

    path: Path
    data: dict[str, np.ndarray]

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key]

    @property
    def name(self) -> str:
        return str(self.data["sequence_id"])

    @property
    def frames(self) -> int:
        return int(self.data["joints"].shape[0])

    @property
    def fps(self) -> float:
        return float(self.data["fps"])


def load_sequence(path: str | Path) -> Sequence:
    """Read a processed sequence and check it against its contract (raises SchemaError)."""
    path = Path(path)
    data, errors = processed.CONTRACT.load(path)
    errors = errors or processed.CONTRACT.validate(data, str(path))
    if errors:
        raise errors[0]
    return Sequence(path, data)


def body_model_for(seq: Sequence) -> BodyModel:
    """The body model recorded in the sequence (see :func:`load_body_model_by_id`)."""
    return load_body_model_by_id(str(seq["body_model"]), str(seq["gender"]), seq.path)
