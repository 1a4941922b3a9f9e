"""The shape library: procedural shapes plus user meshes, listed in a catalogue.

``build_library`` writes each usable shape as a PLY (bounding-box centred,
y up) beside ``catalogue.json``, which lists every entry with its category,
source, size, whether it is closed, its face count and, for a mesh the
library skipped (empty, unreadable, non-manifold beyond repair), the reason.
A user folder may hold meshes anywhere below it (OBJ, PLY, STL, GLB/glTF,
OFF); the category is the first folder name that is a category (``chairs/``,
``table/``) or a ShapeNet synset id, so a ShapeNet-style tree
(``<synset>/<model>/models/model_normalized.obj``) drops in.
"""

from __future__ import annotations

import json
import logging
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from augmentation.cleaning import MESH_SUFFIXES, MeshRejected, clean, read_mesh
from augmentation.shapes import CATEGORIES, build_shape
from core.atomic_io import atomic_path, atomic_write_json
from core.errors import SchemaError
from core.hashing import sha256_file

log = logging.getLogger(__name__)

CATALOGUE = "catalogue.json"
CATALOGUE_VERSION = "forcekit.shapes/1"
SHAPENET_SYNSETS = {"04379243": "table", "03001627": "chair", "02773838": "bag",
                    "02871439": "shelf", "02801938": "basket", "02747177": "basket",
                    "02933112": "shelf", "02876657": "box", "03991062": "basket"}
"""ShapeNetCore synset ids of the library's categories."""


@dataclass
class Entry:
    """One catalogue row. ``mesh``: the PLY relative to the catalogue (None if skipped);
    ``size_m``: bounding-box size in the mesh's units (metres for procedural shapes)."""

    id: str
    category: str
    source: str
    status: str = "ok"
    reason: str = ""
    mesh: str | None = None
    mesh_sha256: str = ""
    size_m: list[float] = field(default_factory=list)
    watertight: bool = False
    faces: int = 0
    seed: int | None = None
    params: dict = field(default_factory=dict)


@dataclass
class Catalogue:
    root: Path
    entries: list[Entry]

    @property
    def usable(self) -> list[Entry]:
        return [e for e in self.entries if e.status == "ok"]

    def by_id(self, entry_id: str) -> Entry:
        for e in self.entries:
            if e.id == entry_id:
                return e
        raise SchemaError(self.root / CATALOGUE, "id", "a shape id of the catalogue",
                          repr(entry_id))

    def mesh(self, entry: Entry) -> tuple[np.ndarray, np.ndarray]:
        """The entry's vertices (V, 3) and faces (F, 3), checked against its hash."""
        from core.mesh import ObjectMesh

        path = self.root / entry.mesh
        if sha256_file(path) != entry.mesh_sha256:
            raise SchemaError(path, None, f"the mesh of SHA-256 {entry.mesh_sha256[:12]}... "
                              "the catalogue records", "a different file")
        m = ObjectMesh.load(path, entry.id)
        return m.vertices, m.faces

    def write(self) -> Path:
        return atomic_write_json(self.root / CATALOGUE, {
            "schema_version": CATALOGUE_VERSION,
            "entries": [asdict(e) for e in self.entries]})


def load_catalogue(root: str | Path) -> Catalogue:
    root = Path(root)
    path = root / CATALOGUE
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SchemaError(path, None, "a shape catalogue (forcekit shapes)", str(exc)) from exc
    if doc.get("schema_version") != CATALOGUE_VERSION:
        raise SchemaError(path, "schema_version", repr(CATALOGUE_VERSION),
                          repr(doc.get("schema_version")))
    return Catalogue(root, [Entry(**e) for e in doc["entries"]])


def _write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray) -> str:
    import trimesh

    with atomic_path(path) as tmp:
        trimesh.Trimesh(vertices, faces, process=False).export(tmp)
    return sha256_file(path)


def category_of(rel: Path) -> str:
    """A user mesh's category from the folders above it (see the module text)."""
    for part in rel.parts[:-1]:
        low = part.lower()
        if low in SHAPENET_SYNSETS:
            return SHAPENET_SYNSETS[low]
        for c in CATEGORIES:
            if low in (c, c + "s", c + "es", c.replace("shelf", "shelves")):
                return c
    return "other"


def _slug(rel: Path) -> str:
    return re.sub(r"[^a-zA-Z0-9]+", "-", rel.with_suffix("").as_posix()).strip("-")[:80]


def build_library(out: str | Path, categories: tuple[str, ...] = CATEGORIES,
                  per_category: int = 3, seed: int = 0, user_dir: str | Path | None = None,
                  max_faces: int = 3000, progress: bool = False) -> Catalogue:
    """Build (or reuse) the library in ``out``: ``per_category`` procedural shapes of
    each category (seeds ``seed .. seed + per_category - 1``) and every mesh under
    ``user_dir``. Entries already built with the same source are kept."""
    from core.progress import bar as progress_bar

    out = Path(out)
    old = {}
    if (out / CATALOGUE).is_file():
        old = {(e.source, e.id): e for e in load_catalogue(out).entries}
    jobs: list[tuple[str, str, object]] = []
    for c in categories:
        for k in range(per_category):
            jobs.append((f"{c}-{seed + k:04d}", f"procedural:{c}:seed={seed + k}", (c, seed + k)))
    if user_dir is not None:
        user_dir = Path(user_dir)
        for p in sorted(user_dir.rglob("*")):
            if p.is_file() and p.suffix.lower() in MESH_SUFFIXES:
                rel = p.relative_to(user_dir)
                jobs.append((f"user-{_slug(rel)}", str(p), rel))
    entries = []
    for entry_id, source, what in progress_bar(jobs, desc="shape library", disable=not progress):
        prev = old.get((source, entry_id))
        if prev is not None and (prev.status != "ok" or (out / prev.mesh).is_file()) and \
                not isinstance(what, Path):
            entries.append(prev)
            continue
        if isinstance(what, tuple):
            shape = build_shape(*what, max_faces=max_faces)
            sha = _write_ply(out / f"{entry_id}.ply", shape.vertices, shape.faces)
            entries.append(Entry(entry_id, shape.category, source, mesh=f"{entry_id}.ply",
                                 mesh_sha256=sha, size_m=_size(shape.vertices),
                                 watertight=True, faces=int(len(shape.faces)),
                                 seed=shape.seed, params=shape.params))
            continue
        entries.append(_user_entry(out, entry_id, Path(source), what, max_faces))
    cat = Catalogue(out, entries)
    cat.write()
    return cat


def _size(v: np.ndarray) -> list[float]:
    return [round(float(x), 6) for x in np.ptp(v, axis=0)]


def _user_entry(out: Path, entry_id: str, path: Path, rel: Path, max_faces: int) -> Entry:
    category = category_of(rel)
    try:
        v, f = read_mesh(path)
        c = clean(v, f, max_faces)
    except MeshRejected as exc:
        log.warning("shape library: %s skipped: %s", path, exc)
        return Entry(entry_id, category, str(path), status="skipped", reason=str(exc))
    centre = 0.5 * (c.vertices.min(axis=0) + c.vertices.max(axis=0))
    sha = _write_ply(out / f"{entry_id}.ply", c.vertices - centre, c.faces)
    return Entry(entry_id, category, str(path), mesh=f"{entry_id}.ply", mesh_sha256=sha,
                 size_m=_size(c.vertices), watertight=c.watertight, faces=int(len(c.faces)),
                 params={"source_sha256": sha256_file(path), **c.removed})
