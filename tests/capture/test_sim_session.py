"""A simulated raw session: schema-valid, seeded, byte-identical for the same seed."""

import hashlib

import numpy as np
import pytest

import schemas
from capture.sim.session import SimConfig, simulate


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    from forcekit.commands.import_force import import_force
    from processing.import_force import ImportForceConfig
    from tests.processing.release_builder import synthetic_sequence, write_release

    root = tmp_path_factory.mktemp("simsrc")
    release = write_release(root / "release", {"s0": synthetic_sequence(frames=120)},
                            [("s0", 1, "B", "F", 1, 5)])
    out = root / "data"
    import_force(ImportForceConfig(release=release, out=out, model="standin", progress=False))
    return out / "sequences" / "s0.npz"


def _digest(root):
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(root).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _cfg(out, src, seed=0):
    return SimConfig(out=out, motion=[src], seconds=0.3, scale=0.25, cameras=2,
                     calibration_poses=3, background_frames=1, seed=seed)


def test_simulated_session_validates_and_is_seeded(processed, tmp_path):
    a = simulate(_cfg(tmp_path / "a", processed))
    assert schemas.validate_path(a) == ("session", [])
    assert len(list((a / "calibration").rglob("*.png"))) == 2 * 3
    take = a / "takes" / "take_000" / "kinect"
    serial = sorted(p.name for p in take.iterdir())[0]
    import cv2

    depth = cv2.imread(str(take / serial / "depth" / "000004.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and (depth > 0).mean() > 0.05
    assert 500 < np.median(depth[depth > 0]) < 5460  # millimetres within the NFOV range
    b = simulate(_cfg(tmp_path / "b", processed))
    assert _digest(a) == _digest(b)
    c = simulate(_cfg(tmp_path / "c", processed, seed=1))
    assert _digest(a) != _digest(c)
