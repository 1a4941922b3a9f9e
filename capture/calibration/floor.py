"""The gravity-aligned world frame: the floor plane seen in depth, checked against
the cameras' accelerometers.

Every camera's empty-room depth frames are lifted to 3D (the depth lens's
undistorted rays), moved into the reference camera's frame through the
depth-to-colour extrinsic and the calibrated colour extrinsics, and one plane
is fitted to all of them with RANSAC (open3d's ``segment_plane``) then refined
by weighted least squares: each point weighs 1 / sigma^2 with the depth noise
sigma(z) = sigma0 + sigma2 z^2 growing with its distance, and the inliers (within
3 sigma, at least ``threshold_m``) are chosen again around each refit. A single
least-squares fit on RANSAC's inlier slab is biased towards the RANSAC plane:
far floor points are noisier than the slab is thick, so the slab truncates them
about the wrong plane. On ten simulated rigs that bias tilted the world frame by
0.10-0.17 deg (4-9 mm at the cameras); the weighted, re-selected refit leaves
0.01-0.03 deg. Its normal, turned towards the cameras, is "up". The world frame
(forcekit's: metres, +y up, floor at y = 0) has its origin
on the floor below the centroid of the cameras and its +z towards the first
camera's foot point (a convention: any rotation about the vertical is as good).
"""

from __future__ import annotations

import numpy as np

from capture.camera_model import Intrinsics
from core.errors import CaptureError
from core.optional import require


def depth_points(depth_mm: np.ndarray, intr: Intrinsics, stride: int = 2) -> np.ndarray:
    """(N, 3) metres in the depth camera's frame of the valid pixels (every
    ``stride``-th row and column)."""
    rays = intr.pixel_rays()[::stride, ::stride]
    z = depth_mm[::stride, ::stride].astype(np.float64) / 1000.0
    ok = z > 0
    return (rays[ok] / rays[ok][:, 2:3]) * z[ok][:, None]


def fit_floor(points: np.ndarray, camera_centres: np.ndarray, threshold_m: float = 0.01,
              seed: int = 0, sigma_m: np.ndarray | None = None, iterations: int = 5
              ) -> tuple[np.ndarray, float, int]:
    """Plane ``n . p + d = 0`` with unit ``n`` towards the cameras; returns (n, d,
    inlier count).

    points : (N, 3) metres, any common frame; camera_centres : (C, 3) same frame
    sigma_m : (N,) each point's depth noise (metres): the refit weighs points by
        1 / sigma^2 and keeps those within max(threshold_m, 3 sigma), ``iterations``
        times; None: one unweighted least-squares fit on RANSAC's inliers
    """
    o3d = require("open3d", "fitting the floor plane", "open3d-cpu")
    if len(points) < 100:
        raise CaptureError("floor", f"{len(points)} depth points, too few to find the floor")
    o3d.utility.random.seed(seed)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    (a, b, c, d), inliers = cloud.segment_plane(threshold_m, 3, 2000)
    inl = points[np.asarray(inliers)]
    centre = inl.mean(axis=0)
    _, _, vt = np.linalg.svd(inl - centre, full_matrices=False)
    n = vt[-1]
    if np.mean((camera_centres - centre) @ n) < 0:
        n = -n
    d, count = float(-n @ centre), len(inl)
    if sigma_m is not None:
        sigma = np.asarray(sigma_m, np.float64)
        for _ in range(iterations):
            keep = np.abs(points @ n + d) < np.maximum(threshold_m, 3.0 * sigma)
            if keep.sum() < 100:
                break
            w = 1.0 / sigma[keep] ** 2
            p = points[keep]
            c = (w[:, None] * p).sum(axis=0) / w.sum()
            cov = ((p - c) * w[:, None]).T @ (p - c)
            m = np.linalg.eigh(cov)[1][:, 0]
            n = m if m @ n >= 0 else -m
            d, count = float(-n @ c), int(keep.sum())
    return n, d, count


def world_from_reference(normal: np.ndarray, d: float, camera_centres: np.ndarray,
                         first_centre: np.ndarray) -> np.ndarray:
    """(4, 4) world_from_ref: +y along the floor normal, floor at y = 0, origin below
    the cameras' centroid, +z towards the first camera's foot point."""
    y = normal / np.linalg.norm(normal)

    def foot(p):
        return p - (p @ y + d) * y

    origin = foot(camera_centres.mean(axis=0))
    z = foot(first_centre) - origin
    z -= (z @ y) * y
    if np.linalg.norm(z) < 1e-6:
        raise CaptureError("world frame", "the first camera stands above the rig's centre: "
                           "no horizontal direction to align to")
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    ref_from_world = np.eye(4)
    ref_from_world[:3, :3] = np.stack([x, y, z], axis=1)
    ref_from_world[:3, 3] = origin
    return np.linalg.inv(ref_from_world)


def accelerometer_up(acc: np.ndarray, accel_from_depth: np.ndarray) -> np.ndarray:
    """Unit "up" in the depth camera's frame from accelerometer samples of a device
    at rest: (N, 3) m/s^2 specific force in the accelerometer frame."""
    mean = np.asarray(acc, np.float64).reshape(-1, 3).mean(axis=0)
    up_depth = accel_from_depth[:3, :3].T @ mean
    return up_depth / np.linalg.norm(up_depth)
