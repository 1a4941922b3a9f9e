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

    def _grid(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) metres -> (3, N) float64 grid coordinates (voxel units)."""
        p = np.asarray(points).reshape(-1, 3)
        out = np.empty((3, p.shape[0]))
        for i in range(3):
            np.subtract(p[:, i], self.origin[i], out=out[i])
        out /= self.voxel
        return out

    def query(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) points in the mesh frame -> (...,) signed distance, metres."""
        from scipy.ndimage import map_coordinates

        out = map_coordinates(self.sdf, self._grid(points), order=1, mode="nearest")
        return out.reshape(np.shape(points)[:-1])

    def lower_bound(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) -> (...,) metres: a value ``b(p)`` with ``query(x) >= b(p) - |x - p|``
        for every x in the grid (for culling).

        The grid holds a 1-Lipschitz signed distance d at its points, and trilinear
        interpolation of it is within half a cell diagonal h (``sqrt(3) / 2`` voxels) of
        d, so ``query(x) >= d(x) - h >= d(q) - |x - q| - h`` for any grid point q. With
        q the grid point nearest p (one read, no interpolation) and ``|x - q| <= |x -
        p| + |p - q|``: ``b(p) = sdf[q] - h - |p - q|`` (``|p - q| <= h``). A point
        beyond the grid is first moved to its nearest point c on the grid's box, which
        is nearer every grid point than p is; there ``b`` is also at least its distance
        to the box less h (the mesh lies inside)."""
        half = 0.5 * np.sqrt(3.0) * self.voxel
        g = self._grid(points)
        top = np.array(self.sdf.shape, dtype=np.float64)[:, None] - 1
        c = np.clip(g, 0.0, top)
        q = np.minimum(np.floor(c + 0.5), top).astype(np.intp)
        off = c - q
        out = (self.sdf[q[0], q[1], q[2]].astype(np.float64) - half
               - self.voxel * np.sqrt(np.einsum("ij,ij->j", off, off)))
        beyond = np.flatnonzero(((g < 0) | (g > top)).any(axis=0))
        if beyond.size:
            gap = self.voxel * np.linalg.norm(g[:, beyond] - c[:, beyond], axis=0)
            out[beyond] = np.maximum(out[beyond], gap - half)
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
