"""Shared fixtures: the stand-in body (built once per run in a temporary
cache), a small random SMPL-layout model, the FORCE release sample (skipped
when absent) and builders of valid files to break in tests."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from core.config import RunOptions

REPO = Path(__file__).resolve().parents[1]
FORCE_SAMPLE = Path(os.environ.get("FORCEKIT_FORCE_SAMPLE",
                                   REPO.parent / "shared" / "data" / "force_release_sample"))


# --- requirements: skipped when absent, or failed under FORCEKIT_REQUIRE ---------------
REQUIRE_ENV = "FORCEKIT_REQUIRE"
PG_URL = os.environ.get("FORCEKIT_TEST_POSTGRES", "postgresql://127.0.0.1:5432/test")


def _have_data() -> str | None:
    if not (FORCE_SAMPLE / "force_npz").is_dir():
        return f"the FORCE release sample is not at {FORCE_SAMPLE} (../shared/data)"
    return None


def _have_postgres() -> str | None:
    try:
        import psycopg

        with psycopg.connect(PG_URL, connect_timeout=3):
            return None
    except Exception as exc:  # noqa: BLE001 - any failure means it is not usable
        return f"PostgreSQL is not reachable at {PG_URL} ({str(exc).splitlines()[0][:120]})"


def _have_chromium() -> str | None:
    import shutil

    return None if shutil.which("/usr/bin/chromium") else \
        "Debian's chromium is not at /usr/bin/chromium (make system-deps installs it)"


def _have_module(name: str):
    def check() -> str | None:
        import importlib.util

        return None if importlib.util.find_spec(name) else \
            f"the Python package {name} is not installed (make setup installs it)"
    return check


REQUIREMENTS = {"data": _have_data, "postgres": _have_postgres, "chromium": _have_chromium,
                "ray": _have_module("ray"), "depthai": _have_module("depthai")}
"""What some tests need from the machine, each with a check that says why it is missing."""


def required() -> set[str]:
    """Requirements named in ``$FORCEKIT_REQUIRE`` (comma-separated; ``all``: every one,
    and every skip of any kind fails)."""
    names = {n.strip() for n in os.environ.get(REQUIRE_ENV, "").split(",") if n.strip()}
    return set(REQUIREMENTS) | {"all"} if "all" in names else names


def kill_when_writing(monkeypatch, module, name: str) -> None:
    """Make ``module``'s ``atomic_write_json`` raise KeyboardInterrupt (a kill, which the
    runner does not catch) when it is about to write a file called ``name``; what was
    written before stays. ``monkeypatch.undo()`` ends it."""
    real = module.atomic_write_json

    def killed(path, doc, *args, **kwargs):
        if Path(path).name == name:
            raise KeyboardInterrupt
        return real(path, doc, *args, **kwargs)

    monkeypatch.setattr(module, "atomic_write_json", killed)


def need(name: str, reason: str | None = None) -> None:
    """Skip the test when requirement ``name`` is missing, or fail it when
    ``$FORCEKIT_REQUIRE`` names it: CI cannot pass by skipping."""
    missing = reason or REQUIREMENTS[name]()
    if missing is None:
        return
    if name in required():
        pytest.fail(f"{REQUIRE_ENV} names {name!r}, which is missing: {missing}", pytrace=False)
    pytest.skip(missing, allow_module_level=True)


def pytest_sessionstart(session):
    """Under ``$FORCEKIT_REQUIRE``, check every named requirement before collecting
    anything and stop with a one-line reason when one is missing."""
    for name in sorted(required() - {"all"}):
        if name not in REQUIREMENTS:
            pytest.exit(f"{REQUIRE_ENV}: unknown requirement {name!r} (known: "
                        f"{', '.join(REQUIREMENTS)}, all)", returncode=4)
        missing = REQUIREMENTS[name]()
        if missing:
            pytest.exit(f"{REQUIRE_ENV} needs {name}: {missing}", returncode=4)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under ``FORCEKIT_REQUIRE=all`` a test that skips, for whatever reason, fails."""
    outcome = yield
    report = outcome.get_result()
    if report.skipped and "all" in required() and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.longrepr = f"{REQUIRE_ENV}=all: the test skipped ({reason})"


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    """Build the stand-in into a fresh cache and never use real SMPL files by accident."""
    old = {k: os.environ.get(k) for k in ("FORCEKIT_CACHE", "FORCEKIT_BODY_MODELS")}
    os.environ["FORCEKIT_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    os.environ.pop("FORCEKIT_BODY_MODELS", None)
    yield
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="session")
def standin():
    from core.body.standin import load_standin

    return load_standin()


@pytest.fixture(scope="session")
def force_sample() -> Path:
    need("data")
    return FORCE_SAMPLE


def tiny_model_arrays(num_joints: int = 24, num_verts: int = 60, num_betas: int = 4,
                      seed: int = 0, posedirs: bool = True) -> dict[str, np.ndarray]:
    """Random arrays in the official SMPL layout (kintree, J_regressor, ...)."""
    from core.body.skeleton import SMPL_PARENTS, SMPLH_PARENTS

    rng = np.random.default_rng(seed)
    parents = SMPL_PARENTS if num_joints == 24 else SMPLH_PARENTS
    v = rng.normal(scale=0.3, size=(num_verts, 3))
    w = rng.random((num_verts, num_joints)) ** 4
    w /= w.sum(1, keepdims=True)
    reg = rng.random((num_joints, num_verts))
    reg /= reg.sum(1, keepdims=True)
    kt = np.stack([parents, np.arange(num_joints)]).astype(np.int64)
    kt[0, 0] = 4294967295
    faces = rng.integers(0, num_verts, size=(40, 3))
    return {
        "v_template": v, "shapedirs": rng.normal(scale=0.01, size=(num_verts, 3, num_betas)),
        "posedirs": (rng.normal(scale=0.01, size=(num_verts, 3, 9 * (num_joints - 1)))
                     if posedirs else np.zeros((num_verts, 3, 0))),
        "J_regressor": reg, "weights": w, "kintree_table": kt, "f": faces,
    }


@pytest.fixture
def tiny_model():
    from core.body.loaders import model_from_arrays

    return model_from_arrays(tiny_model_arrays(), Path("tiny.npz"), name="tiny")


def processed_arrays(frames: int = 12, seed: int = 0) -> dict[str, np.ndarray]:
    """A valid processed-sequence dict (schemas.processed) with random content."""
    from schemas import processed

    rng = np.random.default_rng(seed)
    contacts = np.zeros((frames, 2), bool)
    contacts[frames // 2:, 0] = True
    cp = np.full((frames, 2, 3), np.nan, np.float32)
    cp[contacts] = rng.normal(size=(int(contacts.sum()), 3))
    actions = rng.random((frames, 5)).astype(np.float32)
    actions /= actions.sum(1, keepdims=True)
    return {
        "schema_version": np.array(processed.VERSION), "sequence_id": np.array("seq0"),
        "fps": np.float64(30.0), "body_model": np.array("forcekit-standin@0"),
        "gender": np.array("neutral"), "betas": np.zeros(5, np.float32),
        "poses": rng.normal(size=(frames, 156)).astype(np.float32),
        "trans": rng.normal(size=(frames, 3)).astype(np.float32),
        "joints": rng.normal(size=(frames, 22, 3)).astype(np.float32),
        "obj_id": np.array("box"), "obj_rot": np.zeros((frames, 3), np.float32),
        "obj_trans": np.zeros((frames, 3), np.float32), "contacts": contacts,
        "contact_points": cp, "actions": actions,
        "human_force": np.zeros((frames, 3), np.float32),
        "resistance": np.full(frames, 50.0, np.float32), "added_mass_kg": np.float64(10.0),
        "outcome": np.array("success"), "hand_mode": np.array("both"),
        "world_frame": np.array("y up, floor y=0"),
        "world_from_source": np.eye(4), "provenance": np.array(json.dumps({"test": True})),
    }


def rig_doc(num_cameras: int = 2) -> dict:
    """A valid rig.json document."""
    def intr(w, h):
        return {"width": w, "height": h, "fx": 500.0, "fy": 500.0, "cx": w / 2, "cy": h / 2,
                "distortion": {"model": "brown_conrady", "k": [0.0] * 6, "p": [0.0, 0.0]}}
    eye = {"R": np.eye(3).tolist(), "t": [0.0, 0.0, 0.0]}
    return json.loads(json.dumps({
        "schema_version": "forcekit.rig/1", "rig_id": "test-rig",
        "world_frame": {"up": "+y", "units": "m", "floor_height": 0.0},
        "cameras": [{"serial": f"00{i}", "model": "sim", "color": intr(128, 72),
                     "depth": intr(64, 58), "depth_scale_m": 0.001, "depth_to_color": eye,
                     "world_from_camera": eye} for i in range(num_cameras)],
        "imu_suit": {"kind": "xsens_mvn", "segments": 23, "sensors": 17, "frame_rate": 60},
        "sync": {"clock": "hardware", "master": "000"},
    }))  # a deep copy: no nested dict is shared


@pytest.fixture(scope="session")
def imported_sample(force_sample, tmp_path_factory):
    """The whole FORCE sample imported (stand-in body) and split, once per run."""
    from processing.import_force import ImportForceConfig, import_force
    from processing.splits import SplitsConfig, run_splits

    out = tmp_path_factory.mktemp("force_import")
    cfg = ImportForceConfig(release=force_sample, out=out, model="standin",
                            run=RunOptions(workers=2, progress=False))
    result = import_force(cfg)
    result["splits_result"] = run_splits(SplitsConfig(data=out))
    result["root"] = out
    result["config"] = cfg
    return result


@pytest.fixture(scope="session")
def sample_sequences(imported_sample):
    """The imported FORCE sample: (Dataset, its sequences sorted by name)."""
    from benchmark.data import Dataset

    ds = Dataset(imported_sample["root"])
    names = sorted(p.stem for p in (ds.root / "sequences").glob("*.npz"))
    return ds, [ds.sequence(n) for n in names]


@pytest.fixture(scope="session")
def bench_data(tmp_path_factory) -> Path:
    """A small processed dataset (5 synthetic sequences, 200 frames at 60 Hz) with
    splits: the benchmark's and the baselines' tests score and train on it."""
    from processing.import_force import ImportForceConfig, import_force
    from processing.splits import SplitsConfig, run_splits
    from tests.processing.release_builder import synthetic_sequence, write_release

    root = tmp_path_factory.mktemp("bench")
    seqs = {f"s{i}": synthetic_sequence(frames=200, seed=i) for i in range(5)}
    ann = [(n, 1 if i % 2 else 2, "B", "F", 1, 5 * i) for i, n in enumerate(seqs)]
    release = write_release(root / "release", seqs, ann)
    out = root / "data"
    import_force(ImportForceConfig(release=release, out=out, model="standin",
                                   run=RunOptions(progress=False)))
    run_splits(SplitsConfig(data=out, test_fraction=0.4, val_fraction=0.2))
    return out


# --- simulated sessions shared by the capture and tracking tests -----------------------

@pytest.fixture(scope="session")
def processed(tmp_path_factory):
    from processing.import_force import ImportForceConfig, import_force
    from tests.processing.release_builder import synthetic_sequence, write_release

    root = tmp_path_factory.mktemp("simsrc")
    release = write_release(root / "release", {"s0": synthetic_sequence(frames=120)},
                            [("s0", 1, "B", "F", 1, 5)])
    out = root / "data"
    import_force(ImportForceConfig(release=release, out=out, model="standin",
                                   run=RunOptions(progress=False)))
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


@pytest.fixture(scope="session")
def calibrated_session(rig_session):
    """``rig_session`` calibrated once (``<session>/calibrated/``, picture included)."""
    from capture.calibration.stage import CalibrateConfig, run_calibration

    run_calibration(CalibrateConfig(session=rig_session))
    return rig_session


# ---------------------------------------------------------------- the viewer in a browser
class ViewerPage:
    """A chromium page (Playwright, Debian's chromium) on a ``forcekit view`` server at
    ``url``; ``alive()`` says whether the server can still come up (for a background
    process). Pictures are checked by colour with :meth:`masks`."""

    def __init__(self, url: str, alive=lambda: True, log: str = ""):
        self.url, self.alive, self.log = url, alive, log

    def __enter__(self):
        import time

        from playwright.sync_api import sync_playwright

        self.pw = sync_playwright().start()
        self.browser = self.pw.chromium.launch(executable_path="/usr/bin/chromium", args=[
            "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader"])
        self.page = self.browser.new_page(viewport={"width": 1200, "height": 800})
        deadline = time.monotonic() + 90
        while True:
            try:
                self.page.goto(self.url)
                break
            except Exception:
                if not self.alive() or time.monotonic() > deadline:
                    self.__exit__()
                    raise AssertionError(f"the viewer did not come up at {self.url}\n"
                                         f"{self.log}") from None
                time.sleep(0.5)
        self.page.get_by_text("Frame").first.wait_for(timeout=60_000)
        self.page.get_by_text("frame 0 /").wait_for(timeout=60_000)
        toast = self.page.locator(".mantine-Notification-closeButton")
        if toast.count():
            toast.first.click()
        return self

    def scrub(self, frame: int) -> None:
        """Type a frame into the timeline's box and wait for the scene to follow."""
        import time

        box = self.page.locator("input.mantine-NumberInput-input").first
        box.fill(str(frame))
        box.press("Enter")
        self.page.get_by_text(f"frame {frame} /").wait_for(timeout=30_000)
        time.sleep(2.0)  # the bones' and clouds' updates reach the client and it redraws

    def shot(self, path: Path) -> np.ndarray:
        """A screenshot (kept at ``path``, and under ``$FORCEKIT_SCREENSHOTS`` when set)
        as (H, W, 3) int RGB."""
        import shutil

        from PIL import Image

        self.page.screenshot(path=str(path))
        if os.environ.get("FORCEKIT_SCREENSHOTS"):
            keep = Path(os.environ["FORCEKIT_SCREENSHOTS"])
            keep.mkdir(parents=True, exist_ok=True)
            shutil.copy(path, keep / path.name)
        from numpy import asarray

        return asarray(Image.open(path).convert("RGB")).astype(int)

    @staticmethod
    def masks(img: np.ndarray) -> dict[str, np.ndarray]:
        """Pixels of the 3D view (left of the panel) by the colour they are drawn in:
        the body blue, the object orange, a reference body grey, a depth cloud
        grey-lavender, the rig's cameras near-black."""
        r, g, b = img[..., 0], img[..., 1], img[..., 2]
        view = np.zeros(r.shape, bool)
        view[:, :850] = True                       # the panel sits on the right
        return {"body": view & (b > r + 50) & (b > g + 10),
                "object": view & (r > b + 70) & (r > g + 20) & (g > b),
                "grey": view & (abs(r - g) < 8) & (abs(g - b) < 8) & (r > 120) & (r < 200),
                "cloud": view & (abs(r - g) < 10) & (b > r + 8) & (b < r + 40) & (r > 110),
                "camera": view & (r < 70) & (g < 70) & (b < 70)}

    @staticmethod
    def touching(a: np.ndarray, b: np.ndarray, reach: int = 3) -> int:
        """Pixels of mask ``a`` within ``reach`` pixels of mask ``b``."""
        from scipy.ndimage import binary_dilation

        return int((a & binary_dilation(b, iterations=reach)).sum())

    def __exit__(self, *exc):
        self.browser.close()
        self.pw.stop()


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
