"""Xsens MVN exports (MVNX 4 XML, FORMATS.md).

Every per-frame field FORMATS.md lists is read when present, for any segment
configuration (full body, upper body, ...): the header's segment, sensor and
joint lists give the counts, and a frame whose values disagree with them is an
error naming the frame and field. Calibration frames (``identity``, ``tpose``,
``tpose-isb``) are kept apart from the normal frames. Values stay in MVN's
frame (z up, x forward at calibration); :data:`WORLD_FROM_MVN` turns positions
into the forcekit world (y up).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET  # MVNX files come from the user's own suit software
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from capture.readers.registry import Reader, register
from core.errors import SchemaError

NS = "{http://www.xsens.com/mvn/mvnx}"
WORLD_FROM_MVN = np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]])
"""forcekit world (x, y up, z) from MVN (x forward, y left, z up): p_world = M @ p_mvn."""

SEGMENT_FIELDS = {"orientation": 4, "position": 3, "velocity": 3, "acceleration": 3,
                  "angularVelocity": 3, "angularAcceleration": 3}
SENSOR_FIELDS = {"sensorOrientation": 4, "sensorFreeAcceleration": 3,
                 "sensorMagneticField": 3}
JOINT_FIELDS = {"jointAngle": 3, "jointAngleXZY": 3}
FREE_FIELDS = {"jointAngleErgo": 3, "jointAngleErgoXZY": 3, "centerOfMass": 3,
               "footContacts": 1}
"""Fields whose item count is not in the header: consistent across frames instead."""
CALIBRATION_TYPES = ("identity", "tpose", "tpose-isb")


@dataclass
class MvnxRecording:
    """An MVNX file.

    frames : normal frames only; ``time_ms`` (N,) ms since the recording started,
        ``epoch_ms`` (N,) absolute ms, ``index`` (N,) frame numbers (gaps: dropped
        frames), ``tc`` timecodes
    fields : name -> (N, items, width) float64, MVN frame (quaternions w x y z,
        metres, m/s, m/s^2, rad/s, degrees for joint angles)
    calibration : frame type -> field -> (items, width)
    """

    path: Path
    version: str
    frame_rate: float
    configuration: str
    segments: list[str]
    sensors: list[str]
    joints: list[str]
    time_ms: np.ndarray
    epoch_ms: np.ndarray
    index: np.ndarray
    tc: list[str]
    fields: dict[str, np.ndarray]
    calibration: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    @property
    def time_s(self) -> np.ndarray:
        """(N,) seconds on the suit's clock, absolute (``epoch_ms`` / 1000)."""
        return self.epoch_ms / 1000.0

    def __len__(self) -> int:
        return int(self.time_ms.size)

    def segment(self, name: str) -> int:
        return self.segments.index(name)

    def summary(self) -> dict:
        t = self.time_ms / 1000.0
        dropped = int(np.sum(np.diff(self.index) - 1)) if self.index.size > 1 else 0
        return {"format": "mvnx", "path": str(self.path), "version": self.version,
                "configuration": self.configuration, "frame_rate": self.frame_rate,
                "segments": len(self.segments), "sensors": len(self.sensors),
                "joints": len(self.joints), "normal_frames": len(self),
                "calibration_frames": sorted(self.calibration),
                "dropped_frames": dropped, "fields": sorted(self.fields),
                "span_s": [float(t[0]), float(t[-1])] if t.size else None}


def read_mvnx(path: str | Path) -> MvnxRecording:
    """Parse an MVNX file (streamed: memory grows with the values, not the XML)."""
    path = Path(path)
    if not path.is_file():
        raise SchemaError(path, None, "an MVNX file", "no such file")
    version, rate, config = "", 0.0, ""
    segments, sensors, joints = [], [], []
    header_counts = {}
    times, epochs, indices, tcs = [], [], [], []
    texts: dict[str, list[str]] = {}
    calibration: dict[str, dict[str, np.ndarray]] = {}
    widths: dict[str, int] = {}
    n_frame = 0
    try:
        for event, el in ET.iterparse(path, events=("start", "end")):  # noqa: S314
            tag = el.tag[len(NS):] if el.tag.startswith(NS) else el.tag
            if event == "start":
                if tag == "mvnx":
                    version = el.get("version", "")
                elif tag == "subject":
                    rate = float(el.get("frameRate", 0) or 0)
                    config = el.get("configuration", "")
                elif tag == "frames":
                    header_counts = {k: int(el.get(k)) for k in
                                     ("segmentCount", "sensorCount", "jointCount") if el.get(k)}
                continue
            if tag == "segment" and el.get("label"):
                segments.append(el.get("label"))
            elif tag == "sensor" and el.get("label"):
                sensors.append(el.get("label"))
            elif tag == "joint" and el.get("label"):
                joints.append(el.get("label"))
            elif tag == "frame":
                kind = el.get("type", "normal")
                values = {}
                for child in el:
                    name = child.tag[len(NS):] if child.tag.startswith(NS) else child.tag
                    values[name] = child.text or ""
                if kind in CALIBRATION_TYPES:
                    calibration[kind] = {k: _parse(path, k, v, None, _items(k, segments,
                                                    sensors, joints), kind)
                                         for k, v in values.items() if _known(k)}
                elif kind == "normal":
                    frame_no = el.get("index")
                    for k, v in values.items():
                        if not _known(k):
                            continue
                        count = len(v.split())
                        items = _items(k, segments, sensors, joints)
                        width = _width(k)
                        expected = items * width if items else None
                        if expected is not None and count != expected:
                            raise SchemaError(path, k, f"{expected} values ({items} x {width}"
                                              f", from the header)", f"{count} values",
                                              frame=int(frame_no) if frame_no else n_frame)
                        if expected is None:
                            if widths.setdefault(k, count) != count:
                                raise SchemaError(path, k, f"{widths[k]} values as in the "
                                                  "first frame", f"{count} values",
                                                  frame=int(frame_no) if frame_no else n_frame)
                        texts.setdefault(k, []).append(v)
                    try:
                        times.append(int(el.get("time")))
                        epochs.append(int(el.get("ms", el.get("time"))))
                        indices.append(int(frame_no) if frame_no is not None else n_frame)
                    except (TypeError, ValueError) as exc:
                        raise SchemaError(path, "frame", "integer time, ms and index attributes",
                                          str(dict(el.attrib)), frame=n_frame) from exc
                    tcs.append(el.get("tc", ""))
                    n_frame += 1
                el.clear()
    except ET.ParseError as exc:
        raise SchemaError(path, None, "well-formed MVNX XML", str(exc),
                          frame=n_frame if n_frame else None) from exc
    for key, n in (("segmentCount", len(segments)), ("sensorCount", len(sensors)),
                   ("jointCount", len(joints))):
        if key in header_counts and header_counts[key] != n:
            raise SchemaError(path, key, f"{n} (the listed items)", str(header_counts[key]))
    fields = {}
    for k, chunks in texts.items():
        if len(chunks) != n_frame:
            raise SchemaError(path, k, f"in all {n_frame} normal frames",
                              f"in {len(chunks)} of them")
        flat = np.array(" ".join(chunks).split(), dtype=np.float64)
        items = _items(k, segments, sensors, joints)
        width = _width(k)
        fields[k] = flat.reshape(n_frame, -1, width) if items is None else \
            flat.reshape(n_frame, items, width)
    return MvnxRecording(path, version, rate, config, segments, sensors, joints,
                         np.array(times, np.int64), np.array(epochs, np.int64),
                         np.array(indices, np.int64), tcs, fields, calibration)


def _known(key: str) -> bool:
    return key in SEGMENT_FIELDS or key in SENSOR_FIELDS or key in JOINT_FIELDS or \
        key in FREE_FIELDS


def _width(key: str) -> int:
    for table in (SEGMENT_FIELDS, SENSOR_FIELDS, JOINT_FIELDS, FREE_FIELDS):
        if key in table:
            return table[key]
    raise KeyError(key)


def _items(key, segments, sensors, joints) -> int | None:
    if key in SEGMENT_FIELDS:
        return len(segments)
    if key in SENSOR_FIELDS:
        return len(sensors)
    if key in JOINT_FIELDS:
        return len(joints)
    return None


def _parse(path, key, text, frame, items, kind) -> np.ndarray:
    vals = np.array(text.split(), dtype=np.float64)
    width = _width(key)
    if items is not None and vals.size != items * width:
        raise SchemaError(path, f"{kind}/{key}", f"{items * width} values", f"{vals.size}",
                          frame=frame)
    return vals.reshape(-1, width)


class MvnxReader(Reader):
    name = "mvnx"
    description = "Xsens MVN export (MVNX 4 XML): segments, sensors, joints per frame"
    suffixes = (".mvnx",)
    stream_kind = "mvnx"
    role = "suit"

    def open(self, path: Path) -> MvnxRecording:
        return read_mvnx(path)


register(MvnxReader())
