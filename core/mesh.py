"""Triangle meshes in an object frame: loading, centring, distances.

The object frame is the mesh's bounding-box centre (what the FORCE release's
object poses refer to). Unsigned distances and closest points use open3d's
``RaycastingScene`` (exact, tolerant of open scans); signed distances use a
precomputed voxel distance field (:mod:`core.sdf`) that also works on scans
with holes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.errors import SchemaError
from core.optional import require


class ObjectMesh:
    """A mesh in its object frame (centred on its bounding-box centre).

    vertices : (V, 3) float64 metres, object frame; faces : (F, 3) int
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, name: str = "",
                 source: str = ""):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.name = name
        self.source = source
        self._scene = None

    @classmethod
    def load(cls, path: str | Path, name: str = "") -> ObjectMesh:
        """Read a mesh file and centre it on its bounding-box centre."""
        trimesh = require("trimesh", "reading object meshes")
        path = Path(path)
        if not path.is_file():
            raise SchemaError(path, None, "an object mesh file", "no such file")
        mesh = trimesh.load(path, process=False, force="mesh")
        v = np.asarray(mesh.vertices, dtype=np.float64)
        if v.size == 0 or len(mesh.faces) == 0:
            raise SchemaError(path, None, "a triangle mesh", "no faces")
        centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
        return cls(v - centre, np.asarray(mesh.faces), name or path.stem, str(path))

    @property
    def extent(self) -> np.ndarray:
        """(3,) bounding-box size in metres."""
        return self.vertices.max(axis=0) - self.vertices.min(axis=0)

    def _raycasting(self):
        if self._scene is None:
            o3d = require("open3d", "distances to object meshes", "open3d-cpu")
            scene = o3d.t.geometry.RaycastingScene()
            scene.add_triangles(o3d.core.Tensor(self.vertices.astype(np.float32)),
                                o3d.core.Tensor(self.faces.astype(np.uint32)))
            self._scene = (o3d, scene)
        return self._scene

    def closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unsigned distance and closest surface point for points in the object frame.

        points : (..., 3) metres  ->  ((...,) metres, (..., 3) metres)
        """
        o3d, scene = self._raycasting()
        flat = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        res = scene.compute_closest_points(o3d.core.Tensor(flat))
        closest = res["points"].numpy().astype(np.float64)
        dist = np.linalg.norm(closest - flat, axis=1)
        return dist.reshape(points.shape[:-1]), closest.reshape(points.shape)

    def __getstate__(self):  # the raycasting scene cannot be pickled (process pools)
        state = dict(self.__dict__)
        state["_scene"] = None
        return state
