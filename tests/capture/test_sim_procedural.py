"""Procedural motion: posture and speed follow the resistance; too heavy is never moved;
hands stay on the object while they hold it; forces balance the object's motion."""

import numpy as np
import pytest

from capture.sim.procedural import (
    HAND_VERTICES,
    L_HAND,
    PALM_M,
    R_HAND,
    TOUCH_M,
    G,
    Scenario,
    generate,
    sample_scenarios,
)
from core.body.loaders import load_body_model
from core.errors import ConfigError
from core.rotations import axis_angle_to_matrix


@pytest.fixture(scope="module")
def model():
    return load_body_model("standin")


def _gen(model, sc, seconds=6.0, seed=0):
    return generate(sc, seconds, model, np.random.default_rng(seed))


def _phase(m, name):
    return next((s, e) for n, s, e in m.extra["phases"] if n == name)


def _frames(m, name):
    s, e = _phase(m, name)
    t = np.arange(m.frames) / m.fps
    return (t >= s) & (t <= e)


def _forward_lean_deg(m, rows):
    """Mean angle of the pelvis -> neck line from vertical, towards the walking direction."""
    h = np.radians(m.extra["scenario"]["heading_deg"])
    fwd = np.array([np.sin(h), 0.0, np.cos(h)])
    j = m.arrays["joints"][rows]
    v = j[:, 12] - j[:, 0]
    return float(np.degrees(np.arctan2(v @ fwd, v[:, 1])).mean())


def test_heavier_carry_leans_further_forward_and_walks_slower(model):
    light = _gen(model, Scenario("carry", "both", added_mass_kg=0.0))
    heavy = _gen(model, Scenario("carry", "both", added_mass_kg=30.0))
    assert light.meta["outcome"] == heavy.meta["outcome"] == "success"
    lean_light = _forward_lean_deg(light, _frames(light, "move"))
    lean_heavy = _forward_lean_deg(heavy, _frames(heavy, "move"))
    assert lean_heavy > lean_light + 10.0, (lean_light, lean_heavy)

    def carry_speed(m):
        rows = _frames(m, "move")
        p = m.arrays["obj_trans"][rows][:, [0, 2]]
        return np.linalg.norm(p[-1] - p[0]) / (rows.sum() / m.fps)

    assert carry_speed(heavy) < 0.75 * carry_speed(light)


def test_an_object_beyond_capacity_is_never_lifted(model):
    m = _gen(model, Scenario("carry", "both", added_mass_kg=60.0))
    assert m.meta["outcome"] == "failed"
    ot = m.arrays["obj_trans"]
    assert np.ptp(ot, axis=0).max() == 0.0                       # never moves at all
    assert ot[0, 1] == pytest.approx(m.mesh.extent[1] / 2)       # resting on the floor
    contact = m.arrays["contacts"].all(axis=1)
    assert contact.any()                                         # the attempt is made
    weight = m.extra["object_mass_kg"] * G
    assert np.all(m.arrays["human_force"][:, 1] < weight)        # with less than its weight
    assert m.arrays["resistance"][contact] == pytest.approx(weight)
    assert m.arrays["actions"][contact, 2].min() == 1.0          # labelled as a carry attempt
    one = _gen(model, Scenario("carry", "left", added_mass_kg=25.0))
    assert one.meta["outcome"] == "failed"                       # one hand lifts less
    pushed = _gen(model, Scenario("push", "both", added_mass_kg=120.0, own_mass_kg=6.0))
    assert pushed.meta["outcome"] == "failed"
    assert np.ptp(pushed.arrays["obj_trans"], axis=0).max() == 0.0


@pytest.mark.parametrize("sc", [Scenario("carry", "both", 10.0), Scenario("carry", "right", 4.0),
                                Scenario("carry", "left", 4.0, heading_deg=120.0),
                                Scenario("push", "both", 20.0, 6.0, heading_deg=45.0),
                                Scenario("pull", "both", 20.0, 6.0, heading_deg=-60.0)])
def test_hands_hold_the_object_and_it_rests_on_the_floor(model, sc):
    m = _gen(model, sc)
    a = m.arrays
    rot = axis_angle_to_matrix(a["obj_rot"])
    world = np.einsum("tij,vj->tvi", rot, m.mesh.vertices) + a["obj_trans"][:, None]
    np.testing.assert_allclose(world[0, :, 1].min(), 0.0, atol=1e-6)   # on the floor
    np.testing.assert_allclose(world[-1, :, 1].min(), 0.0, atol=1e-6)  # put back down
    full = model.forward(a["poses"], m.betas, a["trans"])
    assert np.abs(full.vertices[..., 1].min(axis=1)).max() < 1e-6      # feet on the floor
    np.testing.assert_allclose(full.body_joints, a["joints"], atol=1e-9)
    used = {"both": (0, 1), "left": (0,), "right": (1,)}[sc.hands]
    phases = {name: (s, e) for name, s, e in m.extra["phases"]}
    t = np.arange(len(a["trans"])) / m.fps
    gripping = (t >= phases["grip"][0]) & (t <= phases["release"][1] - 0.05)
    skin = model.hand_vertex_ids(HAND_VERTICES)
    for k, side in enumerate(("left", "right")):
        rows = np.flatnonzero(a["contacts"][:, k])
        assert (rows.size > 0) == (k in used)
        if not rows.size:
            continue
        hand = full.joints[rows, (L_HAND, R_HAND)[k]]
        local = np.einsum("tji,tj->ti", rot[rows], hand - a["obj_trans"][rows])
        dist, _ = m.mesh.closest(local)
        grip = gripping[rows]
        assert dist[grip].max() < PALM_M + 0.01, sc  # gripping: the palm on the surface
        touch = np.einsum("tji,tnj->tni", rot[rows], full.vertices[rows][:, skin[side]]
                          - a["obj_trans"][rows, None])
        assert m.mesh.closest(touch)[0].min(axis=1)[~grip].max() < TOUCH_M  # else touching
        cp = a["contact_points"][rows, k]
        np.testing.assert_allclose(np.linalg.norm(local - cp, axis=1), dist, atol=1e-4)
    assert np.isnan(a["contact_points"][~a["contacts"]]).all()
    np.testing.assert_allclose(a["actions"].sum(axis=1), 1.0)
    moved = a["obj_trans"][-1] - a["obj_trans"][0]
    h = np.radians(sc.heading_deg)
    along = moved @ np.array([np.sin(h), 0.0, np.cos(h)])
    assert m.meta["outcome"] == "success"
    if sc.action == "pull":
        assert along < -0.5
    else:
        assert along > 0.5


def test_forces_balance_the_carried_object(model):
    m = _gen(model, Scenario("carry", "both", added_mass_kg=15.0))
    rows = _frames(m, "move")
    f = m.arrays["human_force"][rows]
    weight = m.extra["object_mass_kg"] * G
    assert f[:, 1].mean() == pytest.approx(weight, rel=0.05)
    p = _gen(model, Scenario("push", "both", added_mass_kg=20.0, own_mass_kg=6.0))
    rows = _frames(p, "move")
    friction = p.extra["resistance_n"]
    horizontal = np.linalg.norm(p.arrays["human_force"][rows][:, [0, 2]], axis=1)
    assert np.median(horizontal) == pytest.approx(friction, rel=0.1)
    np.testing.assert_allclose(p.arrays["resistance"][p.arrays["contacts"].any(axis=1)], friction)


def test_scenarios_are_seeded_and_checked(model):
    a = sample_scenarios(6, np.random.default_rng(3))
    b = sample_scenarios(6, np.random.default_rng(3))
    assert a == b and [s.action for s in a[:4]] == ["carry", "push", "carry", "pull"]
    assert sample_scenarios(6, np.random.default_rng(4)) != a
    m1, m2 = _gen(model, a[0], seed=1), _gen(model, a[0], seed=1)
    np.testing.assert_array_equal(m1.arrays["poses"], m2.arrays["poses"])
    with pytest.raises(ConfigError, match="two-handed"):
        Scenario("push", "left")
    with pytest.raises(ConfigError, match="carry, push or pull"):
        Scenario("throw")
    with pytest.raises(ConfigError, match="at least 5"):
        _gen(model, Scenario(), seconds=3.0)
