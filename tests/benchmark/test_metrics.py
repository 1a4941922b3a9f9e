"""Metrics against cases computed by hand."""

import numpy as np
import pytest
import trimesh

from benchmark import collision, metrics
from benchmark.table import correlation
from core.mesh import ObjectMesh
from core.sdf import build_distance_field


def test_mpjpe_best_of_n_and_root_relative():
    gt = np.zeros((5, 22, 3))
    a = gt + [0.03, 0.04, 0.0]          # 5 cm everywhere, 0 root-relative
    b = gt.copy()
    b[:, 1:] += [0.0, 0.1, 0.0]         # 10 cm on 21 of 22 joints
    best, per = metrics.mpjpe(np.stack([a, b]), gt)
    np.testing.assert_allclose(per, [5.0, 10.0 * 21 / 22])
    assert best == pytest.approx(5.0)
    rr, per_rr = metrics.mpjpe(np.stack([a, b]), gt, root_relative=True)
    np.testing.assert_allclose(per_rr, [0.0, 10.0 * 21 / 22], atol=1e-12)
    assert metrics.mpjpe(gt, gt)[0] == 0.0


def test_sample_diversity_of_known_offsets():
    base = np.random.default_rng(0).normal(size=(4, 22, 3))
    samples = np.stack([base, base.copy(), base.copy()])
    samples[1, :, 1:] += [0.1, 0.0, 0.0]
    samples[2, :, 1:] += [0.2, 0.0, 0.0]
    # pairs: 0.1, 0.2, 0.1 on 21 of 22 joints
    assert metrics.diversity(samples) == pytest.approx((0.4 / 3) * 21 / 22)
    assert metrics.diversity(samples[:1]) is None


def test_jerk_of_known_motions():
    t = np.arange(121) / 60.0
    j = np.zeros((121, 22, 3))
    j[:, :, 0] = (0.5 * t ** 3)[:, None]         # x = t^3 / 2: jerk 3 m/s^3 everywhere
    assert metrics.jerk(j, 60.0) == pytest.approx(3.0, rel=1e-6)
    assert metrics.jerk(j[::2], 30.0) == pytest.approx(3.0, rel=1e-6)  # rate-independent
    noisy = j + np.random.default_rng(0).normal(scale=0.005, size=j.shape)
    assert metrics.jerk(noisy, 60.0) > 50 * metrics.jerk(j, 60.0)
    assert metrics.jerk(j[:2], 60.0) is None


def test_hand_contact_counts():
    d = np.array([[0.05, 0.5], [0.05, 0.05], [0.5, 0.5], [0.5, 0.05]])
    gt = np.array([[True, False], [True, False], [True, True], [False, True]])
    assert metrics.hand_contact_counts(d, gt, 0.10) == (3, 1, 2)
    assert metrics.hand_contact_counts(d, gt, 0.01) == (0, 0, 5)


def test_known_penetration_depth(standin, tmp_path):
    """A box pushed 3 cm over the left fingertips: depth 3 cm, as the naive trimesh test."""
    box_size = np.array([0.4, 0.3, 0.3])
    path = tmp_path / "box.ply"
    trimesh.creation.box(extents=box_size).export(path)
    mesh = ObjectMesh.load(path)
    field = build_distance_field(mesh, voxel=0.005)
    v = standin.v_template
    tip = v[np.argmax(v[:, 0])]
    centre = tip + [box_size[0] / 2 - 0.03, 0.0, 0.0]
    poses, trans = np.zeros((3, 156)), np.zeros((3, 3))
    rot = np.tile(np.eye(3), (3, 1, 1))
    obj = np.stack([centre, centre + [0.05, 0, 0], centre + [1.0, 0, 0]])  # 3, -2, far
    tester = collision.CollisionTester(standin, field, tolerance_m=0.01)
    pen = tester.run(poses, None, trans, rot, obj)
    np.testing.assert_allclose(pen.depth, [0.03, 0.0, 0.0], atol=0.003)
    assert pen.colliding.tolist() == [True, False, False]
    assert pen.non_collision_pct == pytest.approx(100 * 2 / 3)
    assert pen.mean_depth_cm == pytest.approx(1.0, abs=0.1)
    naive = collision.naive_penetration(standin, mesh.vertices, mesh.faces, poses[:2], None,
                                      trans[:2], rot[:2], obj[:2], 0.01)
    np.testing.assert_allclose(naive.depth, pen.depth[:2], atol=0.003)
    assert pen.vertices_tested < 0.2 * 3 * standin.num_vertices  # the culling works


def test_com_shift_and_correlation():
    j = np.zeros((10, 22, 3))
    j[:, :, 1] = 1.0
    obj = np.tile([0.0, 0.5, 2.0], (10, 1))  # object ahead (+z)
    leaned = j.copy()
    leaned[:, [3, 6, 9, 12, 15], 2] += 0.1  # trunk and head lean towards the object
    active = np.ones(10, bool)
    assert metrics.com_shift(j, obj, active) == pytest.approx(0.0, abs=1e-12)
    assert metrics.com_shift(leaned, obj, active) > 0.03
    assert correlation(np.array([1, 2, 3, 4.0]), np.array([2, 4, 6, 8.0])) == pytest.approx(1.0)
    assert np.isnan(correlation(np.array([1, 1, 1.0]), np.array([1, 2, 3.0])))
    assert np.isnan(correlation(np.array([0.1, 0.1, 0.1]), np.array([1, 2, 3.0])))
    batch = correlation(np.array([[1, 2, 3.0], [3, 2, 1.0]]), np.array([1, 2, 3.0]))
    np.testing.assert_allclose(batch, [1.0, -1.0])


def test_success_time_and_feasibility():
    fps = 30.0
    d = np.full((301, 2), 0.5)
    d[90:, 0] = 0.05                      # left wrist on the object from 3 s
    d[150:, 1] = 0.05                     # right from 5 s
    assert metrics.success_time(fps, "left", d, None, "carry") == 3.0
    assert metrics.success_time(fps, "both", d, None, "carry") == 5.0
    obj = np.zeros((301, 3))
    obj[200:, 1] = 0.2                    # lifted at 200 / 30 s
    assert metrics.success_time(fps, "both", d, obj, "carry") == pytest.approx(200 / 30)
    assert metrics.success_time(fps, "both", d, obj, "carry", time_limit_s=6.0) is None
    assert metrics.success_time(fps, "both", d, obj, "push") is None  # lifting is no push
    slid = np.zeros((301, 3))
    slid[:, 2] = np.maximum(0, np.arange(301) - 160) * 0.01  # moves from 160, 20 cm at 180
    assert metrics.success_time(fps, "both", d, slid, "pull") == pytest.approx(180 / 30)
    assert metrics.success_time(fps, "both", d, slid, "carry") == pytest.approx(180 / 30)
    # moved before the hands touched it: the displacement counts from the touch on
    early = np.zeros((301, 3))
    early[:150, 2] = np.linspace(0, 1, 150)
    early[150:, 2] = 1.0
    assert metrics.success_time(fps, "both", d, early, "push") is None
    assert metrics.feasibility([True, False, True], [True, True, True]) == pytest.approx(
        200 / 3)
