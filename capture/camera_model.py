"""Camera intrinsics: pinhole + rational Brown-Conrady distortion, as the Azure
Kinect's factory calibration and OpenCV's ``CALIB_RATIONAL_MODEL`` use.

Pixel coordinates follow OpenCV: the centre of the top-left pixel is (0, 0);
camera frames are x right, y down, z forward (metres).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from core.errors import SchemaError


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole + rational Brown-Conrady distortion (OpenCV order k1 k2 p1 p2 k3 k4 k5 k6)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    k: tuple[float, ...] = (0.0,) * 6
    p: tuple[float, float] = (0.0, 0.0)

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def dist(self) -> np.ndarray:
        """(8,) OpenCV distortion vector."""
        k = self.k
        return np.array([k[0], k[1], self.p[0], self.p[1], k[2], k[3], k[4], k[5]])

    def scaled(self, s: float) -> Intrinsics:
        """The same lens at ``s`` times the resolution (pixel-centre convention)."""
        w, h = max(2, int(round(self.width * s))), max(2, int(round(self.height * s)))
        sx, sy = w / self.width, h / self.height
        return Intrinsics(w, h, self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5,
                          (self.cy + 0.5) * sy - 0.5, self.k, self.p)

    @classmethod
    def from_opencv(cls, width: int, height: int, matrix: np.ndarray,
                    dist: np.ndarray) -> Intrinsics:
        """From a 3 x 3 camera matrix and an OpenCV distortion vector (4, 5, 8 or more
        values: k1 k2 p1 p2 [k3 [k4 k5 k6]]; thin-prism / tilt terms must be zero)."""
        m = np.asarray(matrix, np.float64).reshape(3, 3)
        d = np.zeros(14)
        flat = np.asarray(dist, np.float64).ravel()
        d[: flat.size] = flat
        if np.any(d[8:] != 0):
            raise SchemaError(None, "distortion", "k1 k2 p1 p2 [k3 [k4 k5 k6]] (thin-prism "
                              "and tilt terms zero)", f"{np.count_nonzero(d[8:])} non-zero "
                              "thin-prism / tilt terms")
        return cls(int(width), int(height), float(m[0, 0]), float(m[1, 1]), float(m[0, 2]),
                   float(m[1, 2]), (d[0], d[1], d[4], d[5], d[6], d[7]), (d[2], d[3]))

    @classmethod
    def from_json(cls, doc: dict) -> Intrinsics:
        """Inverse of :meth:`to_json`."""
        dist = doc.get("distortion", {})
        return cls(int(doc["width"]), int(doc["height"]), float(doc["fx"]), float(doc["fy"]),
                   float(doc["cx"]), float(doc["cy"]),
                   tuple(float(x) for x in dist.get("k", (0.0,) * 6)),
                   tuple(float(x) for x in dist.get("p", (0.0, 0.0))))

    def to_json(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
                "cx": self.cx, "cy": self.cy,
                "distortion": {"model": "brown_conrady", "k": list(self.k), "p": list(self.p)}}

    def pixel_rays(self) -> np.ndarray:
        """(H, W, 3) unit ray directions (camera frame) through every pixel centre,
        undistorted with the lens model (computed once per lens; read-only)."""
        return _pixel_rays(self)


    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """(N, 3) camera-frame points -> (N, 2) distorted pixel coordinates."""
        import cv2

        px, _ = cv2.projectPoints(np.asarray(points_cam, np.float64).reshape(-1, 1, 3),
                                  np.zeros(3), np.zeros(3), self.matrix, self.dist)
        return px.reshape(-1, 2)


@functools.lru_cache(maxsize=32)
def _pixel_rays(intr: Intrinsics) -> np.ndarray:
    """Per-pixel unit rays of ``intr`` (see :meth:`Intrinsics.pixel_rays`)."""
    import cv2

    u, v = np.meshgrid(np.arange(intr.width), np.arange(intr.height))
    pts = np.stack([u, v], axis=-1).reshape(-1, 1, 2).astype(np.float64)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    und = cv2.undistortPoints(pts, intr.matrix, intr.dist, None, None, None,
                              crit).reshape(-1, 2)
    rays = np.concatenate([und, np.ones((und.shape[0], 1))], axis=1)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    rays = rays.reshape(intr.height, intr.width, 3)
    rays.flags.writeable = False
    return rays


def pose_from_json(doc: dict) -> np.ndarray:
    """(4, 4) from a rig.json pose ``{"R": 3 x 3, "t": 3}`` (p_target = R p_source + t, m)."""
    from core.transforms import make_transform

    return np.asarray(make_transform(np.asarray(doc["R"], np.float64),
                                     np.asarray(doc["t"], np.float64)))


def pose_to_json(m: np.ndarray) -> dict:
    """Inverse of :func:`pose_from_json`."""
    m = np.asarray(m)
    return {"R": m[:3, :3].tolist(), "t": m[:3, 3].tolist()}
