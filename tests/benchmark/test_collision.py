"""The culled collision test against looking up every skin vertex of every frame."""

import numpy as np
import pytest
import trimesh

from benchmark import collision
from core.mesh import ObjectMesh
from core.rotations import axis_angle_to_matrix
from core.sdf import build_distance_field

TOL = 0.02
BACKENDS = pytest.mark.parametrize("backend", ["numpy", "compiled"])


@pytest.fixture(scope="module")
def box_field(tmp_path_factory):
    path = tmp_path_factory.mktemp("collision") / "box.ply"
    trimesh.creation.box(extents=[0.16, 0.12, 0.1]).export(path)
    return build_distance_field(ObjectMesh.load(path), voxel=0.01)


def _posed_scene(standin, frames: int, seed: int):
    """Bent bodies (every joint up to 0.8 rad, fingers curled) with a small box placed
    by a random skin vertex of each frame, from 8 cm clear of it to 4 cm into it, so
    that some frames collide deeply, some barely, some not at all."""
    rng = np.random.default_rng(seed)
    poses = rng.normal(scale=0.35, size=(frames, standin.num_joints * 3)).clip(-0.8, 0.8)
    poses[:, 66:] += 0.4                       # curled fingers
    trans = rng.normal(scale=0.2, size=(frames, 3))
    rot_aa = rng.normal(scale=1.0, size=(frames, 3))
    kin = standin.kinematics(poses, None, trans)
    v = rng.integers(0, standin.num_vertices, frames)
    anchor = standin.skin_points(kin, np.arange(frames), v)
    direction = rng.normal(size=(frames, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    push = rng.uniform(-0.08, 0.04, frames)
    obj_trans = anchor + direction * (0.06 - push)[:, None]
    return poses, trans, axis_angle_to_matrix(rot_aa), obj_trans


def _every_vertex(standin, field, poses, betas, trans, rot, obj_trans) -> np.ndarray:
    """The deepest of all skin vertices (the tester's skinning), per frame, metres."""
    kin = standin.kinematics(poses, betas, trans)
    t, v = poses.shape[0], standin.num_vertices
    pts = standin.skin_points(kin, np.repeat(np.arange(t), v), np.tile(np.arange(v), t))
    local = np.einsum("nji,nj->ni", np.repeat(rot, v, axis=0),
                      pts - np.repeat(obj_trans, v, axis=0))
    return np.maximum(-field.query(local).reshape(t, v), 0.0).max(axis=1)


@BACKENDS
def test_same_answer_as_every_vertex(standin, box_field, backend):
    poses, trans, rot, obj = _posed_scene(standin, 160, seed=0)
    pen = collision.CollisionTester(standin, box_field, TOL, backend).run(poses, None, trans,
                                                                          rot, obj)
    deepest = _every_vertex(standin, box_field, poses, None, trans, rot, obj)
    truth = deepest > TOL
    assert 0.2 < truth.mean() < 0.8                       # a real mix of frames
    assert pen.colliding.tolist() == truth.tolist()
    np.testing.assert_allclose(pen.depth, np.where(truth, deepest, 0.0), atol=1e-6)
    assert np.all(pen.depth[~pen.colliding] == 0.0)       # within tolerance counts 0
    assert pen.vertices_tested < 0.1 * poses.shape[0] * standin.num_vertices


@BACKENDS
def test_per_frame_shapes(standin, box_field, backend):
    poses, trans, rot, obj = _posed_scene(standin, 60, seed=1)
    betas = np.random.default_rng(2).normal(scale=1.5, size=(60, standin.num_betas))
    pen = collision.CollisionTester(standin, box_field, TOL, backend).run(poses, betas, trans,
                                                                          rot, obj)
    deepest = _every_vertex(standin, box_field, poses, betas, trans, rot, obj)
    assert pen.colliding.tolist() == (deepest > TOL).tolist()
    np.testing.assert_allclose(pen.depth, np.where(deepest > TOL, deepest, 0.0), atol=1e-6)


def test_every_cluster_bound_holds(standin, box_field):
    """The culling's premise, cluster by cluster: no member lies deeper than the bound."""
    poses, trans, rot, obj = _posed_scene(standin, 40, seed=3)
    tester = collision.CollisionTester(standin, box_field, TOL)
    kin = standin.kinematics(poses, None, trans)
    geo = tester._measure(kin.rest_vertices, kin.rest_joints)
    skin = np.einsum("tji,tajk->taik", rot, kin.skin)
    skin[..., 3] -= np.einsum("tji,tj->ti", rot, obj)[:, None]
    motion = collision._pair_motion(skin, geo, tester.h.pairs)
    h, t = tester.h, poses.shape[0]
    fr = np.repeat(np.arange(t), h.count.size)
    cl = np.tile(np.arange(h.count.size), t)
    most = collision._deepest(geo.clusters, skin, geo.clusters.bounds(motion), box_field,
                              fr, cl)
    v = h.flat
    pts = standin.skin_points(kin, np.repeat(np.arange(t), v.size), np.tile(v, t), skin=skin)
    depth = -box_field.query(pts).reshape(t, v.size)
    member_max = np.maximum.reduceat(depth, h.start, axis=1).ravel()
    inside = member_max > 0                 # (beyond the grid the field reads its border)
    assert inside.sum() > 100
    assert np.all(most[inside] >= member_max[inside] - 1e-9)
    assert np.median(most[inside] - member_max[inside]) < 0.05  # and it is not vacuous


@BACKENDS
def test_far_object_costs_no_lookups(standin, box_field, backend):
    poses, trans, rot, obj = _posed_scene(standin, 10, seed=4)
    pen = collision.CollisionTester(standin, box_field, TOL, backend).run(
        poses, None, trans, rot, obj + [5.0, 0.0, 0.0])
    assert pen.vertices_tested == 0 and not pen.colliding.any()


def test_backends_agree_group_by_group(standin, box_field):
    """The compiled loop makes the numpy path's decisions: the same lookups on every
    frame (so the same groups kept at every level) and the same depths, on a long
    batch split in chunks, with a shared shape and with betas given once."""
    poses, trans, rot, obj = _posed_scene(standin, 300, seed=5)
    poses[::2, 9:90] *= 1e-4     # rotations under 1e-3 rad: Rodrigues' series in the kernel
    poses[::3, 90:] = 0.0
    betas = np.random.default_rng(6).normal(scale=1.0, size=standin.num_betas)
    for b in (None, betas):
        out = [collision.CollisionTester(standin, box_field, TOL, k).run(
            poses, b, trans, rot, obj, chunk=128) for k in ("numpy", "compiled")]
        assert out[0].vertices_tested == out[1].vertices_tested > 0
        assert out[0].colliding.tolist() == out[1].colliding.tolist()
        np.testing.assert_allclose(out[0].depth, out[1].depth, atol=1e-7)


def test_unknown_backend_is_refused(standin, box_field):
    with pytest.raises(ValueError, match="collision backend 'gpu'"):
        collision.CollisionTester(standin, box_field, TOL, "gpu")


def test_without_numba(standin, box_field, monkeypatch):
    """Where numba is missing, ``auto`` keeps the numpy path (same answer) and
    ``compiled`` says what to install."""
    import sys

    import benchmark
    from core.errors import MissingDependencyError

    monkeypatch.setitem(sys.modules, "numba", None)          # import numba -> ImportError
    monkeypatch.delitem(sys.modules, "benchmark.collision_kernel", raising=False)
    monkeypatch.delattr(benchmark, "collision_kernel", raising=False)
    tester = collision.CollisionTester(standin, box_field, TOL)
    assert tester.kernel is None
    poses, trans, rot, obj = _posed_scene(standin, 40, seed=7)
    deepest = _every_vertex(standin, box_field, poses, None, trans, rot, obj)
    assert tester.run(poses, None, trans, rot, obj).colliding.tolist() == (
        deepest > TOL).tolist()
    with pytest.raises(MissingDependencyError, match="pip install numba"):
        collision.CollisionTester(standin, box_field, TOL, "compiled")
