"""The takes of a raw session as the tracking stages see them: folders, take.json,
the object template, the tracked folder, and the per-take summaries the stages
store in their outputs."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.errors import CaptureError
from core.mesh import ObjectMesh

TRACKED = "tracked"
SUMMARY_KEY = "summary"
"""Key of the JSON summary (frames, quality figures) in each per-take output npz."""


@dataclass
class Take:
    """A take: id, folder, take.json, and its folder under the tracked folder."""

    id: str
    dir: Path
    doc: dict
    out: Path

    def fps(self) -> float:
        """The cameras' frame rate (the first RGB-D or MKV stream's ``fps``; 30 when the
        take.json does not say: the Azure Kinect's default)."""
        for stream in self.doc.get("streams", []):
            if stream.get("kind") in ("rgbd", "mkv") and stream.get("fps"):
                return float(stream["fps"])
        return 30.0

    def mvnx(self) -> Path:
        """The take's suit recording (the stream whose reader has the ``suit`` role)."""
        from capture.readers import registry

        s = registry.streams_with_role(self.doc, "suit", self.dir / "take.json")
        if not s:
            raise CaptureError("tracking", "the take has no suit (MVNX) stream", file=self.dir)
        stream, reader = s[0]
        return reader.stream_path(self.dir, stream)


def session_doc(session: Path) -> dict:
    path = Path(session) / "session.json"
    if not path.is_file():
        raise CaptureError("tracking", "not a raw session folder (no session.json)", file=path)
    return json.loads(path.read_text())


def session_takes(session: Path, tracked: Path | None = None) -> list[Take]:
    """Every take of ``session``, with ``tracked`` (default ``<session>/tracked``)."""
    session = Path(session)
    root = Path(tracked) if tracked else session / TRACKED
    return [Take(t["take_id"], session / t["path"],
                 json.loads((session / t["path"] / "take.json").read_text()),
                 root / t["take_id"]) for t in session_doc(session)["takes"]]


def objects_folder(session: Path) -> Path:
    return Path(session) / session_doc(session).get("objects", "objects")


def object_table(session: Path) -> dict[str, dict]:
    """The session's object table, name -> row."""
    path = objects_folder(session) / "objects.json"
    if not path.is_file():
        raise CaptureError("tracking", "no object table", file=path)
    return {o["name"]: o for o in json.loads(path.read_text()).get("objects", [])}


def object_mesh_path(session: Path, object_id: str) -> Path:
    row = object_table(session).get(object_id, {})
    path = objects_folder(session) / (row.get("mesh") or f"{object_id}.ply")
    if not path.is_file():
        raise CaptureError("tracking", f"no template mesh for object '{object_id}'", file=path)
    return path


def object_mesh(session: Path, object_id: str) -> ObjectMesh:
    return ObjectMesh.load(object_mesh_path(session, object_id), object_id)


def summaries(outputs: dict[str, Path], skipped: list[str], key: str = SUMMARY_KEY
              ) -> dict[str, dict]:
    """Per take: the summary stored under ``key`` in its output npz, with
    ``"skipped": "up to date"`` added for a take the runner skipped (so that a rerun's
    report keeps every take's figures)."""
    out = {}
    for tid, path in outputs.items():
        if path.is_file():
            with np.load(path, allow_pickle=False) as z:
                out[tid] = json.loads(str(z[key])) if key in z.files else {}
        elif tid in skipped:
            out[tid] = {}
        else:
            continue
        if tid in skipped:
            out[tid]["skipped"] = "up to date"
    return out
