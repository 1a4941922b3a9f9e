"""Benchmark submission NPZ: predictions any method can write, loaded without pickle.

One archive per submission. For every test sequence (offline protocol) or
trial (online protocol) ``<name>`` the method writes its predicted joints,
optionally with S samples as a leading axis (best-of-N scoring, diversity).
Body-model parameters enable the mesh-based metrics (non-collision,
penetration); the object's trajectory enables success and force feasibility.
Method metadata go under ``meta/`` (``meta/method`` and ``meta/protocol``
required, any other ``meta/*`` free).
"""

from __future__ import annotations

from core.errors import SchemaError
from schemas.npz_contract import Field, NpzContract

VERSION = "forcekit.submission/1"
PROTOCOLS = ("offline", "online")
MAX_SAMPLES = 64
META = "meta/"
WORLD = "world (y up, floor y=0)"


def _has_sequences(data, file):
    if not any(k.endswith("/joints") and not k.startswith(META) for k in data):
        return [SchemaError(file, "<sequence>/joints", "at least one sequence's joints",
                            "no '<sequence>/joints' key")]
    return []


CONTRACT = NpzContract(
    name="benchmark submission",
    version=VERSION,
    symbols={"P": (66, 72, 156), "S": tuple(range(1, MAX_SAMPLES + 1))},
    free_prefixes=(META,),
    fields=[
        Field("schema_version", (), "str", "contract version (optional)", choices=(VERSION,),
              required=False),
        Field("meta/method", (), "str", "method name shown on the leaderboard"),
        Field("meta/protocol", (), "str", "benchmark protocol", choices=PROTOCOLS),
        Field("{seq}/joints", ("S", "T", 22, 3), "float", "predicted 22 SMPL body joints "
              "(S samples, or (T, 22, 3) for one)", units="m", frame=WORLD,
              alt_shapes=(("T", 22, 3),)),
        Field("{seq}/poses", ("S", "T", "P"), "float", "SMPL(-H) axis-angle poses for mesh "
              "metrics (optional)", units="rad", required=False, alt_shapes=(("T", "P"),)),
        Field("{seq}/trans", ("S", "T", 3), "float", "SMPL root translation, with poses",
              units="m", frame=WORLD, required=False, alt_shapes=(("T", 3),)),
        Field("{seq}/betas", ("B",), "float", "shape coefficients of the body model, with "
              "poses (optional)", required=False, alt_shapes=(("S", "B"),)),
        Field("{seq}/obj_trans", ("S", "T", 3), "float", "object position the method "
              "produced (optional; online success, force feasibility)", units="m",
              frame=WORLD, required=False, alt_shapes=(("T", 3),)),
        Field("{seq}/obj_rot", ("S", "T", 3), "float", "object rotation, axis-angle "
              "(optional, with obj_trans)", units="rad", required=False,
              alt_shapes=(("T", 3),)),
    ],
    checks=[_has_sequences],
)
