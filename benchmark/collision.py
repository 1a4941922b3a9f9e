"""Body-object penetration: the deepest skin vertex inside the object, per frame.

A frame collides when any skin vertex of the body model (posed with linear
blend skinning on its 4 largest weights, no pose blend shapes) lies deeper than
``tolerance_m`` inside the object; the depth is read from the object's distance
field (:mod:`core.sdf`, trilinear, metres). The per-frame depth is the deepest
vertex's depth on colliding frames and 0 on the others, so that it does not
depend on how much of the skin a test looks at.

Posing every vertex of every frame is what :func:`naive_penetration` does (for
tests and benchmarks). :class:`CollisionTester` gives the same answer from a
small part of the skin. The skin is split once into a hierarchy: the vertices
each joint carries (its largest weight), binned in 10 cm cells of the rest pose
(patches) and those in 3 cm cells (clusters). Per frame, level by level, a group
is dropped when none of its vertices can lie deeper than the tolerance:

1. joints (their carried vertices' reach around the posed joint), first against
   the object's bounding sphere, then against the distance field;
2. the kept joints' patches, 3. the kept patches' clusters (their centre moved
   rigidly with the joint, their radius);
4. one vertex of each kept cluster is posed exactly, which gives the frame a
   depth it reaches at least; clusters that cannot go deeper are dropped (branch
   and bound);
5. the remaining clusters' vertices are posed and looked up.

Each test needs a bound on how far skinning moves a vertex from the rigid motion
of its joint d, computed per frame from the skinning transforms ``S`` (3 x 4, rest
to object frame), not assumed: another influence k with weight ``w`` moves a
vertex ``v`` by ``w |(S_k - S_d) v|``, and for the vertices of d that k moves,
with centroid ``a`` and farthest ``s`` from it, ``|(S_k - S_d) v| <= |(S_k - S_d) a|
+ |R_k - R_d| s`` (``|R_k - R_d| = 2 sin(angle / 2)``, the operator norm). A group
with centre ``c`` and radius ``r`` therefore lies within ``r + sum_k w_k (...)`` of
``S_d c``, and :meth:`~core.sdf.DistanceField.lower_bound` gives a value the field
cannot undercut within that distance. The answer is exactly that of looking up
every vertex (tested), at a small part of the cost.

Two implementations make the same decisions: array passes per level over all
(frame, group) pairs of a batch (numpy), and one loop per frame compiled by numba
(:mod:`benchmark.collision_kernel`, which also does the forward kinematics), about
four times faster. The tester uses the compiled one where numba is installed.
"""

from __future__ import annotations

import hashlib
import threading
from dataclasses import dataclass

import numpy as np

from core.body import BodyModel
from core.sdf import DistanceField

CM = 100.0


@dataclass
class Penetration:
    """Per frame: colliding (T,) bool and depth (T,) metres (the deepest vertex's
    depth where colliding, else 0); ``vertices_tested``: skin lookups made."""

    colliding: np.ndarray
    depth: np.ndarray
    vertices_tested: int

    @property
    def non_collision_pct(self) -> float:
        return float(100.0 * (1.0 - self.colliding.mean())) if self.colliding.size else 100.0

    @property
    def mean_depth_cm(self) -> float:
        return float(CM * self.depth.mean()) if self.depth.size else 0.0


@dataclass(frozen=True)
class SkinHierarchy:
    """A body model's skin as a hierarchy: joints, patches, clusters, vertices.

    Every vertex belongs to the joint with its largest weight; a joint's vertices
    are binned in coarse cells of the rest pose (patches), a patch's in fine cells
    (clusters). Ragged arrays: joint j carries the vertices
    ``carried_flat[carried_start[j]:carried_start[j] + carried_count[j]]`` and owns
    patches ``joint_patch_start[j]`` .. ``+ joint_patch_count[j]``; patch p owns
    clusters ``patch_cluster_start[p]`` .. ``+ patch_cluster_count[p]``; cluster c
    holds the vertices ``flat[start[c]:start[c] + count[c]]``. ``rep`` (C,): the
    member nearest the cluster's rest centre. ``influence`` (V, 3): each vertex's
    other three influences as indices into ``pairs`` (P, 2) of (dominant, other)
    joints, -1 where the weight is 0; ``patch_of``, ``cluster_of`` (V,)."""

    carried_start: np.ndarray
    carried_count: np.ndarray
    carried_flat: np.ndarray
    joint_patch_start: np.ndarray
    joint_patch_count: np.ndarray
    patch_joint: np.ndarray
    patch_cluster_start: np.ndarray
    patch_cluster_count: np.ndarray
    cluster_joint: np.ndarray
    start: np.ndarray
    count: np.ndarray
    flat: np.ndarray
    rep: np.ndarray
    influence: np.ndarray
    pairs: np.ndarray
    patch_of: np.ndarray
    cluster_of: np.ndarray


def _bins(points: np.ndarray, cell_m: float) -> np.ndarray:
    """(N, 3) -> (N,) the index of each point's cell among the occupied cells."""
    _, inverse = np.unique(np.floor(points / cell_m).astype(np.int64), axis=0,
                           return_inverse=True)
    return inverse.ravel()


class _Cache:
    """A small thread-safe cache: ``get(key, make)`` builds a missing value outside the
    lock and keeps the ``size`` newest keys."""

    def __init__(self, size: int):
        self.size, self.items, self.lock = size, {}, threading.Lock()

    def get(self, key, make):
        with self.lock:
            value = self.items.get(key)
        if value is None:
            value = make()
            with self.lock:
                self.items[key] = value
                while len(self.items) > self.size:
                    self.items.pop(next(iter(self.items)))
        return value


_HIERARCHY = _Cache(8)    # the skin split per model id (its content) and cell sizes
_GEOMETRY = _Cache(16)    # the skin measured per model, cells and rest shape


def skin_hierarchy(model: BodyModel, patch_m: float, cluster_m: float) -> SkinHierarchy:
    """Split the rest skin of ``model`` (cached per model content and cell sizes, so
    that a model loaded again, as every scoring run does, is not split again)."""
    return _HIERARCHY.get((model.id, patch_m, cluster_m),
                          lambda: _split_skin(model, patch_m, cluster_m))


def _one_shape(rest_v: np.ndarray) -> bool:
    """Whether a batch's rest vertices (B, V, 3) are one shape for every frame (one
    row, or one broadcast with zero stride)."""
    return rest_v.shape[0] == 1 or rest_v.strides[0] == 0


def _split_skin(model: BodyModel, patch_m: float, cluster_m: float) -> SkinHierarchy:
    idx, w = model.top_weights(4)
    dom = idx[:, 0]
    rest_v = model.v_template
    n_v, n_j = rest_v.shape[0], model.num_joints
    carried = [np.flatnonzero(dom == j) for j in range(n_j)]
    joint_patches, patch_joint, patch_clusters, cluster_joint, members = [], [], [], [], []
    for j, ids in enumerate(carried):
        patches = 0
        if ids.size:
            coarse = _bins(rest_v[ids], patch_m)
            for q in range(coarse.max() + 1):
                pid = ids[coarse == q]
                fine = _bins(rest_v[pid], cluster_m)
                for c in range(fine.max() + 1):
                    cluster_joint.append(j)
                    members.append(pid[fine == c])
                patch_joint.append(j)
                patch_clusters.append(fine.max() + 1)
                patches += 1
        joint_patches.append(patches)
    count = np.array([m.size for m in members])
    flat = np.concatenate(members)
    cluster_of = np.empty(n_v, dtype=np.int64)
    cluster_of[flat] = np.repeat(np.arange(count.size), count)
    patch_clusters = np.array(patch_clusters)
    patch_of = np.repeat(np.repeat(np.arange(patch_clusters.size), patch_clusters), count)
    patch_of = patch_of[np.argsort(flat)]
    rep = np.array([m[np.argmin(np.linalg.norm(rest_v[m] - rest_v[m].mean(axis=0), axis=1))]
                    for m in members])
    codes = np.where(w[:, 1:] > 0, dom[:, None] * n_j + idx[:, 1:], -1)
    unique = np.unique(codes[codes >= 0])
    influence = np.where(codes >= 0, np.searchsorted(unique, codes), -1)
    carried_count = np.array([c.size for c in carried])
    joint_patches = np.array(joint_patches)
    return SkinHierarchy(
        _starts(carried_count), carried_count, np.concatenate(carried),
        _starts(joint_patches), joint_patches, np.array(patch_joint),
        _starts(patch_clusters), patch_clusters, np.array(cluster_joint), _starts(count),
        count, flat, rep, influence, np.stack([unique // n_j, unique % n_j], axis=1),
        patch_of, cluster_of)


def _starts(counts: np.ndarray) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)


def _ragged(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Concatenated ranges ``[s, s + c)`` for each start / count pair."""
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    offsets = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    return np.arange(total) + offsets


def _frame_max(depth: np.ndarray, frames: np.ndarray, values: np.ndarray) -> None:
    """``depth[f] = max(depth[f], values where frames == f)``; frames (N,) non-decreasing."""
    if not frames.size:
        return
    starts = np.flatnonzero(np.r_[True, frames[1:] != frames[:-1]])
    f = frames[starts]
    depth[f] = np.maximum(depth[f], np.maximum.reduceat(values, starts))


@dataclass(frozen=True)
class _Level:
    """Groups of vertices (joints, patches or clusters) measured on one rest mesh:
    centre (G, 3) and radius (G,) metres, the joint that carries each (G,), and
    ``slack`` (G, 2P) sparse: the skinning bound of a group is ``slack @ [moved,
    turned]`` (see :func:`_pair_motion`): per influence pair among its vertices, the
    other joint's largest weight there, times 1 and times those vertices' farthest
    distance from the pair's anchor."""

    centre: np.ndarray
    radius: np.ndarray
    joint: np.ndarray
    slack: object

    def bounds(self, motion: np.ndarray) -> np.ndarray:
        """motion : (2P, t) ``[moved; turned]``  ->  (G, t) metres."""
        return np.asarray(self.slack @ motion)


@dataclass(frozen=True)
class _Geometry:
    """The skin measured on one shaped rest mesh: ``anchor`` (P, 3) metres, per
    influence pair (d, k) the centroid of d's vertices that k moves; the three
    levels of :class:`SkinHierarchy` as :class:`_Level` (a joint's centre is its rest
    position, its radius the reach of its carried vertices)."""

    anchor: np.ndarray
    joints: _Level
    patches: _Level
    clusters: _Level


def _level(group_of: np.ndarray, n_groups: int, joint: np.ndarray, rest_v: np.ndarray,
           pair: np.ndarray, v: np.ndarray, wt: np.ndarray, off: np.ndarray, n_pairs: int,
           grow: float, centre: np.ndarray | None = None) -> _Level:
    """Measure groups of vertices: group_of (V,) the group of each vertex; pair, v, wt,
    off (E,) every (vertex, influence) with its pair, vertex, weight and distance from
    the pair's anchor; ``centre`` (G, 3) given (joints) or the groups' centroids."""
    from scipy.sparse import csr_matrix

    if centre is None:
        size = np.bincount(group_of, minlength=n_groups)
        centre = np.stack([np.bincount(group_of, weights=rest_v[:, i], minlength=n_groups)
                           for i in range(3)], axis=1) / np.maximum(size, 1)[:, None]
    radius = np.zeros(n_groups)
    np.maximum.at(radius, group_of, np.linalg.norm(rest_v - centre[group_of], axis=1))
    code = group_of[v] * n_pairs + pair
    uniq, inverse = np.unique(code, return_inverse=True)
    e_spread, e_weight = np.zeros(uniq.size), np.zeros(uniq.size)
    np.maximum.at(e_spread, inverse, off)
    np.maximum.at(e_weight, inverse, wt)
    rows, cols = uniq // n_pairs, uniq % n_pairs
    slack = csr_matrix((np.r_[e_weight, e_weight * e_spread], (np.r_[rows, rows],
                        np.r_[cols, cols + n_pairs])), shape=(n_groups, 2 * n_pairs))
    return _Level(centre, radius + grow, joint, slack)


def _geometry(h: SkinHierarchy, top_weights, rest_v: np.ndarray, rest_j: np.ndarray,
              grow: float) -> _Geometry:
    """Measure ``h`` on a rest mesh: rest_v (V, 3), rest_j (J, 3) metres; every radius
    and spread grows by ``grow`` (other frames' shapes)."""
    idx, w = top_weights
    v, slot = np.nonzero(h.influence >= 0)
    pair, wt = h.influence[v, slot], w[v, slot + 1]
    n_pairs = h.pairs.shape[0]
    size = np.bincount(pair, minlength=n_pairs)
    anchor = np.stack([np.bincount(pair, weights=rest_v[v, i], minlength=n_pairs)
                       for i in range(3)], axis=1) / np.maximum(size, 1)[:, None]
    off = np.linalg.norm(rest_v[v] - anchor[pair], axis=1) + grow
    args = (rest_v, pair, v, wt, off, n_pairs, grow)
    n_j = rest_j.shape[0]
    joints = _level(idx[:, 0], n_j, np.arange(n_j), *args, centre=rest_j)
    return _Geometry(anchor, joints, _level(h.patch_of, h.patch_joint.size, h.patch_joint, *args),
                     _level(h.cluster_of, h.count.size, h.cluster_joint, *args))


def _pair_motion(skin: np.ndarray, geo: _Geometry, pairs: np.ndarray) -> np.ndarray:
    """Per pair (d, k) and frame: how far ``S_k - S_d`` moves the pair's anchor (metres),
    and its rotation part's operator norm ``|R_k - R_d| = 2 sin(angle / 2)``.

    skin : (t, J, 3, 4) skinning transforms  ->  (2P, t): the distances, then the norms.
    """
    sd, sk = skin[:, pairs[:, 0]], skin[:, pairs[:, 1]]                  # (t, P, 3, 4)
    diff = sk - sd
    moved = np.einsum("tpij,pj->tpi", diff[..., :3], geo.anchor) + diff[..., 3]
    trace = np.einsum("tpij,tpij->tp", sd[..., :3], sk[..., :3])
    return np.concatenate([np.sqrt(np.einsum("tpi,tpi->pt", moved, moved)),
                           np.sqrt(np.maximum(3.0 - trace, 0.0)).T])


def _deepest(level: _Level, skin: np.ndarray, slack: np.ndarray, field: DistanceField,
             fr: np.ndarray, g: np.ndarray) -> np.ndarray:
    """For (frame, group) pairs (N,): the deepest any of the group's vertices can be
    inside the object (metres; negative: outside by at least that). slack : (G, t)."""
    return level.radius[g] + slack[g, fr] - field.lower_bound(_rigid(skin, level, fr, g))


def _rigid(skin: np.ndarray, level: _Level, fr: np.ndarray, g: np.ndarray) -> np.ndarray:
    """(N,) (frame, group) pairs -> (N, 3): the group's rest centre moved rigidly by its
    joint's skinning transform (skin : (t, J, 3, 4))."""
    a = skin.reshape(-1, 12).take(fr * skin.shape[1] + level.joint[g], axis=0)   # (N, 12)
    c = level.centre[g]
    return (a[:, 3::4] + a[:, 0::4] * c[:, :1] + a[:, 1::4] * c[:, 1:2]
            + a[:, 2::4] * c[:, 2:3])


def _kernel(required: bool):
    """:mod:`benchmark.collision_kernel` (imports numba, compiling on first use), or
    None where numba is missing and not ``required``."""
    try:
        from benchmark import collision_kernel
    except ImportError as exc:
        if required:
            from core.errors import MissingDependencyError

            raise MissingDependencyError("numba", "the compiled collision test",
                                         "pip install numba (or: make setup)") from exc
        return None
    return collision_kernel


class CollisionTester:
    """Penetration of a body model's skin into an object (see the module text).

    model : the body model; field : the object's distance field (object frame);
    tolerance_m : the depth a vertex may reach before the frame collides;
    backend : ``"compiled"`` (the same tests as one compiled loop per frame,
    :mod:`benchmark.collision_kernel`, which needs numba), ``"numpy"`` (array passes
    per level) or ``"auto"`` (compiled where numba is installed).
    """

    PATCH_M = 0.10
    CLUSTER_M = 0.03
    BACKENDS = ("auto", "compiled", "numpy")

    def __init__(self, model: BodyModel, field: DistanceField, tolerance_m: float = 0.02,
                 backend: str = "auto"):
        if backend not in self.BACKENDS:
            raise ValueError(f"collision backend {backend!r}: expected one of {self.BACKENDS}")
        self.model = model
        self.field = field
        self.tolerance = tolerance_m
        self.kernel = _kernel(required=backend == "compiled") if backend != "numpy" else None
        self.h = skin_hierarchy(model, self.PATCH_M, self.CLUSTER_M)
        lo, hi = field.bounds
        self.centre = 0.5 * (lo + hi)
        self.radius = 0.5 * float(np.linalg.norm(hi - lo))

    def _measure(self, rest_v: np.ndarray, rest_j: np.ndarray) -> _Geometry:
        """The skin's geometry on this batch's rest mesh, rest_v (B, V, 3) and rest_j
        (B, J, 3) metres (cached per shape); a batch with one shape per frame is
        measured on its first frame, grown by the farthest any vertex or joint of
        another frame lies from it."""
        rest_v, rest_j = np.asarray(rest_v), np.asarray(rest_j)
        v0, j0 = rest_v[0], rest_j[0]
        grow = 0.0
        if not _one_shape(rest_v):
            grow = float(np.linalg.norm(rest_v - v0, axis=-1).max()
                         + np.linalg.norm(rest_j - j0, axis=-1).max())
        key = (self.model.id, self.PATCH_M, self.CLUSTER_M,
               hashlib.sha1(v0.tobytes()).hexdigest(), grow)
        return _GEOMETRY.get(key, lambda: _geometry(self.h, self.model.top_weights(4), v0,
                                                      j0, grow))

    def run(self, poses: np.ndarray, betas: np.ndarray | None, trans: np.ndarray,
            obj_rot: np.ndarray, obj_trans: np.ndarray, chunk: int = 1024) -> Penetration:
        """poses : (T, P) axis-angle rad; betas : (S,) or (T, S) or None; trans : (T, 3)
        m, world; obj_rot : (T, 3, 3) object-to-world; obj_trans : (T, 3) m, world."""
        t_count = poses.shape[0]
        depth = np.zeros(t_count)
        tested = 0
        per_frame = betas is not None and np.ndim(betas) == 2
        for s in range(0, t_count, chunk):
            sl = slice(s, min(s + chunk, t_count))
            d, n = self._chunk(poses[sl], betas[sl] if per_frame else betas, trans[sl],
                               obj_rot[sl], obj_trans[sl])
            depth[sl], tested = d, tested + n
        colliding = depth > self.tolerance
        return Penetration(colliding, np.where(colliding, depth, 0.0), tested)

    def _chunk(self, poses, betas, trans, rot, tr) -> tuple[np.ndarray, int]:
        """One batch of frames -> depth (t,) metres (exact where over the tolerance) and
        the number of skin lookups."""
        h, field, tol = self.h, self.field, self.tolerance
        if self.kernel is not None:   # poses the joints and moves them itself, per frame
            pose, trans, rest_v, rest_j = self.model.rest_pose(poses, betas, trans)
            geo = self._measure(rest_v, rest_j)
            one = _one_shape(rest_v)
            idx, w = self.model.top_weights(4)
            return self.kernel.depth_per_frame(
                pose, trans, self.model.parents, rot, tr, rest_j[:1] if one else rest_j,
                rest_v[:1] if one else rest_v, idx, w, h.pairs, geo.anchor,
                (geo.joints, geo.patches, geo.clusters), h, field, self.centre, self.radius,
                tol)
        kin = self.model.kinematics(poses, betas, trans)
        geo = self._measure(kin.rest_vertices, kin.rest_joints)
        depth = np.zeros(poses.shape[0])
        # the skinning transforms in the object frame, once: (t, J, 3, 4)
        skin = np.einsum("tji,tajk->taik", rot, kin.skin)
        skin[..., 3] -= np.einsum("tji,tj->ti", rot, tr)[:, None]
        skin = skin.astype(np.float32)          # 0.1 um at a metre: the lookups' precision
        joints = np.einsum("taij,taj->tai", skin[..., :3], np.asarray(kin.rest_joints)
                           ) + skin[..., 3]
        motion = _pair_motion(skin, geo, h.pairs)                           # (2P, t)
        # 1. joints whose carried skin (reach, plus what skinning adds) can come near the
        #    object's bounding sphere, and deeper than the tolerance into it
        extent = geo.joints.radius[:, None] + geo.joints.bounds(motion)       # (J, t)
        near = (np.linalg.norm(joints - self.centre, axis=-1).T < self.radius + extent + tol
                ) & (h.carried_count > 0)[:, None]
        j, fr = np.nonzero(near)
        order = np.argsort(fr, kind="stable")
        j, fr = j[order], fr[order]
        keep = extent[j, fr] - field.lower_bound(joints[fr, j]) > tol
        fr, j = fr[keep], j[keep]
        # 2. their patches, 3. the patches' clusters, that can come deeper than that
        fr2 = np.repeat(fr, h.joint_patch_count[j])
        g = _ragged(h.joint_patch_start[j], h.joint_patch_count[j])
        keep = _deepest(geo.patches, skin, geo.patches.bounds(motion), field, fr2, g) > tol
        fr, g = fr2[keep], g[keep]
        fr3 = np.repeat(fr, h.patch_cluster_count[g])
        cl = _ragged(h.patch_cluster_start[g], h.patch_cluster_count[g])
        most = _deepest(geo.clusters, skin, geo.clusters.bounds(motion), field, fr3, cl)
        keep = most > tol
        fr, cl, most = fr3[keep], cl[keep], most[keep]
        if not fr.size:
            return depth, 0
        # 4. one member of each cluster, exactly: a depth the frame reaches; drop the
        #    clusters that cannot beat it
        rep = self.model.skin_points(kin, fr, h.rep[cl], skin=skin)
        _frame_max(depth, fr, np.maximum(-field.query(rep), 0.0))
        tested = fr.size
        keep = most > np.maximum(depth[fr], tol)
        fr, cl = fr[keep], cl[keep]
        if not fr.size:
            return depth, tested
        # 5. the remaining clusters' vertices, exactly
        vfr = np.repeat(fr, h.count[cl])
        vid = h.flat[_ragged(h.start[cl], h.count[cl])]
        tested += vid.size
        pen = np.maximum(-field.query(self.model.skin_points(kin, vfr, vid, skin=skin)), 0.0)
        _frame_max(depth, vfr, pen)
        return depth, tested


def naive_penetration(model: BodyModel, mesh_vertices: np.ndarray, mesh_faces: np.ndarray,
                      poses: np.ndarray, betas, trans: np.ndarray, obj_rot: np.ndarray,
                      obj_trans: np.ndarray, tolerance_m: float = 0.02) -> Penetration:
    """The reference: every skin vertex of every frame against the mesh with trimesh's
    signed distance (exact, slow). For benchmarks and tests only; arguments as
    :meth:`CollisionTester.run`, mesh_vertices (V, 3) m and mesh_faces (F, 3) int in
    the object frame."""
    import trimesh

    mesh = trimesh.Trimesh(mesh_vertices, mesh_faces, process=False)
    depth = np.zeros(poses.shape[0])
    for t in range(poses.shape[0]):
        v = model.forward(poses[t], betas, trans[t]).vertices
        local = (v - obj_trans[t]) @ obj_rot[t]
        sd = trimesh.proximity.signed_distance(mesh, local)  # positive inside
        depth[t] = max(0.0, float(sd.max()))
    colliding = depth > tolerance_m
    return Penetration(colliding, np.where(colliding, depth, 0.0),
                       poses.shape[0] * model.num_vertices)
