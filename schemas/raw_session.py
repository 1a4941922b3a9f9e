"""Raw session folder: what a rig (or the simulator) writes before processing.

Layout (paths relative to the session folder)::

    session.json              forcekit.raw_session/1 (schemas/json/session.schema.json)
    rig.json                  forcekit.rig/1
    calibration/<serial>/     ChArUco captures, <frame:06d>.png        (optional)
    calibration_intrinsics/<serial>/  close-up captures per camera      (optional)
    background/<serial>/depth empty-room depth frames                  (optional)
    objects/objects.json      object templates (forcekit.objects/1) + meshes (optional)
    takes/<take_id>/take.json forcekit.take/1 (schemas/json/take.schema.json)
    takes/<take_id>/...       streams: rgbd folders + timestamps.csv, .mvnx, .bvh, .mkv
    ground_truth/             simulator only; no pipeline stage reads it

Timestamps CSV: header ``frame,device_time_us``, one row per frame, frame
indices 0..N-1, device times strictly increasing (microseconds).
"""

from __future__ import annotations

import csv
from pathlib import Path

from core.errors import SchemaError
from schemas import rig as rig_schema
from schemas.json_contract import JsonContract

VERSION = "forcekit.raw_session/1"
TAKE_VERSION = "forcekit.take/1"
SESSION_FILE = "session.json"
TAKE_FILE = "take.json"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")

SESSION_CONTRACT = JsonContract("raw session", VERSION, "session")
TAKE_CONTRACT = JsonContract("take", TAKE_VERSION, "take")


def _frames_in(folder: Path) -> int:
    return sum(1 for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def _check_timestamps(path: Path, frames: int) -> list[SchemaError]:
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        return [SchemaError(path, None, "a timestamps CSV", "no such file")]
    if not rows or rows[0] != ["frame", "device_time_us"]:
        return [SchemaError(path, "header", "'frame,device_time_us'",
                            repr(",".join(rows[0])) if rows else "an empty file")]
    body = rows[1:]
    if len(body) != frames:
        return [SchemaError(path, None, f"{frames} rows (the take's frame count)",
                            f"{len(body)} rows")]
    last = None
    for i, row in enumerate(body):
        try:
            idx, t = int(row[0]), int(row[1])
        except (ValueError, IndexError):
            return [SchemaError(path, "device_time_us", "two integers per row", repr(row), i)]
        if idx != i:
            return [SchemaError(path, "frame", f"frame index {i}", str(idx), i)]
        if last is not None and t <= last:
            return [SchemaError(path, "device_time_us", f"a time after {last}", str(t), i)]
        last = t
    return []


def _check_objects(folder: Path) -> tuple[set[str], list[SchemaError]]:
    """The object names of ``folder/objects.json`` and problems with it or its meshes."""
    import json

    path = folder / "objects.json"
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        return set(), [SchemaError(path, None, "an object table (forcekit.objects/1)",
                                   f"unreadable ({exc})")]
    rows = doc.get("objects") if isinstance(doc, dict) else None
    if doc.get("schema_version") != "forcekit.objects/1" or not isinstance(rows, list):
        return set(), [SchemaError(path, "schema_version", "forcekit.objects/1 with an "
                                   "objects list", str(doc.get("schema_version")))]
    names, errors = set(), []
    for i, row in enumerate(rows):
        if not isinstance(row, dict) or "name" not in row:
            errors.append(SchemaError(path, f"objects[{i}]", "an object with a name", str(row)))
            continue
        names.add(row["name"])
        mesh = row.get("mesh")
        if mesh and not (folder / mesh).is_file():
            errors.append(SchemaError(path, f"objects[{i}].mesh", "an existing mesh file",
                                      f"no file {folder / mesh}"))
    return names, errors


def validate_take(take_dir: Path, serials: set[str],
                  objects: set[str] | None = None) -> list[SchemaError]:
    """Check a take folder: take.json and every stream it lists (and, given the
    session's object names, that the take's object is one of them)."""
    path = take_dir / TAKE_FILE
    doc, errors = TAKE_CONTRACT.load(path)
    if errors:
        return errors
    if objects is not None and doc["object_id"] not in objects:
        errors.append(SchemaError(path, "object_id", f"an object of the session's table "
                                  f"{sorted(objects)}", f"'{doc['object_id']}'"))
    for i, stream in enumerate(doc["streams"]):
        key = f"streams[{i}]"
        if "serial" in stream and serials and stream["serial"] not in serials:
            errors.append(SchemaError(path, f"{key}.serial", f"a camera serial of the rig "
                                      f"{sorted(serials)}", f"'{stream['serial']}'"))
        if stream["kind"] == "rgbd":
            for sub in ("color", "depth"):
                folder = take_dir / stream[sub]
                if not folder.is_dir():
                    errors.append(SchemaError(path, f"{key}.{sub}", "an existing folder",
                                              f"no folder {folder}"))
                    continue
                n = _frames_in(folder)
                if n != stream["frames"]:
                    errors.append(SchemaError(folder, None, f"{stream['frames']} frames "
                                              f"({key}.frames)", f"{n} image files"))
            errors += _check_timestamps(take_dir / stream["timestamps"], stream["frames"])
        elif not (take_dir / stream["path"]).is_file():
            errors.append(SchemaError(path, f"{key}.path", "an existing file",
                                      f"no file {take_dir / stream['path']}"))
    return errors


def validate_session(folder: str | Path) -> list[SchemaError]:
    """Check a raw session folder: session.json, rig.json, every take."""
    folder = Path(folder)
    path = folder / SESSION_FILE
    if not folder.is_dir():
        return [SchemaError(folder, None, "a raw session folder", "no such folder")]
    doc, errors = SESSION_CONTRACT.load(path)
    if errors:
        return errors
    rig_doc, errors = rig_schema.CONTRACT.load(folder / doc["rig"])
    serials = {c["serial"] for c in rig_doc["cameras"]} if not errors else set()
    for key in ("background", "ground_truth", "objects"):
        if key in doc and not (folder / doc[key]).is_dir():
            errors.append(SchemaError(path, key, "an existing folder", f"no folder {doc[key]}"))
    objects = None
    if "objects" in doc and (folder / doc["objects"]).is_dir():
        objects, bad = _check_objects(folder / doc["objects"])
        errors += bad
    for key in ("path", "intrinsics"):
        sub = doc.get("calibration", {}).get(key)
        if sub is not None and not (folder / sub).is_dir():
            errors.append(SchemaError(path, f"calibration.{key}", "an existing folder",
                                      f"no folder {sub}"))
    ids = set()
    for i, take in enumerate(doc["takes"]):
        if take["take_id"] in ids:
            errors.append(SchemaError(path, f"takes[{i}].take_id", "unique take ids",
                                      f"'{take['take_id']}' again"))
        ids.add(take["take_id"])
        take_dir = folder / take["path"]
        if not take_dir.is_dir():
            errors.append(SchemaError(path, f"takes[{i}].path", "an existing folder",
                                      f"no folder {take['path']}"))
            continue
        errors += validate_take(take_dir, serials, objects)
    return errors
