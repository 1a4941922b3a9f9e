"""Cleaning user meshes with pymeshlab before they join the shape library.

Merge close vertices, remove duplicate and degenerate faces and unreferenced
vertices, repair non-manifold edges and vertices, close holes up to a size,
and decimate to a face budget. A mesh that cannot be used (empty, unreadable,
nothing left after cleaning, still non-manifold) raises :class:`MeshRejected`
with the reason the catalogue records.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.optional import require

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")


class MeshRejected(Exception):
    """A mesh the library skips, with the reason."""


@dataclass(frozen=True)
class CleanMesh:
    """vertices (V, 3) float64 (the file's units), faces (F, 3) int64, and what the
    cleaning found: whether the result is closed (watertight) and what it removed."""

    vertices: np.ndarray
    faces: np.ndarray
    watertight: bool
    removed: dict


def read_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A file's triangles as arrays (scenes flattened into one mesh); raises
    :class:`MeshRejected` for unreadable or empty files."""
    trimesh = require("trimesh", "reading meshes")
    path = Path(path)
    try:
        if path.stat().st_size == 0:
            raise MeshRejected("empty file")
        mesh = trimesh.load(path, force="mesh", process=False)
    except MeshRejected:
        raise
    except Exception as exc:  # trimesh raises many kinds for a broken file
        raise MeshRejected(f"unreadable ({type(exc).__name__}: {str(exc)[:120]})") from exc
    v = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
    f = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(v) == 0 or len(f) == 0:
        raise MeshRejected("no triangles in the file")
    if not np.isfinite(v).all():
        raise MeshRejected("vertices that are not finite numbers")
    return v, f


def clean(vertices: np.ndarray, faces: np.ndarray, max_faces: int = 3000,
          max_hole_edges: int = 100) -> CleanMesh:
    """Clean a triangle mesh (see the module text)."""
    pml = require("pymeshlab", "cleaning meshes")
    trimesh = require("trimesh", "cleaning meshes")
    ms = pml.MeshSet()
    ms.add_mesh(pml.Mesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int32)))
    f0 = ms.current_mesh().face_number()
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    if diag <= 0:
        raise MeshRejected("all vertices at one point")
    ms.meshing_merge_close_vertices(threshold=pml.PureValue(1e-6 * diag))
    ms.meshing_remove_duplicate_faces()
    ms.meshing_remove_null_faces()
    ms.meshing_remove_unreferenced_vertices()
    after_basic = ms.current_mesh().face_number()
    if after_basic == 0:
        raise MeshRejected("no faces left after removing degenerate and duplicate ones")
    ms.meshing_repair_non_manifold_edges()
    ms.meshing_repair_non_manifold_vertices()
    ms.meshing_remove_unreferenced_vertices()
    try:
        ms.meshing_close_holes(maxholesize=max_hole_edges)
    except pml.PyMeshLabException:
        pass  # a mesh whose holes cannot be closed stays open (still usable)
    if ms.current_mesh().face_number() > max_faces:
        ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(max_faces),
                                                    preservetopology=True, qualitythr=0.5)
    m = ms.current_mesh()
    v, f = m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)
    if len(f) == 0:
        raise MeshRejected("no faces left after repair")
    tm = trimesh.Trimesh(v, f, process=False)
    edges = np.sort(tm.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    if (counts > 2).any():
        raise MeshRejected(f"non-manifold beyond repair ({int((counts > 2).sum())} edges "
                           "shared by more than two faces)")
    watertight = bool(tm.is_watertight)
    with np.errstate(all="ignore"):  # a flat closed mesh has zero volume
        inverted = watertight and tm.volume < 0
    if inverted:
        f = f[:, ::-1].copy()
    return CleanMesh(v, f, watertight, {"faces_in": int(f0), "faces_out": int(len(f)),
                                        "degenerate_or_duplicate": int(f0 - after_basic)})
