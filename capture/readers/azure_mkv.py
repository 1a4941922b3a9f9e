"""Azure Kinect recordings (Matroska) read with PyAV, without Microsoft's SDK.

Tracks are found by title (``COLOR``, ``DEPTH``, ``IR``, ``IMU``); the mode tags
(``K4A_COLOR_MODE``, ``K4A_DEPTH_MODE``, ``K4A_IR_MODE``) are looked up on the
track, then on the file; the device tags (``K4A_DEVICE_SERIAL_NUMBER``,
``K4A_WIRED_SYNC_MODE``, ``K4A_START_OFFSET_NS``, ``K4A_DEPTH_DELAY_NS``,
``K4A_SUBORDINATE_DELAY_NS``) on the file. Device time of a block =
block timestamp + ``K4A_START_OFFSET_NS``. The ``calibration.json`` attachment
gives the intrinsics of the recorded modes at the frames' size
(:mod:`capture.azure_kinect`) and the depth-to-colour and IMU extrinsics.

A file whose Matroska segment is shorter than it declares (a recording cut
off) is refused before decoding, naming the bytes missing; a block that does
not decode names its track and frame.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from capture import azure_kinect as k4a
from capture.camera_model import Intrinsics
from capture.frames import RgbdFrame
from capture.readers.registry import Reader, register
from core.errors import SchemaError
from core.optional import require

TRACKS = ("COLOR", "DEPTH", "IR", "IMU")
_EBML, _SEGMENT = 0x1A45DFA3, 0x18538067


def _vint(buf: bytes, pos: int, keep_marker: bool) -> tuple[int, int, bool]:
    """(value, next position, all-ones) of the EBML variable-length integer at ``pos``."""
    first = buf[pos]
    length = 1
    while length <= 8 and not first & (0x80 >> (length - 1)):
        length += 1
    if length > 8 or pos + length > len(buf):
        raise ValueError("bad EBML integer")
    value = first if keep_marker else first & (0xFF >> length)
    for b in buf[pos + 1: pos + length]:
        value = (value << 8) | b
    ones = (value == (1 << (7 * length)) - 1) and not keep_marker
    return value, pos + length, ones


def check_complete(path: Path) -> None:
    """Refuse a Matroska file that ends before its segment does (truncated)."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(4096)
    try:
        ident, pos, _ = _vint(head, 0, True)
        if ident != _EBML:
            raise SchemaError(path, "EBML", "a Matroska file (EBML header)",
                              f"first element 0x{ident:X}")
        length, pos, _ = _vint(head, pos, False)
        pos += length
        ident, pos, _ = _vint(head, pos, True)
        length, pos, unknown = _vint(head, pos, False)
    except (ValueError, IndexError) as exc:
        raise SchemaError(path, "EBML", "a Matroska file", f"unreadable header ({exc})") from exc
    if ident != _SEGMENT:
        raise SchemaError(path, "Segment", "a Matroska Segment after the EBML header",
                          f"element 0x{ident:X}")
    if not unknown and pos + length > size:
        raise SchemaError(path, "Segment", f"{pos + length} bytes (the segment's declared "
                          "size)", f"{size} bytes: the recording is truncated")


class AzureKinectMkv:
    """One device's recording.

    serial, sync_mode (``STANDALONE`` / ``MASTER`` / ``SUBORDINATE``), start_offset_ns,
    depth_delay_ns, subordinate_delay_ns; color_format (``MJPG``, ``NV12``, ``YUY2``,
    ``BGRA``), color_mode / depth_mode (:class:`capture.azure_kinect.Mode`), ir_mode;
    calibration (:class:`capture.azure_kinect.FactoryCalibration`), tracks
    (title -> codec, width, height).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise SchemaError(self.path, None, "an Azure Kinect MKV file", "no such file")
        check_complete(self.path)
        self._av = require("av", "reading Azure Kinect MKV files", "av")
        try:
            with self._av.open(str(self.path)) as c:
                self.tags = dict(c.metadata)
                streams = list(c.streams)
                self.tracks, track_tags, attachments = {}, {}, {}
                for s in streams:
                    if s.type == "attachment":
                        attachments[s.name] = bytes(s.data)
                        continue
                    title = s.metadata.get("title", "")
                    if title in TRACKS:
                        # the recorder's IMU track (codec id S_K4A/IMU) has no decoder in
                        # FFmpeg: no codec context; its blocks are read as raw packets
                        ctx = s.codec_context
                        video = ctx if s.type == "video" else None
                        self.tracks[title] = {
                            "codec": ctx.name if ctx is not None else "raw packets",
                            "width": video.width if video else None,
                            "height": video.height if video else None}
                        track_tags.update({k: v for k, v in s.metadata.items()
                                           if k.startswith("K4A_")})
        except self._av.error.FFmpegError as exc:
            raise SchemaError(self.path, None, "a readable Matroska file", str(exc)) from exc
        tags = {**self.tags, **track_tags}
        self.serial = tags.get("K4A_DEVICE_SERIAL_NUMBER", "")
        self.sync_mode = tags.get("K4A_WIRED_SYNC_MODE", "STANDALONE")
        self.start_offset_ns = int(tags.get("K4A_START_OFFSET_NS", 0))
        self.depth_delay_ns = int(tags.get("K4A_DEPTH_DELAY_NS", 0))
        self.subordinate_delay_ns = int(tags.get("K4A_SUBORDINATE_DELAY_NS", 0))
        self.ir_mode = tags.get("K4A_IR_MODE")
        self.color_format, self.color_mode = None, None
        if "COLOR" in self.tracks:
            tag = tags.get("K4A_COLOR_MODE")
            try:
                self.color_format, self.color_mode = k4a.color_mode(tag)
            except SchemaError as exc:
                raise SchemaError(self.path, "K4A_COLOR_MODE", "a colour mode such as "
                                  "MJPG_720P", repr(tag)) from exc
        self.depth_mode = None
        if "DEPTH" in self.tracks or "IR" in self.tracks:
            tag = tags.get("K4A_DEPTH_MODE")
            try:
                self.depth_mode = k4a.depth_mode(tag)
            except SchemaError as exc:
                raise SchemaError(self.path, "K4A_DEPTH_MODE", "a depth mode such as "
                                  "NFOV_UNBINNED", repr(tag)) from exc
        name = tags.get("K4A_CALIBRATION_FILE", "calibration.json")
        if name not in attachments:
            raise SchemaError(self.path, "calibration.json", "the factory calibration "
                              "attachment", f"attachments {sorted(attachments)}")
        try:
            doc = json.loads(attachments[name])
        except json.JSONDecodeError as exc:
            raise SchemaError(self.path, name, "JSON", f"invalid ({exc})") from exc
        self.calibration = k4a.FactoryCalibration.parse(doc, f"{self.path}:{name}")
        self.calibration_json = doc

    # --- calibration -------------------------------------------------------------------

    def _size(self, title: str) -> tuple[int, int] | None:
        t = self.tracks.get(title)
        return (t["width"], t["height"]) if t and t["width"] else None

    def color_intrinsics(self) -> Intrinsics:
        """The colour lens in the recorded mode, at the COLOR track's frame size."""
        if self.color_mode is None:
            raise SchemaError(self.path, "COLOR", "a colour track", "none")
        return k4a.mode_intrinsics(self.calibration.color_params, self.color_mode,
                                   self._size("COLOR"))

    def depth_intrinsics(self) -> Intrinsics:
        """The depth lens in the recorded mode, at the DEPTH (or IR) track's frame size."""
        if self.depth_mode is None:
            raise SchemaError(self.path, "DEPTH", "a depth track", "none")
        return k4a.mode_intrinsics(self.calibration.depth_params, self.depth_mode,
                                   self._size("DEPTH") or self._size("IR"))

    def depth_to_color(self) -> np.ndarray:
        """(4, 4): colour-camera points from depth-camera points (metres)."""
        return self.calibration.depth_to_color

    def accel_from_depth(self) -> np.ndarray:
        """(4, 4): accelerometer frame from the depth camera frame."""
        return self.calibration.accel_from_depth

    # --- frames ----------------------------------------------------------------------

    def _stream(self, container, title: str):
        for s in container.streams:
            if s.type != "attachment" and s.metadata.get("title") == title:
                return s
        raise SchemaError(self.path, title, f"a track titled {title}",
                          f"tracks {sorted(self.tracks)}")

    def _device_us(self, pts: int, time_base) -> int:
        return int(round(float(pts * time_base) * 1e6 + self.start_offset_ns / 1000))

    def track(self, title: str) -> Iterator[tuple[int, np.ndarray]]:
        """(device_time_us, image) of each frame of a video track: COLOR as (H, W, 3)
        uint8 RGB (MJPEG and raw formats), DEPTH as (h, w) uint16 mm, IR as uint16."""
        av = self._av
        with av.open(str(self.path)) as c:
            s = self._stream(c, title)
            k = -1
            try:
                for k, frame in enumerate(c.decode(s)):
                    img = (frame.to_ndarray(format="rgb24") if title == "COLOR"
                           else frame.to_ndarray())
                    if title != "COLOR" and img.dtype != np.uint16:
                        raise SchemaError(self.path, title, "16-bit frames (b16g)",
                                          f"{img.dtype} ({frame.format.name})", frame=k)
                    yield self._device_us(frame.pts, frame.time_base), img
            except av.error.FFmpegError as exc:
                raise SchemaError(self.path, title, "a decodable frame", str(exc),
                                  frame=k + 1) from exc

    def timestamps(self, title: str) -> np.ndarray:
        """(N,) int64 device microseconds of a track's blocks (no decoding)."""
        with self._av.open(str(self.path)) as c:
            s = self._stream(c, title)
            return np.array([self._device_us(p.pts, p.time_base) for p in c.demux(s)
                             if p.size and p.pts is not None], np.int64)

    def captures(self) -> Iterator[RgbdFrame]:
        """Colour, depth and IR of each capture, matched by device time (within half a
        frame, after the depth delay)."""
        present = [t for t in ("COLOR", "DEPTH", "IR") if t in self.tracks]
        its = {t: self.track(t) for t in present}
        heads = {t: next(its[t], None) for t in present}
        shift = {"COLOR": 0, "DEPTH": -self.depth_delay_ns // 1000,
                 "IR": -self.depth_delay_ns // 1000}
        index = 0
        while any(h is not None for h in heads.values()):
            t0 = min(h[0] + shift[t] for t, h in heads.items() if h is not None)
            frame = RgbdFrame(index, t0)
            for t in present:
                h = heads[t]
                if h is not None and abs(h[0] + shift[t] - t0) < 16_000:
                    setattr(frame, t.lower() if t != "COLOR" else "color", h[1])
                    heads[t] = next(its[t], None)
            yield frame
            index += 1

    def imu(self) -> np.ndarray:
        """Every IMU sample (:data:`capture.azure_kinect.IMU_SAMPLE`), in file order."""
        if "IMU" not in self.tracks:
            return np.zeros(0, k4a.IMU_SAMPLE)
        with self._av.open(str(self.path)) as c:
            s = self._stream(c, "IMU")
            blocks = []
            for k, p in enumerate(c.demux(s)):
                if not p.size:
                    continue
                data = bytes(p)
                if len(data) % k4a.IMU_SAMPLE.itemsize:
                    raise SchemaError(self.path, "IMU", f"blocks of {k4a.IMU_SAMPLE.itemsize}"
                                      "-byte samples", f"{len(data)} bytes", frame=k)
                blocks.append(data)
        return np.frombuffer(b"".join(blocks), k4a.IMU_SAMPLE).copy()

    def summary(self) -> dict:
        """What ``forcekit inspect`` prints."""
        out = {"format": "azure_kinect_mkv", "path": str(self.path), "serial": self.serial,
               "sync_mode": self.sync_mode, "start_offset_ns": self.start_offset_ns,
               "depth_delay_ns": self.depth_delay_ns,
               "color_mode": (f"{self.color_format}_{self.color_mode.name}"
                              if self.color_mode else None),
               "depth_mode": self.depth_mode.name if self.depth_mode else None,
               "ir_mode": self.ir_mode, "streams": {}}
        for title, info in self.tracks.items():
            if title == "IMU":
                imu = self.imu()
                t = imu["acc_timestamp_ns"].astype(np.int64) / 1e9
                out["streams"]["IMU"] = {"samples": int(imu.size),
                                         "rate_hz": _rate(t), "span_s": _span(t)}
                continue
            t = self.timestamps(title) / 1e6
            out["streams"][title] = {**info, "frames": int(t.size), "rate_hz": _rate(t),
                                     "span_s": _span(t)}
        if self.color_mode:
            out["color_intrinsics"] = self.color_intrinsics().to_json()
        if self.depth_mode:
            out["depth_intrinsics"] = self.depth_intrinsics().to_json()
        out["depth_to_color"] = self.depth_to_color().tolist()
        return out


def _rate(t: np.ndarray) -> float | None:
    return round(float((t.size - 1) / (t[-1] - t[0])), 3) if t.size > 1 and t[-1] > t[0] \
        else None


def _span(t: np.ndarray) -> list[float] | None:
    return [round(float(t[0]), 6), round(float(t[-1]), 6)] if t.size else None


class AzureMkvReader(Reader):
    name = "azure_kinect_mkv"
    description = ("Azure Kinect recording (Matroska: colour, depth, IR, IMU, factory "
                   "calibration)")
    suffixes = (".mkv",)
    stream_kind = "mkv"
    role = "camera_recording"

    def open(self, path: Path) -> AzureKinectMkv:
        return AzureKinectMkv(path)


register(AzureMkvReader())
