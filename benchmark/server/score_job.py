"""The scoring subprocess: ``python -m benchmark.server.score_job SUB DATA SPLIT TOL OUT``.

Runs :func:`benchmark.scoring.score` under the CPU, memory and time limits the
worker sets, and writes only numbers to ``OUT`` (JSON). Exit codes: 0 scored;
3 the submission cannot be scored, whatever the scorer raised on a file that the
checker passed (``{"error": message}``); 4 out of memory; 5 (or anything else) a
failure of the server's own: its ground truth could not be loaded, or the disk.
"""

from __future__ import annotations

import math
import sys

from benchmark import registry

EXIT_FILE, EXIT_MEMORY, EXIT_SERVER = 3, 4, 5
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


def _preflight(data: str, sub: str, split: str) -> None:
    """Load what the server provides (the split's ground truth, the online trials, the
    object table) before touching the submission: a failure here is the server's."""
    from benchmark.checker import PROTOCOL_KEY, read_small_string
    from benchmark.data import Dataset
    from benchmark.scoring import protocol_targets
    from schemas.npz_contract import read_headers

    headers, _ = read_headers(sub, 2**40)
    protocol = read_small_string(sub, PROTOCOL_KEY, headers.get(PROTOCOL_KEY)) or "offline"
    dataset = Dataset(data)
    targets, _ = protocol_targets(dataset, protocol if protocol in ("offline", "online")
                                  else "offline", split)
    for seq in targets if isinstance(targets, list) else ():
        seq["joints"]
    dataset.object_table()


def main(argv: list[str]) -> int:
    """Exit 0 scored; 3 the file's fault (``{"error": ...}``); 4 out of memory; 5 the
    server's (ground truth, disk)."""
    sub, data, split, tol, out = argv
    import traceback

    from core.atomic_io import atomic_write_json
    from core.errors import SchemaError

    try:
        _preflight(data, sub, split)
    except MemoryError:
        return EXIT_MEMORY
    except Exception:  # noqa: BLE001 - whatever it is, the server's data or disk failed
        traceback.print_exc()
        return EXIT_SERVER
    try:
        from benchmark.scoring import score

        res = score(sub, data, split, float(tol))
    except SchemaError as exc:
        atomic_write_json(out, {"error": exc.message()})
        return EXIT_FILE
    except MemoryError:
        return EXIT_MEMORY
    except OSError:  # the disk, not the file: the file was read and checked before
        traceback.print_exc()
        return EXIT_SERVER
    except Exception as exc:  # noqa: BLE001 - the file passed the checker but not the scorer
        traceback.print_exc()
        atomic_write_json(out, {"error": "the scorer could not score this file "
                                f"({type(exc).__name__}: {exc})"})
        return EXIT_FILE
    atomic_write_json(out, {"scores": numbers_only(res), "seconds": res["seconds"]})
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
