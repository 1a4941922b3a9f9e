"""Reading processed sequences back, with the body model that made them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.body import BodyModel, load_body_model
from core.body.standin import STANDIN_NAME
from core.errors import BodyModelError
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
    """The body model recorded in the sequence (stand-in, or the SMPL files in
    ``FORCEKIT_BODY_MODELS``); an error if the model found is not the one recorded."""
    recorded = str(seq["body_model"])
    name, _, digest = recorded.partition("@")
    kind = "standin" if name == STANDIN_NAME else "auto"
    model = load_body_model(kind, str(seq["gender"]) if kind == "auto" else "neutral")
    if model.hash != digest:
        raise BodyModelError(f"{seq.path}: made with body model {recorded}, but the model "
                             f"available is {model.id} ({model.source})")
    return model
