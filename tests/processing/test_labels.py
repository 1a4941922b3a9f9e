"""Label building blocks against closed-form cases."""

import numpy as np
import pytest

from processing.actions import CARRY, IDLE, PUSH, WALK, soft_channels
from processing.contacts import hysteresis
from processing.forces import ForceConfig, failed_force, fill_static, moving_force
from processing.kinematics import butterworth_derivatives
from processing.world_frame import align_to_floor, detect_up_axis, rotation_to_y_up

FPS = 60.0


def test_butterworth_is_zero_phase_and_differentiates():
    t = np.arange(600) / FPS
    pos = np.stack([0.2 * np.sin(2 * np.pi * 0.5 * t), 0.5 * t ** 2, t], axis=1)
    smooth, vel, acc = butterworth_derivatives(pos, FPS, 3.0)
    inner = slice(90, -90)  # away from the padded ends
    np.testing.assert_allclose(smooth[inner], pos[inner], atol=2e-3)  # no lag
    np.testing.assert_allclose(vel[inner, 1], t[inner], atol=1e-2)
    np.testing.assert_allclose(acc[inner, 1], 1.0, atol=2e-2)
    np.testing.assert_allclose(acc[inner, 0], -0.2 * (np.pi) ** 2 * np.sin(np.pi * t[inner]),
                               atol=3e-2)


def test_carry_and_push_forces():
    cfg = ForceConfig()
    t = np.arange(600) / FPS
    lift = np.stack([np.zeros_like(t), 0.5 * 2.0 * t ** 2, np.zeros_like(t)], axis=1)
    f = moving_force(lift, "carry", 5.0, FPS, cfg)
    np.testing.assert_allclose(f[90:-90, 1], 5.0 * (2.0 + 10.0), rtol=1e-2)  # m (a + g)
    slide = np.stack([0.8 * t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    f = moving_force(slide, "push_pull", 20.0, FPS, ForceConfig(eta=0.5))
    np.testing.assert_allclose(f[90:-90], np.tile([20 * 10 * 0.5, 0, 0], (420, 1)), atol=0.5)
    accel = np.stack([0.5 * 1.5 * t ** 2, np.zeros_like(t), np.zeros_like(t)], axis=1)
    f = moving_force(accel, "push_pull", 20.0, FPS, cfg)
    np.testing.assert_allclose(f[90:-90, 0], 20 * 10 + 20 * 1.5, rtol=1e-2)


def test_static_contact_ramps_and_failed_force():
    force = np.tile([0.0, 100.0, 0.0], (20, 1))
    contact = np.zeros(20, bool)
    contact[4:16] = True
    moving = np.zeros(20, bool)
    moving[8:12] = True
    out = fill_static(force, contact, moving)
    assert (out[:4] == 0).all() and (out[16:] == 0).all()
    np.testing.assert_allclose(out[8:12, 1], 100.0)
    np.testing.assert_allclose(out[4:9, 1], [20, 40, 60, 80, 100])  # zero at frame 3
    np.testing.assert_allclose(out[11:16, 1], [100, 80, 60, 40, 20])
    assert (fill_static(force, contact, np.zeros(20, bool)) == 0).all()
    f = failed_force(contact, np.tile([0.0, 1.0, 0.0], (20, 1)), 250.0)
    assert f[contact, 1].tolist() == [250.0] * 12 and (f[~contact] == 0).all()


def test_hysteresis_and_soft_channels():
    d = np.array([0.3, 0.06, 0.04, 0.07, 0.075, 0.09, 0.04, 0.3] + [0.01] * 10)
    out = hysteresis(d, 0.05, 0.08, min_frames=1)
    assert out.tolist()[:8] == [False, False, True, True, True, False, True, False]
    assert hysteresis(d, 0.05, 0.08, min_frames=3)[:8].tolist() == [False, False, True, True,
                                                                    True, False, False, False]
    assert hysteresis(d, 0.05, 0.08, min_frames=4)[:8].tolist() == [False] * 8
    labels = np.array([IDLE] * 30 + [WALK] * 30 + [CARRY] * 60 + [PUSH] * 30)
    soft = soft_channels(labels, FPS, 0.15)
    np.testing.assert_allclose(soft.sum(axis=1), 1.0, atol=1e-6)
    assert soft.min() >= 0 and soft.max() <= 1
    assert soft[0, IDLE] > 0.99 and soft[90, CARRY] > 0.99
    assert 0.3 < soft[60, CARRY] < 0.7  # halfway through the walk -> carry transition


@pytest.mark.parametrize("up", ["+y", "-y", "+z", "-z", "+x", "-x"])
def test_up_axis_detection_and_rotation(up):
    r = rotation_to_y_up(up)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    i, sign = "xyz".index(up[1]), 1.0 if up[0] == "+" else -1.0
    axis = np.zeros(3)
    axis[i] = sign
    np.testing.assert_allclose(r @ axis, [0, 1, 0], atol=1e-12)
    pelvis = np.random.default_rng(0).normal(size=(50, 3))
    assert detect_up_axis(pelvis + 0.6 * axis, pelvis) == up
    lowest = np.r_[np.full(40, -0.9), np.full(10, -0.5)]
    a = align_to_floor(up, lowest)
    assert a.floor_height == -0.9 and a.translation[1] == 0.9


def test_hand_distance_is_exact_near_the_object_and_bounded_far(standin):
    """The coarse-then-fine hand distance equals the full query wherever the hand may be
    within the exact range, and far away stays an upper bound within the hand's
    coarse spacing, so the labels equal those of measuring every vertex."""
    import trimesh

    from processing.contacts import ContactConfig, _hand_distance, hand_contacts
    from processing.objects import ObjectMesh

    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.25)  # its box is larger
    mesh = ObjectMesh(ball.vertices, ball.faces, "ball")
    rng = np.random.default_rng(0)
    ids = standin.hand_vertex_ids(160)["left"]
    hand = standin.v_template[ids] - standin.v_template[ids].mean(axis=0)  # a real hand
    t = 200
    path = np.linspace(1.5, 0.3, t)[:, None] * np.ones(3) / np.sqrt(3)  # towards a corner

    local = hand[None] + path[:, None]
    local += rng.normal(scale=0.003, size=local.shape)       # fingers move a little
    full, _ = mesh.closest(local)
    truth = full.min(axis=1)
    d, p = _hand_distance(local, mesh, exact_within_m=0.16)
    near = truth <= 0.16
    assert near.any() and (~near).any()
    np.testing.assert_allclose(d[near], truth[near], atol=1e-6)
    far = ~near
    assert np.all(d[far] > 0.16)                              # shown to be out of reach
    boxed = far & np.isnan(p[:, 0])                           # decided by the bounding box
    assert boxed.any() and np.all(d[boxed] <= truth[boxed] + 1e-6)
    coarse = far & ~boxed                                     # by the coarse vertices
    assert coarse.any() and np.all(d[coarse] >= truth[coarse] - 1e-6)
    assert np.all(d[coarse] - truth[coarse] < 0.03)           # within the coarse spacing
    nearest = local[near][np.arange(near.sum()), full[near].argmin(axis=1)]
    np.testing.assert_allclose(np.linalg.norm(p[near] - nearest, axis=1), truth[near],
                               atol=1e-5)
    # labels: the same as from every vertex
    cfg = ContactConfig()
    world = {"left": local, "right": local[::-1].copy()}
    rot, tr = np.broadcast_to(np.eye(3), (t, 3, 3)), np.zeros((t, 3))
    contacts, _, dists = hand_contacts(world, rot, tr, mesh, cfg, FPS)
    expect = hysteresis(truth, cfg.on_m, cfg.off_m, cfg.min_frames(FPS))
    np.testing.assert_array_equal(contacts[:, 0], expect)
    np.testing.assert_array_equal(
        contacts[:, 1], hysteresis(truth[::-1], cfg.on_m, cfg.off_m, cfg.min_frames(FPS)))
    close = truth <= cfg.off_m  # exact where a contact could start or hold
    assert close.any()
    np.testing.assert_allclose(dists[close, 0], truth[close], atol=1e-6)
