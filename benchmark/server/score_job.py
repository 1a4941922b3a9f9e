"""The scoring subprocess: ``python -m benchmark.server.score_job SUB DATA SPLIT TOL OUT``.

Runs :func:`benchmark.scoring.score` under the CPU, memory and time limits the
worker sets, and writes only numbers to ``OUT`` (JSON). Exit codes: 0 scored;
3 the submission cannot be scored (``{"error": message}``); 4 out of memory;
anything else is a server-side failure.
"""

from __future__ import annotations

import math
import sys

from benchmark import registry

SUMMARY_KEYS = (*registry.keys(), "sequences")
"""The figures a score keeps (aggregates only: no per-sequence rows of a hidden split)."""
BREAKDOWN_GROUPS = ("carry", "push", "pull")


def _number(v):
    if isinstance(v, bool) or v is None:
        return None if v is None else float(v)
    if isinstance(v, int | float) and math.isfinite(float(v)):
        return float(v)
    return None


def numbers_only(res: dict) -> dict:
    """The aggregate figures of a scoring result, as numbers (or None) and nothing else."""
    out = {k: _number(res.get(k)) for k in SUMMARY_KEYS if k in res}
    for k in SUMMARY_KEYS:
        ci = res.get(f"{k}_ci95")
        if isinstance(ci, list | tuple) and len(ci) == 2:
            lo, hi = _number(ci[0]), _number(ci[1])
            if lo is not None and hi is not None:
                out[f"{k}_ci95"] = [lo, hi]
    ds = res.get("dataset")
    if isinstance(ds, dict):
        out["dataset"] = {k: _number(ds.get(k)) for k in SUMMARY_KEYS if k in ds}
    pa = res.get("per_action")
    if isinstance(pa, dict):
        out["per_action"] = {a: {k: _number(v) for k, v in pa[a].items()
                                 if isinstance(k, str) and k.isidentifier()}
                             for a in BREAKDOWN_GROUPS if isinstance(pa.get(a), dict)}
    return out


def main(argv: list[str]) -> int:
    sub, data, split, tol, out = argv
    from core.atomic_io import atomic_write_json
    from core.errors import SchemaError

    try:
        from benchmark.scoring import score

        res = score(sub, data, split, float(tol))
    except SchemaError as exc:
        atomic_write_json(out, {"error": exc.message()})
        return 3
    except MemoryError:
        return 4
    atomic_write_json(out, {"scores": numbers_only(res), "seconds": res["seconds"]})
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
