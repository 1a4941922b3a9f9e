"""Versioned data contracts and their validators.

| kind | file | version |
|---|---|---|
| ``processed`` | processed sequence ``.npz`` | ``forcekit.processed/1`` |
| ``submission`` | benchmark submission ``.npz`` | ``forcekit.submission/1`` |
| ``session`` | raw session folder (``session.json``) | ``forcekit.raw_session/1`` |
| ``take`` | ``take.json`` in a take folder | ``forcekit.take/1`` |
| ``rig`` | ``rig.json`` | ``forcekit.rig/1`` |
| ``manifest`` | ``manifest.json`` | ``forcekit.manifest/1`` |
| ``dataset`` | processed dataset folder (its ``manifest.json``) | ``forcekit.manifest/1`` |
| ``amass`` | AMASS export ``.npz`` | AMASS keys (:mod:`schemas.exports`) |
| ``bvh`` | BVH export | ``HIERARCHY`` / ``MOTION`` |
| ``usd`` | USD export (``.usd``, ``.usda``, ``.usdc``) | crate or text header |

:func:`validate_path` detects the kind of a path and returns every
violation; :func:`ensure_valid` raises the first.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from core.errors import ConfigError, SchemaError
from schemas import exports, manifest, processed, raw_session, rig, submission

KINDS = ("processed", "submission", "session", "take", "rig", "manifest", "dataset", "amass",
         "bvh", "usd")
_JSON_BY_VERSION = {
    rig.VERSION: "rig", manifest.VERSION: "manifest",
    raw_session.VERSION: "session", raw_session.TAKE_VERSION: "take",
}
_JSON_BY_NAME = {"rig.json": "rig", "manifest.json": "manifest",
                 raw_session.SESSION_FILE: "session", raw_session.TAKE_FILE: "take"}


def _npz_version(path: Path) -> str | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            if "schema_version" in z.files:
                return str(z["schema_version"])
            if "meta/protocol" in z.files or any(k.endswith("/joints") for k in z.files):
                return submission.VERSION
    except (OSError, ValueError, zipfile.BadZipFile, EOFError):
        return None
    return None


def detect_kind(path: str | Path) -> str:
    """The contract kind of ``path`` (see the module table)."""
    path = Path(path)
    if path.is_dir():
        if (path / raw_session.SESSION_FILE).exists():
            return "session"
        if (path / raw_session.TAKE_FILE).exists():
            return "take"
        if (path / "manifest.json").exists():
            return "dataset"
        raise SchemaError(path, None, "a raw session folder (session.json), a take folder "
                          "(take.json) or a processed dataset folder (manifest.json)",
                          "a folder with none of them")
    if not path.exists():
        raise SchemaError(path, None, "an existing file or folder", "no such file or folder")
    if path.suffix.lower() == ".bvh":
        return "bvh"
    if path.suffix.lower() in exports.USD_SUFFIXES:
        return "usd"
    if path.suffix == ".npz":
        if exports.looks_like_amass(path):
            return "amass"
        version = _npz_version(path)
        return "submission" if version == submission.VERSION else "processed"
    if path.suffix == ".json":
        try:
            version = json.loads(path.read_text(encoding="utf-8")).get("schema_version")
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            version = None
        kind = _JSON_BY_VERSION.get(version) or _JSON_BY_NAME.get(path.name)
        if kind:
            return kind
        raise SchemaError(path, "schema_version", "one of " + ", ".join(_JSON_BY_VERSION),
                          repr(version))
    raise SchemaError(path, None, "one of the kinds forcekit writes: " + ", ".join(KINDS)
                      + " (a .npz, .json, .bvh, .usd file or a session, take or dataset "
                      "folder)", f"'{path.suffix or path.name}'")


def validate_path(path: str | Path, kind: str | None = None,
                  verify_files: bool = False) -> tuple[str, list[SchemaError]]:
    """Validate ``path`` as ``kind`` (detected when ``None``).

    Returns the kind and the list of violations (empty when valid).
    ``verify_files`` also checks sizes and hashes of a manifest's files.
    """
    path = Path(path)
    if kind is None:
        try:
            kind = detect_kind(path)
        except SchemaError as err:
            return "unknown", [err]
    if kind not in KINDS:
        raise ConfigError(f"kind must be one of {KINDS}, got {kind!r}")
    if kind == "processed":
        return kind, processed.CONTRACT.validate_file(path)
    if kind == "submission":
        return kind, submission.CONTRACT.validate_file(path)
    if kind == "session":
        return kind, raw_session.validate_session(path)
    if kind == "take":
        return kind, raw_session.validate_take(path if path.is_dir() else path.parent, set())
    if kind == "rig":
        return kind, rig.CONTRACT.validate_file(path)
    if kind == "amass":
        return kind, exports.validate_amass(path)
    if kind == "bvh":
        return kind, exports.validate_bvh(path)
    if kind == "usd":
        return kind, exports.validate_usd(path)
    if kind == "dataset":
        path = path / "manifest.json" if path.is_dir() else path
    errors = manifest.CONTRACT.validate_file(path)
    if verify_files and not errors:
        doc = json.loads(path.read_text(encoding="utf-8"))
        errors = manifest.verify_files(doc, path, path.parent)
    return kind, errors


def ensure_valid(path: str | Path, kind: str | None = None) -> str:
    """Raise the first :class:`SchemaError` of ``path``; return its kind when valid."""
    kind, errors = validate_path(path, kind)
    if errors:
        raise errors[0]
    return kind
