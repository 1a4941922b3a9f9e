"""Kinect-like depth rendering with open3d's ``RaycastingScene``.

Depth is the z coordinate in the depth camera's frame (what a Kinect stores),
in millimetres as uint16, 0 for invalid pixels. Artefacts, all seeded:

- noise: Gaussian with sigma = 1.0 mm + 1.5 mm x z^2 (z in metres);
- invalid pixels at depth edges (a neighbour more than 5 cm nearer or farther)
  and at grazing angles (incidence cosine below 0.15);
- random dropout of 0.5 % of pixels; beyond 5.46 m (NFOV range) invalid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capture.sim.cameras import Intrinsics
from core.optional import require

MAX_RANGE_M = 5.46


@dataclass(frozen=True)
class DepthNoise:
    """Noise model parameters (see the module text)."""

    sigma0_mm: float = 1.0
    sigma2_mm_per_m2: float = 1.5
    edge_m: float = 0.05
    grazing_cos: float = 0.15
    dropout: float = 0.005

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


def render_depth(intr: Intrinsics, world_from_depth: np.ndarray,
                 meshes: list[tuple[np.ndarray, np.ndarray]] | Scene, rng: np.random.Generator,
                 noise: DepthNoise | None = DepthNoise()) -> tuple[np.ndarray, np.ndarray]:
    """Render (H, W) uint16 depth (mm) and the noise-free (H, W) float z (m, NaN: no hit).

    meshes : [(vertices (V, 3) metres world, faces (F, 3))] or a prebuilt :class:`Scene`
    """
    scene = meshes if isinstance(meshes, Scene) else Scene.of(meshes)
    rays_c = intr.pixel_rays()
    r, t = world_from_depth[:3, :3], world_from_depth[:3, 3]
    dirs = rays_c @ r.T
    rays = np.concatenate([np.broadcast_to(t, dirs.shape), dirs], axis=-1)
    hit = scene.cast(rays)
    rng_m = hit["t_hit"].numpy().astype(np.float64)
    normal = hit["primitive_normals"].numpy().astype(np.float64)
    z = rng_m * rays_c[..., 2]  # range along the unit ray -> camera z
    z[~np.isfinite(z) | (z > MAX_RANGE_M)] = np.nan
    clean = z.copy()
    if noise is None:
        return _to_mm(clean), clean
    valid = np.isfinite(z)
    cos = np.abs(np.einsum("hwc,hwc->hw", normal, dirs))
    valid &= cos >= noise.grazing_cos
    zz = np.where(np.isfinite(z), z, 0.0)
    pad = np.pad(zz, 1, mode="edge")
    edge = np.zeros_like(valid)
    for du in (-1, 0, 1):
        for dv in (-1, 0, 1):
            nb = pad[1 + dv: 1 + dv + z.shape[0], 1 + du: 1 + du + z.shape[1]]
            edge |= np.abs(nb - zz) > noise.edge_m
    valid &= ~edge
    valid &= rng.random(z.shape) >= noise.dropout
    noisy = zz + rng.normal(size=z.shape) * noise.sigma_mm(zz) / 1000.0
    noisy[~valid] = np.nan
    return _to_mm(noisy), clean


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
    a light sensor noise (``noise_std`` grey levels); background: a dim wall grey."""
    scene = meshes if isinstance(meshes, Scene) else Scene.of(meshes)
    ids = scene.ids
    dirs = intr.pixel_rays() @ world_from_color[:3, :3].T
    rays = np.concatenate([np.broadcast_to(world_from_color[:3, 3], dirs.shape), dirs], axis=-1)
    hit = scene.cast(rays)
    geom = hit["geometry_ids"].numpy()
    normals = hit["primitive_normals"].numpy()
    shade = np.abs((normals * dirs.astype(np.float32)).sum(axis=-1))
    palette = np.full((max(ids, default=0) + 2, 3), 0.35, np.float32)  # last row: background
    for k, gid in enumerate(ids):
        palette[gid] = GEOMETRY_COLOURS[min(k, 2)]
    hit_any = geom < len(palette) - 1
    index = np.where(hit_any, geom, len(palette) - 1)
    light = np.where(hit_any, 0.3 + 0.7 * shade, 1.0).astype(np.float32)
    img = palette[index] * (255.0 * light)[..., None]
    img += noise_std * rng.standard_normal(img.shape, dtype=np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)
