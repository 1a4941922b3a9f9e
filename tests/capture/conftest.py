"""Fixtures of the capture tests: a processed sequence to replay and a short simulated
session (replay, 2 cameras, MKV included) that the reader tests read back."""

import pytest


@pytest.fixture(scope="session")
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


@pytest.fixture(scope="session")
def short_session(processed, tmp_path_factory):
    from capture.sim.session import SimConfig, simulate

    return simulate(SimConfig(out=tmp_path_factory.mktemp("short") / "session",
                              motion=f"force:{processed}", takes=1, seconds=0.3, scale=0.25,
                              cameras=2, calibration_poses=3, background_frames=1, seed=0))


@pytest.fixture(scope="session")
def rig_session(tmp_path_factory):
    """4 cameras, 3 procedural takes of 5 s at --scale 0.5 (calibration stills at full
    resolution), 5 minutes apart on the clock (10 minutes in all), MKV on."""
    from capture.sim.session import SimConfig, simulate

    return simulate(SimConfig(out=tmp_path_factory.mktemp("rig") / "session", takes=3,
                              seconds=5.0, scale=0.5, cameras=4, calibration_poses=20,
                              background_frames=2, seed=0))
