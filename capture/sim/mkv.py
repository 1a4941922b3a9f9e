"""Azure-Kinect-style Matroska recordings written with PyAV (FORMATS.md).

One file per device and take, laid out as the Azure Kinect recorder does:

- track ``COLOR``: MJPEG, the very JPEG bytes of the image sequence
  (``K4A_COLOR_MODE`` = ``MJPG_720P``);
- track ``DEPTH``: raw 16-bit big-endian grey, millimetres, codec tag ``b16g``
  (``V_MS/VFW/FOURCC``; ``K4A_DEPTH_MODE`` = ``NFOV_UNBINNED``);
- track ``IR``: raw 16-bit active-IR amplitude, the same codec (``K4A_IR_MODE`` = ``ACTIVE``);
- track ``IMU``: one block per frame of accelerometer + gyro samples, each
  :data:`capture.azure_kinect.IMU_SAMPLE` (40 bytes, the Azure Kinect's layout), a
  subtitle track with the recorder's codec id ``S_K4A/IMU`` (``K4A_IMU_MODE`` = ``ON``).
  FFmpeg cannot mux that codec id, so the track is muxed as ``S_TEXT/UTF8`` and its
  CodecID element is then rewritten in place (:func:`set_imu_codec_id`: the shorter id
  plus a 2-byte EBML Void element, so no size or offset changes). As in a file from
  Microsoft's recorder, FFmpeg knows no decoder for the track: readers take its raw
  packets;
- attachment ``calibration.json`` (:func:`calibration_json`);
- container tags ``K4A_DEVICE_SERIAL_NUMBER``, ``K4A_WIRED_SYNC_MODE``,
  ``K4A_START_OFFSET_NS``, ``K4A_DEPTH_DELAY_NS``, ``K4A_SUBORDINATE_DELAY_NS``
  (subordinates).

Block timestamps are relative to ``K4A_START_OFFSET_NS`` (device time of the
first frame). FFmpeg's Matroska muxer stores them in milliseconds, so a block
time is the device time rounded to 1 ms; the image sequence's
``timestamps.csv`` and the IMU samples keep exact device times.

Intrinsics in ``calibration.json`` are for the native sensors (colour
4096 x 3072, depth 1024 x 1024), see :mod:`capture.azure_kinect`; simulated
sessions at ``--scale`` below 1 store frames smaller than the mode, and
readers scale the mode's intrinsics to the frames' size.
"""

from __future__ import annotations

import fractions
from pathlib import Path

import numpy as np

from capture.azure_kinect import (
    COLOR_LOCATION,
    COLOR_MODES,
    DEPTH_LOCATION,
    DEPTH_MODES,
    IMU_SAMPLE,
    native_parameters,
    rt_json,
)
from capture.sim.cameras import SimCamera
from core.atomic_io import atomic_path
from core.errors import SchemaError
from core.optional import require

TIME_BASE = fractions.Fraction(1, 1_000_000)
IMU_RATE_HZ = 1600.0
COLOR_MODE, DEPTH_MODE = COLOR_MODES["720P"], DEPTH_MODES["NFOV_UNBINNED"]
COLOR_MODE_TAG = "MJPG_720P"
ACC_FROM_DEPTH = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
ACC_FROM_DEPTH_T = np.array([-0.0510, 0.0034, 0.0015])
"""Accelerometer / gyro frame relative to the depth camera (rotation, metres)."""


def calibration_json(cam: SimCamera) -> dict:
    """The device's factory calibration as the Azure Kinect stores it."""
    acc = np.eye(4)
    acc[:3, :3], acc[:3, 3] = ACC_FROM_DEPTH, ACC_FROM_DEPTH_T

    def camera(loc, purpose, intr, mode, rt):
        return {"Location": loc, "Purpose": purpose, "MetricRadius": 1.7,
                "SensorWidth": mode.native[0], "SensorHeight": mode.native[1],
                "Intrinsics": {"ModelType": "CALIBRATION_LensDistortionModelBrownConrady",
                               "ModelParameterCount": 14,
                               "ModelParameters": native_parameters(intr, mode)},
                "Rt": rt_json(rt)}

    return {"CalibrationInformation": {
        "Cameras": [
            camera(DEPTH_LOCATION, "CALIBRATION_CameraPurposeDepth",
                   cam.depth, DEPTH_MODE, np.eye(4)),
            camera(COLOR_LOCATION, "CALIBRATION_CameraPurposePhotoVideo",
                   cam.color, COLOR_MODE, cam.depth_to_color)],
        "InertialSensors": [
            {"SensorType": "CALIBRATION_InertialSensorType_Gyro", "Rt": rt_json(acc)},
            {"SensorType": "CALIBRATION_InertialSensorType_Accelerometer", "Rt": rt_json(acc)}],
        "Metadata": {"SerialId": cam.serial, "FactoryCalDate": "2026-01-01",
                     "Version": {"Major": 1, "Minor": 2}, "DeviceName": "AzureKinect-PV",
                     "Notes": "forcekit simulated device"}}}


def imu_samples(cam: SimCamera, t0_us: int, t1_us: int, rng: np.random.Generator,
                acc_noise: float = 0.02, gyro_noise: float = 0.002,
                acc_bias: float = 0.03) -> np.ndarray:
    """Structured :data:`IMU_SAMPLE` array of a static device from device time ``t0_us``
    to ``t1_us``: the accelerometer reads the specific force of gravity (+9.81 m/s^2
    up, world) in its own frame plus bias and noise; the gyro reads noise."""
    n = max(1, int((t1_us - t0_us) * 1e-6 * IMU_RATE_HZ))
    t_ns = t0_us * 1000 + np.rint(np.arange(n) * 1e9 / IMU_RATE_HZ).astype(np.uint64)
    world_from_depth = cam.world_from_depth[:3, :3]
    up = ACC_FROM_DEPTH @ world_from_depth.T @ np.array([0.0, 9.81, 0.0])
    bias = rng.normal(0, acc_bias, 3)
    out = np.zeros(n, IMU_SAMPLE)
    out["acc_timestamp_ns"] = t_ns
    out["gyro_timestamp_ns"] = t_ns
    out["acc"] = up + bias + rng.normal(0, acc_noise, (n, 3))
    out["gyro"] = rng.normal(0, gyro_noise, (n, 3))
    return out


class KinectMkvWriter:
    """Write one device's take; use as a context manager (the file appears, atomically,
    when the block ends without an error)."""

    def __init__(self, path: Path, cam: SimCamera, start_us: int, sync_mode: str,
                 fps: float = 30.0, color_format: str = "MJPG"):
        """color_format : ``MJPG`` (the JPEG bytes given to :meth:`add`) or ``BGRA``
        (raw 32-bit frames, as the recorder's ``BGRA_720P`` mode stores them)."""
        if color_format not in ("MJPG", "BGRA"):
            raise ValueError(f"colour format must be MJPG or BGRA, got {color_format!r}")
        self.path, self.cam, self.start_us, self.sync_mode = Path(path), cam, start_us, sync_mode
        self.fps, self.color_format = fps, color_format

    def __enter__(self) -> KinectMkvWriter:
        av = require("av", "writing Azure Kinect MKV files", "av")
        import json

        self._av = av
        self._atomic = atomic_path(self.path)
        tmp = self._atomic.__enter__()
        self._tmp = tmp
        c = av.open(str(tmp), "w", format="matroska",
                    options={"allow_raw_vfw": "1", "strict": "unofficial",
                             "fflags": "+bitexact", "write_crc32": "0"})
        self.container = c
        c.metadata.update({"K4A_DEVICE_SERIAL_NUMBER": self.cam.serial,
                           "K4A_WIRED_SYNC_MODE": self.sync_mode,
                           "K4A_START_OFFSET_NS": str(self.start_us * 1000),
                           "K4A_DEPTH_DELAY_NS": "0",
                           "K4A_IMU_MODE": "ON",
                           "K4A_CALIBRATION_FILE": "calibration.json"})
        if self.sync_mode == "SUBORDINATE":
            c.metadata["K4A_SUBORDINATE_DELAY_NS"] = "0"
        if self.color_format == "MJPG":
            col = c.add_mux_stream("mjpeg", width=self.cam.color.width,
                                   height=self.cam.color.height, time_base=TIME_BASE)
        else:
            col = c.add_stream("rawvideo", rate=int(round(self.fps)))
            col.width, col.height, col.pix_fmt = self.cam.color.width, self.cam.color.height, \
                "bgra"
            col.codec_context.codec_tag = "BGRA"
            col.time_base = TIME_BASE
        col.metadata.update({"title": "COLOR", "K4A_COLOR_MODE":
                             COLOR_MODE_TAG.replace("MJPG", self.color_format)})
        self.color = col
        self.depth = self._raw("DEPTH", {"K4A_DEPTH_MODE": DEPTH_MODE.name})
        self.ir = self._raw("IR", {"K4A_IR_MODE": "ACTIVE"})
        self.imu = c.add_mux_stream("subrip", time_base=TIME_BASE)
        self.imu.metadata["title"] = "IMU"
        c.add_attachment("calibration.json", "application/octet-stream",
                         json.dumps(calibration_json(self.cam), indent=1).encode())
        return self

    def _raw(self, title: str, tags: dict):
        s = self.container.add_stream("rawvideo", rate=int(round(self.fps)))
        s.width, s.height, s.pix_fmt = self.cam.depth.width, self.cam.depth.height, "gray16be"
        s.codec_context.codec_tag = "b16g"
        s.time_base = TIME_BASE
        s.metadata.update({"title": title, **tags})
        return s

    def _packet(self, data: bytes, stream, t_us: int, duration_us: int = 0):
        p = self._av.Packet(data)
        p.stream, p.time_base = stream, TIME_BASE
        p.pts = p.dts = t_us - self.start_us
        if duration_us:
            p.duration = duration_us
        p.is_keyframe = True
        self.container.mux(p)

    def add(self, t_us: int, color: bytes | np.ndarray, depth_mm: np.ndarray, ir: np.ndarray,
            imu: np.ndarray) -> None:
        """One capture: colour (JPEG bytes for MJPG, an (H, W, 3) uint8 RGB array for
        BGRA), (H, W) uint16 depth (mm) and IR at device time ``t_us`` (microseconds), and
        the IMU samples since the previous capture."""
        if self.color_format == "MJPG":
            self._packet(color, self.color, t_us)
        else:
            rgb = np.asarray(color, np.uint8)
            bgra = np.concatenate([rgb[..., ::-1], np.full(rgb.shape[:2] + (1,), 255,
                                                            np.uint8)], axis=-1)
            frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(bgra), format="bgra")
            frame.pts, frame.time_base = t_us - self.start_us, TIME_BASE
            for p in self.color.encode(frame):
                self.container.mux(p)
        for stream, img in ((self.depth, depth_mm), (self.ir, ir)):
            frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(img, np.uint16),
                                                     format="gray16be")
            frame.pts, frame.time_base = t_us - self.start_us, TIME_BASE
            for p in stream.encode(frame):
                self.container.mux(p)
        if imu.size:
            first = int(imu["acc_timestamp_ns"][0]) // 1000
            self._packet(imu.tobytes(), self.imu, first, int(round(1e6 / self.fps)))

    def __exit__(self, exc_type, exc, tb):
        try:
            if exc_type is None:
                streams = (self.depth, self.ir) + ((self.color,) if self.color_format != "MJPG"
                                                   else ())
                for s in streams:
                    for p in s.encode(None):
                        self.container.mux(p)
        finally:
            self.container.close()
        if exc_type is None:
            set_imu_codec_id(self._tmp)
        return self._atomic.__exit__(exc_type, exc, tb)


MUXED_IMU_CODEC = b"\x86\x8bS_TEXT/UTF8"
"""The IMU track's CodecID element as FFmpeg muxes it (EBML id 0x86, size 11)."""
RECORDER_IMU_CODEC = b"\x86\x89S_K4A/IMU" + b"\xec\x80"
"""The recorder's CodecID (size 9) followed by an empty EBML Void element (id 0xEC,
size 0): the same 13 bytes, so every parent size and offset stays valid."""


def set_imu_codec_id(path: Path) -> None:
    """Rewrite the IMU track's codec id of a freshly muxed file to ``S_K4A/IMU``, in
    place (the file is still the writer's temp file)."""
    data = Path(path).read_bytes()
    at = data.find(MUXED_IMU_CODEC)
    count = data.count(MUXED_IMU_CODEC)
    if count != 1:
        raise SchemaError(path, "IMU CodecID", "one S_TEXT/UTF8 element to rewrite",
                          f"{count}")
    with open(path, "r+b") as fh:
        fh.seek(at)
        fh.write(RECORDER_IMU_CODEC)
