"""What the readers see in a file: the summary ``forcekit inspect`` prints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from core.errors import ConfigError, SchemaError


def inspect_path(path: str | Path) -> dict:
    """Format, streams with frame counts, rates and time spans, and format-specific
    facts, for an MKV, MVNX, BVH, OpenCV YAML file or a take folder."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such file or folder")
    suffix = path.suffix.lower()
    if path.is_dir():
        return _take(path)
    if suffix == ".mkv":
        from capture.readers.azure_mkv import AzureKinectMkv

        return AzureKinectMkv(path).summary()
    if suffix == ".mvnx":
        from capture.readers.mvnx import read_mvnx

        return read_mvnx(path).summary()
    if suffix == ".bvh":
        from capture.readers.bvh import read_bvh

        return read_bvh(path).summary()
    if suffix in (".yml", ".yaml"):
        return _yaml(path)
    raise ConfigError(f"{path}: not a format forcekit reads (.mkv, .mvnx, .bvh, .yml, "
                      "or a take folder with take.json)")


def _yaml(path: Path) -> dict:
    from capture.readers.opencv_yaml import read_cameras

    try:
        cams = read_cameras(path)
        return {"format": "opencv_intrinsics", "path": str(path), "cameras": {
            n: {"K": c.K.tolist(), "dist": c.dist.ravel().tolist()} for n, c in cams.items()}}
    except SchemaError as exc:
        if exc.key is None or not str(exc.key).startswith("K_"):
            raise
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        node = fs.getNode("names")
        names = [node.at(i).string() for i in range(node.size())]
        out = {}
        for n in names:
            t = fs.getNode(f"T_{n}").mat()
            if t is None:
                raise SchemaError(path, f"T_{n}", "a 3 x 1 translation", "missing")
            out[n] = {"T": t.ravel().tolist(), "has_rotation":
                      fs.getNode(f"Rot_{n}").mat() is not None or
                      fs.getNode(f"R_{n}").mat() is not None}
    finally:
        fs.release()
    return {"format": "opencv_extrinsics", "path": str(path), "cameras": out}


def _take(folder: Path) -> dict:
    from capture.readers.image_sequence import ImageSequence

    doc_path = folder / "take.json"
    if not doc_path.is_file():
        raise ConfigError(f"{folder}: a folder to inspect must be a take (with take.json)")
    doc = json.loads(doc_path.read_text())
    streams = []
    for s in doc.get("streams", []):
        if s["kind"] == "rgbd":
            seq = ImageSequence(folder, s)
            t = seq.timestamps / 1e6
            streams.append({"kind": "rgbd", "serial": seq.serial, "frames": len(seq),
                            "rate_hz": round(float((t.size - 1) / (t[-1] - t[0])), 3)
                            if t.size > 1 else None,
                            "span_s": [float(t[0]), float(t[-1])] if t.size else None})
        else:
            streams.append({"kind": s["kind"], "path": s["path"],
                            "summary": inspect_path(folder / s["path"])})
    return {"format": "take", "path": str(folder), "take_id": doc.get("take_id"),
            "object_id": doc.get("object_id"), "streams": streams}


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
