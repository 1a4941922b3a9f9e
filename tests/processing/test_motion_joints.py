"""The ``body pose`` stage: joints and centre of mass of motion files."""

import json

import numpy as np
import pytest

from core.config import RunOptions
from core.errors import SchemaError
from core.runner import run_stage
from processing.motion_joints import BodyPoseConfig, BodyPoseStage, read_motion


def _motion(path, frames=40, layout="force", seed=0):
    rng = np.random.default_rng(seed)
    pose = rng.normal(scale=0.2, size=(frames, 156)).astype(np.float32)
    trans = rng.normal(size=(frames, 3)).astype(np.float32)
    if layout == "force":
        np.savez(path, smpl_pose=pose, smpl_trans=trans)
    else:
        np.savez(path, poses=pose, trans=trans, mocap_framerate=np.float64(120),
                 betas=np.zeros(16), gender=np.array("male"))
    return pose, trans


def test_stage_output_matches_the_body_model(tmp_path, standin):
    src = tmp_path / "motion"
    src.mkdir()
    pose, trans = _motion(src / "a.npz")
    _motion(src / "b.npz", layout="amass", seed=1)
    cfg = BodyPoseConfig(motion=src, out=tmp_path / "out", run=RunOptions(progress=False))
    report = run_stage(BodyPoseStage(), cfg)
    assert sorted(report.ran) == ["a", "b"]
    with np.load(tmp_path / "out" / "a.body.npz", allow_pickle=False) as z:
        ref = standin.forward(pose.astype(np.float64), trans=trans.astype(np.float64))
        np.testing.assert_allclose(z["joints"], ref.joints, atol=1e-5)
        np.testing.assert_allclose(z["body_joints"], ref.joints[:, :22], atol=1e-5)
        np.testing.assert_allclose(z["com"], standin.center_of_mass(ref), atol=1e-5)
        assert float(z["fps"]) == 60.0 and str(z["body_model"]) == standin.id
        assert json.loads(str(z["provenance"]))["body_model"] == standin.id
    with np.load(tmp_path / "out" / "b.body.npz") as z:
        assert float(z["fps"]) == 120.0 and z["joints"].shape == (40, 52, 3)
    assert run_stage(BodyPoseStage(), cfg).skipped == ["a", "b"]


def test_bad_motion_files_name_the_key_and_frame(tmp_path):
    np.savez(tmp_path / "x.npz", foo=np.zeros(3))
    with pytest.raises(SchemaError, match="keys \\['foo'\\]"):
        read_motion(tmp_path / "x.npz")
    pose = np.zeros((5, 156))
    pose[3, 0] = np.nan
    np.savez(tmp_path / "y.npz", smpl_pose=pose, smpl_trans=np.zeros((5, 3)))
    with pytest.raises(SchemaError) as info:
        read_motion(tmp_path / "y.npz")
    assert info.value.key == "smpl_pose" and info.value.frame == 3
    np.savez(tmp_path / "z.npz", smpl_pose=np.zeros((5, 10)), smpl_trans=np.zeros((5, 3)))
    with pytest.raises(SchemaError, match=r"shape \(T, 66\|72\|156\)"):
        read_motion(tmp_path / "z.npz")


def test_force_release_sequences(tmp_path, force_sample, standin):
    src = force_sample / "force_npz" / "0630_19-1.npz"
    cfg = BodyPoseConfig(motion=src, out=tmp_path, run=RunOptions(progress=False))
    run_stage(BodyPoseStage(), cfg)
    with np.load(tmp_path / "0630_19-1.body.npz") as z, np.load(src) as m:
        assert z["joints"].shape == (m["smpl_pose"].shape[0], 52, 3)
        # the centre of mass stays near the pelvis over a whole real sequence
        d = np.linalg.norm(z["com"] - z["joints"][:, 0], axis=1)
        assert d.max() < 0.25
