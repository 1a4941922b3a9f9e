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

from core.errors import SchemaError
from core.mesh import ObjectMesh  # noqa: F401  (re-exported: the object frame's mesh)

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
