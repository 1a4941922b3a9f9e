"""The body model against its definition, and the stand-in against SMPL's conventions."""

import numpy as np
import pytest
import torch

from core.body import SMPLH_PARENTS
from core.body.skeleton import SMPLH_JOINT_NAMES
from core.rotations import axis_angle_to_matrix

RNG = np.random.default_rng(0)


def _poses(b, j, scale=0.3, seed=0):
    return np.random.default_rng(seed).normal(scale=scale, size=(b, j * 3))


@pytest.mark.parametrize("which", ["tiny", "standin"])
def test_lbs_at_rest_equals_template(which, tiny_model, standin):
    m = tiny_model if which == "tiny" else standin
    out = m.forward(np.zeros((2, m.num_joints * 3)))
    np.testing.assert_allclose(out.vertices, np.broadcast_to(m.v_template, out.vertices.shape),
                               atol=1e-12)
    np.testing.assert_allclose(out.joints[0], m.J_regressor @ m.v_template, atol=1e-12)
    np.testing.assert_allclose(out.transforms[0, :, :3, :3],
                               np.broadcast_to(np.eye(3), (m.num_joints, 3, 3)), atol=1e-12)


def test_joints_equal_regressor_on_shaped_mesh(tiny_model, standin):
    for m in (tiny_model, standin):
        betas = RNG.normal(size=(3, m.num_betas))
        out = m.forward(np.zeros((3, m.num_joints * 3)), betas, RNG.normal(size=(3, 3)))
        np.testing.assert_allclose(m.regress_joints(out.vertices), out.joints, atol=1e-10)


def test_joints_follow_regressor_on_posed_standin(standin):
    """The regressor applied to the posed skin finds the FK joints: body joints
    within 2 cm, finger joints (whose skin merges with the neighbours') within 3 cm."""
    out = standin.forward(_poses(16, 52, scale=0.35), RNG.normal(size=(16, 5)))
    err = np.linalg.norm(standin.regress_joints(out.vertices) - out.joints, axis=-1)
    assert err[:, :22].max() < 0.02, err[:, :22].max()
    assert err.max() < 0.03, err.max()


def test_rigidly_weighted_vertex_moves_with_its_joint(tiny_model):
    m = tiny_model
    m.weights[:] = 0
    m.weights[:, 5] = 1.0
    m.posedirs = None
    m.__dict__.pop("_np_arrays", None)
    pose = _poses(2, 24)
    out = m.forward(pose)
    g = out.transforms[:, 5]
    local = m.v_template - out.rest_joints[:, 5][:, None]
    expect = np.einsum("bij,bvj->bvi", g[:, :3, :3], local) + g[:, None, :3, 3]
    np.testing.assert_allclose(out.vertices, expect, atol=1e-12)


def test_pose_blend_shapes_follow_definition(tiny_model):
    """v = sum_j w_j G_j (v_shaped + posedirs . (R - I)): the offsets are skinned too."""
    m = tiny_model
    pose = _poses(1, 24)
    rot = axis_angle_to_matrix(pose.reshape(1, 24, 3))
    feat = (rot[0, 1:] - np.eye(3)).reshape(-1)
    offsets = (m.posedirs.reshape(-1, feat.shape[0]) @ feat).reshape(-1, 3)
    without = type(m)(**{**m.__dict__, "posedirs": None})
    out = m.forward(pose)
    skin_rot = np.einsum("vj,jik->vik", m.weights, out.transforms[0, :, :3, :3])
    np.testing.assert_allclose(out.vertices[0] - without.forward(pose).vertices[0],
                               np.einsum("vij,vj->vi", skin_rot, offsets), atol=1e-12)


@pytest.mark.parametrize("which", ["tiny", "standin"])
def test_partial_skinning_equals_the_whole_mesh(which, tiny_model, standin):
    """skin_vertices / skin_coordinate (what the importer skins: hands, then one axis of
    every vertex) give exactly the vertices of forward(), pose blend shapes (the tiny
    model has them) and shapes included."""
    m = tiny_model if which == "tiny" else standin
    j = m.num_joints
    pose = _poses(7, j, seed=3)
    betas = np.random.default_rng(4).normal(size=(7, 3))
    betas[:] = betas[0]  # one shape for the sequence, as a subject has
    trans = np.random.default_rng(5).normal(size=(7, 3))
    whole = m.forward(pose, betas, trans).vertices
    kin = m.kinematics(pose, betas, trans)
    ids = np.array([0, 3, m.num_vertices - 1, 5, 3])
    np.testing.assert_allclose(m.skin_vertices(kin, ids), whole[:, ids], atol=1e-12)
    for axis in range(3):
        np.testing.assert_allclose(m.skin_coordinate(kin, axis), whole[..., axis], atol=1e-12)


@pytest.mark.parametrize("which", ["tiny", "standin"])
@pytest.mark.parametrize("shared", [True, False])
def test_skin_at_equals_forward_and_is_differentiable(which, shared, tiny_model, standin):
    """skin_at (what body fitting skins: each frame's own vertices) gives the vertices of
    forward(), pose blend shapes (tiny) and per-frame shapes included, in numpy and in
    torch, and its gradient is forward()'s."""
    m = tiny_model if which == "tiny" else standin
    pose, trans = _poses(6, m.num_joints, seed=7), RNG.normal(size=(6, 3))
    betas = np.random.default_rng(8).normal(size=(6, 3))
    if shared:
        betas = betas[0]
    ids = np.random.default_rng(9).integers(0, m.num_vertices, size=(6, 11))
    whole = m.forward(pose, betas, trans).vertices
    np.testing.assert_allclose(m.skin_at(m.kinematics(pose, betas, trans), ids),
                               np.take_along_axis(whole, ids[..., None], 1), atol=1e-12)
    weights = torch.tensor(RNG.normal(size=(6, 11, 3)))
    grads = []
    for part in (True, False):
        p = torch.tensor(pose, requires_grad=True)
        args = (p, torch.tensor(betas), torch.tensor(trans))
        if part:
            v = m.skin_at(m.kinematics(*args), torch.from_numpy(ids))
        else:
            v = torch.gather(m.forward(*args).vertices, 1,
                             torch.from_numpy(ids)[..., None].expand(-1, -1, 3))
        (v * weights).sum().backward()
        grads.append(p.grad.numpy())
    np.testing.assert_allclose(grads[0], grads[1], atol=1e-10)


@pytest.mark.parametrize("which", ["tiny", "standin"])
def test_body_only_model_poses_the_body_as_the_whole_model(which, tiny_model, standin):
    """The 22-joint cut (body fitting's) gives the whole model's skin and body joints for
    poses whose hand joints do not turn, pose blend shapes (tiny) included; and it
    differs where they do turn (the cut is not the whole model)."""
    m = tiny_model if which == "tiny" else standin
    body = m.body_only
    assert body.num_joints == 22 and body.body_only is body
    np.testing.assert_allclose(body.weights.sum(1), 1.0, atol=1e-12)
    pose, trans = _poses(5, 22, seed=11), RNG.normal(size=(5, 3))
    betas = RNG.normal(size=(5, 3))
    whole, cut = m.forward(pose, betas, trans), body.forward(pose, betas, trans)
    np.testing.assert_allclose(cut.vertices, whole.vertices, atol=1e-12)
    np.testing.assert_allclose(cut.joints, whole.joints[:, :22], atol=1e-12)
    turned = np.concatenate([pose, _poses(5, m.num_joints - 22, seed=12)], axis=1)
    assert np.abs(m.forward(turned, betas, trans).vertices - cut.vertices).max() > 1e-3


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-10), (torch.float32, 1e-5)])
def test_numpy_and_torch_agree(standin, dtype, tol):
    pose, betas, trans = _poses(4, 52), RNG.normal(size=(4, 5)), RNG.normal(size=(4, 3))
    ref = standin.forward(pose, betas, trans)
    out = standin.forward(*(torch.tensor(x, dtype=dtype) for x in (pose, betas, trans)))
    for a, b in ((out.vertices, ref.vertices), (out.joints, ref.joints)):
        assert isinstance(a, torch.Tensor) and a.dtype == dtype
        np.testing.assert_allclose(a.numpy(), b, atol=tol)
    np.testing.assert_allclose(standin.center_of_mass(out).numpy(),
                               standin.center_of_mass(ref), atol=tol)


def test_torch_gradients_match_finite_differences(tiny_model):
    pose = torch.tensor(_poses(1, 24, 0.5), requires_grad=True)
    betas = torch.tensor(RNG.normal(size=(1, 4)), requires_grad=True)
    torch.autograd.gradcheck(lambda p, b: tiny_model.forward(p, b).vertices, (pose, betas))


def test_one_shape_for_a_batch_is_shaped_once_and_stays_differentiable(standin, monkeypatch):
    rng = np.random.default_rng(4)
    b = 5
    pose = torch.tensor(rng.normal(scale=0.3, size=(b, 22 * 3)), dtype=torch.float64)
    betas = torch.tensor(rng.normal(size=standin.num_betas), dtype=torch.float64,
                         requires_grad=True)
    rows = []
    real = type(standin).shaped
    monkeypatch.setattr(type(standin), "shaped", lambda self, bt, like=None: (
        rows.append(bt.shape[0]), real(self, bt, like))[1])
    one = standin.forward(pose, betas).vertices
    assert rows == [1]                       # the one shape, not b copies of it
    full = standin.forward(pose, betas.detach()[None].repeat(b, 1).contiguous()).vertices
    assert rows == [1, b]                    # distinct rows are shaped row by row
    torch.testing.assert_close(one.detach(), full, rtol=0, atol=1e-9)
    one.sum().backward()
    assert betas.grad is not None and torch.isfinite(betas.grad).all()
    assert betas.grad.abs().sum() > 0


def test_partial_and_unbatched_poses(standin):
    body = _poses(1, 22)
    full = np.concatenate([body, np.zeros((1, 90))], axis=1)
    np.testing.assert_allclose(standin.forward(body).vertices, standin.forward(full).vertices)
    single = standin.forward(full[0], trans=np.ones(3))
    assert single.vertices.shape == (standin.num_vertices, 3)
    from core.errors import BodyModelError

    with pytest.raises(BodyModelError, match="6 shape coefficients"):
        standin.forward(full, np.zeros(6))
    with pytest.raises(BodyModelError, match="pose has 10 joints"):
        standin.forward(np.zeros((1, 30)))


# ------------------------------------------------------------------ stand-in
def test_standin_follows_smplh_conventions(standin):
    assert standin.num_joints == 52 and standin.joint_names == SMPLH_JOINT_NAMES
    np.testing.assert_array_equal(standin.parents, SMPLH_PARENTS)
    j = standin.J_regressor @ standin.v_template
    names = {n: i for i, n in enumerate(SMPLH_JOINT_NAMES)}
    assert j[names["left_hip"], 0] > 0 > j[names["right_hip"], 0]  # left is +x
    assert j[names["head"], 1] > j[names["neck"], 1] > j[names["pelvis"], 1] > j[
        names["left_knee"], 1] > j[names["left_ankle"], 1]  # y up
    lw, ls = j[names["left_wrist"]], j[names["left_shoulder"]]
    assert lw[0] - ls[0] > 0.45 and abs(lw[1] - ls[1]) < 0.03  # T-pose: arm along +x
    ids = standin.landmarks
    assert standin.v_template[ids["left_toe"], 2] > standin.v_template[ids["left_heel"], 2] + 0.2
    np.testing.assert_allclose(j[names["pelvis"]], [0.0, -0.22, 0.02], atol=1e-9)
    mirror = j * (-1, 1, 1)
    lr = [names[n.replace("left_", "right_")] if n.startswith("left_") else
          names[n.replace("right_", "left_")] if n.startswith("right_") else i
          for i, n in enumerate(SMPLH_JOINT_NAMES)]
    np.testing.assert_allclose(mirror[lr], j, atol=1e-9)


def test_standin_segment_lengths_are_de_levas(standin):
    from core.body.anthropometry import DE_LEVA_MALE

    j = standin.J_regressor @ standin.v_template
    for seg, a, b in (("thigh", 1, 4), ("shank", 4, 7), ("upper_arm", 16, 18),
                      ("forearm", 18, 20)):
        assert abs(np.linalg.norm(j[b] - j[a]) - DE_LEVA_MALE[seg][1]) < 0.02, seg


def test_standin_height_mass_and_closed_skin(standin):
    import trimesh

    assert 1.6 <= standin.rest_height() <= 1.9
    assert sum(standin.segment_mass_fractions().values()) == pytest.approx(1.0, abs=1e-12)
    mesh = trimesh.Trimesh(standin.v_template, standin.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert 2000 <= standin.num_vertices <= 8000
    assert 50 <= standin.mass_kg() <= 90
    np.testing.assert_allclose(standin.weights.sum(1), 1.0, atol=1e-12)
    assert standin.num_betas >= 4


def test_standin_shape_components(standin):
    h0, v0 = standin.rest_height(), standin.volume()
    assert standin.rest_height(np.array([1.0])) == pytest.approx(1.04 * h0, rel=1e-3)
    assert standin.volume(np.array([0.0, 1.0])) > 1.1 * v0  # girth
    assert standin.rest_height(np.array([0.0, 0.0, 1.0])) > h0 + 0.02  # leg length
    out = standin.forward(np.zeros(156), np.array([0, 0, 0, 1.0]))
    assert out.joints[20, 0] > (standin.J_regressor @ standin.v_template)[20, 0] + 0.01  # arms


def test_standin_is_deterministic(tmp_path):
    from core.body.loaders import load_model_file
    from core.body.standin import write_standin

    first = load_model_file(write_standin(tmp_path / "a.npz"))
    again = load_model_file(write_standin(tmp_path / "b.npz"))
    assert again.hash == first.hash  # on one machine, to the bit


def test_the_stand_in_is_the_shipped_build_on_every_machine(standin, tmp_path, monkeypatch):
    """Every import records the same stand-in, whatever the host's vector extensions (an
    AVX-512 host's own build is 1e-16 off and has another id) or its cache holds."""
    from core.body.loaders import load_model_file
    from core.body.standin import STANDIN_FILE, STANDIN_ID, load_standin, standin_path

    assert STANDIN_FILE.is_file() and standin.id == STANDIN_ID
    assert load_model_file(STANDIN_FILE).hash == standin.hash
    monkeypatch.setenv("FORCEKIT_CACHE", str(tmp_path))
    other = dict(np.load(STANDIN_FILE))
    other["v_template"] = other["v_template"] + 0.01  # a stale or foreign build in the cache
    np.savez(standin_path(), **other)
    assert load_standin().id == STANDIN_ID


def test_a_build_here_is_the_shipped_stand_in_up_to_rounding():
    from core.body.standin import STANDIN_FILE, build_standin_arrays

    built, shipped = build_standin_arrays(), np.load(STANDIN_FILE)
    assert sorted(built) == sorted(shipped.files)
    for k, v in built.items():
        v, ref = np.asarray(v), shipped[k]
        assert v.shape == ref.shape and v.dtype == ref.dtype, k
        if v.dtype.kind == "f":  # 2.7e-15 at most on the AVX-512 host (J_regressor)
            assert np.abs(v - ref).max(initial=0.0) < 1e-12, k
        else:
            assert np.array_equal(v, ref), k


def test_without_the_shipped_file_the_stand_in_is_built_and_cached(tmp_path, monkeypatch):
    from core.body import standin as mod

    monkeypatch.setattr(mod, "STANDIN_FILE", tmp_path / "missing.npz")
    monkeypatch.setenv("FORCEKIT_CACHE", str(tmp_path / "cache"))
    with pytest.warns(UserWarning, match="missing.npz is missing"):
        model = mod.load_standin()
    assert mod.standin_path().is_file() and model.kind == "standin"
    assert model.num_joints == 52 and model.name == mod.STANDIN_NAME


def test_smpl_pose_drives_standin_like_smpl(standin):
    """Rotating SMPL's left shoulder by -90 deg about z lowers the left arm (SMPL's T-pose)."""
    pose = np.zeros(156)
    pose[16 * 3 + 2] = -np.pi / 2
    out = standin.forward(pose)
    sh, wr = out.joints[16], out.joints[20]
    assert wr[1] < sh[1] - 0.45 and abs(wr[0] - sh[0]) < 0.05
    pose = np.zeros(156)
    pose[4 * 3] = np.pi / 2  # left knee flexes: the shank swings backwards (-z)
    out = standin.forward(pose)
    assert out.joints[7, 2] < out.joints[4, 2] - 0.35


def test_center_of_mass(standin):
    rest = standin.forward(np.zeros(156))
    com = standin.center_of_mass(rest)
    j = rest.joints
    assert abs(com[0]) < 1e-3 and j[1, 1] < com[1] < j[6, 1]  # between hips and spine2
    arms_up = np.zeros(156)
    arms_up[16 * 3 + 2], arms_up[17 * 3 + 2] = np.pi / 2, -np.pi / 2
    assert standin.center_of_mass(standin.forward(arms_up))[1] > com[1] + 0.02
    moved = standin.center_of_mass(standin.forward(np.zeros(156), trans=np.array([1.0, 2, 3])))
    np.testing.assert_allclose(moved, com + (1, 2, 3), atol=1e-12)
    lean = np.zeros(156)
    lean[3 * 3] = 0.6  # bend forward at spine1
    assert standin.center_of_mass(standin.forward(lean))[2] > com[2] + 0.03


def test_force_release_motion_keeps_feet_on_one_floor(standin, force_sample):
    """Real SMPL-H poses from the release drive the stand-in: the lowest foot
    point stays on one floor height and the head stays above the pelvis."""
    z = np.load(force_sample / "force_npz" / "0630_19-1.npz")
    out = standin.forward(z["smpl_pose"][::4].astype(np.float64),
                          trans=z["smpl_trans"][::4].astype(np.float64))
    lowest = out.vertices[:, :, 1].min(axis=1)
    assert np.percentile(lowest, 95) - np.percentile(lowest, 5) < 0.06
    assert (out.joints[:, 15, 1] > out.joints[:, 0, 1] + 0.3).all()
