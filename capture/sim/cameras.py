"""Simulated RGB-D cameras with Azure-Kinect-like models, and the lab rig.

Camera frames follow OpenCV: x right, y down, z forward (metres). Intrinsics
use OpenCV's rational Brown-Conrady model (k1..k6, p1, p2), as the Azure
Kinect's calibration does. ``world_from_color`` maps colour-camera points to
the world (+y up, floor y = 0); ``depth_to_color`` maps depth-camera points
to the colour camera, as the Kinect's extrinsic does.

Defaults (full scale): colour 1280 x 720 (720p, fx = fy = 605 px), depth
640 x 576 (NFOV unbinned, fx = fy = 504 px); 4 cameras on a 2.8 m circle around a
4 x 4 m capture area, 2.0 m high, looking at the area's centre at 0.9 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capture.camera_model import Intrinsics, pose_to_json

COLOR_720P = Intrinsics(1280, 720, 605.0, 605.0, 639.5, 364.5,
                        (0.35, -2.5, 1.5, 0.2, -2.3, 1.4), (0.0005, -0.0003))
DEPTH_NFOV = Intrinsics(640, 576, 504.0, 504.0, 319.5, 331.5,
                        (0.6, 0.15, 0.0, 0.95, 0.3, 0.02), (0.0001, -0.0002))
DEPTH_TO_COLOR_T = np.array([-0.032, -0.002, 0.004])
DEPTH_TO_COLOR_TILT_DEG = 6.0


@dataclass(frozen=True)
class SimCamera:
    """One RGB-D device of the rig."""

    serial: str
    color: Intrinsics
    depth: Intrinsics
    world_from_color: np.ndarray   # (4, 4)
    depth_to_color: np.ndarray     # (4, 4)

    @property
    def world_from_depth(self) -> np.ndarray:
        return self.world_from_color @ self.depth_to_color

    def to_json(self) -> dict:
        return {"serial": self.serial, "model": "sim", "color": self.color.to_json(),
                "depth": self.depth.to_json(), "depth_scale_m": 0.001,
                "depth_to_color": pose_to_json(self.depth_to_color),
                "world_from_camera": pose_to_json(self.world_from_color)}


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """(4, 4) world_from_camera for an OpenCV camera at ``eye`` looking at ``target``."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))  # image right
    x /= np.linalg.norm(x)
    y = np.cross(z, x)                      # image down
    m = np.eye(4)
    m[:3, :3] = np.stack([x, y, z], axis=1)
    m[:3, 3] = eye
    return m


def _depth_to_color() -> np.ndarray:
    a = np.radians(DEPTH_TO_COLOR_TILT_DEG)
    m = np.eye(4)
    m[:3, :3] = [[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]
    m[:3, 3] = DEPTH_TO_COLOR_T
    return m


def lab_rig(num_cameras: int = 4, radius: float = 2.8, height: float = 2.0,
            target=(0.0, 0.9, 0.0), scale: float = 1.0, seed: int = 0) -> list[SimCamera]:
    """Cameras evenly around the capture area (a small seeded jitter on each pose)."""
    rng = np.random.default_rng(seed)
    cams = []
    for i in range(num_cameras):
        a = 2 * np.pi * i / num_cameras + np.pi / 4 + rng.normal(scale=0.03)
        eye = np.array([radius * np.sin(a), height + rng.normal(scale=0.03),
                        radius * np.cos(a)])
        serial = f"{int(rng.integers(10**11, 10**12)):012d}"
        cams.append(SimCamera(serial, COLOR_720P.scaled(scale), DEPTH_NFOV.scaled(scale),
                              look_at(eye, np.asarray(target) + rng.normal(scale=0.02, size=3)),
                              _depth_to_color()))
    return cams


def rig_document(cameras: list[SimCamera], rig_id: str = "sim-rig", fps: float = 30.0) -> dict:
    """The rig.json content (``forcekit.rig/1``) a rig has before calibration: each
    device's factory intrinsics and depth-to-colour extrinsic, no world extrinsics
    (those are for ``forcekit calibrate`` to find; the truth is in ``ground_truth/``)."""
    cams = []
    for c in cameras:
        doc = c.to_json()
        del doc["world_from_camera"]
        cams.append(doc)
    return {"schema_version": "forcekit.rig/1", "rig_id": rig_id, "calibrated": False,
            "world_frame": {"up": "+y", "units": "m"},
            "cameras": cams,
            "imu_suit": {"kind": "xsens_mvn", "segments": 23, "sensors": 17, "frame_rate": 60},
            "sync": {"clock": "hardware", "master": cameras[0].serial, "frame_rate": fps}}
