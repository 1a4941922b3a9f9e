"""Every error path of the NPZ validators names file, key, frame, expected, actual."""

import io
import json
import zipfile

import numpy as np
import pytest

import schemas
from core.errors import SchemaError
from schemas import processed
from tests.conftest import processed_arrays


def _write(tmp_path, arrays, name="seq.npz"):
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


def _errors(tmp_path, **changes):
    arrays = processed_arrays()
    for k, v in changes.items():
        if v is None:
            del arrays[k]
        else:
            arrays[k] = v
    path = _write(tmp_path, arrays)
    kind, errors = schemas.validate_path(path)
    assert kind == "processed"
    return path, errors


def test_valid_processed_sequence(tmp_path):
    path, errors = _errors(tmp_path)
    assert errors == []
    assert schemas.ensure_valid(path) == "processed"


def test_missing_key(tmp_path):
    path, [err] = _errors(tmp_path, joints=None)
    assert (err.file, err.key, err.actual) == (str(path), "joints", "the key is missing")
    assert "(T, 22, 3) float" in err.expected


def test_wrong_shape_names_expected_and_actual(tmp_path):
    _, [err] = _errors(tmp_path, joints=np.zeros((12, 24, 3), np.float32))
    assert err.key == "joints"
    assert err.expected == "shape (T, 22, 3)" and err.actual == "shape (12, 24, 3)"
    assert "key 'joints'" in str(err)


def test_frame_count_must_agree_across_keys(tmp_path):
    _, [err] = _errors(tmp_path, trans=np.zeros((11, 3), np.float32))
    assert err.key == "trans" and "T = 12" in err.expected and err.actual == "shape (11, 3)"


def test_symbol_values_are_restricted(tmp_path):
    _, [err] = _errors(tmp_path, poses=np.zeros((12, 100), np.float32))
    assert err.key == "poses" and "P in [66, 72, 156]" in err.expected


def test_wrong_dtype(tmp_path):
    _, [err] = _errors(tmp_path, contacts=np.zeros((12, 2), np.float32))
    assert err.key == "contacts" and err.expected.startswith("dtype bool")
    assert err.actual == "dtype float32"


def test_nan_reports_the_first_frame(tmp_path):
    joints = np.zeros((12, 22, 3), np.float32)
    joints[7, 3, 1] = np.nan
    joints[9, 0, 0] = np.inf
    _, [err] = _errors(tmp_path, joints=joints)
    assert (err.key, err.frame, err.actual) == ("joints", 7, "NaN or inf")
    assert "frame 7" in str(err)


def test_contact_points_nan_only_without_contact(tmp_path):
    arrays = processed_arrays()
    cp = arrays["contact_points"].copy()
    cp[8, 0] = np.nan  # frame 8 has a left contact
    _, [err] = _errors(tmp_path, contact_points=cp)
    assert (err.key, err.frame) == ("contact_points", 8)


def test_value_range_and_soft_one_hot(tmp_path):
    a = processed_arrays()["actions"].copy()
    a[3, 1] = 1.5
    _, [err] = _errors(tmp_path, actions=a)
    assert (err.key, err.frame) == ("actions", 3) and "[0.0, 1.0]" in err.expected
    a = processed_arrays()["actions"].copy()
    a[5] = 0.1
    _, [err] = _errors(tmp_path, actions=a)
    assert (err.key, err.frame) == ("actions", 5) and "sum to 1" in err.expected
    _, [err] = _errors(tmp_path, resistance=np.full(12, -1.0, np.float32))
    assert (err.key, err.frame) == ("resistance", 0)


def test_choices_version_and_unknown_keys(tmp_path):
    _, [err] = _errors(tmp_path, outcome=np.array("maybe"))
    assert err.key == "outcome" and "success" in err.expected and err.actual == "'maybe'"
    _, errs = _errors(tmp_path, schema_version=np.array("forcekit.processed/0"))
    assert errs[0].key == "schema_version" and errs[0].expected == f"'{processed.VERSION}'"
    _, [err] = _errors(tmp_path, surprise=np.zeros(3))
    assert err.key == "surprise" and err.actual == "an unknown key"
    _, errs = _errors(tmp_path, **{"extra/debug": np.zeros(3)})
    assert errs == []


def test_cross_checks(tmp_path):
    m = np.eye(4)
    m[0, 0] = 2.0
    _, [err] = _errors(tmp_path, world_from_source=m)
    assert err.key == "world_from_source" and "rigid" in err.expected
    _, [err] = _errors(tmp_path, provenance=np.array("{not json"))
    assert err.key == "provenance" and "invalid JSON" in err.actual


def test_pickled_object_arrays_are_refused(tmp_path):
    arrays = processed_arrays()
    arrays["sequence_id"] = np.array([{"a": 1}], dtype=object)
    path = tmp_path / "obj.npz"
    np.savez(path, **arrays)
    errs = processed.CONTRACT.validate_file(path)
    assert errs[0].key == "sequence_id" and errs[0].actual == "a pickled object array"


def test_unreadable_and_missing_files(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    _, [err] = schemas.validate_path(bad, "processed")
    assert err.key is None and "NPZ" in err.expected
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("joints.npy", b"garbage")
    bad.write_bytes(buf.getvalue())
    _, errs = schemas.validate_path(bad, "processed")
    assert errs and errs[0].file == str(bad)
    _, [err] = schemas.validate_path(tmp_path / "none.npz")
    assert err.actual == "no such file or folder"
    with pytest.raises(SchemaError, match="none.npz"):
        schemas.ensure_valid(tmp_path / "none.npz")


def _submission(seqs=("a", "b"), samples=2, frames=10):
    rng = np.random.default_rng(0)
    out = {"meta/method": np.array("m"), "meta/protocol": np.array("offline"),
           "meta/authors": np.array("A. Author")}
    for s in seqs:
        out[f"{s}/joints"] = rng.normal(size=(samples, frames, 22, 3)).astype(np.float32)
    return out


def test_submission_contract(tmp_path):
    path = _write(tmp_path, _submission(), "sub.npz")
    assert schemas.validate_path(path) == ("submission", [])
    sub = _submission()
    sub["c/joints"] = np.zeros((10, 22, 3), np.float32)  # one sample without the S axis
    sub["a/poses"] = np.zeros((2, 10, 156), np.float32)
    sub["a/betas"] = np.zeros(10, np.float32)
    assert schemas.validate_path(_write(tmp_path, sub, "sub1.npz"))[1] == []
    sub = _submission()
    sub["a/poses"] = np.zeros((2, 10, 156), np.float32)
    sub["a/trans"] = np.zeros((3, 10, 3), np.float32)
    _, [err] = schemas.validate_path(_write(tmp_path, sub, "sub2.npz"))
    assert err.key == "a/trans" and "(S, T, 3) or (T, 3)" in err.expected
    assert err.actual == "shape (3, 10, 3)"
    sub = _submission()
    sub["c/poses"] = np.zeros((2, 10, 156), np.float32)
    _, [err] = schemas.validate_path(_write(tmp_path, sub, "sub3.npz"))
    assert err.key == "c/joints" and err.actual == "the key is missing"
    sub = _submission(seqs=())
    _, [err] = schemas.validate_path(_write(tmp_path, sub, "sub4.npz"), "submission")
    assert "at least one sequence" in err.expected
    sub = _submission()
    sub["meta/protocol"] = np.array("cheating")
    _, [err] = schemas.validate_path(_write(tmp_path, sub, "sub5.npz"))
    assert err.key == "meta/protocol"
    sub = _submission(seqs=("a",), samples=65)
    _, [err] = schemas.validate_path(_write(tmp_path, sub, "sub6.npz"))
    assert err.key == "a/joints"
    sub = _submission()
    sub["a/joints"][0, 3, 2, 1] = np.nan
    _, [err] = schemas.validate_path(_write(tmp_path, sub, "sub7.npz"))
    assert err.key == "a/joints" and err.actual == "NaN or inf"


def test_contract_describes_every_field():
    text = processed.CONTRACT.describe()
    for f in processed.CONTRACT.fields:
        assert f"`{f.key}`" in text
    assert json.dumps(text)


def test_docs_reference_is_current():
    from schemas.docs import markdown
    from tests.conftest import REPO

    assert (REPO / "docs" / "schemas.md").read_text() == markdown(), \
        "docs/schemas.md is stale: python -m schemas.docs > docs/schemas.md"
