"""SMPL-family model files: official pickles without chumpy, npz, discovery."""

import pickle
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from core.body.loaders import find_body_model, load_body_model, load_model_file
from core.errors import BodyModelError
from tests.conftest import tiny_model_arrays


def _official_style_pickle(path: Path, arrays: dict) -> None:
    """Write a pickle shaped like SMPL's: chumpy ``Ch`` objects holding ``x``,
    a scipy-0.x ``csc_matrix`` for ``J_regressor``, protocol 2, extra strings."""
    ch_mod = types.ModuleType("chumpy.ch")
    sp_mod = types.ModuleType("scipy.sparse.csc")

    class Ch:  # chumpy stores its value in __dict__['x'] (plus bookkeeping)
        def __init__(self, x):
            self.x = x
            self._dirty_vars = set()

    class csc_matrix:  # the fields old scipy pickled
        def __init__(self, dense):
            import scipy.sparse as sp

            m = sp.csc_matrix(dense)
            self.data, self.indices, self.indptr = m.data, m.indices, m.indptr
            self._shape = m.shape
            self.maxprint = 50

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    csc_matrix.__module__, csc_matrix.__qualname__ = "scipy.sparse.csc", "csc_matrix"
    ch_mod.Ch, sp_mod.csc_matrix = Ch, csc_matrix
    saved = {k: sys.modules.get(k) for k in ("chumpy", "chumpy.ch", "scipy.sparse.csc")}
    sys.modules.update({"chumpy": types.ModuleType("chumpy"), "chumpy.ch": ch_mod,
                        "scipy.sparse.csc": sp_mod})
    try:
        data = {
            "v_template": arrays["v_template"], "shapedirs": Ch(arrays["shapedirs"]),
            "posedirs": arrays["posedirs"], "J_regressor": csc_matrix(arrays["J_regressor"]),
            "weights": Ch(arrays["weights"]), "kintree_table": arrays["kintree_table"],
            "f": arrays["f"].astype(np.uint32), "J": Ch(arrays["J_regressor"] @
                                                        arrays["v_template"]),
            "bs_style": "lbs", "bs_type": "lrotmin", "vert_sym_idxs": np.arange(5),
        }
        path.write_bytes(pickle.dumps(data, protocol=2))
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v


def test_official_pickle_loads_without_chumpy(tmp_path):
    assert "chumpy" not in sys.modules
    arrays = tiny_model_arrays()
    path = tmp_path / "basicModel_neutral_lbs_10_207_0_v1.0.0.pkl"
    _official_style_pickle(path, arrays)
    m = load_model_file(path)
    assert "chumpy" not in sys.modules
    assert m.kind == "smpl" and m.num_joints == 24 and m.num_betas == 4
    np.testing.assert_allclose(m.shapedirs, arrays["shapedirs"])
    np.testing.assert_allclose(m.J_regressor, arrays["J_regressor"])
    np.testing.assert_allclose(m.weights, arrays["weights"])
    assert m.parents[0] == -1
    npz = tmp_path / "same.npz"
    np.savez(npz, **arrays)
    pose = np.random.default_rng(0).normal(scale=0.3, size=(3, 72))
    np.testing.assert_allclose(m.forward(pose).vertices, load_model_file(npz).forward(
        pose).vertices, atol=1e-12)


def test_pickle_with_code_is_refused(tmp_path):
    class Evil:
        def __reduce__(self):
            import os

            return (os.system, ("echo pwned",))

    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({"v_template": Evil()}, protocol=2))
    with pytest.raises(BodyModelError, match="refusing to load"):
        load_model_file(path)


def test_missing_keys_and_bad_files_are_named(tmp_path):
    arrays = tiny_model_arrays()
    del arrays["weights"]
    np.savez(tmp_path / "m.npz", **arrays)
    with pytest.raises(BodyModelError, match=r"m\.npz: missing key\(s\) \['weights'\]"):
        load_model_file(tmp_path / "m.npz")
    (tmp_path / "x.npz").write_text("not a zip")
    with pytest.raises(BodyModelError, match="x.npz"):
        load_model_file(tmp_path / "x.npz")
    with pytest.raises(BodyModelError, match="expected a .pkl or .npz"):
        (tmp_path / "m.obj").write_text("")
        load_model_file(tmp_path / "m.obj")


def test_discovery_through_env(tmp_path, monkeypatch):
    (tmp_path / "smplh" / "male").mkdir(parents=True)
    np.savez(tmp_path / "smplh" / "male" / "model.npz", **tiny_model_arrays(52, seed=3))
    np.savez(tmp_path / "SMPL_NEUTRAL.npz", **tiny_model_arrays(24, seed=4))
    monkeypatch.setenv("FORCEKIT_BODY_MODELS", str(tmp_path))
    assert find_body_model("smplh", "male") == tmp_path / "smplh" / "male" / "model.npz"
    assert find_body_model("smpl", "neutral") == tmp_path / "SMPL_NEUTRAL.npz"
    assert load_body_model("auto", "neutral").num_joints == 52  # SMPL-H male for neutral
    assert load_body_model("smpl").num_joints == 24
    with pytest.raises(BodyModelError, match="no smplh female model file found"):
        load_body_model("smplh", "female")
    monkeypatch.delenv("FORCEKIT_BODY_MODELS")
    assert load_body_model("auto").kind == "standin"


def test_gender_comes_from_the_official_file_name(tmp_path):
    (tmp_path / "female").mkdir()
    for rel, gender in (("SMPLH_FEMALE.npz", "female"), ("female/model.npz", "female"),
                        ("basicmodel_m_lbs_10_207_0_v1.1.0.npz", "male"),
                        ("SMPL_NEUTRAL.npz", "neutral")):
        np.savez(tmp_path / rel, **tiny_model_arrays())
        assert load_model_file(tmp_path / rel).gender == gender, rel
