"""What the readers see in a file: the summary ``forcekit inspect`` prints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from capture.readers import registry
from core.errors import ConfigError


def inspect_path(path: str | Path) -> dict:
    """Format, streams with frame counts, rates and time spans, and format-specific
    facts, for any file a registered reader reads (:mod:`capture.readers.registry`:
    MKV, MVNX, BVH, OpenCV YAML, ...) or a take folder."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such file or folder")
    if path.is_dir():
        return _take(path)
    return registry.for_path(path).inspect(path)


def _take(folder: Path) -> dict:
    doc_path = folder / "take.json"
    if not doc_path.is_file():
        raise ConfigError(f"{folder}: a folder to inspect must be a take (with take.json)")
    doc = json.loads(doc_path.read_text())
    streams = [registry.for_kind(s.get("kind", ""), doc_path).inspect_stream(folder, s)
               for s in doc.get("streams", [])]
    return {"format": "take", "path": str(folder), "take_id": doc.get("take_id"),
            "object_id": doc.get("object_id"), "streams": streams}


def formats() -> str:
    """One line per registered reader: name, suffixes or stream kind, description."""
    rows = []
    for r in registry.readers():
        what = ", ".join(r.suffixes) or f"take streams of kind {r.stream_kind}"
        rows.append(f"{r.name} ({what}): {r.description}")
    return "\n".join(rows)


def describe(summary: dict, indent: int = 0) -> str:
    """Readable text of a summary (nested dicts indented, long lists shortened)."""
    pad = "  " * indent
    lines = []
    for k, v in summary.items():
        if isinstance(v, dict):
            lines.append(f"{pad}{k}:")
            lines.append(describe(v, indent + 1))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            lines.append(f"{pad}{k}:")
            for item in v:
                lines.append(describe(item, indent + 1))
                lines.append("")
        elif isinstance(v, list) and len(v) > 12:
            lines.append(f"{pad}{k}: {v[:6]} ... ({len(v)} items)")
        else:
            lines.append(f"{pad}{k}: {np.round(v, 6).tolist() if isinstance(v, np.ndarray) else v}")
    return "\n".join(line for line in lines if line is not None)
