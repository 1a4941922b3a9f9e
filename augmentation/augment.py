"""Augmenting a processed sequence with another object shape.

For a source sequence and a library shape: the shape is centred and scaled to
the source object's bounding box (per axis, or uniformly so that it fits);
each contact point moves to the nearest point of the new surface; per contact
run, the hand skin vertex nearest the source contact is the hand point that
the IK (:mod:`augmentation.ik`) brings onto that point, lifted off the
surface by the source's own gap (at most ``clearance_mm``), with the change
ramped in and out over ``ramp_s`` around each run. The object's motion, the
human force, the resistance, the actions and the outcome are kept; the
joints, the contacts and the contact points are recomputed with the new body
and shape. Every parameter is recorded (``Variant``), so that
:func:`augment_sequence` with the same record reproduces the variant exactly.
"""

from __future__ import annotations

import json
import zlib
from dataclasses import asdict, dataclass, field

import numpy as np

from augmentation.ik import ARMS, IKConfig, solve
from core.body import BodyModel
from core.errors import SchemaError
from core.mesh import ObjectMesh
from core.rotations import axis_angle_to_matrix
from core.runs import true_runs

VARIANT_VERSION = "forcekit.augmentation/1"
HAND_VERTICES = 160


@dataclass
class Variant:
    """Everything that defines one augmented sequence."""

    variant_id: str
    source: str
    source_sha256: str
    shape_id: str
    shape_category: str
    shape_source: str
    shape_mesh_sha256: str
    scale_mode: str
    scale: list[float]
    clearance_mm: float
    ramp_s: float
    ik: dict
    seed: int
    source_object: str = ""
    schema_version: str = VARIANT_VERSION
    results: dict = field(default_factory=dict)

    @property
    def object_name(self) -> str:
        return self.variant_id


def variant_id(source: str, shape_id: str) -> str:
    return f"{source}~{shape_id}"


def choose_shapes(source: str, shape_ids: list[str], count: int, seed: int) -> list[str]:
    """``count`` library shapes for ``source``: seeded by ``seed`` and the sequence name,
    without repeats while the library has enough."""
    rng = np.random.default_rng([seed, zlib.crc32(source.encode())])
    ids = sorted(shape_ids)
    if count <= len(ids):
        return [ids[i] for i in rng.choice(len(ids), size=count, replace=False)]
    return [ids[i] for i in rng.choice(len(ids), size=count, replace=True)]


def align(source: ObjectMesh, vertices: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Centre ``vertices`` on their bounding box and scale them to the source's box.

    mode : ``axis`` (each axis to the source's extent) or ``uniform`` (the largest
    uniform scale that fits inside the source's box). Returns (vertices, scale (3,)).
    """
    v = np.asarray(vertices, np.float64)
    v = v - 0.5 * (v.min(axis=0) + v.max(axis=0))
    ratio = source.extent / np.maximum(np.ptp(v, axis=0), 1e-9)
    scale = ratio if mode == "axis" else np.full(3, ratio.min())
    return v * scale, scale


def _closest_with_normals(mesh: ObjectMesh, points: np.ndarray):
    """Closest points (N, 3) and the outward face normals (N, 3) there."""
    o3d, scene = mesh._raycasting()
    res = scene.compute_closest_points(o3d.core.Tensor(points.astype(np.float32)))
    return (res["points"].numpy().astype(np.float64),
            res["primitive_normals"].numpy().astype(np.float64))


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def hand_targets(model: BodyModel, seq: dict, src_mesh: ObjectMesh, new_mesh: ObjectMesh,
                 clearance_m: float, ramp_frames: int):
    """IK targets, weights and wrist-frame hand points for both hands (see module text).

    Returns targets (T, 2, 3) world, weights (T, 2), hand_local (T, 2, 3) wrist frame,
    and the transferred contact points (T, 2, 3) object frame (NaN without contact).
    """
    poses, trans = np.asarray(seq["poses"], np.float64), np.asarray(seq["trans"], np.float64)
    betas = np.asarray(seq["betas"], np.float64)
    t = poses.shape[0]
    rot = axis_angle_to_matrix(np.asarray(seq["obj_rot"], np.float64))
    otr = np.asarray(seq["obj_trans"], np.float64)
    contacts = np.asarray(seq["contacts"], bool)
    kin = model.kinematics(poses, betas if betas.size else None, trans)
    g = np.asarray(kin.transforms)
    ids = model.hand_vertex_ids(HAND_VERTICES)
    targets = np.zeros((t, 2, 3))
    weights = np.zeros((t, 2))
    local = np.zeros((t, 2, 3))
    moved = np.full((t, 2, 3), np.nan)
    for h, side in enumerate(("left", "right")):
        wrist = ARMS[side][-1]
        runs = true_runs(contacts[:, h])
        if not runs:
            continue
        frames = np.arange(t)
        verts = model.skin_points(kin, np.repeat(frames, len(ids[side])),
                                  np.tile(ids[side], t)).reshape(t, len(ids[side]), 3)
        src_pts = np.asarray(seq["contact_points"], np.float64)[:, h]
        for s, e in runs:
            mid = (s + e) // 2
            cp_world = rot[mid] @ src_pts[mid] + otr[mid]
            k = int(np.argmin(np.linalg.norm(verts[mid] - cp_world, axis=1)))
            lo, hi = max(0, s - ramp_frames), min(t, e + ramp_frames)
            span = np.arange(lo, hi)
            v = verts[span, k]
            inv = np.linalg.inv(g[span, wrist])
            local[span, h] = (inv[:, :3, :3] @ v[..., None])[..., 0] + inv[:, :3, 3]
            # the run's frames: the transferred point, lifted by the source's gap
            run = np.arange(s, e)
            new_pts, normals = _closest_with_normals(new_mesh, src_pts[run])
            moved[run, h] = new_pts
            v_obj = np.einsum("tji,tj->ti", rot[run], verts[run, k] - otr[run])
            gap, _ = src_mesh.closest(v_obj)
            lift = np.minimum(gap, clearance_m)[:, None] * normals
            targets[run, h] = np.einsum("tij,tj->ti", rot[run], new_pts + lift) + otr[run]
            weights[run, h] = 1.0
            # ramps: the offset at the run's ends, faded in and out
            for edge, side_frames in ((s, np.arange(lo, s)), (e - 1, np.arange(e, hi))):
                if side_frames.size == 0:
                    continue
                offset = targets[edge, h] - verts[edge, k]
                fade = _smoothstep(1.0 - np.abs(side_frames - edge) / (ramp_frames + 1))
                free = weights[side_frames, h] == 0
                f = side_frames[free]
                targets[f, h] = verts[f, k] + fade[free][:, None] * offset
                weights[f, h] = 1.0
    return targets, weights, local, moved


def augment_sequence(seq: dict, model: BodyModel, src_mesh: ObjectMesh, shape_vertices,
                     shape_faces, variant: Variant) -> tuple[dict, ObjectMesh, Variant]:
    """The augmented arrays, the aligned object mesh and the variant with its results."""
    from processing.contacts import ContactConfig, hand_contacts

    verts, scale = align(src_mesh, shape_vertices, variant.scale_mode)
    if variant.scale and not np.allclose(scale, variant.scale, rtol=0, atol=1e-12):
        raise SchemaError(variant.source, "scale", f"the recorded scale {variant.scale}",
                          f"{scale.tolist()} (the source object changed)")
    new_mesh = ObjectMesh(verts, shape_faces, variant.object_name)
    fps = float(seq["fps"])
    ramp = max(1, int(round(variant.ramp_s * fps)))
    targets, weights, local, moved = hand_targets(model, seq, src_mesh, new_mesh,
                                                  variant.clearance_mm / 1000.0, ramp)
    betas = np.asarray(seq["betas"], np.float64)
    res = solve(model, seq["poses"], betas if betas.size else None, seq["trans"], targets,
                weights, local, fps, IKConfig(**variant.ik))
    out = dict(seq)
    dtype = np.asarray(seq["poses"]).dtype
    out["poses"] = res.poses.astype(dtype)
    kin = model.kinematics(res.poses, betas if betas.size else None, seq["trans"])
    out["joints"] = np.asarray(kin.transforms)[:, :22, :3, 3].astype(
        np.asarray(seq["joints"]).dtype)
    rot = axis_angle_to_matrix(np.asarray(seq["obj_rot"], np.float64))
    otr = np.asarray(seq["obj_trans"], np.float64)
    ids = model.hand_vertex_ids(HAND_VERTICES)
    t = res.poses.shape[0]
    hands = {side: model.skin_points(kin, np.repeat(np.arange(t), len(ids[side])),
                                     np.tile(ids[side], t)).reshape(t, len(ids[side]), 3)
             for side in ("left", "right")}
    contacts, points, dists = hand_contacts(hands, rot, otr, new_mesh, ContactConfig(), fps)
    out["contacts"] = contacts
    out["contact_points"] = points.astype(np.asarray(seq["contact_points"]).dtype)
    out["obj_id"] = np.array(variant.object_name)
    out["sequence_id"] = np.array(variant.variant_id)
    src_contacts = np.asarray(seq["contacts"], bool)
    at_contact = dists[src_contacts]
    legs = [0, 1, 2, 4, 5, 7, 8, 10, 11]
    results = {
        "spine_used": res.spine, "ik_iterations": res.iterations,
        "ik_residual_max_mm": _nanmax(res.residual_m) * 1000.0,
        "hand_surface_max_mm": float(at_contact.max() * 1000.0) if at_contact.size else None,
        "hand_surface_mean_mm": float(at_contact.mean() * 1000.0) if at_contact.size else None,
        "pelvis_legs_max_mm": float(np.abs(out["joints"][:, legs].astype(np.float64)
                                           - np.asarray(seq["joints"])[:, legs]).max() * 1000.0),
        "contact_frames": [int(x) for x in contacts.sum(axis=0)],
        "source_contact_frames": [int(x) for x in src_contacts.sum(axis=0)],
    }
    variant = Variant(**{**asdict(variant), "scale": [float(x) for x in scale],
                         "results": results})
    prov = json.loads(str(seq["provenance"]))
    out["provenance"] = np.array(json.dumps({**prov, "augmentation": asdict(variant)},
                                            sort_keys=True))
    return out, new_mesh, variant


def _nanmax(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else 0.0
