"""SMPL-family body models: loading, linear blend skinning, the stand-in body."""

from core.body.loaders import find_body_model, load_body_model, load_model_file
from core.body.model import BodyModel, BodyOutput
from core.body.skeleton import BODY_JOINT_NAMES, SMPL_PARENTS, SMPLH_JOINT_NAMES, SMPLH_PARENTS

__all__ = [
    "BODY_JOINT_NAMES",
    "SMPLH_JOINT_NAMES",
    "SMPLH_PARENTS",
    "SMPL_PARENTS",
    "BodyModel",
    "BodyOutput",
    "find_body_model",
    "load_body_model",
    "load_model_file",
]
