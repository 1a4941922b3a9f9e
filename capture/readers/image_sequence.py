"""The raw session's own RGB-D layout: ``color/`` and ``depth/`` folders of
``<frame:06d>`` images and ``timestamps.csv`` (``frame,device_time_us``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from capture.frames import RgbdFrame
from capture.readers.registry import Reader, register
from core.errors import ConfigError, SchemaError
from core.optional import require

SUFFIXES = (".png", ".jpg", ".jpeg")


def read_timestamps(path: Path) -> np.ndarray:
    """(N,) int64 device microseconds of ``timestamps.csv``, checked: header
    ``frame,device_time_us``, frames 0..N-1, strictly increasing times."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise SchemaError(path, None, "a timestamps CSV", f"unreadable ({exc})") from exc
    if not lines or lines[0].strip() != "frame,device_time_us":
        raise SchemaError(path, "header", "frame,device_time_us",
                          repr(lines[0]) if lines else "an empty file")
    out = np.empty(len(lines) - 1, np.int64)
    for i, line in enumerate(lines[1:]):
        parts = line.split(",")
        try:
            frame, t = int(parts[0]), int(parts[1])
        except (ValueError, IndexError) as exc:
            raise SchemaError(path, "row", "frame,device_time_us integers", repr(line),
                              frame=i) from exc
        if frame != i:
            raise SchemaError(path, "frame", f"frame index {i}", str(frame), frame=i)
        if i and t <= out[i - 1]:
            raise SchemaError(path, "device_time_us", f"a time after {out[i - 1]}", str(t),
                              frame=i)
        out[i] = t
    return out


class ImageSequence:
    """One camera's stream of a take (folders relative to the take, as take.json names)."""

    def __init__(self, take_dir: Path, stream: dict):
        self.take_dir = Path(take_dir)
        self.serial = str(stream.get("serial", ""))
        self.color_dir = self.take_dir / stream["color"]
        self.depth_dir = self.take_dir / stream["depth"]
        self.timestamps = read_timestamps(self.take_dir / stream["timestamps"])
        self.fps = float(stream.get("fps", 30.0))
        self._color = self._files(self.color_dir)
        self._depth = self._files(self.depth_dir)
        for name, files in (("color", self._color), ("depth", self._depth)):
            if len(files) != len(self.timestamps):
                raise SchemaError(self.take_dir / stream[name], None,
                                  f"{len(self.timestamps)} frames (timestamps.csv)",
                                  f"{len(files)} image files")

    @staticmethod
    def _files(folder: Path) -> list[Path]:
        if not folder.is_dir():
            raise SchemaError(folder, None, "a folder of frames", "no such folder")
        return sorted(p for p in folder.iterdir() if p.suffix.lower() in SUFFIXES)

    def __len__(self) -> int:
        return len(self.timestamps)

    def _read(self, path: Path, flags: int, frame: int) -> np.ndarray:
        cv2 = require("cv2", "reading images", "opencv-contrib-python-headless")
        img = cv2.imread(str(path), flags)
        if img is None:
            raise SchemaError(path, None, "a readable image", "undecodable", frame=frame)
        return img

    def color(self, k: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of frame ``k``."""
        import cv2

        return self._read(self._color[k], cv2.IMREAD_COLOR, k)[..., ::-1].copy()

    def depth(self, k: int) -> np.ndarray:
        """(h, w) uint16 depth of frame ``k``, millimetres."""
        import cv2

        d = self._read(self._depth[k], cv2.IMREAD_UNCHANGED, k)
        if d.dtype != np.uint16 or d.ndim != 2:
            raise SchemaError(self._depth[k], None, "16-bit single-channel depth (mm)",
                              f"{d.dtype} {d.shape}", frame=k)
        return d

    def frame(self, k: int, color: bool = True, depth: bool = True) -> RgbdFrame:
        return RgbdFrame(k, int(self.timestamps[k]), self.color(k) if color else None,
                         self.depth(k) if depth else None)

    def __iter__(self) -> Iterator[RgbdFrame]:
        for k in range(len(self)):
            yield self.frame(k)


def take_streams(take_dir: Path) -> list[ImageSequence]:
    """Every RGB-D stream of a take (from its take.json): the streams whose reader has
    the ``camera`` role, opened (an :class:`ImageSequence` or an object with its
    interface: ``serial``, ``timestamps``, ``len``, ``color(k)``, ``depth(k)``,
    ``frame(k)``)."""
    import json

    from capture.readers import registry

    path = Path(take_dir) / "take.json"
    doc = json.loads(path.read_text())
    return [r.open_stream(take_dir, s) for s, r in registry.streams_with_role(doc, "camera",
                                                                               path)]


class ImageSequenceReader(Reader):
    """The raw session's own RGB-D streams: colour and depth frame folders and a
    timestamps CSV (``kind: rgbd`` in take.json)."""

    name = "image_sequence"
    description = "RGB-D image sequence of a take (colour + 16-bit depth PNG, timestamps)"
    stream_kind = "rgbd"
    role = "camera"

    def open(self, path: Path) -> ImageSequence:
        raise ConfigError(f"{path}: an image sequence is opened through its take "
                          "(forcekit inspect TAKE_FOLDER)")

    def stream_path(self, take_dir: Path, stream: dict) -> Path:
        return Path(take_dir) / stream["depth"]

    def open_stream(self, take_dir: Path, stream: dict) -> ImageSequence:
        return ImageSequence(take_dir, stream)

    def inspect_stream(self, take_dir: Path, stream: dict) -> dict:
        seq = ImageSequence(take_dir, stream)
        t = seq.timestamps / 1e6
        return {"kind": stream["kind"], "serial": seq.serial, "frames": len(seq),
                "rate_hz": round(float((t.size - 1) / (t[-1] - t[0])), 3) if t.size > 1
                else None, "span_s": [float(t[0]), float(t[-1])] if t.size else None}

    def stream_files(self, take_dir: Path, stream: dict) -> list[Path]:
        take_dir = Path(take_dir)
        files = [take_dir / stream["timestamps"]]
        for sub in ("depth", "color"):
            folder = take_dir / stream[sub]
            files += ImageSequence._files(folder) if folder.is_dir() else [folder]
        return files


register(ImageSequenceReader())
