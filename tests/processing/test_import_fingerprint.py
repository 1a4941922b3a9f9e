"""The import fingerprint passes imports within its tolerance and catches changes."""

import numpy as np
import pytest

from tests.processing import import_fingerprint as fp


def _write(root, **arrays):
    (root / "sequences").mkdir(parents=True, exist_ok=True)
    (root / "objects").mkdir(exist_ok=True)
    np.savez(root / "sequences" / "s.npz", **arrays)
    return fp.fingerprint(root)


@pytest.fixture
def arrays():
    rng = np.random.default_rng(0)
    return {"joints": rng.normal(0, 1, (150, 22, 3)).astype(np.float32),
            "human_force": rng.normal(0, 300, (150, 3)).astype(np.float32),
            "contacts": rng.random((150, 2)) > 0.5, "obj_id": np.array("chair"),
            "betas": np.zeros(0, np.float32), "fps": np.float64(60.0),
            "provenance": np.array("{\"code\": \"a\"}"),
            "extra/hand_distance": rng.uniform(0, 0.5, (150, 2)).astype(np.float32)}


def test_within_tolerance_passes(tmp_path, arrays):
    ref = _write(tmp_path / "a", **arrays)
    rng = np.random.default_rng(1)
    moved = dict(arrays)
    # every element moved by up to 1e-6 of its scale, the worst case of the bound
    moved["joints"] = (arrays["joints"].astype(np.float64)
                       + rng.choice([-1, 1], arrays["joints"].shape) * 0.9e-6
                       ).astype(np.float32)
    moved["human_force"] = arrays["human_force"] * np.float32(1 + 2e-7)  # < 4 float32 steps
    moved["provenance"] = np.array("{\"code\": \"b\"}")  # the commit is not compared
    hd = arrays["extra/hand_distance"]  # beyond off_m the importer stores a bound
    moved["extra/hand_distance"] = np.where(
        hd > fp.HAND_EXACT_M, np.maximum(hd * 0.5, fp.HAND_EXACT_M), hd).astype(np.float32)
    assert fp.compare(ref, _write(tmp_path / "b", **moved)) == []


@pytest.mark.parametrize("change, expect", [
    (lambda a: a["joints"].__setitem__((97, 5, 1), a["joints"][97, 5, 1] + 0.01),
     "s.npz:joints: frames 60-119 differ"),
    (lambda a: a.__setitem__("joints", a["joints"] + np.float32(1e-3)),
     "s.npz:joints: frames"),
    (lambda a: a["human_force"].__setitem__((3, 0), a["human_force"][3, 0] + 1.0),
     "s.npz:human_force: frames 0-59 differ"),
    (lambda a: a["contacts"].__setitem__((7, 1), not a["contacts"][7, 1]),
     "s.npz:contacts: sha256 expected"),
    (lambda a: a.__setitem__("joints", a["joints"][:-1]), "s.npz:joints: shape expected"),
    (lambda a: a.__setitem__("fps", np.float32(60.0)), "s.npz:fps: dtype expected"),
    (lambda a: a["joints"].__setitem__((0, 0, 0), np.nan), "s.npz:joints: nan_sha256"),
    (lambda a: a.__setitem__("obj_id", np.array("chairs")), "s.npz:obj_id: dtype expected"),
    (lambda a: a.__setitem__("obj_id", np.array("table")), "s.npz:obj_id: sha256 expected"),
    (lambda a: a["extra/hand_distance"].__setitem__((140, 0), 0.01),
     "s.npz:extra/hand_distance: frames 120-179 differ"),
    (lambda a: a.pop("fps"), "s: keys expected"),
])
def test_changes_are_named(tmp_path, arrays, change, expect):
    ref = _write(tmp_path / "a", **arrays)
    changed = {k: np.array(v, copy=True) for k, v in arrays.items()}
    changed["extra/hand_distance"][140, 0] = 0.3
    ref = _write(tmp_path / "a", **{**arrays, "extra/hand_distance":
                                    changed["extra/hand_distance"]})
    change(changed)
    problems = fp.compare(ref, _write(tmp_path / "b", **changed))
    assert len(problems) == 1 and problems[0].startswith(expect), problems


def test_meshes_and_sequence_lists_are_compared(tmp_path, arrays):
    ref = _write(tmp_path / "a", **arrays)
    (tmp_path / "a" / "objects" / "chair.ply").write_bytes(b"ply\n1")
    (tmp_path / "b" / "objects").mkdir(parents=True)
    (tmp_path / "b" / "objects" / "chair.ply").write_bytes(b"ply\n2")
    ref = fp.fingerprint(tmp_path / "a")
    new = _write(tmp_path / "b", **arrays)
    np.savez(tmp_path / "b" / "sequences" / "t.npz", **arrays)
    problems = fp.compare(ref, fp.fingerprint(tmp_path / "b"))
    assert [p.split(":")[0] for p in problems] == ["objects/*.ply", "sequences"], problems
    assert new is not None


def test_cli_writes_a_fingerprint_that_loads(tmp_path, arrays, capsys):
    _write(tmp_path / "a", **arrays)
    out = tmp_path / "fp.npz"
    assert fp.main([str(tmp_path / "a"), str(out)]) == 0
    assert "1 sequences" in capsys.readouterr().out
    assert fp.compare(fp.load(out), fp.fingerprint(tmp_path / "a")) == []
    assert not list(tmp_path.glob("*.tmp.npz"))


def test_cli_names_a_folder_without_sequences(tmp_path, capsys):
    out = tmp_path / "fp.npz"
    assert fp.main([str(tmp_path / "missing"), str(out)]) == 2
    assert "missing/sequences: expected" in capsys.readouterr().err and not out.exists()
