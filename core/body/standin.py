"""The built-in stand-in body: an SMPL-H-compatible model that ships with forcekit.

SMPL-family model files are licensed and cannot ship, so without them the
toolkit builds this one. It follows SMPL's conventions exactly, so SMPL /
SMPL-H pose parameters (such as the FORCE release's) drive it correctly:

- the SMPL-H kinematic tree (22 body joints in SMPL order + 30 hand joints);
- rest pose SMPL's T-pose: y up, facing +z, arms along the x axis (left
  arm towards +x), palms down, every joint frame aligned with the world;
- the pelvis joint at SMPL's rest position (so ``smpl_trans`` places it where
  SMPL would), segment lengths from de Leva (1996)'s male table (see
  :mod:`core.body.anthropometry`), which are close to SMPL's mean shape;
- a closed skin mesh (smooth union of rounded cones and ellipsoids,
  marching cubes, quadric decimation to a few thousand vertices) with
  linear-blend-skinning weights from the distance to each bone;
- a joint regressor that reproduces the rest joints exactly from the skin;
- 5 shape components (stature, girth, leg length, arm length, torso girth),
  each about one standard deviation per unit; no pose blend shapes.

The model is written in the SMPL ``.npz`` key layout and loaded with the same loader
as real SMPL files. **It ships built** (:data:`STANDIN_FILE`, 0.5 MB), and
:func:`load_standin` loads that file, so every machine uses the same arrays and every
output records the same model id (:data:`STANDIN_ID`). Building takes a few seconds and
is deterministic on one machine, but not across machines in the last bits: numpy's
AVX-512 paths for ``exp`` and friends round differently from its AVX2 ones, so an AVX-512
host built a model 1e-16 off with another id, its imports of the FORCE release hashed
differently (``benchmark.data.split_hash``) and the server refused the committed
baselines trained on an AVX2 host's import. The shipped file is the AVX2 build (the
one every committed import and result used); to rebuild it on any host::

    NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL" python -c \
        "from core.body.standin import write_standin as w; w('core/body/data/standin_v1.npz')"

Where the shipped file is missing (a stripped install), the model is built on first use
and cached under ``$FORCEKIT_CACHE`` (default ``~/.cache/forcekit``) with a warning.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from core.atomic_io import atomic_save_npz
from core.body.anthropometry import DE_LEVA_MALE
from core.body.model import BodyModel
from core.body.skeleton import FINGERS, SMPLH_JOINT_NAMES, SMPLH_PARENTS
from core.optional import require

STANDIN_VERSION = 1
STANDIN_NAME = "forcekit-standin"
STANDIN_FILE = Path(__file__).parent / "data" / f"standin_v{STANDIN_VERSION}.npz"
"""the shipped, canonical build of the stand-in (the module's docstring)"""
STANDIN_ID = "forcekit-standin@4999c1398d64aa0f"
"""the shipped stand-in's ``BodyModel.id``: what every import without SMPL files records"""
SMPL_PELVIS_REST = np.array([0.0, -0.22, 0.02])
"""Pelvis joint of SMPL's mean-shape rest pose (metres, model frame)."""

SHAPE_COMPONENTS = ("stature", "girth", "leg_length", "arm_length", "torso_girth")
VOXEL_M = 0.005
ANKLE_HEIGHT = 0.039 * 1.741
"""Lateral malleolus above the sole: 0.039 x stature (Drillis & Contini, 1966)."""
TARGET_FACES = 9000


def _length(seg: str) -> float:
    return DE_LEVA_MALE[seg][1]


def rest_joints() -> np.ndarray:
    """(52, 3) float64 rest joints, metres, model frame (pelvis at SMPL's rest position)."""
    j = np.zeros((52, 3))
    ankle_h = ANKLE_HEIGHT
    knee_h = ankle_h + _length("shank")
    hip_h = knee_h + _length("thigh")
    trunk = _length("upper_trunk") + _length("middle_trunk") + _length("lower_trunk")
    neck_h = hip_h + trunk
    head_len = _length("head")

    def put(i, x, y, z, mirror=True):
        j[i] = (x, y, z)
        if mirror:
            j[i + 1] = (-x, y, z)

    j[0] = (0.0, hip_h + 0.16 * trunk, 0.0)
    put(1, 0.075, hip_h, 0.0)
    j[3] = (0.0, hip_h + 0.36 * trunk, -0.01)
    put(4, 0.09, knee_h, 0.01)
    j[6] = (0.0, hip_h + 0.56 * trunk, -0.005)
    put(7, 0.085, ankle_h, -0.02)
    j[9] = (0.0, hip_h + 0.66 * trunk, 0.0)
    put(10, 0.10, 0.02, 0.12)
    j[12] = (0.0, neck_h, -0.02)
    put(13, 0.075, hip_h + 0.86 * trunk, -0.015)
    j[15] = (0.0, neck_h + 0.30 * head_len, 0.03)
    sh_x, sh_y = 0.18, hip_h + 0.90 * trunk
    put(16, sh_x, sh_y, -0.02)
    put(18, sh_x + _length("upper_arm"), sh_y - 0.01, -0.03)
    wrist_x = sh_x + _length("upper_arm") + _length("forearm")
    put(20, wrist_x, sh_y - 0.005, -0.035)
    # Fingers (left hand; the right is the mirror image): knuckle offsets from the wrist
    # and phalanx lengths, the middle knuckle at the hand length (wrist -> MET3).
    hand = _length("hand")
    knuckles = {"index": (hand - 0.004, 0.0, 0.022), "middle": (hand, 0.0, 0.003),
                "pinky": (hand - 0.016, -0.003, -0.034), "ring": (hand - 0.006, -0.001, -0.016),
                "thumb": (0.025, -0.012, 0.022)}
    phalanges = {"index": (0.040, 0.024), "middle": (0.045, 0.028), "pinky": (0.032, 0.019),
                 "ring": (0.042, 0.026), "thumb": (0.034, 0.030)}
    thumb_dir = np.array([0.75, -0.15, 0.64])
    for f, finger in enumerate(FINGERS):
        base = 22 + 3 * f
        j[base] = j[20] + knuckles[finger]
        d = thumb_dir / np.linalg.norm(thumb_dir) if finger == "thumb" else np.array([1.0, 0, 0])
        j[base + 1] = j[base] + d * phalanges[finger][0]
        j[base + 2] = j[base + 1] + d * phalanges[finger][1]
        j[base + 15] = j[base] * (-1, 1, 1)
        j[base + 16] = j[base + 1] * (-1, 1, 1)
        j[base + 17] = j[base + 2] * (-1, 1, 1)
    # The sole is at y = 0 here; move the pelvis onto SMPL's rest position.
    return j + (SMPL_PELVIS_REST - j[0])


def _bone_ends(joints: np.ndarray) -> dict[int, np.ndarray]:
    """End points of the bones of leaf joints (toes, finger tips), metres."""
    ends = {}
    for o in (0, 1):
        ends[10 + o] = joints[10 + o] + (0, -0.005, 0.07)
        for f in range(5):
            tip = 24 + 3 * f + 15 * o
            ends[tip] = joints[tip] + (joints[tip] - joints[tip - 1]) * 0.8
    return ends


# Radius (start, end) in metres of the bones each joint drives; joints not
# listed drive ellipsoids (trunk, head, feet, palms) instead of bones.
_BONE_RADII = {
    1: (0.085, 0.058), 4: (0.055, 0.042), 10: (0.03, 0.025), 12: (0.055, 0.05),
    13: (0.06, 0.05), 16: (0.048, 0.040), 18: (0.040, 0.030),
}
_FINGER_RADII = ((0.0092, 0.0086), (0.0086, 0.0082), (0.0082, 0.0075))


def _bones(joints: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray, float, float]]:
    """Bones as (driving joint, start, end, radius at start, radius at end), metres."""
    radii = dict(_BONE_RADII)
    for a, b in ((1, 2), (4, 5), (10, 11), (13, 14), (16, 17), (18, 19)):
        radii[b] = radii[a]
    for j in range(22, 52):
        radii[j] = _FINGER_RADII[(j - 22) % 3]
    ends = _bone_ends(joints)
    bones = []
    for jid, r in radii.items():
        kids = [c for c in range(1, 52) if SMPLH_PARENTS[c] == jid]
        for end in [joints[c] for c in kids] or [ends[jid]]:
            bones.append((jid, joints[jid], end, *r))
    return bones


def _ellipsoids(joints: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Ellipsoids as (driving joint, centre, semi-axes), metres."""
    hip_y, sole_y = joints[1, 1], joints[7, 1] - ANKLE_HEIGHT
    out = [
        (0, np.array([0.0, hip_y + 0.03, -0.005]), np.array([0.165, 0.13, 0.115])),
        (3, np.array([0.0, joints[3, 1] + 0.06, 0.0]), np.array([0.145, 0.13, 0.105])),
        (6, np.array([0.0, joints[6, 1] + 0.03, 0.0]), np.array([0.155, 0.12, 0.11])),
        (9, np.array([0.0, joints[9, 1] + 0.05, -0.01]), np.array([0.17, 0.14, 0.105])),
        (15, joints[15] + (0, 0.05, 0.005), np.array([0.077, 0.11, 0.097])),
    ]
    for o, sgn in ((0, 1.0), (1, -1.0)):
        ankle = joints[7 + o]
        out.append((7 + o, np.array([ankle[0], sole_y + 0.035, ankle[2] + 0.065]),
                    np.array([0.045, 0.035, 0.13])))
        wrist = joints[20 + o]
        out.append((20 + o, wrist + (sgn * 0.05, -0.004, -0.004), np.array([0.055, 0.017, 0.05])))
    return out


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    h = np.clip(k - np.abs(a - b), 0.0, None) / k
    return np.minimum(a, b) - h * h * k * 0.25


def _cone_sdf(p: np.ndarray, a: np.ndarray, b: np.ndarray, ra: float, rb: float) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1) - (ra + (rb - ra) * t)


def _ellipsoid_sdf(p: np.ndarray, c: np.ndarray, r: np.ndarray) -> np.ndarray:
    q = (p - c) / r
    return (np.linalg.norm(q, axis=-1) - 1.0) * r.min()


def _skin_surface(joints: np.ndarray):
    """Vertices (N, 3) and faces (F, 3) of the closed skin, before decimation."""
    marching_cubes = require("skimage.measure", "building the stand-in body",
                             "scikit-image").marching_cubes

    lo = np.array([-0.98, joints[7, 1] - ANKLE_HEIGHT - 0.02, -0.2])
    hi = np.array([0.98, joints[15, 1] + 0.2, 0.3])
    shape = np.ceil((hi - lo) / VOXEL_M).astype(int) + 1
    sdf = np.full(shape, 1.0, dtype=np.float32)
    prims = [("cone", b) for b in _bones(joints)] + [("ell", e) for e in _ellipsoids(joints)]
    for kind, prim in prims:
        if kind == "cone":
            jid, a, b, ra, rb = prim
            r, blend = max(ra, rb), (0.004 if jid >= 20 else 0.03)
            box_lo, box_hi = np.minimum(a, b) - r, np.maximum(a, b) + r
        else:
            jid, c, rad = prim
            blend = 0.004 if jid >= 20 else 0.04
            box_lo, box_hi = c - rad, c + rad
        i0 = np.clip(np.floor((box_lo - blend - lo) / VOXEL_M).astype(int), 0, shape - 1)
        i1 = np.clip(np.ceil((box_hi + blend - lo) / VOXEL_M).astype(int) + 1, 1, shape)
        axes = [lo[d] + VOXEL_M * np.arange(i0[d], i1[d]) for d in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
        d = _cone_sdf(grid, a, b, ra, rb) if kind == "cone" else _ellipsoid_sdf(grid, c, rad)
        sub = (slice(i0[0], i1[0]), slice(i0[1], i1[1]), slice(i0[2], i1[2]))
        sdf[sub] = _smin(sdf[sub], d.astype(np.float32), blend)
    verts, faces, _, _ = marching_cubes(sdf, level=1e-4, spacing=(VOXEL_M,) * 3,
                                       gradient_direction="ascent")
    return verts + lo, faces[:, ::-1].copy()  # outward winding


def _decimate(verts: np.ndarray, faces: np.ndarray, target: int):
    pymeshlab = require("pymeshlab", "building the stand-in body")
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(verts, faces))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=target, preservetopology=True,
                                                preservenormal=True, qualitythr=0.5)
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    return m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)


def _segment_distances(points: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """(N, 52) distance from each point to the nearest bone driven by each joint."""
    p = SMPLH_PARENTS
    ends = _bone_ends(joints)
    ends[15] = joints[15] + (0, 0.14, 0.0)  # head top
    dist = np.full((points.shape[0], 52), np.inf)
    segs = [(int(p[c]), joints[int(p[c])], joints[c]) for c in range(1, 52)]
    segs += [(j, joints[j], e) for j, e in ends.items()]
    for jid, a, b in segs:
        d = _cone_sdf(points, a, b, 0.0, 0.0)
        dist[:, jid] = np.minimum(dist[:, jid], d)
    return dist


def skinning_weights(verts: np.ndarray, joints: np.ndarray, tau: float = 0.012,
                     top_k: int = 4) -> np.ndarray:
    """(V, 52) weights: softmin of the distance to each joint's bones, top 4 kept."""
    dist = _segment_distances(verts, joints)
    rel = dist - dist.min(axis=1, keepdims=True)
    w = np.exp(-rel / tau)
    cut = np.sort(w, axis=1)[:, -top_k][:, None]
    w[(w < cut) | (rel > 4 * tau)] = 0.0
    return w / w.sum(axis=1, keepdims=True)


def joint_regressor(verts: np.ndarray, joints: np.ndarray, weights: np.ndarray,
                    min_count: int = 16) -> np.ndarray:
    """(52, V) regressor with ``J_regressor @ verts == joints`` exactly.

    For each joint: the ring of skin vertices around it (carried by the joint
    or its parent, within a slab across the bone through the joint), Gaussian
    weights by distance, then the least-norm correction that makes the
    weights sum to 1 and reproduce the joint. The ring surrounds the joint,
    so the correction is small and the regressed joint follows the skin when
    the shape changes.
    """
    dom = np.argmax(weights, axis=1)
    ends = _bone_ends(joints)
    reg = np.zeros((joints.shape[0], verts.shape[0]))
    for j, c in enumerate(joints):
        par = int(SMPLH_PARENTS[j])
        kids = [k for k in range(1, 52) if SMPLH_PARENTS[k] == j]
        tip = joints[kids].mean(axis=0) if kids else ends.get(j, 2 * c - joints[par])
        axis = tip - c if j == 0 or np.linalg.norm(tip - c) > 1e-6 else c - joints[par]
        axis /= np.linalg.norm(axis)
        carried = np.isin(dom, [j, par] if par >= 0 else [j, *kids])
        along = np.abs((verts - c) @ axis)
        dist = np.linalg.norm(verts - c, axis=1)
        for slab in (0.006, 0.01, 0.015, 0.025, 0.04, 0.08):
            ids = np.flatnonzero(carried & (along < slab) & (dist < 0.3))
            if ids.size >= min_count:
                break
        w0 = np.exp(-((dist[ids] / dist[ids].max()) ** 2))
        w0 /= w0.sum()
        a = np.concatenate([verts[ids], np.ones((ids.size, 1))], axis=1)  # (k, 4)
        target = np.append(c, 1.0)
        w = w0 + a @ np.linalg.lstsq(a.T @ a, target - a.T @ w0, rcond=None)[0]
        reg[j, ids] = w
    return reg


def shape_directions(verts: np.ndarray, joints: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(V, 3, 5) displacement per unit beta for :data:`SHAPE_COMPONENTS`."""
    v = verts.shape[0]
    dirs = np.zeros((v, 3, len(SHAPE_COMPONENTS)))
    dirs[:, :, 0] = 0.04 * (verts - joints[0])  # stature: 4 % uniform scale about the pelvis
    # girth: 8 % radial growth away from the nearest bone axis
    dist = _segment_distances(verts, joints)
    near = np.argmin(dist, axis=1)
    radial = np.zeros_like(verts)
    p = SMPLH_PARENTS
    for jid in np.unique(near):
        ids = np.flatnonzero(near == jid)
        kids = [c for c in range(1, 52) if p[c] == jid]
        a = joints[jid]
        b = joints[kids[0]] if kids else a + (0, 0.1, 0)
        ab = b - a
        t = np.clip(((verts[ids] - a) @ ab) / (ab @ ab), 0, 1)
        radial[ids] = verts[ids] - (a + t[:, None] * ab)
    dirs[:, :, 1] = 0.08 * radial
    hip_y = joints[1, 1]
    below = verts[:, 1] < hip_y
    dirs[below, 1, 2] = -0.04 * (hip_y - verts[below, 1])  # legs 4 % longer, pelvis fixed
    sh_x = joints[16, 0]
    out = np.abs(verts[:, 0]) > sh_x
    dirs[out, 0, 3] = 0.04 * np.sign(verts[out, 0]) * (np.abs(verts[out, 0]) - sh_x)
    trunk = weights[:, [0, 3, 6, 9]].sum(axis=1)
    dirs[:, 0, 4] = 0.10 * trunk * (verts[:, 0] - joints[0, 0])
    dirs[:, 2, 4] = 0.10 * trunk * (verts[:, 2] - joints[0, 2])
    return dirs


def build_standin_arrays() -> dict[str, np.ndarray]:
    """All arrays of the stand-in in SMPL's ``.npz`` key layout."""
    joints = rest_joints()
    verts, faces = _skin_surface(joints)
    verts, faces = _decimate(verts, faces, TARGET_FACES)
    weights = skinning_weights(verts, joints)
    jreg = joint_regressor(verts, joints, weights)
    shapedirs = shape_directions(verts, joints, weights)
    kintree = np.stack([SMPLH_PARENTS, np.arange(52)]).astype(np.int64)
    kintree[0, 0] = np.iinfo(np.uint32).max
    return {
        "v_template": verts, "f": faces, "weights": weights, "J_regressor": jreg,
        "shapedirs": shapedirs, "posedirs": np.zeros((verts.shape[0], 3, 0)),
        "kintree_table": kintree, "J": joints,
        "model_type": "smplh", "gender": "neutral", "name": STANDIN_NAME,
        "standin_version": np.int64(STANDIN_VERSION),
        "joint_names": np.array(SMPLH_JOINT_NAMES),
        "shape_components": np.array(SHAPE_COMPONENTS),
    }


def cache_dir() -> Path:
    """``$FORCEKIT_CACHE`` or ``~/.cache/forcekit``."""
    return Path(os.environ.get("FORCEKIT_CACHE") or Path.home() / ".cache" / "forcekit")


def standin_path() -> Path:
    return cache_dir() / f"standin_v{STANDIN_VERSION}.npz"


def write_standin(path: str | Path) -> Path:
    """Build the stand-in and write it (atomically) as an SMPL-layout ``.npz``."""
    return atomic_save_npz(path, build_standin_arrays())


def load_standin() -> BodyModel:
    """The stand-in body: the shipped build (:data:`STANDIN_FILE`), or, where that file is
    missing, one built on first use and cached (:func:`standin_path`; its last bits, and so
    its id, may differ from the shipped one's)."""
    import warnings

    from core.body.loaders import load_model_file

    path = STANDIN_FILE
    if not path.is_file():
        path = standin_path()
        if not path.exists():
            warnings.warn(f"{STANDIN_FILE} is missing: building the stand-in body into "
                          f"{path}; its id may differ from {STANDIN_ID} on this machine, "
                          "and data imported with it hashes differently", stacklevel=2)
            write_standin(path)
    model = load_model_file(path)
    model.kind = "standin"
    return model
