"""A precomputed signed distance field of a mesh, robust to open scans.

Unsigned distances at voxel centres are exact (open3d ``RaycastingScene``);
the sign comes from a voxel solid: the surface shell is closed morphologically
(sealing holes up to ``2 * close_m`` wide), cavities are filled, and the
closing is undone by an erosion, so a scan with small holes gets a proper
inside while an open container (a basket) keeps its open interior outside.
Queries interpolate trilinearly; points beyond the grid read the nearest
border value, which is positive (the grid has a margin around the mesh).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.mesh import ObjectMesh
from core.optional import require


@dataclass(frozen=True)
class DistanceField:
    """sdf : (nx, ny, nz) float32 metres (negative inside) on voxel centres
    ``origin + voxel * index`` (metres, the mesh's frame)."""

    origin: np.ndarray
    voxel: float
    sdf: np.ndarray

    def query(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) points in the mesh frame -> (...,) signed distance, metres."""
        from scipy.ndimage import map_coordinates

        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        idx = ((p - self.origin) / self.voxel).T
        out = map_coordinates(self.sdf, idx, order=1, mode="nearest")
        return out.reshape(np.shape(points)[:-1])

    def lower_bound(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) -> (...,) a value never above the true signed distance (for culling):
        inside the grid the interpolated value less one voxel, outside it the
        distance to the grid's box (the mesh lies inside the box)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        lo, hi = self.bounds
        outside = np.linalg.norm(np.maximum(lo - p, 0.0) + np.maximum(p - hi, 0.0), axis=1)
        out = outside.copy()
        inside = outside == 0.0
        if inside.any():
            out[inside] = self.query(p[inside]) - self.voxel
        return out.reshape(np.shape(points)[:-1])

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Low and high corners of the grid (metres)."""
        return self.origin, self.origin + self.voxel * (np.array(self.sdf.shape) - 1)


def build_distance_field(mesh: ObjectMesh, voxel: float = 0.01, margin: float = 0.06,
                         close_m: float = 0.02) -> DistanceField:
    """The signed distance field of ``mesh`` on a ``voxel`` grid (see the module text)."""
    ndi = require("scipy.ndimage", "distance fields", "scipy")
    lo = mesh.vertices.min(axis=0) - margin
    hi = mesh.vertices.max(axis=0) + margin
    shape = np.ceil((hi - lo) / voxel).astype(int) + 1
    axes = [lo[d] + voxel * np.arange(shape[d]) for d in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    dist, _ = mesh.closest(grid)
    dist = dist.reshape(shape)
    shell = dist <= 0.75 * voxel
    k = max(1, int(round(close_m / voxel)))
    ball = ndi.generate_binary_structure(3, 1)
    closed = ndi.binary_dilation(shell, ball, iterations=k)
    solid = ndi.binary_fill_holes(closed)
    solid = ndi.binary_erosion(solid, ball, iterations=k, border_value=0) | shell
    sdf = np.where(solid & ~shell, -dist, dist).astype(np.float32)
    return DistanceField(lo, float(voxel), sdf)
