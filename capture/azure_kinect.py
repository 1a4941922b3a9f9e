"""Azure Kinect conventions shared by the MKV reader and the simulator's writer:
sensor modes, the factory ``calibration.json`` and the IMU sample layout.

A mode's intrinsics are the native sensor's, cropped and scaled: the native
principal point and focal length are stored normalised by the native sensor
size with the principal point in the pixel-corner convention (the SDK's
``transformation_get_mode_specific_camera_calibration``); for a mode,
``corner = (native * size - crop) * scale``, then OpenCV's pixel-centre value is
``corner - 0.5``. Frames smaller than the mode (downscaled simulated sessions)
scale the same way once more. The crop offsets below are those of the SDK's mode
table as we know it; check them against a real recording's factory file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capture.camera_model import Intrinsics
from core.errors import SchemaError


@dataclass(frozen=True)
class Mode:
    """A sensor mode: the native sensor (w, h), the crop offset (native pixels), the
    scale from the cropped native image to the mode, and the mode's size (w, h)."""

    name: str
    native: tuple[int, int]
    crop: tuple[int, int]
    scale: float
    size: tuple[int, int]


_C, _D = (4096, 3072), (1024, 1024)
COLOR_MODES = {m.name: m for m in (
    Mode("720P", _C, (0, 384), 1280 / 4096, (1280, 720)),
    Mode("1080P", _C, (0, 384), 1920 / 4096, (1920, 1080)),
    Mode("1440P", _C, (0, 384), 2560 / 4096, (2560, 1440)),
    Mode("2160P", _C, (0, 384), 3840 / 4096, (3840, 2160)),
    Mode("1536P", _C, (0, 0), 0.5, (2048, 1536)),
    Mode("3072P", _C, (0, 0), 1.0, (4096, 3072)),
)}
DEPTH_MODES = {m.name: m for m in (
    Mode("NFOV_2X2BINNED", _D, (192, 180), 0.5, (320, 288)),
    Mode("NFOV_UNBINNED", _D, (192, 180), 1.0, (640, 576)),
    Mode("WFOV_2X2BINNED", _D, (0, 0), 0.5, (512, 512)),
    Mode("WFOV_UNBINNED", _D, (0, 0), 1.0, (1024, 1024)),
    Mode("PASSIVE_IR", _D, (0, 0), 1.0, (1024, 1024)),
)}
COLOR_FORMATS = ("MJPG", "NV12", "YUY2", "BGRA")

IMU_SAMPLE = np.dtype([("acc_timestamp_ns", "<u8"), ("acc", "<f4", 3),
                       ("gyro_timestamp_ns", "<u8"), ("gyro", "<f4", 3)])
"""One IMU sample as the recorder stores it (40 bytes, little-endian): accelerometer
timestamp (device ns) and specific force (m/s^2), gyro timestamp and rate (rad/s),
in the sensors' own frames."""

DEPTH_LOCATION = "CALIBRATION_CameraLocationD0"
COLOR_LOCATION = "CALIBRATION_CameraLocationPV0"


def color_mode(tag: str) -> tuple[str, Mode]:
    """``MJPG_720P`` -> (``MJPG``, the 720P mode)."""
    fmt, _, res = str(tag).partition("_")
    if fmt not in COLOR_FORMATS or res not in COLOR_MODES:
        raise SchemaError(None, "colour mode", f"FORMAT_RESOLUTION with FORMAT in "
                          f"{sorted(COLOR_FORMATS)} and RESOLUTION in {sorted(COLOR_MODES)}",
                          repr(tag))
    return fmt, COLOR_MODES[res]


def depth_mode(tag: str) -> Mode:
    if tag not in DEPTH_MODES:
        raise SchemaError(None, "depth mode", f"one of {sorted(DEPTH_MODES)}", repr(tag))
    return DEPTH_MODES[tag]


def native_parameters(intr: Intrinsics, mode: Mode) -> list[float]:
    """The 14 ``ModelParameters`` (cx, cy, fx, fy normalised by the native sensor;
    k1..k6; codx, cody; p2, p1) of lens ``intr`` recorded in ``mode`` (``intr`` may be
    at a smaller frame size than the mode, as in downscaled simulated sessions)."""
    k = intr.width / mode.size[0]
    centre = [((c + 0.5) / k / mode.scale + crop) / n
              for c, crop, n in ((intr.cx, mode.crop[0], mode.native[0]),
                                 (intr.cy, mode.crop[1], mode.native[1]))]
    fx = intr.fx / k / mode.scale / mode.native[0]
    fy = intr.fy / k / mode.scale / mode.native[1]
    return [centre[0], centre[1], fx, fy, *intr.k, 0.0, 0.0, intr.p[1], intr.p[0]]


def mode_intrinsics(params: list[float], mode: Mode, size: tuple[int, int] | None = None
                    ) -> Intrinsics:
    """Inverse of :func:`native_parameters`: the lens in ``mode``, at frame ``size``
    (w, h; default the mode's own size)."""
    p = [float(x) for x in params]
    if len(p) < 14:
        raise SchemaError(None, "ModelParameters", "14 Brown-Conrady parameters",
                          f"{len(p)}")
    w, h = size or mode.size
    k = w / mode.size[0]
    cx = (p[0] * mode.native[0] - mode.crop[0]) * mode.scale * k - 0.5
    cy = (p[1] * mode.native[1] - mode.crop[1]) * mode.scale * k - 0.5
    fx = p[2] * mode.native[0] * mode.scale * k
    fy = p[3] * mode.native[1] * mode.scale * k
    return Intrinsics(int(w), int(h), fx, fy, cx, cy, tuple(p[4:10]), (p[13], p[12]))


def rt_matrix(rt: dict) -> np.ndarray:
    """(4, 4) from a calibration ``Rt`` (``Rotation`` 9 row-major, ``Translation`` 3 m)."""
    m = np.eye(4)
    m[:3, :3] = np.asarray(rt["Rotation"], np.float64).reshape(3, 3)
    m[:3, 3] = np.asarray(rt["Translation"], np.float64)
    return m


def rt_json(m: np.ndarray) -> dict:
    return {"Rotation": [float(x) for x in np.asarray(m)[:3, :3].ravel()],
            "Translation": [float(x) for x in np.asarray(m)[:3, 3]]}


@dataclass
class FactoryCalibration:
    """The parts of ``calibration.json`` forcekit uses.

    depth_params / color_params : 14 ModelParameters each
    depth_to_color : (4, 4) colour camera from depth camera (metres)
    accel_from_depth, gyro_from_depth : (4, 4) IMU frames from the depth camera
    """

    depth_params: list[float]
    color_params: list[float]
    depth_to_color: np.ndarray
    accel_from_depth: np.ndarray
    gyro_from_depth: np.ndarray
    serial: str = ""

    @classmethod
    def parse(cls, doc: dict, source: str = "calibration.json") -> FactoryCalibration:
        try:
            info = doc["CalibrationInformation"]
            cams = {c["Location"]: c for c in info["Cameras"]}
            imus = {s["SensorType"].rsplit("_", 1)[-1]: s for s in info["InertialSensors"]}
            depth, color = cams[DEPTH_LOCATION], cams[COLOR_LOCATION]
            return cls(list(depth["Intrinsics"]["ModelParameters"]),
                       list(color["Intrinsics"]["ModelParameters"]),
                       rt_matrix(color["Rt"]) @ np.linalg.inv(rt_matrix(depth["Rt"])),
                       rt_matrix(imus["Accelerometer"]["Rt"]), rt_matrix(imus["Gyro"]["Rt"]),
                       str(info.get("Metadata", {}).get("SerialId", "")))
        except (KeyError, TypeError, ValueError) as exc:
            raise SchemaError(source, "CalibrationInformation",
                              "Cameras D0 and PV0 with Intrinsics and Rt, InertialSensors "
                              "(Gyro, Accelerometer)", f"missing or malformed ({exc!r})"
                              ) from exc
