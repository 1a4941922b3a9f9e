"""Kinect-like depth rendering with open3d's ``RaycastingScene``.

Depth is the z coordinate in the depth camera's frame (what a Kinect stores),
in millimetres as uint16, 0 for invalid pixels. Artefacts, all seeded:

- noise: Gaussian with sigma = 1.0 mm + 1.5 mm x z^2 (z in metres);
- invalid pixels at depth edges (a neighbour more than 5 cm nearer or farther)
  and at grazing angles (incidence cosine below 0.15); with ``flying_pixels`` > 0
  that share of the edge pixels is kept instead, at a depth drawn between the pixel's
  and its farthest-off neighbour's (the mixed returns a time-of-flight camera reports
  at silhouettes);
- random dropout of 0.5 % of pixels; beyond 5.46 m (NFOV range) invalid.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from capture.sim.cameras import Intrinsics
from core.optional import require

MAX_RANGE_M = 5.46
IR_GAIN = 4000.0
"""Active-IR amplitude of a surface facing the camera 1 m away."""


@dataclass(frozen=True)
class DepthNoise:
    """Noise model parameters (see the module text)."""

    sigma0_mm: float = 1.0
    sigma2_mm_per_m2: float = 1.5
    edge_m: float = 0.05
    grazing_cos: float = 0.15
    dropout: float = 0.005
    flying_pixels: float = 0.0

    def sigma_mm(self, z_m: np.ndarray) -> np.ndarray:
        return self.sigma0_mm + self.sigma2_mm_per_m2 * z_m ** 2


@dataclass
class Scene:
    """Meshes in an open3d ``RaycastingScene``, built once and cast into by every camera.

    meshes : [(vertices (V, 3) metres world, faces (F, 3))]; ``ids[k]`` is mesh k's id.
    """

    raycasting: object
    ids: list[int]

    @classmethod
    def of(cls, meshes: list[tuple[np.ndarray, np.ndarray]]) -> Scene:
        o3d = require("open3d", "rendering", "open3d-cpu")
        scene = o3d.t.geometry.RaycastingScene()
        ids = [scene.add_triangles(o3d.core.Tensor(np.asarray(v, np.float32)),
                                   o3d.core.Tensor(np.asarray(f, np.uint32))) for v, f in meshes]
        return cls(scene, ids)

    def cast(self, rays: np.ndarray) -> dict:
        o3d = require("open3d", "rendering", "open3d-cpu")
        return self.raycasting.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))

    def cast_camera(self, intr: Intrinsics, world_from_camera: np.ndarray
                    ) -> tuple[dict, np.ndarray]:
        """Cast every pixel of a camera; returns the hits and the (H, W, 3) float32 world
        ray directions (the rays of a static camera are built once and reused)."""
        tensor, dirs = _world_rays(intr, np.asarray(world_from_camera, np.float64).tobytes())
        return self.raycasting.cast_rays(tensor), dirs


@functools.lru_cache(maxsize=64)
def _world_rays(intr: Intrinsics, pose_bytes: bytes):
    o3d = require("open3d", "rendering", "open3d-cpu")
    pose = np.frombuffer(pose_bytes, np.float64).reshape(4, 4)
    dirs = intr.pixel_rays() @ pose[:3, :3].T
    rays = np.concatenate([np.broadcast_to(pose[:3, 3], dirs.shape), dirs], axis=-1)
    dirs = dirs.astype(np.float32)
    dirs.flags.writeable = False
    return o3d.core.Tensor(rays.astype(np.float32)), dirs


def render_depth(intr: Intrinsics, world_from_depth: np.ndarray,
                 meshes: list[tuple[np.ndarray, np.ndarray]] | Scene, rng: np.random.Generator,
                 noise: DepthNoise | None = DepthNoise(), ir: bool = False):
    """Render (H, W) uint16 depth (mm) and the noise-free (H, W) float z (m, NaN: no hit).

    meshes : [(vertices (V, 3) metres world, faces (F, 3))] or a prebuilt :class:`Scene`
    ir : also return a third image, (H, W) uint16 active-IR amplitude: the Kinect's own
        illumination falling off with the squared range, times the cosine of incidence,
        with shot noise (0 where nothing is hit)
    """
    scene = meshes if isinstance(meshes, Scene) else Scene.of(meshes)
    rays_c = intr.pixel_rays()
    hit, dirs = scene.cast_camera(intr, world_from_depth)
    rng_m = hit["t_hit"].numpy().astype(np.float64)
    normal = hit["primitive_normals"].numpy()
    z = rng_m * rays_c[..., 2]  # range along the unit ray -> camera z
    z[~np.isfinite(z) | (z > MAX_RANGE_M)] = np.nan
    clean = z.copy()
    cos = np.abs(np.einsum("hwc,hwc->hw", normal, dirs)).astype(np.float64)
    amp = None
    if ir:
        hit_any = np.isfinite(rng_m)
        a = np.where(hit_any, IR_GAIN * cos / np.where(hit_any, rng_m, 1.0) ** 2, 0.0)
        a = a + rng.normal(size=a.shape) * np.sqrt(a + 1.0)
        amp = np.clip(np.rint(np.where(hit_any, a, 0.0)), 0, 65535).astype(np.uint16)
    if noise is None:
        return (_to_mm(clean), clean) + ((amp,) if ir else ())
    valid = np.isfinite(z)
    valid &= cos >= noise.grazing_cos
    zz = np.where(np.isfinite(z), z, 0.0)
    # depth edges: a 3 x 3 neighbour more than edge_m nearer or farther (replicated border)
    cv2 = require("cv2", "rendering depth", "opencv-contrib-python-headless")
    z32 = zz.astype(np.float32)
    kernel = np.ones((3, 3), np.uint8)
    far = cv2.dilate(z32, kernel, borderType=cv2.BORDER_REPLICATE)
    near = cv2.erode(z32, kernel, borderType=cv2.BORDER_REPLICATE)
    edge = (far - z32 > noise.edge_m) | (z32 - near > noise.edge_m)
    valid &= ~edge
    valid &= rng.random(z.shape) >= noise.dropout
    noisy = zz + rng.normal(size=z.shape) * noise.sigma_mm(zz) / 1000.0
    if noise.flying_pixels > 0:
        fly = edge & np.isfinite(z) & (rng.random(z.shape) < noise.flying_pixels)
        other = np.where(far - z32 > z32 - near, far, near).astype(np.float64)
        mix = rng.random(z.shape)
        noisy = np.where(fly, zz + mix * (other - zz), noisy)
        valid |= fly & (other > 0)
    noisy[~valid] = np.nan
    return (_to_mm(noisy), clean) + ((amp,) if ir else ())


def _to_mm(z: np.ndarray) -> np.ndarray:
    mm = np.where(np.isfinite(z), np.round(z * 1000.0), 0.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


GEOMETRY_COLOURS = ((0.72, 0.72, 0.70), (0.85, 0.68, 0.58), (0.45, 0.55, 0.75))
"""RGB of the floor, the body and the object in rendered colour frames."""


def render_color(intr: Intrinsics, world_from_color: np.ndarray,
                 meshes: list[tuple[np.ndarray, np.ndarray]] | Scene, rng: np.random.Generator,
                 noise_std: float = 2.0) -> np.ndarray:
    """(H, W, 3) uint8 RGB colour frame of the same scene, through the colour lens:
    Lambert shading from a head light, each mesh in its ``GEOMETRY_COLOURS`` entry,
    a light sensor noise (about ``noise_std`` grey levels); background: a dim wall grey."""
    scene = meshes if isinstance(meshes, Scene) else Scene.of(meshes)
    ids = scene.ids
    hit, dirs = scene.cast_camera(intr, world_from_color)
    geom = hit["geometry_ids"].numpy()
    normals = hit["primitive_normals"].numpy()
    shade = np.abs(np.einsum("hwc,hwc->hw", normals, dirs))
    palette = np.full((max(ids, default=0) + 2, 3), 0.35 * 255.0, np.float32)  # last: background
    for k, gid in enumerate(ids):
        palette[gid] = 255.0 * np.asarray(GEOMETRY_COLOURS[min(k, 2)])
    hit_any = geom < len(palette) - 1
    index = np.where(hit_any, geom, len(palette) - 1)
    light = np.where(hit_any, 0.3 + 0.7 * shade, 1.0).astype(np.float32)
    img = np.take(palette, index, axis=0)
    img *= light[..., None]
    # sensor noise: uniform integer steps shared by the three channels (std noise_std)
    half = max(1, int(round(noise_std * np.sqrt(3.0))))
    img += rng.integers(-half, half + 1, light.shape, dtype=np.int8)[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)
