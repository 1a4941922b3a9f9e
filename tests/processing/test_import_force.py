"""FORCE import on synthetic releases: labels against known motion, bad input."""

import json

import numpy as np
import pytest

from core.config import RunOptions
from core.errors import SchemaError
from processing.import_force import ImportForceConfig, import_force
from processing.sequence import load_sequence
from tests.processing.release_builder import synthetic_sequence, write_release


def _cfg(release, out, **kw):
    return ImportForceConfig(release=release, out=out, model="standin", **kw,
                             run=RunOptions(progress=False))


@pytest.fixture
def release(tmp_path):
    seqs = {"s_carry": synthetic_sequence(), "s_fail": synthetic_sequence(seed=1)}
    # a box resting at hand height that the person meets but never moves
    seqs["s_fail"]["obj_trans"][:] = seqs["s_fail"]["obj_trans"][130]
    ann = [("s_carry", 1, "B", "F", 1, 10), ("s_fail", 1, "B", "", 3, 30),
           ("s_missing", 2, "L", "L", 1, 0)]
    return write_release(tmp_path / "release", seqs, ann)


def test_synthetic_carry_is_labelled(release, tmp_path):
    res = import_force(_cfg(release, tmp_path / "out"))
    assert res["failures"] == {}
    report = json.loads((tmp_path / "out" / "reports" / "import.json").read_text())
    assert report["annotated_without_npz"] == ["s_missing"]
    seq = load_sequence(tmp_path / "out" / "sequences" / "s_carry.npz")
    t = np.arange(seq.frames) / seq.fps
    carrying = t > 2.0
    assert seq["contacts"][carrying].all()
    assert seq["actions"][carrying & (t < 3.5), 2].mean() > 0.9  # carry channel
    assert seq["actions"][t < 0.8, 1].mean() > 0.9  # walking towards the box
    mass = 1.5 + 10.0  # container's own mass + added
    f = seq["human_force"][(t > 2.7) & (t < 3.5)]  # after the filter settles
    np.testing.assert_allclose(f[:, 1], mass * 10.0, rtol=0.02)  # constant velocity: m g
    np.testing.assert_allclose(f[:, [0, 2]], 0.0, atol=5.0)
    assert seq["resistance"][carrying].max() == pytest.approx(mass * 10.0)
    fail = load_sequence(tmp_path / "out" / "sequences" / "s_fail.npz")
    f = np.linalg.norm(fail["human_force"], axis=1)
    peak = res["class_max"]["carry"]
    assert f.max() == pytest.approx(peak, abs=1e-3)
    assert str(fail["outcome"]) == "failed" and str(fail["hand_mode"]) == "both"


def _no_outputs(out):
    return not out.exists() or not any(p.is_file() for p in out.rglob("*"))


@pytest.mark.parametrize("breakage,key,frame", [
    ("missing", "obj_pose", None),
    ("short", "obj_trans", None),
    ("nan", "smpl_pose", 17),
])
def test_bad_npz_stops_with_file_key_frame(release, tmp_path, breakage, key, frame):
    path = release / "force_npz" / "s_fail.npz"
    arrays = dict(np.load(path))
    if breakage == "missing":
        del arrays["obj_pose"]
    elif breakage == "short":
        arrays["obj_trans"] = arrays["obj_trans"][:-5]
    else:
        arrays["smpl_pose"][17, 4] = np.nan
    np.savez(path, **arrays)
    out = tmp_path / "out"
    with pytest.raises(SchemaError) as info:
        import_force(_cfg(release, out))
    err = info.value
    assert err.file == str(path) and err.key == key and err.frame == frame
    assert "s_fail" in str(err)
    assert _no_outputs(out)


def test_short_annotation_file_and_unknown_object(release, tmp_path):
    hands = release / "annotations_final" / "hands.txt"
    hands.write_text("B\r\nB\r\n")
    with pytest.raises(SchemaError, match=r"hands.txt: expected 3 lines .* found 2 lines"):
        import_force(_cfg(release, tmp_path / "out"))
    hands.write_text("B\r\nB\r\nL\r\n")
    objs = release / "annotations_final" / "objs.txt"
    objs.write_text("1\r\n9\r\n2\r\n")
    with pytest.raises(SchemaError) as info:
        import_force(_cfg(release, tmp_path / "out"))
    assert info.value.file == str(objs) and "9" in info.value.actual
    assert "s_fail" in info.value.key and "line 2" in info.value.key
    assert _no_outputs(tmp_path / "out")


def test_npz_without_annotation_is_reported(release, tmp_path):
    np.savez(release / "force_npz" / "extra.npz", **synthetic_sequence(frames=120))
    import_force(_cfg(release, tmp_path / "out"))
    report = json.loads((tmp_path / "out" / "reports" / "import.json").read_text())
    assert report["npz_without_annotation"] == ["extra"] and report["imported"] == 2


def test_z_up_release_lands_in_the_same_world(release, tmp_path):
    """Rotate a release to z up: detection turns it back; joints agree."""
    import_force(_cfg(release, tmp_path / "y", only=["s_carry"]))
    from core.rotations import axis_angle_to_matrix, matrix_to_axis_angle

    path = release / "force_npz" / "s_carry.npz"
    a = dict(np.load(path))
    r = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # y -> z
    a["smpl_pose"][:, :3] = matrix_to_axis_angle(r @ axis_angle_to_matrix(
        a["smpl_pose"][:, :3].astype(np.float64))).astype(np.float32)
    a["smpl_trans"] = (a["smpl_trans"] @ r.T + [0.3, -0.1, 0.25]).astype(np.float32)
    a["obj_pose"] = matrix_to_axis_angle(r @ axis_angle_to_matrix(
        a["obj_pose"].astype(np.float64))).astype(np.float32)
    a["obj_trans"] = (a["obj_trans"] @ r.T + [0.3, -0.1, 0.25]).astype(np.float32)
    np.savez(path, **a)
    import_force(_cfg(release, tmp_path / "z", only=["s_carry"]))
    y = load_sequence(tmp_path / "y" / "sequences" / "s_carry.npz")
    z = load_sequence(tmp_path / "z" / "sequences" / "s_carry.npz")
    prov = json.loads(str(z["provenance"]))
    assert prov["up_axis"] == "+z"
    # (x, y, z) z-up -> (x, z, -y) y-up: the offset's horizontal part (0.3, 0.1) survives
    shift = np.array([0.3, 0.0, 0.1])
    np.testing.assert_allclose(z["joints"] - shift, y["joints"], atol=1e-4)
    np.testing.assert_allclose(z["obj_trans"] - shift, y["obj_trans"], atol=1e-4)
    np.testing.assert_array_equal(z["contacts"], y["contacts"])


def test_real_smplh_path_uses_release_betas(release, tmp_path, monkeypatch):
    from tests.conftest import tiny_model_arrays

    models = tmp_path / "models"
    models.mkdir()
    np.savez(models / "SMPLH_MALE.npz", **tiny_model_arrays(52, num_betas=16, seed=5))
    monkeypatch.setenv("FORCEKIT_BODY_MODELS", str(models))
    cfg = ImportForceConfig(release=release, out=tmp_path / "out", model="auto", only=["s_carry"],
                            run=RunOptions(progress=False))
    assert import_force(cfg)["failures"] == {}
    seq = load_sequence(tmp_path / "out" / "sequences" / "s_carry.npz")
    np.testing.assert_allclose(seq["betas"], np.linspace(-0.5, 0.5, 10), atol=1e-6)
    assert str(seq["gender"]) == "male" and str(seq["body_model"]).startswith("smplh-male@")
