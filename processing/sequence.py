"""Reading processed sequences back, with the body model that made them."""

from __future__ import annotations

from pathlib import Path

from core.body import BodyModel
from core.body.loaders import load_body_model_by_id
from core.mesh import ObjectMesh
from schemas.processed import ProcessedSequence

Sequence = ProcessedSequence


def load_sequence(path: str | Path) -> Sequence:
    """Read a processed sequence and check it against its contract (raises SchemaError)."""
    return ProcessedSequence.load(path)


def object_mesh_for(seq: Sequence) -> ObjectMesh:
    """The sequence's object mesh from its dataset's ``objects/`` folder."""
    path = seq.path.parent.parent / "objects" / f"{seq['obj_id']}.ply"
    return ObjectMesh.load(path, str(seq["obj_id"]))


def body_model_for(seq: Sequence) -> BodyModel:
    """The body model recorded in the sequence (see :func:`load_body_model_by_id`)."""
    return load_body_model_by_id(str(seq["body_model"]), str(seq["gender"]), seq.path)
