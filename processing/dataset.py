"""The processed dataset folder: the one layout every later stage reads and writes.

    <root>/sequences/<name>.npz   processed sequences (schemas.processed)
    <root>/objects/<name>.ply     object meshes in their object frame
    <root>/objects/objects.json   the object table used
    <root>/splits.json            train / val / test (``forcekit splits``)
    <root>/manifest.json          every file with size and SHA-256 (schemas.manifest)
    <root>/reports/import.json    what the import did, per sequence
    <root>/archives/<split>.tar.gz  one archive per split, for download
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

from core.atomic_io import atomic_write_json
from core.hashing import sha256_file
from core.provenance import code_version
from schemas import manifest as manifest_schema

SEQUENCES = "sequences"
OBJECTS = "objects"
REPORTS = "reports"
ARCHIVES = "archives"
SPLITS_FILE = "splits.json"
MANIFEST_FILE = "manifest.json"
OBJECT_TABLE_FILE = "objects.json"


def sequence_paths(root: str | Path) -> list[Path]:
    """Sorted processed sequence files of a dataset folder."""
    return sorted((Path(root) / SEQUENCES).glob("*.npz"))


def write_manifest(root: str | Path, name: str | None = None,
                   splits: dict[str, list[str]] | None = None) -> Path:
    """Hash every file of the dataset (not the manifest itself, not hidden state)."""
    root = Path(root)
    split_of = {}
    for split, names in (splits or {}).items():
        for n in names:
            split_of[f"{SEQUENCES}/{n}.npz"] = split
    files = []
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root).as_posix()
        if not p.is_file() or rel == MANIFEST_FILE or any(
                part.startswith(".") for part in p.relative_to(root).parts):
            continue
        entry = {"path": rel, "size": p.stat().st_size, "sha256": sha256_file(p)}
        if rel in split_of:
            entry["split"] = split_of[rel]
        files.append(entry)
    doc = {"schema_version": manifest_schema.VERSION, "name": name or root.name,
           "created": datetime.now(UTC).isoformat(timespec="seconds"),
           "code_version": code_version(), "files": files}
    return atomic_write_json(root / MANIFEST_FILE, doc)
