"""The reader registry: every built-in reader is found by suffix, stream kind and
role, and a new reader is one registered module (``toy_reader``) that ``forcekit
inspect`` then reads, lists in its help and finds in a take."""

from __future__ import annotations

import json

import pytest

from capture.readers import registry
from core.errors import ConfigError


def test_built_in_readers_by_suffix_kind_and_role():
    names = {r.name for r in registry.readers()}
    assert {"azure_kinect_mkv", "mvnx", "bvh", "opencv_yaml", "image_sequence"} <= names
    assert registry.for_path("a/b.MVNX").name == "mvnx"
    assert registry.for_path("intri.yaml").name == "opencv_yaml"
    assert registry.for_kind("rgbd").role == "camera"
    assert registry.for_kind("mkv").role == "camera_recording"
    doc = {"streams": [{"kind": "rgbd"}, {"kind": "mvnx", "path": "x.mvnx"},
                       {"kind": "mkv", "path": "k.mkv"}]}
    assert [r.name for _, r in registry.streams_with_role(doc, "suit")] == ["mvnx"]
    with pytest.raises(ConfigError, match=r"\.mvnx \(mvnx\)"):
        registry.for_path("notes.txt")
    with pytest.raises(ConfigError, match="take.json: stream kind 'lidar' has no reader"):
        registry.streams_with_role({"streams": [{"kind": "lidar"}]}, "camera", "take.json")


def test_a_reader_may_not_claim_another_readers_suffix():
    class Clash(registry.Reader):
        name = "clash"
        suffixes = (".bvh",)

    with pytest.raises(ConfigError, match="already read by 'bvh'"):
        registry.register(Clash())


def test_a_toy_reader_appears_in_inspect_with_no_other_file_touched(tmp_path, capsys):
    from forcekit.cli import main
    from schemas.raw_session import validate_take
    from tests.capture import toy_reader  # noqa: F401  (registers on import)

    mat = tmp_path / "take" / "mat.toy"
    mat.parent.mkdir()
    mat.write_text("0 1.5 2\n0 3.25 1\n0 0 0\n")
    assert main(["inspect", str(mat), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == {"format": "toy_mat", "path": str(mat), "frames": 3, "cells": 3,
                   "peak_kpa": 3.25}
    with pytest.raises(SystemExit):
        main(["inspect", "--help"])
    assert "toy (.toy): toy pressure mat" in capsys.readouterr().out

    # in a take: the take schema accepts the new kind; inspect lists the stream
    (mat.parent / "take.json").write_text(json.dumps({
        "schema_version": "forcekit.take/1", "take_id": "t", "object_id": "box",
        "streams": [{"kind": "toy_mat", "path": "mat.toy"}]}))
    assert validate_take(mat.parent, set()) == []
    assert main(["inspect", str(mat.parent), "--json"]) == 0
    take = json.loads(capsys.readouterr().out)
    assert take["streams"][0]["summary"]["frames"] == 3

    mat.write_text("1 2\n3\n")                     # a bad file: the error names it
    assert main(["inspect", str(mat)]) != 0
    assert str(mat) in capsys.readouterr().err
