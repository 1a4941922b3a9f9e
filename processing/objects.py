"""The object table and object meshes.

The table (``processing/data/force_objects.json`` by default, any file of the
same layout with ``--objects``) names every object of a dataset: its
annotation index, mesh file, category, action class (``carry`` or
``push_pull``) and own mass in kg (the FORCE release lacks masses, so the
shipped values are documented estimates).

Meshes are centred on their bounding-box centre, which is the object frame
the FORCE release's ``obj_pose`` / ``obj_trans`` refer to. Distances to the
surface use open3d's ``RaycastingScene`` (unsigned, so open scans such as the
chair work without repair).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from core.errors import SchemaError
from core.optional import require

ACTIONS = ("carry", "push_pull")
TABLE_VERSION = "forcekit.objects/1"


@dataclass(frozen=True)
class ObjectInfo:
    """One row of the object table."""

    index: int
    name: str
    mesh: str | None
    category: str
    action: str
    own_mass_kg: float


@dataclass
class ObjectTable:
    """All objects of a dataset, by annotation index and by name."""

    objects: list[ObjectInfo]
    source: str

    def by_index(self, index: int, file: str | None = None, where: str = "object index"
                 ) -> ObjectInfo:
        """The object with annotation ``index``; an error naming ``file`` and ``where``
        (e.g. the annotation line and sequence) when the table has none."""
        for o in self.objects:
            if o.index == index:
                return o
        raise SchemaError(file, where, "an object index of the table "
                          + str(sorted(o.index for o in self.objects)) + f" ({self.source})",
                          str(index))

    def by_name(self, name: str) -> ObjectInfo:
        for o in self.objects:
            if o.name == name:
                return o
        raise SchemaError(self.source, "name", f"one of {[o.name for o in self.objects]}",
                          repr(name))

    def to_json(self) -> dict:
        return {"schema_version": TABLE_VERSION, "source": self.source,
                "objects": [asdict(o) for o in self.objects]}


def default_table_path() -> Path:
    return Path(str(resources.files("processing").joinpath("data", "force_objects.json")))


def load_object_table(path: str | Path | None = None) -> ObjectTable:
    """Read an object table (the shipped FORCE defaults when ``path`` is None)."""
    path = Path(path) if path is not None else default_table_path()
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise SchemaError(path, None, "an object table JSON file", "no such file") from exc
    except json.JSONDecodeError as exc:
        raise SchemaError(path, None, "valid JSON", f"a parse error ({exc})") from exc
    if doc.get("schema_version") != TABLE_VERSION:
        raise SchemaError(path, "schema_version", f"'{TABLE_VERSION}'",
                          repr(doc.get("schema_version")))
    objects = []
    for i, row in enumerate(doc.get("objects", [])):
        key = f"objects[{i}]"
        missing = [k for k in ("index", "name", "mesh", "category", "action", "own_mass_kg")
                   if k not in row]
        if missing:
            raise SchemaError(path, f"{key}.{missing[0]}", "a required field", "it is missing")
        if row["action"] not in ACTIONS:
            raise SchemaError(path, f"{key}.action", f"one of {list(ACTIONS)}",
                              repr(row["action"]))
        if not isinstance(row["own_mass_kg"], (int, float)) or row["own_mass_kg"] <= 0:
            raise SchemaError(path, f"{key}.own_mass_kg", "a mass > 0 in kg",
                              repr(row["own_mass_kg"]))
        objects.append(ObjectInfo(int(row["index"]), str(row["name"]), row["mesh"],
                                  str(row["category"]), row["action"],
                                  float(row["own_mass_kg"])))
    if not objects:
        raise SchemaError(path, "objects", "at least one object", "none")
    return ObjectTable(objects, str(path))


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
