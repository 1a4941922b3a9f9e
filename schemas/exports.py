"""What the toolkit's exports must look like to the tools that read them: an AMASS
``.npz`` (``poses`` (T, 156) SMPL-H axis-angle, ``trans`` (T, 3), ``betas``,
``gender``, ``mocap_framerate``; no ``schema_version``), a BVH file (``HIERARCHY``
then ``MOTION`` with as many frame lines as it declares) and a USD file (the
crate or text header). These are header and shape checks, cheap enough for
``forcekit validate``; the round-trip tests read the files with their own tools."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from core.errors import SchemaError

AMASS_KEYS = ("poses", "trans", "betas", "gender", "mocap_framerate")
USD_SUFFIXES = (".usd", ".usda", ".usdc")


def looks_like_amass(path: Path) -> bool:
    try:
        with np.load(path, allow_pickle=False) as z:
            return "schema_version" not in z.files and "mocap_framerate" in z.files
    except (OSError, ValueError, zipfile.BadZipFile, EOFError):
        return False


def validate_amass(path: Path) -> list[SchemaError]:
    errors = []
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in AMASS_KEYS if k not in z.files]
        errors += [SchemaError(path, k, "an AMASS key", "missing") for k in missing]
        if missing:
            return errors
        poses, trans = z["poses"], z["trans"]
        if poses.ndim != 2 or poses.shape[1] not in (156, 165):
            errors.append(SchemaError(path, "poses", "(T, 156) SMPL-H axis-angle (or 165)",
                                      str(poses.shape)))
        if trans.shape != (len(poses), 3):
            errors.append(SchemaError(path, "trans", f"({len(poses)}, 3)", str(trans.shape)))
        fps = float(z["mocap_framerate"])
        if not fps > 0:
            errors.append(SchemaError(path, "mocap_framerate", "> 0", str(fps)))
        for k in ("poses", "trans", "betas"):
            if not np.isfinite(z[k]).all():
                errors.append(SchemaError(path, k, "finite values", "NaN or inf"))
    return errors


def validate_bvh(path: Path) -> list[SchemaError]:
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    if not lines or lines[0].strip() != "HIERARCHY":
        return [SchemaError(path, None, "a BVH file starting with HIERARCHY",
                            repr(lines[0][:40]) if lines else "an empty file")]
    try:
        m = next(i for i, ln in enumerate(lines) if ln.strip() == "MOTION")
        frames = int(lines[m + 1].split(":")[1])
    except (StopIteration, IndexError, ValueError):
        return [SchemaError(path, "MOTION", "a MOTION section with 'Frames: N'", "none")]
    channels = sum(int(ln.split()[1]) for ln in lines[:m] if ln.strip().startswith("CHANNELS"))
    body = [ln for ln in lines[m + 3:] if ln.strip()]
    errors = []
    if len(body) != frames:
        errors.append(SchemaError(path, "MOTION", f"{frames} frame lines", str(len(body))))
    bad = next((i for i, ln in enumerate(body) if len(ln.split()) != channels), None)
    if bad is not None:
        errors.append(SchemaError(path, "MOTION", f"{channels} values per frame",
                                  str(len(body[bad].split())), frame=bad))
    return errors


def validate_usd(path: Path) -> list[SchemaError]:
    head = path.read_bytes()[:16]
    if head.startswith(b"PXR-USDC") or head.startswith(b"#usda"):
        return []
    return [SchemaError(path, None, "a USD file (crate 'PXR-USDC' or '#usda' header)",
                        repr(head[:8]))]
