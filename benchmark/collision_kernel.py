"""The collision test of :mod:`benchmark.collision` as one compiled loop per frame.

The numpy path of :class:`~benchmark.collision.CollisionTester` runs every level of
the culling as array passes over all (frame, group) pairs of a batch: about twenty
gathers and temporaries per level, each a pass over memory. This module does the
same tests, in the same order and with the same bounds, frame by frame in a loop
that numba compiles (no temporaries; the distance field is read in place), so it
gives the same per-frame depth (to float rounding) at a fraction of the cost. The
loop releases the GIL, so the scorer's threads run it side by side.

This module imports numba; :mod:`benchmark.collision` imports it only when a
tester runs, and keeps its numpy path where numba is missing. The compiled code is
cached on disk (``__pycache__``, or ``NUMBA_CACHE_DIR``), so only the first process
on a machine pays the compilation (seconds).
"""

from __future__ import annotations

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


def depth_per_frame(pose, trans, parents, obj_rot, obj_trans, rest_joints, rest, top_idx,
                    top_w, pairs, anchor, levels, h, field, sphere_centre, sphere_radius,
                    tolerance):
    """The deepest skin vertex per frame, culled as :class:`CollisionTester` does.

    pose : (t, J, 3) axis-angle radians, trans (t, 3) metres, world; parents : (J,)
    (each before its children); obj_rot (t, 3, 3) object to world, obj_trans (t, 3)
    metres, world: the object's pose. The kernel does the forward kinematics
    (:meth:`~core.body.BodyModel.kinematics`: Rodrigues, the chain) and moves the
    skinning transforms into the object frame, rounded to float32 as the numpy path
    does. rest_joints : (1 or t, J, 3), rest : (1 or t, V, 3) the rest joints and
    vertices, metres (one shape, or one per frame); top_idx, top_w : (V, 4) the four
    largest influences and their renormalised weights; pairs (P, 2), anchor (P, 3):
    the influence pairs and their anchors (:class:`~benchmark.collision._Geometry`);
    levels : the joints', patches' and clusters' :class:`~benchmark.collision._Level`;
    h : the :class:`~benchmark.collision.SkinHierarchy`; field : the object's
    :class:`~core.sdf.DistanceField`; sphere_centre (3,), sphere_radius: the
    field's bounding sphere (metres); tolerance : metres.

    Returns depth (t,) float64 metres (the deepest vertex looked up, 0 if none is
    inside; exact wherever it exceeds the tolerance) and the number of skin lookups.
    """
    t = pose.shape[0]
    depth = np.zeros(t)
    tested = np.zeros(t, dtype=np.int64)
    arrays = []
    for level in levels:
        s = level.slack.tocsr()
        arrays += [_c(level.centre, np.float64), _c(level.radius, np.float64),
                   _c(level.joint, np.int64), _c(s.indptr, np.int64),
                   _c(s.indices, np.int64), _c(s.data, np.float64)]
    ints = [_c(a, np.int64) for a in (
        h.carried_count, h.joint_patch_start, h.joint_patch_count, h.patch_cluster_start,
        h.patch_cluster_count, h.start, h.count, h.flat, h.rep)]
    _depth_per_frame(
        _c(pose, np.float64), _c(trans, np.float64), _c(parents, np.int64),
        _c(obj_rot, np.float64), _c(obj_trans, np.float64),
        _c(rest_joints, np.float64), _c(rest, np.float32),
        _c(top_idx, np.int64), _c(top_w, np.float32), _c(pairs, np.int64),
        _c(anchor, np.float64), *arrays, *ints, _c(field.sdf, np.float32),
        _c(field.origin, np.float64), float(field.voxel), _c(sphere_centre, np.float64),
        float(sphere_radius), float(tolerance), depth, tested)
    return depth, int(tested.sum())


def _c(a, dtype) -> np.ndarray:
    """C-contiguous and writeable (numba compiles read-only arrays as another type:
    one signature, one compilation)."""
    return np.require(a, dtype, ["C", "W"])


@_jit
def _axis(v, top):
    """One grid coordinate (voxels): its cell's lower index and the fraction within
    it, the coordinate clamped to [0, top] (the last cell taken for the top face)."""
    v = min(max(v, 0.0), top)
    k = int(np.floor(v))
    if k > top - 1.0:
        k = max(int(top) - 1, 0)
    return k, v - k


@_jit
def _trilinear(sdf, origin, voxel, x, y, z):
    """The field at one point (object frame, metres), as ``map_coordinates(order=1,
    mode="nearest")`` reads it: coordinates clamped to the grid."""
    n0, n1, n2 = sdf.shape
    i0, f0 = _axis((x - origin[0]) / voxel, n0 - 1.0)
    i1, f1 = _axis((y - origin[1]) / voxel, n1 - 1.0)
    i2, f2 = _axis((z - origin[2]) / voxel, n2 - 1.0)
    j0, j1, j2 = min(i0 + 1, n0 - 1), min(i1 + 1, n1 - 1), min(i2 + 1, n2 - 1)
    c00 = sdf[i0, i1, i2] * (1.0 - f2) + sdf[i0, i1, j2] * f2
    c01 = sdf[i0, j1, i2] * (1.0 - f2) + sdf[i0, j1, j2] * f2
    c10 = sdf[j0, i1, i2] * (1.0 - f2) + sdf[j0, i1, j2] * f2
    c11 = sdf[j0, j1, i2] * (1.0 - f2) + sdf[j0, j1, j2] * f2
    c0 = c00 * (1.0 - f1) + c01 * f1
    c1 = c10 * (1.0 - f1) + c11 * f1
    return c0 * (1.0 - f0) + c1 * f0


@_jit
def _lower_bound(sdf, origin, voxel, x, y, z):
    """:meth:`~core.sdf.DistanceField.lower_bound` at one point (metres): the nearest
    grid point's value less half a cell diagonal and the distance to it."""
    half = 0.5 * np.sqrt(3.0) * voxel
    n0, n1, n2 = sdf.shape
    q0, o0, g0 = _nearest((x - origin[0]) / voxel, n0 - 1.0)
    q1, o1, g1 = _nearest((y - origin[1]) / voxel, n1 - 1.0)
    q2, o2, g2 = _nearest((z - origin[2]) / voxel, n2 - 1.0)
    out = sdf[q0, q1, q2] - half - voxel * np.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
    gap = g0 + g1 + g2
    if gap > 0.0:
        out = max(out, voxel * np.sqrt(gap) - half)
    return out


@_jit
def _nearest(v, top):
    """One grid coordinate (voxels): clamped to [0, top], the nearest grid index, the
    offset from it and the squared overshoot."""
    gap2 = 0.0
    if v < 0.0:
        gap2 = v * v
        v = 0.0
    elif v > top:
        gap2 = (v - top) * (v - top)
        v = top
    q = min(np.floor(v + 0.5), top)
    return int(q), v - q, gap2


@_jit
def _depth_per_frame(pose, trans, parents, obj_rot, obj_trans, rest_j, rest, top_idx, top_w,
                     pairs, anchor,
                     jc, jr, jj, jptr, jind, jdat,
                     pc, pr, pj, pptr, pind, pdat,
                     cc, cr, cj, cptr, cind, cdat,
                     carried_count, jp_start, jp_count, pc_start, pc_count, start, count,
                     flat, rep, sdf, origin, voxel, sph_c, sph_r, tol, depth, tested):
    """The loop of :func:`depth_per_frame`, writing depth (t,) and tested (t,) in place.
    Per level (joints j, patches p, clusters c): centre, radius, carrying joint and
    the slack rows (CSR: indptr, indices, data); then the hierarchy's ragged arrays
    (:class:`~benchmark.collision.SkinHierarchy`), the field's grid, origin and voxel,
    and the bounding sphere."""
    t, n_j = pose.shape[0], pose.shape[1]
    n_p = pairs.shape[0]
    n_c = count.shape[0]
    motion = np.empty(2 * n_p)
    kept = np.empty(n_c, dtype=np.int64)
    most_of = np.empty(n_c)
    per_frame_rest = rest.shape[0] > 1
    blend = np.empty((3, 4), dtype=np.float32)
    world = np.empty((n_j, 3, 4))
    s = np.empty((n_j, 3, 4), dtype=np.float32)
    joints = np.empty((n_j, 3))
    for f in range(t):
        rf = f if per_frame_rest else 0
        rj = rest_j[f if rest_j.shape[0] > 1 else 0]
        _skinning(pose[f], trans[f], parents, rj, world)
        _to_object(world, obj_rot[f], obj_trans[f], rj, s, joints)
        # how far each influence pair's transforms differ (moved anchor, turned)
        for p in range(n_p):
            a, b = pairs[p, 0], pairs[p, 1]
            moved2 = 0.0
            trace = 0.0
            for r in range(3):
                m = s[b, r, 3] - s[a, r, 3]
                for q in range(3):
                    m += (s[b, r, q] - s[a, r, q]) * anchor[p, q]
                    trace += s[a, r, q] * s[b, r, q]
                moved2 += m * m
            motion[p] = np.sqrt(moved2)
            motion[n_p + p] = np.sqrt(max(3.0 - trace, 0.0))
        n_kept = 0
        for j in range(n_j):
            if carried_count[j] == 0:
                continue
            extent = jr[j]
            for e in range(jptr[j], jptr[j + 1]):
                extent += jdat[e] * motion[jind[e]]
            x, y, z = joints[j, 0], joints[j, 1], joints[j, 2]
            dist = np.sqrt((x - sph_c[0]) ** 2 + (y - sph_c[1]) ** 2 + (z - sph_c[2]) ** 2)
            if not dist < sph_r + extent + tol:
                continue
            if not extent - _lower_bound(sdf, origin, voxel, x, y, z) > tol:
                continue
            for g in range(jp_start[j], jp_start[j] + jp_count[j]):
                if not _group_depth(s, g, pc, pr, pj, pptr, pind, pdat, motion, sdf, origin,
                                    voxel) > tol:
                    continue
                for c in range(pc_start[g], pc_start[g] + pc_count[g]):
                    most = _group_depth(s, c, cc, cr, cj, cptr, cind, cdat, motion, sdf,
                                        origin, voxel)
                    if most > tol:
                        kept[n_kept] = c
                        most_of[n_kept] = most
                        n_kept += 1
        # one member of each kept cluster, exactly: a depth the frame reaches
        deepest = 0.0
        for k in range(n_kept):
            d = -_vertex_field(s, rest, rf, rep[kept[k]], top_idx, top_w, blend, sdf, origin,
                                voxel)
            deepest = max(deepest, d)
        n_tested = n_kept
        # the clusters that can beat it, every member
        bar = max(deepest, tol)
        for k in range(n_kept):
            if not most_of[k] > bar:
                continue
            c = kept[k]
            for e in range(start[c], start[c] + count[c]):
                d = -_vertex_field(s, rest, rf, flat[e], top_idx, top_w, blend, sdf, origin,
                                   voxel)
                deepest = max(deepest, d)
            n_tested += count[c]
        depth[f] = deepest
        tested[f] = n_tested


@_jit
def _skinning(pose, trans, parents, rest_j, out):
    """One frame's forward kinematics: out (J, 3, 4) the skinning transforms, rest to
    world (``skin`` of :class:`~core.body.Kinematics`); pose (J, 3) axis-angle
    radians, trans (3,) metres, rest_j (J, 3) metres. The chain's global transforms
    are kept in ``out`` as they are built and turned into skinning ones at the end."""
    n_j = pose.shape[0]
    rot = np.empty((3, 3))
    for j in range(n_j):
        _rodrigues(pose[j, 0], pose[j, 1], pose[j, 2], rot)
        p = parents[j]
        if p < 0:
            for r in range(3):
                for q in range(3):
                    out[j, r, q] = rot[r, q]
                out[j, r, 3] = rest_j[j, r]
            continue
        rel0 = rest_j[j, 0] - rest_j[p, 0]
        rel1 = rest_j[j, 1] - rest_j[p, 1]
        rel2 = rest_j[j, 2] - rest_j[p, 2]
        for r in range(3):
            for q in range(3):
                out[j, r, q] = (out[p, r, 0] * rot[0, q] + out[p, r, 1] * rot[1, q]
                                + out[p, r, 2] * rot[2, q])
            out[j, r, 3] = (out[p, r, 0] * rel0 + out[p, r, 1] * rel1 + out[p, r, 2] * rel2
                            + out[p, r, 3])
    for j in range(n_j):   # the posed joint, less where the rotation takes its rest position
        for r in range(3):
            out[j, r, 3] += trans[r] - (out[j, r, 0] * rest_j[j, 0] + out[j, r, 1] * rest_j[j, 1]
                                        + out[j, r, 2] * rest_j[j, 2])


@_jit
def _rodrigues(x, y, z, out):
    """:func:`core.rotations.axis_angle_to_matrix` of one axis-angle (radians) into
    out (3, 3), with its series below 1e-6 rad^2."""
    t2 = x * x + y * y + z * z
    if t2 < 1e-6:
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
    else:
        theta = np.sqrt(t2)
        a = np.sin(theta) / theta
        b = (1.0 - np.cos(theta)) / t2
    out[0, 0] = 1.0 - b * (y * y + z * z)
    out[1, 1] = 1.0 - b * (x * x + z * z)
    out[2, 2] = 1.0 - b * (x * x + y * y)
    out[0, 1] = -a * z + b * x * y
    out[1, 0] = a * z + b * x * y
    out[0, 2] = a * y + b * x * z
    out[2, 0] = -a * y + b * x * z
    out[1, 2] = -a * x + b * y * z
    out[2, 1] = a * x + b * y * z


@_jit
def _to_object(world, rot, trans, rest_j, s, joints):
    """One frame's transforms into the object frame: s = float32(R^T [S_j | t_j - o])
    (J, 3, 4), and the posed joints from it (J, 3) metres; world (J, 3, 4) rest to
    world, rot (3, 3) object to world, trans (3,) the object's position."""
    n_j = world.shape[0]
    for j in range(n_j):
        for r in range(3):
            for q in range(4):
                acc = 0.0
                for i in range(3):
                    acc += rot[i, r] * world[j, i, q]
                if q == 3:
                    for i in range(3):
                        acc -= rot[i, r] * trans[i]
                s[j, r, q] = acc
        for r in range(3):
            joints[j, r] = (s[j, r, 0] * rest_j[j, 0] + s[j, r, 1] * rest_j[j, 1]
                            + s[j, r, 2] * rest_j[j, 2] + s[j, r, 3])


@_jit
def _group_depth(s, g, centre, radius, joint, ptr, ind, dat, motion, sdf, origin, voxel):
    """The deepest a group's vertices can be inside the object on this frame (see
    :func:`benchmark.collision._deepest`); s : (J, 3, 4) the frame's transforms."""
    bound = radius[g]
    for e in range(ptr[g], ptr[g + 1]):
        bound += dat[e] * motion[ind[e]]
    a = s[joint[g]]
    x = a[0, 3] + a[0, 0] * centre[g, 0] + a[0, 1] * centre[g, 1] + a[0, 2] * centre[g, 2]
    y = a[1, 3] + a[1, 0] * centre[g, 0] + a[1, 1] * centre[g, 1] + a[1, 2] * centre[g, 2]
    z = a[2, 3] + a[2, 0] * centre[g, 0] + a[2, 1] * centre[g, 1] + a[2, 2] * centre[g, 2]
    return bound - _lower_bound(sdf, origin, voxel, x, y, z)


@_jit
def _vertex_field(s, rest, rf, v, top_idx, top_w, b, sdf, origin, voxel):
    """The field at skin vertex v posed on this frame (its four largest influences,
    blended in float32 as :meth:`~core.body.BodyModel.skin_points` does); b : a
    (3, 4) float32 scratch buffer."""
    b[:] = 0.0
    for k in range(top_idx.shape[1]):
        w = top_w[v, k]
        if k > 0 and not w > 0:
            continue
        a = s[top_idx[v, k]]
        for r in range(3):
            for q in range(4):
                b[r, q] += w * a[r, q]
    px, py, pz = rest[rf, v, 0], rest[rf, v, 1], rest[rf, v, 2]
    x = b[0, 0] * px + b[0, 1] * py + b[0, 2] * pz + b[0, 3]
    y = b[1, 0] * px + b[1, 1] * py + b[1, 2] * pz + b[1, 3]
    z = b[2, 0] * px + b[2, 1] * py + b[2, 2] * pz + b[2, 3]
    return _trilinear(sdf, origin, voxel, x, y, z)
