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


INVALID_ID = 4294967295
"""Geometry id of a ray that hits nothing (open3d's ``RaycastingScene.INVALID_ID``)."""


def _floor_rectangle(vertices: np.ndarray, faces: np.ndarray) -> tuple | None:
    """(height, x0, x1, z0, z1) when the mesh is a horizontal, axis-aligned rectangle of
    two triangles (the lab floor), else None."""
    v = np.asarray(vertices, np.float64)
    if v.shape != (4, 3) or len(faces) != 2 or np.ptp(v[:, 1]) > 0:
        return None
    xs, zs = np.unique(v[:, 0]), np.unique(v[:, 2])
    if len(xs) != 2 or len(zs) != 2:
        return None
    return float(v[0, 1]), float(xs[0]), float(xs[1]), float(zs[0]), float(zs[1])


@dataclass
class Scene:
    """Meshes to cast rays into, built once per frame and cast into by every camera.

    meshes : [(vertices (V, 3) metres world, faces (F, 3))]; ``ids[k]`` is mesh k's id
    in the hits. A horizontal, axis-aligned rectangle (the lab floor) is intersected
    analytically, and only the rays that can reach the other meshes' bounding box are
    cast into open3d's ``RaycastingScene`` (an Embree BVH): the body and the object fill
    a fifth of a view or less, so a frame costs a fraction of casting every pixel, with
    the same hits (``reference=True`` casts every ray into every mesh, for tests).
    """

    raycasting: object | None
    ids: list[int]
    floor: tuple | None = None
    floor_id: int = 0
    bounds: tuple[tuple[np.ndarray, np.ndarray], ...] = ()
    mesh_ids: tuple[int, ...] = ()
    reference: bool = False
    threads: int = 0

    @classmethod
    def of(cls, meshes: list[tuple[np.ndarray, np.ndarray]], reference: bool = False,
           threads: int = 0) -> Scene:
        """The scene of ``meshes``; ``threads``: how many threads build and cast into it
        (0: open3d's default, every CPU; 1 in a process that shares the CPUs with others)."""
        o3d = require("open3d", "rendering", "open3d-cpu")
        floor, floor_id, ids, mesh_ids = None, 0, [], []
        dynamic = []
        for k, (v, f) in enumerate(meshes):
            rect = None if reference or floor is not None else _floor_rectangle(v, f)
            if rect is not None:
                floor, floor_id = rect, k
            else:
                dynamic.append((k, v, f))
            ids.append(k)
        scene = None
        if dynamic:
            scene = o3d.t.geometry.RaycastingScene(nthreads=threads)
            for k, v, f in dynamic:
                got = scene.add_triangles(o3d.core.Tensor(np.asarray(v, np.float32)),
                                          o3d.core.Tensor(np.asarray(f, np.uint32)))
                mesh_ids.append(k)
                assert got == len(mesh_ids) - 1
            boxes = tuple((np.asarray(v, np.float64).min(axis=0),
                           np.asarray(v, np.float64).max(axis=0)) for _, v, _ in dynamic)
        return cls(scene, ids, floor, floor_id, boxes if dynamic else (), tuple(mesh_ids),
                   reference, threads)

    def cast_camera(self, intr: Intrinsics, world_from_camera: np.ndarray
                    ) -> tuple[dict, np.ndarray]:
        """Cast every pixel of a camera. Returns the hits, ``{"t_hit": (H, W) float32
        metres (inf: none), "geometry_ids": (H, W) uint32 (INVALID_ID: none),
        "cos": (H, W) float32 |surface normal . ray| (0: none),
        "blocks": [(rows, columns) slices]: outside them only the floor was hit}``, and the
        (H, W, 3) float32 world ray directions (the rays of a static camera are built once
        and reused)."""
        pose = np.asarray(world_from_camera, np.float64)
        key = pose.tobytes()
        tensor, dirs = _world_rays(intr, key)
        h, w = dirs.shape[:2]
        if self.floor is not None:
            t_hit, gid, cos = (a.copy() for a in _floor_hits(intr, key, self.floor,
                                                             self.floor_id))
        else:
            t_hit = np.full((h, w), np.inf, np.float32)
            gid = np.full((h, w), INVALID_ID, np.uint32)
            cos = np.zeros((h, w), np.float32)
        out = {"t_hit": t_hit, "geometry_ids": gid, "cos": cos, "blocks": []}
        if self.raycasting is None:
            return out, dirs
        blocks = None if self.reference else _blocks(
            [_box_pixels(intr, pose, lo, hi) for lo, hi in self.bounds])
        if blocks is None:
            blocks = [(slice(0, h), slice(0, w))]
        o3d = require("open3d", "rendering", "open3d-cpu")
        remap = np.asarray(self.mesh_ids, np.uint32)
        for block in blocks:
            if block == (slice(0, h), slice(0, w)):
                hit = self.raycasting.cast_rays(tensor, nthreads=self.threads)
            else:
                sub = dirs[block].reshape(-1, 3)
                rays = np.concatenate([np.broadcast_to(pose[:3, 3].astype(np.float32),
                                                       sub.shape), sub], axis=1)
                hit = self.raycasting.cast_rays(o3d.core.Tensor(rays), nthreads=self.threads)
            view_t, view_g, view_c = t_hit[block], gid[block], cos[block]  # views: written
            th = hit["t_hit"].numpy().reshape(view_t.shape)
            nearer = th < view_t
            ids = hit["geometry_ids"].numpy().reshape(view_t.shape)
            n = hit["primitive_normals"].numpy().reshape(*view_t.shape, 3)
            d = dirs[block]
            shade = np.abs(n[..., 0] * d[..., 0] + n[..., 1] * d[..., 1] + n[..., 2] * d[..., 2])
            np.copyto(view_t, th, where=nearer)
            np.copyto(view_g, remap[np.minimum(ids, len(remap) - 1)], where=nearer)
            np.copyto(view_c, shade, where=nearer)
        out["blocks"] = blocks
        return out, dirs


def _blocks(blocks: list) -> list | None:
    """The pixel blocks to cast: one per mesh, or their bounding block when that is no
    larger than the two apart (the body holding the object); None: cast every pixel."""
    if any(b is None for b in blocks):
        return None
    blocks = [b for b in blocks if b[0].start < b[0].stop and b[1].start < b[1].stop]

    def area(b):
        return (b[0].stop - b[0].start) * (b[1].stop - b[1].start)

    while len(blocks) > 1:
        a, b = blocks[0], blocks[1]
        both = (slice(min(a[0].start, b[0].start), max(a[0].stop, b[0].stop)),
                slice(min(a[1].start, b[1].start), max(a[1].stop, b[1].stop)))
        if area(both) > area(a) + area(b):
            break  # apart: cast separately (an overlap is cast twice, harmlessly)
        blocks = [both, *blocks[2:]]
    return blocks


@functools.lru_cache(maxsize=64)
def _world_rays(intr: Intrinsics, pose_bytes: bytes):
    o3d = require("open3d", "rendering", "open3d-cpu")
    pose = np.frombuffer(pose_bytes, np.float64).reshape(4, 4)
    dirs = intr.pixel_rays() @ pose[:3, :3].T
    rays = np.concatenate([np.broadcast_to(pose[:3, 3], dirs.shape), dirs], axis=-1)
    dirs = dirs.astype(np.float32)
    dirs.flags.writeable = False
    return o3d.core.Tensor(rays.astype(np.float32)), dirs


@functools.lru_cache(maxsize=64)
def _floor_hits(intr: Intrinsics, pose_bytes: bytes, floor: tuple, floor_id: int):
    """The floor rectangle's hits for a static camera (computed once; read-only)."""
    height, x0, x1, z0, z1 = floor
    pose = np.frombuffer(pose_bytes, np.float64).reshape(4, 4)
    dirs = intr.pixel_rays() @ pose[:3, :3].T
    o = pose[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (height - o[1]) / dirs[..., 1]
    p = o + t[..., None] * dirs
    hit = (t > 0) & (p[..., 0] >= x0) & (p[..., 0] <= x1) & (p[..., 2] >= z0) & (p[..., 2] <= z1)
    t_hit = np.where(hit, t, np.inf).astype(np.float32)
    gid = np.where(hit, floor_id, INVALID_ID).astype(np.uint32)
    cos = np.where(hit, np.abs(dirs[..., 1].astype(np.float32)), 0.0).astype(np.float32)
    for a in (t_hit, gid, cos):
        a.flags.writeable = False
    return t_hit, gid, cos


@functools.lru_cache(maxsize=32)
def _normalised(intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Each pixel ray's x / z and y / z in the camera frame (undistorted)."""
    r = intr.pixel_rays()
    return r[..., 0] / r[..., 2], r[..., 1] / r[..., 2]


def _box_pixels(intr: Intrinsics, world_from_camera: np.ndarray, lo: np.ndarray,
                hi: np.ndarray, margin: float = 0.01) -> tuple[slice, slice] | None:
    """(rows, columns): the pixel block whose rays may hit the box ``lo``..``hi``
    (world, metres, grown by ``margin``), or None when the camera is too close to tell
    (then every pixel is cast). The box's image lies in the rectangle of its corners'
    pinhole projections (a convex set in front of the camera projects into the hull of
    its corners); the rows and columns whose undistorted rays reach into that rectangle
    in normalised coordinates bound the block, so the lens distortion is accounted for
    (the block may be a little larger than needed, never smaller)."""
    corners = np.array(np.meshgrid(*zip(lo - margin, hi + margin, strict=True), indexing="ij")
                       ).reshape(3, -1).T
    cam = (corners - world_from_camera[:3, 3]) @ world_from_camera[:3, :3]
    if np.any(cam[:, 2] <= 0.05):
        return None
    x, y = cam[:, 0] / cam[:, 2], cam[:, 1] / cam[:, 2]
    row_lo, row_hi, col_lo, col_hi = _normalised_ranges(intr)
    rows = np.flatnonzero((row_lo <= y.max()) & (row_hi >= y.min()))
    cols = np.flatnonzero((col_lo <= x.max()) & (col_hi >= x.min()))
    if not rows.size or not cols.size:
        return slice(0, 0), slice(0, 0)
    return slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)


@functools.lru_cache(maxsize=32)
def _normalised_ranges(intr: Intrinsics):
    """Per image row, the smallest and largest y / z of its pixels' rays; per column
    the same of x / z (camera frame, undistorted): a pixel block that holds every ray
    of a normalised rectangle is found from these in O(H + W)."""
    nx, ny = _normalised(intr)
    return ny.min(axis=1), ny.max(axis=1), nx.min(axis=0), nx.max(axis=0)


def render_depth(intr: Intrinsics, world_from_depth: np.ndarray,
                 meshes: list[tuple[np.ndarray, np.ndarray]] | Scene, rng: np.random.Generator,
                 noise: DepthNoise | None = DepthNoise(), ir: bool = False):
    """Render (H, W) uint16 depth (mm) and the noise-free (H, W) float32 z (m, NaN: no hit).

    meshes : [(vertices (V, 3) metres world, faces (F, 3))] or a prebuilt :class:`Scene`
    ir : also return a third image, (H, W) uint16 active-IR amplitude: the Kinect's own
        illumination falling off with the squared range, times the cosine of incidence,
        with shot noise (0 where nothing is hit)

    The arrays are float32 throughout: at the 5.46 m range a float32 resolves 0.5 um,
    far below the millimetres stored.
    """
    scene = meshes if isinstance(meshes, Scene) else Scene.of(meshes)
    hit, dirs = scene.cast_camera(intr, world_from_depth)
    rng_m = hit["t_hit"]  # float32 range along the unit ray, inf: no hit
    hit_any = rng_m < np.inf
    z = rng_m * _ray_z(intr)  # -> camera z
    seen = z <= MAX_RANGE_M  # False where nothing is hit (inf)
    clean = np.where(seen, z, np.float32(np.nan))
    cos = hit["cos"]  # 0 where nothing is hit
    amp = None
    if ir:  # drawn where something is hit only
        at = np.flatnonzero(hit_any)
        r = rng_m.ravel()[at]
        a = cos.ravel()[at] * np.float32(IR_GAIN) / (r * r)
        a += rng.standard_normal(a.shape, np.float32) * np.sqrt(a + np.float32(1.0))
        amp = np.zeros(z.shape, np.uint16)
        amp.ravel()[at] = np.clip(np.rint(a), 0, 65535)
    if noise is None:
        return (_to_mm(clean), clean) + ((amp,) if ir else ())
    zz = np.where(seen, z, np.float32(0.0))
    # depth edges: a 3 x 3 neighbour more than edge_m nearer or farther (replicated border)
    cv2 = require("cv2", "rendering depth", "opencv-contrib-python-headless")
    kernel = np.ones((3, 3), np.uint8)
    far = cv2.dilate(zz, kernel, borderType=cv2.BORDER_REPLICATE)
    near = cv2.erode(zz, kernel, borderType=cv2.BORDER_REPLICATE)
    edge_m = np.float32(noise.edge_m)
    edge = (far - zz > edge_m) | (zz - near > edge_m)
    valid = seen & (cos >= np.float32(noise.grazing_cos)) & ~edge
    valid &= rng.random(z.shape, np.float32) >= np.float32(noise.dropout)
    at = np.flatnonzero(valid)  # the noise is drawn for the pixels kept only
    zv = zz.ravel()[at]
    sigma_m = (np.float32(noise.sigma0_mm) + np.float32(noise.sigma2_mm_per_m2) * zv * zv) \
        * np.float32(1e-3)
    noisy = np.full(z.shape, np.float32(np.nan))
    noisy.ravel()[at] = zv + rng.standard_normal(zv.shape, np.float32) * sigma_m
    if noise.flying_pixels > 0:
        fly = edge & seen & (rng.random(z.shape, np.float32) < noise.flying_pixels)
        other = np.where(far - zz > zz - near, far, near)
        mix = rng.random(z.shape, np.float32)
        fly &= other > 0
        noisy[fly] = (zz + mix * (other - zz))[fly]
    return (_to_mm(noisy), clean) + ((amp,) if ir else ())


@functools.lru_cache(maxsize=32)
def _ray_z(intr: Intrinsics) -> np.ndarray:
    """(H, W) float32 z component of the unit pixel rays (read-only)."""
    z = np.ascontiguousarray(intr.pixel_rays()[..., 2], np.float32)
    z.flags.writeable = False
    return z


def _to_mm(z: np.ndarray) -> np.ndarray:
    """(H, W) metres (NaN: none) -> uint16 millimetres (0: none)."""
    mm = np.rint(z * np.float32(1000.0))
    np.clip(mm, 0, 65535, out=mm)
    mm[np.isnan(mm)] = 0
    return mm.astype(np.uint16)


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
    palette = np.full((max(ids, default=0) + 2, 3), 0.35 * 255.0, np.float32)  # last: background
    for k, gid in enumerate(ids):
        palette[gid] = 255.0 * np.asarray(GEOMETRY_COLOURS[min(k, 2)])
    if scene.floor is not None:  # the lit floor is the same on every frame: shade the block
        img = _floor_colour(intr, np.asarray(world_from_color, np.float64).tobytes(),
                            scene.floor, scene.floor_id, palette.tobytes()).copy()
        blocks = hit["blocks"]
    else:
        img = np.empty((*hit["cos"].shape, 3), np.uint8)
        blocks = [(slice(None), slice(None))]
    for block in blocks:
        img[block] = _shaded(hit["geometry_ids"][block], hit["cos"][block], palette)
    # sensor noise: uniform integer steps shared by the three channels (std noise_std);
    # on the truncated shading, exactly clip(shade + noise) truncated as before
    half = max(1, int(round(noise_std * np.sqrt(3.0))))
    noise = rng.integers(-half, half + 1, img.shape[:2], dtype=np.int8)
    # clip(img + noise) with OpenCV's saturating uint8 arithmetic: one of the two is 0
    cv2 = require("cv2", "rendering colour", "opencv-contrib-python-headless")
    up = np.maximum(noise, 0).view(np.uint8)
    down = np.maximum(-noise, 0).view(np.uint8)
    return cv2.subtract(cv2.add(img, cv2.merge((up, up, up))), cv2.merge((down, down, down)))


def _shaded(geom: np.ndarray, cos: np.ndarray, palette: np.ndarray) -> np.ndarray:
    """Lambert shading from a head light, truncated to uint8 (..., 3)."""
    hit_any = geom < len(palette) - 1
    index = np.where(hit_any, geom, len(palette) - 1)
    light = np.where(hit_any, 0.3 + 0.7 * cos, 1.0).astype(np.float32)
    img = np.take(palette, index, axis=0)
    img *= light[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=64)
def _floor_colour(intr: Intrinsics, pose_bytes: bytes, floor: tuple, floor_id: int,
                  palette_bytes: bytes) -> np.ndarray:
    """(H, W, 3) uint8: the floor alone, shaded, before noise (a static camera's)."""
    _, gid, cos = _floor_hits(intr, pose_bytes, floor, floor_id)
    palette = np.frombuffer(palette_bytes, np.float32).reshape(-1, 3)
    img = _shaded(gid, cos, palette)
    img.flags.writeable = False
    return img
