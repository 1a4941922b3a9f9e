"""The inputs package: exactly the offline protocol's givens, no body motion, and a
method run on it alone scores the same as on the dataset."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmark.controller import ConstantVelocity, offline_episode, run_protocol
from benchmark.data import Dataset
from benchmark.inputs import package_files, read_episodes, write_inputs
from core.atomic_io import atomic_save_npz
from core.errors import SchemaError
from forcekit.cli import main
from schemas.inputs import BODY_MOTION_KEYS


@pytest.fixture
def data(bench_data, tmp_path):
    import shutil

    root = tmp_path / "data"
    shutil.copytree(bench_data, root, ignore=shutil.ignore_patterns(".forcekit"))
    return root


def test_the_package_holds_the_protocols_givens_and_no_motion(data, tmp_path):
    manifest = json.loads(write_inputs(data, "test").read_text())
    ds = Dataset(data)
    files = package_files(data, "test-inputs")
    assert {f["path"] for f in files} == {e["path"] for e in manifest["files"]}
    assert {f"inputs/test/{n}.npz" for n in ds.split("test")} <= {f["path"] for f in files}
    assert not [f for f in files if f["path"].startswith(("sequences/", "archives/"))]
    for seq in ds.sequences("test"):
        with np.load(data / "inputs" / "test" / f"{seq.name}.npz") as z:
            assert not set(z.files) & set(BODY_MOTION_KEYS)
            assert not any(z[k].shape == seq["joints"].shape for k in z.files)
            assert not any(z[k].shape == seq["poses"].shape for k in z.files)
    # a method on the package alone writes what it writes on the dataset
    from_inputs = run_protocol(ConstantVelocity(), read_episodes(data / "inputs" / "test"),
                               "offline")
    from_data = run_protocol(ConstantVelocity(), [offline_episode(s) for s in
                                                  ds.sequences("test")], "offline")
    for k, v in from_data.items():
        if k.endswith("/joints"):
            np.testing.assert_allclose(from_inputs[k], v, atol=1e-5)
    # only <split>-inputs names an inputs package
    assert package_files(data, "test") is None and package_files(data, "-inputs") is None


def test_cli_inputs_reference_and_score(data, tmp_path):
    assert main(["benchmark", "inputs", "--data", str(data), "--split", "test"]) == 0
    sub = tmp_path / "cv.npz"
    assert main(["benchmark", "reference", "constant-velocity", "--inputs",
                 str(data / "inputs" / "test"), "--out", str(sub)]) == 0
    assert main(["check-submission", str(sub), "--data", str(data)]) == 0
    assert main(["score", str(sub), "--data", str(data), "--json",
                 str(tmp_path / "s.json")]) == 0
    assert json.loads((tmp_path / "s.json").read_text())["mpjpe_cm"] > 0


def test_a_tampered_inputs_file_or_manifest_is_refused(data, tmp_path):
    write_inputs(data, "test")
    folder = data / "inputs" / "test"
    victim = sorted(folder.glob("*.npz"))[0]
    with np.load(victim) as z:
        arrays = dict(z)
    arrays["control/trans"] = arrays["control/trans"][:-1]
    atomic_save_npz(victim, arrays)
    with pytest.raises(SchemaError) as err:
        read_episodes(folder)
    assert err.value.key in ("control/trans", "control/root_orient")  # T disagrees
    doc = json.loads((folder / "manifest.json").read_text())
    doc["files"].append({"path": "sequences/s0.npz", "size": 1, "sha256": "0" * 64})
    (folder / "manifest.json").write_text(json.dumps(doc))
    with pytest.raises(SchemaError) as err:
        package_files(data, "test-inputs")
    assert "sequences/s0.npz" in str(err.value)
