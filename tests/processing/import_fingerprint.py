"""A fingerprint of an imported dataset folder, to compare one import with another
array by array without keeping (or redistributing) the arrays themselves.

Each sequence array is cut along its first axis into blocks of :data:`BLOCK` frames,
and every block is projected onto :data:`PROJECTIONS` fixed random vectors (seeded
by the key and the block's shape, so two imports use the same vectors). Two imports
whose arrays agree element by element within ``tol`` have projections that agree
within ``tol * sum(|w|)``: :func:`compare` never fails them. The price of that
guarantee is reach: a difference is seen once it moves a projection past the
bound, so a single joint coordinate off by 1 cm in a one-second block of 22 joints
is caught with probability 99.6 % (|w| > 0.32 on one of four vectors), and a block
of them all off by 1 mm almost surely. ``tol`` is 1e-6 in the array's units
(metres for positions), or four float32 steps at the reference array's largest
magnitude where that is more (1.2e-6 m at 5 m; 9e-5 N at 375 N), so that forces in
newtons get the same relative slack.

Integers, booleans, strings and the NaN pattern of float arrays are compared
exactly (by SHA-256). The provenance (it records the importer's commit) is left
out; ``extra/hand_distance`` is compared clipped at :data:`HAND_EXACT_M`, the
contact stage's ``off_m``, beyond which the importer stores a lower bound, not the
distance. The object meshes (``objects/*.ply``) are compared by their bytes.

Make a reference from an import (any code version)::

    .venv/bin/python -m tests.processing.import_fingerprint IMPORT_DIR OUT.npz
"""

from __future__ import annotations

import hashlib
import json
import sys
import zlib
from pathlib import Path

import numpy as np

BLOCK = 60
PROJECTIONS = 4
TOL = 1e-6
HAND_EXACT_M = 0.08
SKIP = {"provenance"}


def _weights(key: str, shape: tuple[int, ...]) -> np.ndarray:
    """(PROJECTIONS, prod(shape)) float64: the fixed random vectors for one block."""
    seed = zlib.crc32(f"{key}:{shape}".encode())
    return np.random.default_rng(seed).standard_normal((PROJECTIONS, int(np.prod(shape))))


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def array_fingerprint(key: str, x: np.ndarray) -> dict:
    """The fingerprint of one array: ``meta`` (shape, dtype, exact hashes, scale)
    and, for float arrays, ``proj`` ((blocks, PROJECTIONS) float32: each block of
    frames projected on its fixed vectors)."""
    meta = {"shape": list(x.shape), "dtype": x.dtype.str}
    if x.dtype.kind != "f":
        meta["sha256"] = _sha(np.ascontiguousarray(x).tobytes())
        return {"meta": meta}
    x = np.asarray(x, np.float64)
    if key == "extra/hand_distance":
        x = np.minimum(x, HAND_EXACT_M)
    nan = np.isnan(x)
    meta["nan_sha256"] = _sha(np.packbits(nan).tobytes())
    x = np.where(nan, 0.0, x)
    meta["scale"] = float(np.abs(x).max(initial=0.0))
    if x.size == 0:
        return {"meta": meta}
    rows = x.reshape(1, -1) if x.ndim == 0 else x.reshape(x.shape[0], -1)
    proj = [_weights(key, rows[s:s + BLOCK].shape) @ rows[s:s + BLOCK].ravel()
            for s in range(0, rows.shape[0], BLOCK)]
    return {"meta": meta, "proj": np.array(proj, np.float32).reshape(-1, PROJECTIONS)}


def _tolerance(tol: float, scale: float) -> float:
    """What an element may differ by: ``tol`` in the array's units, or four float32
    steps at the array's largest magnitude ``scale`` where that is more (forces in
    newtons)."""
    return max(tol, 4 * 2.0 ** -24 * scale)


def _bounds(key: str, shape: list[int]) -> np.ndarray:
    """(blocks, PROJECTIONS) float64: sum of |w| of each block's vectors, for an
    array of ``shape`` (what one unit of difference an element can move a
    projection)."""
    rows = (1, int(np.prod(shape))) if not shape else (shape[0], int(np.prod(shape[1:])))
    return np.array([np.abs(_weights(key, (min(BLOCK, rows[0] - s), rows[1]))).sum(axis=1)
                     for s in range(0, rows[0], BLOCK)]).reshape(-1, PROJECTIONS)


def fingerprint(root: Path) -> dict[str, np.ndarray]:
    """Fingerprint of an imported dataset folder ``root`` (its ``sequences/*.npz``
    and ``objects/*.ply``), as arrays for ``np.savez``: ``meta`` (a JSON string)
    and ``proj/<sequence>/<key>``."""
    root = Path(root)
    meta: dict = {"block": BLOCK, "projections": PROJECTIONS, "sequences": {},
                  "objects": {}}
    out: dict[str, np.ndarray] = {}
    for path in sorted((root / "sequences").glob("*.npz")):
        rows = meta["sequences"][path.stem] = {}
        with np.load(path, allow_pickle=False) as npz:
            for key in sorted(npz.files):
                if key in SKIP:
                    continue
                fp = array_fingerprint(key, npz[key])
                rows[key] = fp["meta"]
                if "proj" in fp:
                    out[f"proj/{path.stem}/{key}"] = fp["proj"]
    for path in sorted((root / "objects").glob("*.ply")):
        meta["objects"][path.name] = _sha(path.read_bytes())
    out["meta"] = np.array(json.dumps(meta, sort_keys=True))
    return out


def compare(reference: dict[str, np.ndarray], new: dict[str, np.ndarray],
            tol: float = TOL) -> list[str]:
    """Differences between two fingerprints, one line each (empty when they agree):
    the sequence and key, what was expected and what was found."""
    ref_meta = json.loads(str(reference["meta"]))
    new_meta = json.loads(str(new["meta"]))
    problems = []
    if ref_meta["objects"] != new_meta["objects"]:
        problems.append(f"objects/*.ply: expected {ref_meta['objects']}, "
                        f"found {new_meta['objects']}")
    ref_seqs, new_seqs = ref_meta["sequences"], new_meta["sequences"]
    if sorted(ref_seqs) != sorted(new_seqs):
        problems.append(f"sequences: expected {sorted(ref_seqs)}, found {sorted(new_seqs)}")
    for seq in sorted(set(ref_seqs) & set(new_seqs)):
        ref_keys, new_keys = ref_seqs[seq], new_seqs[seq]
        if sorted(ref_keys) != sorted(new_keys):
            problems.append(f"{seq}: keys expected {sorted(ref_keys)}, found {sorted(new_keys)}")
        for key in sorted(set(ref_keys) & set(new_keys)):
            a, b = ref_keys[key], new_keys[key]
            where = f"{seq}.npz:{key}"
            fields = [f for f in ("shape", "dtype") if a[f] != b[f]] or [
                f for f in ("sha256", "nan_sha256") if a.get(f) != b.get(f)]
            problems += [f"{where}: {f} expected {a.get(f)}, found {b.get(f)}" for f in fields]
            if fields or f"proj/{seq}/{key}" not in reference:
                continue
            pa = reference[f"proj/{seq}/{key}"].astype(np.float64)
            pb = new[f"proj/{seq}/{key}"].astype(np.float64)
            # float32 storage rounds a projection by up to 2^-24 of its size
            allowed = (_tolerance(tol, a["scale"]) * _bounds(key, a["shape"])
                       + 2.0 ** -23 * np.maximum(np.abs(pa), np.abs(pb)))
            off = np.abs(pa - pb) - allowed
            if off.max() > 0:
                i = np.unravel_index(off.argmax(), off.shape)
                problems.append(
                    f"{where}: frames {i[0] * BLOCK}-{(i[0] + 1) * BLOCK - 1} differ by "
                    f"more than {_tolerance(tol, a['scale']):.3g} an element (projection "
                    f"{pa[i]:.9g} expected, {pb[i]:.9g} found, {allowed[i]:.3g} allowed)")
    return problems


def load(path: Path) -> dict[str, np.ndarray]:
    """A fingerprint written by :func:`main` (``np.savez_compressed``)."""
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[-1].strip(), file=sys.stderr)
        return 2
    root, out = Path(argv[0]), Path(argv[1])
    if not any((root / "sequences").glob("*.npz")):
        print(f"{root / 'sequences'}: expected an imported dataset's sequences (*.npz), "
              "found none", file=sys.stderr)
        return 2
    fp = fingerprint(root)
    tmp = out.with_name(out.name + ".tmp.npz")
    np.savez_compressed(tmp, **fp)
    tmp.replace(out)
    n = len(json.loads(str(fp["meta"]))["sequences"])
    print(f"fingerprint of {n} sequences: {out} ({out.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
