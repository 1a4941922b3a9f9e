"""Benchmark submission NPZ: predictions any method can write, loaded without pickle.

One archive per submission. For every test sequence ``<seq>`` the method
writes its predicted joints; S samples per sequence allow best-of-N scoring.
Body-model parameters are optional and enable the mesh-based metrics.
"""

from __future__ import annotations

from schemas.npz_contract import Field, NpzContract

VERSION = "forcekit.submission/1"
PROTOCOLS = ("offline", "online")
MAX_SAMPLES = 64

CONTRACT = NpzContract(
    name="benchmark submission",
    version=VERSION,
    symbols={"P": (66, 72, 156), "S": tuple(range(1, MAX_SAMPLES + 1))},
    fields=[
        Field("schema_version", (), "str", "contract version", choices=(VERSION,)),
        Field("method", (), "str", "method name shown on the leaderboard"),
        Field("protocol", (), "str", "benchmark protocol", choices=PROTOCOLS),
        Field("joints/{seq}", ("S", "T", 22, 3), "float", "predicted 22 SMPL body joints, "
              "S samples", units="m", frame="world (y up, floor y=0)"),
        Field("poses/{seq}", ("S", "T", "P"), "float", "predicted body-model pose "
              "(optional, for mesh metrics)", units="rad", required=False),
        Field("trans/{seq}", ("S", "T", 3), "float", "predicted root translation "
              "(optional, with poses)", units="m", required=False),
    ],
)


def _has_sequences(data, file):
    from core.errors import SchemaError

    if not any(k.startswith("joints/") for k in data):
        return [SchemaError(file, "joints/<seq>", "at least one sequence's predicted joints",
                            "no 'joints/...' key")]
    return []


CONTRACT.checks.append(_has_sequences)
