"""Which files of the processed dataset a split's download offers.

A split offers its archive (``archives/<split>.tar.gz``), its sequence files
and the object table and meshes, each with the size and SHA-256 of the
dataset's ``manifest.json``. A name is served only if it is one of these
entries (never a path built from the request), and never for a split that a
hidden phase scores against.
"""

from __future__ import annotations

import json
from pathlib import Path

from core.errors import ConfigError, SchemaError
from core.hashing import sha256_file


def split_files(root: str | Path, split: str) -> list[dict]:
    """Manifest entries ``{path, size, sha256}`` that the ``split`` download offers."""
    root = Path(root)
    path = root / "manifest.json"
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: no manifest (run forcekit splits --data {root})") from exc
    if "files" not in doc:
        raise SchemaError(path, "files", "a list of {path, size, sha256}", "no 'files' key")
    out = []
    for e in doc["files"]:
        rel = str(e["path"])
        if (e.get("split") == split or rel == f"archives/{split}.tar.gz"
                or rel.startswith("objects/")):
            out.append({"path": rel, "size": int(e["size"]), "sha256": str(e["sha256"])})
    if not any(e["path"].startswith("sequences/") or e["path"].startswith("archives/")
               for e in out):
        raise ConfigError(f"{path}: split {split!r} has no files in the manifest")
    return sorted(out, key=lambda e: e["path"])


def verify(root: str | Path, files: list[dict]) -> None:
    """Check every offered file's size and SHA-256 against the manifest (raises)."""
    root = Path(root)
    for e in files:
        p = root / e["path"]
        if not p.is_file():
            raise SchemaError(root / "manifest.json", e["path"], "an existing file",
                              "no such file")
        if p.stat().st_size != e["size"] or sha256_file(p) != e["sha256"]:
            raise SchemaError(root / "manifest.json", e["path"],
                              f"size {e['size']} and SHA-256 {e['sha256'][:12]}...",
                              "a different file (rerun forcekit splits)")


def resolve(root: str | Path, files: list[dict], name: str) -> Path | None:
    """The file for a requested ``name``, if it is one of ``files`` and inside ``root``."""
    root = Path(root).resolve()
    for e in files:
        if e["path"] == name:
            p = (root / e["path"]).resolve()
            return p if p.is_relative_to(root) and p.is_file() else None
    return None
