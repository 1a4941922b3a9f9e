import numpy as np
import pytest

from core.atomic_io import TMP_PREFIX, atomic_save_npz, atomic_write, atomic_write_json


def test_atomic_write_replaces_only_on_success(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_write(target, "w") as fh:
        fh.write("half")
        raise RuntimeError("killed")
    assert target.read_text() == "old"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(TMP_PREFIX)]
    with atomic_write(target, "w") as fh:
        fh.write("new")
    assert target.read_text() == "new"


def test_atomic_save_npz_refuses_object_arrays(tmp_path):
    with pytest.raises(TypeError, match="'bad'"):
        atomic_save_npz(tmp_path / "x.npz", {"ok": np.zeros(3), "bad": np.array([{}, 1],
                                                                                dtype=object)})
    assert not list(tmp_path.iterdir())
    atomic_save_npz(tmp_path / "x.npz", {"a": np.arange(3), "s": "text"})
    with np.load(tmp_path / "x.npz", allow_pickle=False) as z:
        assert str(z["s"]) == "text" and z["a"].tolist() == [0, 1, 2]


def test_atomic_write_json(tmp_path):
    atomic_write_json(tmp_path / "a" / "b.json", {"b": 1, "a": [1, 2]})
    assert (tmp_path / "a" / "b.json").read_text().startswith('{\n  "a"')



def test_atomic_path_for_writers_that_take_a_name(tmp_path):
    from core.atomic_io import atomic_path

    target = tmp_path / "scene.usda"
    with pytest.raises(ValueError), atomic_path(target) as tmp:
        tmp.write_text("partial")
        raise ValueError("writer crashed")
    assert not target.exists() and list(tmp_path.iterdir()) == []
    with atomic_path(target) as tmp:
        assert tmp.suffix == ".usda" and tmp.parent == tmp_path
        tmp.write_text("#usda 1.0")
    assert target.read_text() == "#usda 1.0" and len(list(tmp_path.iterdir())) == 1


def test_npz_bytes_are_reproducible_and_load_without_pickle(tmp_path):
    import time

    import numpy as np

    from core.atomic_io import atomic_save_npz, npz_bytes

    arrays = {"a/x": np.arange(6, dtype=np.float32).reshape(2, 3), "name": np.array("s1"),
              "flag": np.array([True, False])}
    first = npz_bytes(arrays)
    time.sleep(2.1)  # np.savez would stamp members with the current time (2 s resolution)
    assert npz_bytes(arrays) == first
    p = atomic_save_npz(tmp_path / "x.npz", arrays)
    with np.load(p, allow_pickle=False) as z:
        assert z.files == ["a/x", "name", "flag"]
        assert np.array_equal(z["a/x"], arrays["a/x"]) and str(z["name"]) == "s1"
    with pytest.raises(TypeError, match="pickle"):
        npz_bytes({"bad": np.array([object()], dtype=object)})


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_outputs_get_the_mode_a_plain_open_would(tmp_path, umask):
    """mkstemp makes its files 0600; a finished output gets 0666 less the umask (0644
    by default), so that a dataset folder can be shared and served by another user."""
    import os
    import stat

    from core.atomic_io import atomic_path, atomic_save_npz, atomic_write_json

    old = os.umask(umask)
    try:
        paths = [atomic_write_json(tmp_path / f"a{umask}.json", {"x": 1}),
                 atomic_save_npz(tmp_path / f"b{umask}.npz", {"x": np.zeros(3)})]
        with atomic_path(tmp_path / f"c{umask}.bin") as tmp:
            tmp.write_bytes(b"x")
        paths.append(tmp_path / f"c{umask}.bin")
    finally:
        os.umask(old)
    for p in paths:
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask, p
