"""Procedural object shapes: tables, chairs, bags, shelves, boxes, baskets, suitcases.

Each category is a union of primitives (rounded boxes, capped cylinders,
capsules) with seeded proportions, evaluated as a signed distance field on a
voxel grid and meshed with marching cubes, so every shape is one closed,
manifold surface; it is then decimated to a face budget with pymeshlab.
Shapes are built y up, centred on their bounding-box centre, in metres; an
augmentation scales them to the source object's bounding box.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core.optional import require

CATEGORIES = ("table", "chair", "bag", "shelf", "box", "basket", "suitcase")
GRID = 72
"""Voxels along a shape's longest side (before decimation)."""


@dataclass(frozen=True)
class ProceduralShape:
    """A built shape: vertices (V, 3) float64 metres (bounding-box centred, y up),
    faces (F, 3) int64, and the seeded parameters that made it."""

    category: str
    seed: int
    params: dict
    vertices: np.ndarray
    faces: np.ndarray


# --------------------------------------------------------------- primitive SDFs
def rounded_box(p: np.ndarray, centre, half, r: float = 0.0) -> np.ndarray:
    """Signed distance (m) from points ``p`` (..., 3) to an axis-aligned box."""
    q = np.abs(p - np.asarray(centre)) - (np.asarray(half) - r)
    return (np.linalg.norm(np.maximum(q, 0.0), axis=-1)
            + np.minimum(q.max(axis=-1), 0.0) - r)


def cylinder_y(p: np.ndarray, centre, radius: float, half_h: float) -> np.ndarray:
    """Signed distance to a capped cylinder along y."""
    c = np.asarray(centre)
    d = np.stack([np.hypot(p[..., 0] - c[0], p[..., 2] - c[2]) - radius,
                  np.abs(p[..., 1] - c[1]) - half_h], axis=-1)
    return np.minimum(d.max(axis=-1), 0.0) + np.linalg.norm(np.maximum(d, 0.0), axis=-1)


def capsule(p: np.ndarray, a, b, radius: float) -> np.ndarray:
    """Signed distance to the capsule from ``a`` to ``b``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1) - radius


def arch(p: np.ndarray, left, right, height: float, radius: float, pieces: int = 6
         ) -> np.ndarray:
    """A handle: capsules along a half-ellipse from ``left`` to ``right``, ``height`` up."""
    left, right = np.asarray(left, float), np.asarray(right, float)
    ang = np.linspace(0.0, np.pi, pieces + 1)
    mid, half = 0.5 * (left + right), 0.5 * (right - left)
    pts = [mid - np.cos(a) * half + np.array([0.0, np.sin(a) * height, 0.0]) for a in ang]
    return np.min([capsule(p, pts[i], pts[i + 1], radius) for i in range(pieces)], axis=0)


# ------------------------------------------------------------------ categories
def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _legs(p, w, d, h, r, inset):
    xs, zs = (-w / 2 + inset, w / 2 - inset), (-d / 2 + inset, d / 2 - inset)
    return np.min([cylinder_y(p, (x, h / 2, z), r, h / 2) for x in xs for z in zs], axis=0)


def _table(rng):
    k = {"width": _u(rng, 0.8, 1.4), "depth": _u(rng, 0.5, 0.9), "height": _u(rng, 0.6, 0.8),
         "top": _u(rng, 0.03, 0.05), "leg_radius": _u(rng, 0.02, 0.035)}

    def sdf(p):
        top = rounded_box(p, (0, k["height"] - k["top"] / 2, 0),
                          (k["width"] / 2, k["top"] / 2, k["depth"] / 2), 0.005)
        legs = _legs(p, k["width"], k["depth"], k["height"] - k["top"], k["leg_radius"],
                     2.5 * k["leg_radius"])
        return np.minimum(top, legs)
    return k, sdf, (k["width"], k["height"], k["depth"])


def _chair(rng):
    k = {"width": _u(rng, 0.4, 0.5), "seat_height": _u(rng, 0.42, 0.48),
         "back_height": _u(rng, 0.35, 0.5), "leg_radius": _u(rng, 0.015, 0.025)}
    w, sh, t = k["width"], k["seat_height"], 0.04

    def sdf(p):
        seat = rounded_box(p, (0, sh - t / 2, 0), (w / 2, t / 2, w / 2), 0.005)
        back = rounded_box(p, (0, sh + k["back_height"] / 2, -w / 2 + t / 2),
                           (w / 2, k["back_height"] / 2, t / 2), 0.005)
        legs = _legs(p, w, w, sh - t, k["leg_radius"], 1.5 * k["leg_radius"])
        return np.min([seat, back, legs], axis=0)
    return k, sdf, (w, sh + k["back_height"], w)


def _bag(rng):
    k = {"width": _u(rng, 0.3, 0.45), "height": _u(rng, 0.35, 0.5), "depth": _u(rng, 0.15, 0.25),
         "handle": _u(rng, 0.08, 0.14)}
    w, h, d = k["width"], k["height"], k["depth"]

    def sdf(p):
        body = rounded_box(p, (0, h / 2, 0), (w / 2, h / 2, d / 2), min(0.05, d / 3))
        handle = arch(p, (-w / 4, h - 0.01, 0), (w / 4, h - 0.01, 0), k["handle"], 0.012)
        return np.minimum(body, handle)
    return k, sdf, (w, h + k["handle"] + 0.02, d)


def _shelf(rng):
    k = {"width": _u(rng, 0.6, 1.0), "height": _u(rng, 0.8, 1.6), "depth": _u(rng, 0.25, 0.4),
         "boards": int(rng.integers(3, 6))}
    w, h, d, t = k["width"], k["height"], k["depth"], 0.025

    def sdf(p):
        parts = [rounded_box(p, (s * (w / 2 - t / 2), h / 2, 0), (t / 2, h / 2, d / 2))
                 for s in (-1, 1)]
        parts.append(rounded_box(p, (0, h / 2, -d / 2 + 0.005), (w / 2, h / 2, 0.005)))
        for y in np.linspace(t / 2, h - t / 2, k["boards"]):
            parts.append(rounded_box(p, (0, y, 0), (w / 2, t / 2, d / 2)))
        return np.min(parts, axis=0)
    return k, sdf, (w, h, d)


def _box(rng):
    k = {"width": _u(rng, 0.3, 0.7), "height": _u(rng, 0.25, 0.6), "depth": _u(rng, 0.3, 0.6),
         "rounding": _u(rng, 0.0, 0.03)}

    def sdf(p):
        return rounded_box(p, (0, k["height"] / 2, 0),
                           (k["width"] / 2, k["height"] / 2, k["depth"] / 2), k["rounding"])
    return k, sdf, (k["width"], k["height"], k["depth"])


def _basket(rng):
    k = {"width": _u(rng, 0.4, 0.6), "height": _u(rng, 0.25, 0.4), "depth": _u(rng, 0.3, 0.45),
         "wall": _u(rng, 0.012, 0.02)}
    w, h, d, t = k["width"], k["height"], k["depth"], k["wall"]

    def sdf(p):
        outer = rounded_box(p, (0, h / 2, 0), (w / 2, h / 2, d / 2), 0.02)
        inner = rounded_box(p, (0, h / 2 + t, 0), (w / 2 - t, h / 2, d / 2 - t), 0.01)
        shell = np.maximum(outer, -inner)
        handles = np.min([arch(p, (s * (w / 2 - 0.01), h - 0.02, -0.07),
                               (s * (w / 2 - 0.01), h - 0.02, 0.07), 0.05, 0.01)
                          for s in (-1, 1)], axis=0)
        return np.minimum(shell, handles)
    return k, sdf, (w + 0.04, h + 0.06, d)


def _suitcase(rng):
    k = {"width": _u(rng, 0.4, 0.55), "height": _u(rng, 0.55, 0.75),
         "depth": _u(rng, 0.2, 0.3), "wheel_radius": _u(rng, 0.025, 0.04)}
    w, h, d, r = k["width"], k["height"], k["depth"], k["wheel_radius"]

    def sdf(p):
        body = rounded_box(p, (0, 2 * r + h / 2, 0), (w / 2, h / 2, d / 2), 0.03)
        handle = arch(p, (-0.07, 2 * r + h - 0.005, 0), (0.07, 2 * r + h - 0.005, 0), 0.05,
                      0.012)
        wheels = np.min([capsule(p, (s * (w / 2 - 0.05) - 0.015, r, -d / 2 + r),
                                 (s * (w / 2 - 0.05) + 0.015, r, -d / 2 + r), r)
                         for s in (-1, 1)], axis=0)
        return np.min([body, handle, wheels], axis=0)
    return k, sdf, (w, 2 * r + h + 0.07, d + 0.02)


BUILDERS: dict[str, Callable] = {"table": _table, "chair": _chair, "bag": _bag,
                                 "shelf": _shelf, "box": _box, "basket": _basket,
                                 "suitcase": _suitcase}


def _mesh_sdf(sdf: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray,
              grid: int) -> tuple[np.ndarray, np.ndarray]:
    skm = require("skimage.measure", "procedural shapes", "scikit-image")
    voxel = float((hi - lo).max()) / grid
    lo, hi = lo - 2 * voxel, hi + 2 * voxel
    axes = [np.arange(lo[i], hi[i] + voxel, voxel) for i in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    values = sdf(pts.reshape(-1, 3)).reshape(pts.shape[:3])
    verts, faces, _, _ = skm.marching_cubes(values.astype(np.float32), 0.0,
                                            spacing=(voxel,) * 3)
    return verts.astype(np.float64) + lo, faces.astype(np.int64)


def decimate(vertices: np.ndarray, faces: np.ndarray, max_faces: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """Quadric edge-collapse decimation to at most ``max_faces`` (pymeshlab), keeping the
    topology (a closed surface stays closed)."""
    if len(faces) <= max_faces:
        return vertices, faces
    pml = require("pymeshlab", "mesh decimation")
    ms = pml.MeshSet()
    ms.add_mesh(pml.Mesh(vertices, faces))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(max_faces),
                                                preservetopology=True, preservenormal=True,
                                                qualitythr=0.5)
    m = ms.current_mesh()
    return m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)


def build_shape(category: str, seed: int, max_faces: int = 3000, grid: int = GRID
                ) -> ProceduralShape:
    """The shape of ``category`` for ``seed`` (the same seed gives the same shape)."""
    from core.errors import ConfigError

    if category not in BUILDERS:
        raise ConfigError(f"shape category {category!r}: expected one of {', '.join(CATEGORIES)}")
    rng = np.random.default_rng([seed, CATEGORIES.index(category)])
    params, sdf, (w, h, d) = BUILDERS[category](rng)
    margin = 0.03
    lo, hi = np.array([-w / 2, 0.0, -d / 2]) - margin, np.array([w / 2, h, d / 2]) + margin
    v, f = _mesh_sdf(sdf, lo, hi, grid)
    v, f = decimate(v, f, max_faces)
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    return ProceduralShape(category, int(seed), params, v - centre, f)
