"""Benchmark inputs NPZ: what the offline protocol gives a method for one test sequence.

The inputs package of a split (``inputs/<split>/<sequence>.npz``, downloadable
while the split's ground truth stays hidden) holds exactly the offline
protocol's givens: the first frame's body (the pose the motion starts from),
the ground-truth control signals of every frame (root trajectory, object
motion, actions, contacts, resistance, the human force), the object's name,
the frame rate and count, and the body model with its shape. Body pose and
joints of any later frame are never in it.
"""

from __future__ import annotations

from schemas.npz_contract import Field, NpzContract

VERSION = "forcekit.inputs/1"
WORLD = "world (y up, floor y=0)"
BODY_MOTION_KEYS = ("poses", "joints", "contact_points")
"""Per-frame keys of a processed sequence that an inputs file never holds (the body's
motion, and where the hands touch: what a method is asked to produce)."""

CONTRACT = NpzContract(
    name="benchmark inputs (offline protocol)",
    version=VERSION,
    symbols={"P": (66, 72, 156)},
    fields=[
        Field("schema_version", (), "str", "contract version", choices=(VERSION,)),
        Field("sequence_id", (), "str", "test sequence name (the submission's key prefix)"),
        Field("fps", (), "float", "frame rate", units="Hz", value_range=(1.0, 1000.0)),
        Field("frames", (), "int", "frames to predict (T)", value_range=(1, 10**7)),
        Field("obj_id", (), "str", "object name (key of objects/objects.json)"),
        Field("body_model", (), "str", "body model id the scores use (name@hash)"),
        Field("gender", (), "str", "body model gender", choices=("neutral", "male", "female")),
        Field("betas", ("B",), "float", "shape coefficients (B = 0: the mean shape)"),
        Field("init_joints", (22, 3), "float", "the first frame's 22 body joints", units="m",
              frame=WORLD),
        Field("init_poses", ("P",), "float", "the first frame's body-model pose, axis-angle",
              units="rad"),
        Field("control/trans", ("T", 3), "float", "root translation (SMPL trans)", units="m",
              frame=WORLD),
        Field("control/root_orient", ("T", 3), "float", "root orientation, axis-angle",
              units="rad", frame=WORLD),
        Field("control/actions", ("T", 5), "float", "action channels idle/walk/carry/push/"
              "pull", value_range=(0.0, 1.0)),
        Field("control/obj_rot", ("T", 3), "float", "object rotation, object to world, "
              "axis-angle", units="rad", frame=WORLD),
        Field("control/obj_trans", ("T", 3), "float", "object position", units="m",
              frame=WORLD),
        Field("control/contacts", ("T", 2), "bool", "hand-object contact [left, right]"),
        Field("control/resistance", ("T",), "float", "resistance on contact frames, 0 "
              "elsewhere", units="N"),
        Field("control/human_force", ("T", 3), "float", "force the person applies to the "
              "object", units="N", frame=WORLD),
    ],
)
