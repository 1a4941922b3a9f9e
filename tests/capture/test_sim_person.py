"""The simulated person unlike the fitting model (``--body mismatch``): proportions
outside the stand-in's shape space, clothing 1-3 cm thick, shoes and closed hands;
its skeleton's joints are the ground truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from capture.sim.person import BONE_GROUPS, FEET, HANDS, make_person
from core.body.loaders import load_body_model


@pytest.fixture(scope="module")
def standin():
    return load_body_model("standin")


def test_bones_take_their_drawn_factors(standin):
    person = make_person(standin, np.random.default_rng(3))
    j0 = standin.J_regressor @ standin.v_template
    j1 = person.model.J_regressor @ person.model.v_template
    parents = standin.parents
    for group, joints in BONE_GROUPS.items():
        f = person.settings["bone_factors"][group]
        assert 0.93 <= f <= 1.07
        for k in joints:
            ratio = np.linalg.norm(j1[k] - j1[parents[k]]) / np.linalg.norm(j0[k] - j0[parents[k]])
            # limbs stretch with their bone; the trunk's regressed joints follow loosely
            tol = 0.01 if group in ("thigh", "shin", "upper_arm", "forearm") else 0.06
            assert ratio == pytest.approx(f, abs=tol), (group, k)
    assert len(set(person.settings["bone_factors"].values())) > 4   # drawn, not one factor


def test_the_person_is_outside_the_models_shape_space(standin):
    """The best shape coefficients still leave about a centimetre of joint error in the
    rest pose (measured: worst joint 0.6-2.2 cm, mean 0.3-0.7 cm over seeds 0-11): the
    fitter cannot explain this person by its shape alone."""
    base = (standin.J_regressor @ standin.v_template)[:22]
    dirs = np.einsum("jv,vcs->jcs", standin.J_regressor, standin.shapedirs)[:22]
    a = dirs.reshape(-1, standin.num_betas)
    worst = []
    for seed in range(6):
        person = make_person(standin, np.random.default_rng(seed))
        target = (person.model.J_regressor @ person.model.v_template)[:22]
        betas, *_ = np.linalg.lstsq(a, (target - base).ravel(), rcond=None)
        residual = np.linalg.norm((base + (a @ betas).reshape(22, 3)) - target, axis=1)
        worst.append(residual.max())
    assert min(worst) > 0.005 and np.mean(worst) > 0.009


def test_clothing_shoes_and_hands(standin):
    person = make_person(standin, np.random.default_rng(7))
    dom = standin.weights.argmax(axis=1)
    thick = np.linalg.norm(person.offset, axis=1)
    body = ~np.isin(dom, FEET + HANDS + (15,))
    assert 0.0099 <= thick[body].min() and thick[body].max() <= 0.0301
    assert np.ptp(thick[body]) > 0.01                       # it varies over the body
    feet = np.isin(dom, FEET)
    assert np.abs(person.offset[feet, 1]).max() == 0.0      # soles stay where they were
    hands = np.isin(dom, HANDS)
    assert thick[hands].max() > 0.002
    # the surface is the skeleton's skin plus the offset, posed by the same transforms
    rng = np.random.default_rng(0)
    poses = rng.normal(scale=0.3, size=(3, 156))
    trans = rng.normal(size=(3, 3))
    bare = person.model.forward(poses, None, trans).vertices
    person.offset[:] = 0.0
    np.testing.assert_allclose(person.surface(poses, None, trans), bare, atol=1e-9)


def test_a_mismatch_session_records_its_person_and_grounds_its_truth(tmp_path):
    from capture.sim.procedural import Scenario
    from capture.sim.session import SimConfig, simulate

    cfg = SimConfig(out=tmp_path / "m", takes=1, seconds=5.0, scale=0.2, cameras=1,
                    calibration_poses=2, background_frames=1, mkv=False, body="mismatch",
                    scenarios=[Scenario("carry", "both", 3.0)])
    root = simulate(cfg)
    truth = json.loads((root / "ground_truth" / "truth.json").read_text())
    body = truth["takes"][0]["body"]
    assert body["body"] == "mismatch" and set(body["bone_factors"]) == set(BONE_GROUPS)
    with np.load(root / truth["takes"][0]["ground_truth"]) as z:
        joints = z["joints"]
        poses, betas, trans = z["poses"], z["betas"], z["trans"]
    # the truth is the person's skeleton, not the stand-in posed with the same parameters
    standin_j = load_body_model("standin").forward(poses.astype(np.float64), betas,
                                                    trans.astype(np.float64)).body_joints
    assert np.linalg.norm(standin_j - joints, axis=-1).mean() > 0.01
    with pytest.raises(Exception, match="--body 'other'"):
        simulate(SimConfig(out=tmp_path / "x", takes=1, body="other"))
