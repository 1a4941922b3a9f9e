"""Foreground depth points: what moves in front of the empty room, lifted to the world.

A pixel is foreground when its depth is valid and nearer than the empty-room
background by more than ``margin_m`` (or the background has no depth there).
Points are lifted through the depth lens's undistorted rays and moved into the
world with the calibrated ``world_from_camera`` and the depth-to-colour
extrinsic; points at the floor (y < ``floor_m``) or outside the capture area are
dropped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.camera_model import Intrinsics, pose_from_json
from core.errors import CaptureError
from core.optional import require


@dataclass
class DepthCamera:
    """A calibrated depth camera: its lens, world_from_depth (4, 4) and empty-room depth
    (h, w) float64 mm (0: no depth), all at ``stride`` (every stride-th row and column)."""

    serial: str
    rays: np.ndarray          # (h, w, 3) rays with z = 1, depth camera frame
    world_from_depth: np.ndarray
    background_mm: np.ndarray
    stride: int

    @classmethod
    def from_rig(cls, cam: dict, background: Path, stride: int = 2) -> DepthCamera:
        """From a calibrated rig.json camera and its ``background/<serial>/depth`` folder."""
        cv2 = require("cv2", "reading depth", "opencv-contrib-python-headless")
        serial = cam["serial"]
        if "world_from_camera" not in cam:
            raise CaptureError("foreground", "the rig is not calibrated (no "
                               "world_from_camera); run forcekit calibrate first", serial)
        files = sorted((Path(background) / serial / "depth").glob("*.png"))
        if not files:
            raise CaptureError("foreground", "no empty-room depth frames", serial,
                               Path(background) / serial / "depth")
        bg = np.median(np.stack([cv2.imread(str(f), cv2.IMREAD_UNCHANGED).astype(np.float64)
                                 for f in files]), axis=0)[::stride, ::stride]
        rays = Intrinsics.from_json(cam["depth"]).pixel_rays()[::stride, ::stride]
        world_from_depth = pose_from_json(cam["world_from_camera"]) @ \
            pose_from_json(cam["depth_to_color"])
        return cls(serial, rays / rays[..., 2:3], world_from_depth, bg, stride)

    def foreground(self, depth_mm: np.ndarray, margin_m: float = 0.06, floor_m: float = 0.02,
                   area_m: float = 4.0) -> np.ndarray:
        """(N, 3) world points (metres) of a full-resolution depth frame's foreground."""
        d = depth_mm[::self.stride, ::self.stride].astype(np.float64)
        fg = (d > 0) & ((self.background_mm == 0) | (d < self.background_mm - 1000 * margin_m))
        if not fg.any():
            return np.zeros((0, 3))
        p = self.rays[fg] * (d[fg] / 1000.0)[:, None]
        w = p @ self.world_from_depth[:3, :3].T + self.world_from_depth[:3, 3]
        return w[(w[:, 1] > floor_m) & (np.abs(w[:, 0]) < area_m) & (np.abs(w[:, 2]) < area_m)]
