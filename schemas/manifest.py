"""Dataset manifest (``manifest.json``): every released file with size and SHA-256."""

from __future__ import annotations

from pathlib import Path

from core.errors import SchemaError
from core.hashing import sha256_file
from schemas.json_contract import JsonContract

VERSION = "forcekit.manifest/1"


def _unique_paths(doc, file, base):
    errors, seen = [], {}
    for i, entry in enumerate(doc["files"]):
        if entry["path"] in seen:
            errors.append(SchemaError(file, f"files[{i}].path", "paths unique in the manifest",
                                      f"'{entry['path']}' again (as files[{seen[entry['path']]}])"))
        seen.setdefault(entry["path"], i)
    return errors


CONTRACT = JsonContract("manifest", VERSION, "manifest", checks=[_unique_paths])


def verify_files(doc: dict, file: str | Path, base: Path) -> list[SchemaError]:
    """Check every listed file under ``base`` exists with the listed size and hash."""
    errors = []
    for i, entry in enumerate(doc["files"]):
        path = base / entry["path"]
        key = f"files[{i}] ({entry['path']})"
        if not path.is_file():
            errors.append(SchemaError(file, key, "an existing file", "no such file"))
            continue
        size = path.stat().st_size
        if size != entry["size"]:
            errors.append(SchemaError(file, key, f"size {entry['size']} bytes", f"{size} bytes"))
            continue
        digest = sha256_file(path)
        if digest != entry["sha256"]:
            errors.append(SchemaError(file, key, f"sha256 {entry['sha256']}", digest))
    return errors
