"""Rig, manifest and raw-session validators."""

import copy
import json

import numpy as np
import pytest

import schemas
from core.hashing import sha256_file
from schemas import raw_session
from tests.conftest import rig_doc


def _dump(path, doc):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc))
    return path


def test_valid_rig(tmp_path):
    assert schemas.validate_path(_dump(tmp_path / "rig.json", rig_doc())) == ("rig", [])


@pytest.mark.parametrize("mutate,key,expect", [
    (lambda d: d["cameras"][1]["color"].pop("fx"), "cameras[1].color.fx", "a required field"),
    (lambda d: d["cameras"][0]["depth"].__setitem__("fy", -2), "cameras[0].depth.fy",
     "exclusiveMinimum 0"),
    (lambda d: d["cameras"][0].__setitem__("serial", 7), "cameras[0].serial", "type \"string\""),
    (lambda d: d["world_frame"].__setitem__("up", "+z"), "world_frame.up", "const \"+y\""),
    (lambda d: d["cameras"][1]["world_from_camera"].__setitem__(
        "R", [[1, 0, 0], [0, 2, 0], [0, 0, 1]]), "cameras[1].world_from_camera.R", "rotation"),
    (lambda d: d["cameras"][1].__setitem__("serial", "000"), "cameras[1].serial", "unique"),
    (lambda d: d["sync"].__setitem__("master", "999"), "sync.master", "one of the serials"),
    (lambda d: d["cameras"][0]["color"].__setitem__("cx", 5000), "cameras[0].color.cx",
     "principal point"),
    (lambda d: d.__setitem__("surprise", 1), "(root)", "only the fields"),
])
def test_rig_errors(tmp_path, mutate, key, expect):
    doc = rig_doc()
    mutate(doc)
    path = _dump(tmp_path / "rig.json", doc)
    _, errors = schemas.validate_path(path)
    assert errors, "expected an error"
    err = errors[0]
    assert err.file == str(path) and err.key == key and expect in err.expected, err


def test_unparseable_json(tmp_path):
    path = tmp_path / "rig.json"
    path.write_text("{oops")
    _, [err] = schemas.validate_path(path)
    assert "parse error" in err.actual


def _manifest(tmp_path):
    (tmp_path / "data").mkdir()
    f = tmp_path / "data" / "a.npz"
    f.write_bytes(b"x" * 100)
    doc = {"schema_version": "forcekit.manifest/1", "name": "test",
           "files": [{"path": "data/a.npz", "size": 100, "sha256": sha256_file(f),
                      "split": "train"}]}
    return _dump(tmp_path / "manifest.json", doc), doc


def test_manifest_and_file_verification(tmp_path):
    path, doc = _manifest(tmp_path)
    assert schemas.validate_path(path, verify_files=True) == ("manifest", [])
    (tmp_path / "data" / "a.npz").write_bytes(b"y" * 100)
    _, [err] = schemas.validate_path(path, verify_files=True)
    assert "data/a.npz" in err.key and err.expected.startswith("sha256")
    (tmp_path / "data" / "a.npz").write_bytes(b"y" * 10)
    _, [err] = schemas.validate_path(path, verify_files=True)
    assert err.expected == "size 100 bytes" and err.actual == "10 bytes"
    bad = copy.deepcopy(doc)
    bad["files"].append(dict(bad["files"][0]))
    bad["files"].append({"path": "../etc/passwd", "size": 1, "sha256": "0" * 64})
    _, errs = schemas.validate_path(_dump(path, bad))
    assert [e.key for e in errs] == ["files[2].path"]


def make_session(root, frames=3):
    """A minimal valid raw session folder with one RGB-D take."""
    from PIL import Image

    _dump(root / "rig.json", rig_doc(1))
    take = root / "takes" / "t0"
    for sub in ("color", "depth"):
        (take / "kinect" / "000" / sub).mkdir(parents=True)
        for i in range(frames):
            arr = np.zeros((4, 4), np.uint16 if sub == "depth" else np.uint8)
            Image.fromarray(arr).save(take / "kinect" / "000" / sub / f"{i:06d}.png")
    (take / "kinect" / "000" / "timestamps.csv").write_text(
        "frame,device_time_us\n" + "".join(f"{i},{1000 + 33333 * i}\n" for i in range(frames)))
    _dump(take / "take.json", {
        "schema_version": "forcekit.take/1", "take_id": "t0", "object_id": "box",
        "added_mass_kg": 5, "streams": [{
            "kind": "rgbd", "serial": "000", "color": "kinect/000/color",
            "depth": "kinect/000/depth", "timestamps": "kinect/000/timestamps.csv",
            "frames": frames, "fps": 30}]})
    _dump(root / "session.json", {"schema_version": "forcekit.raw_session/1",
                                  "session_id": "s", "rig": "rig.json",
                                  "takes": [{"take_id": "t0", "path": "takes/t0"}]})
    return root


def test_valid_session(tmp_path):
    root = make_session(tmp_path / "sess")
    assert schemas.validate_path(root) == ("session", [])
    assert schemas.validate_path(root / "takes" / "t0")[1] == []


def test_session_errors(tmp_path):
    root = make_session(tmp_path / "sess")
    ts = root / "takes" / "t0" / "kinect" / "000" / "timestamps.csv"
    ts.write_text("frame,device_time_us\n0,10\n1,5\n2,20\n")
    _, [err] = schemas.validate_path(root)
    assert (err.file, err.key, err.frame) == (str(ts), "device_time_us", 1)
    ts.write_text("frame,device_time_us\n0,10\n")
    _, [err] = schemas.validate_path(root)
    assert err.expected.startswith("3 rows")
    root = make_session(tmp_path / "sess2")
    (root / "takes" / "t0" / "kinect" / "000" / "depth" / "000002.png").unlink()
    _, errs = schemas.validate_path(root)
    assert "3 frames" in errs[0].expected and errs[0].actual == "2 image files"
    take_json = root / "takes" / "t0" / "take.json"
    doc = json.loads(take_json.read_text())
    doc["streams"][0]["serial"] = "zzz"
    _dump(take_json, doc)
    _, errs = schemas.validate_path(root)
    assert any(e.key == "streams[0].serial" for e in errs)
    doc = json.loads((root / "session.json").read_text())
    doc["takes"].append({"take_id": "t1", "path": "takes/missing"})
    _dump(root / "session.json", doc)
    _, errs = schemas.validate_path(root)
    assert any(e.key == "takes[1].path" for e in errs)
    _, [err] = schemas.validate_path(tmp_path)
    assert "session.json" in err.expected
    assert raw_session.validate_session(tmp_path / "nowhere")[0].actual == "no such folder"
