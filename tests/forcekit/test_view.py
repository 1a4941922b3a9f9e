"""``forcekit view`` started in the background and driven in Debian's chromium.

The pictures are checked by colour: the body is drawn blue, the ground truth's body
grey, the object orange; "touching" means body pixels right beside object pixels.
Each test keeps its screenshot (``tmp_path``; also under ``$FORCEKIT_SCREENSHOTS``
when set, which is how the docs' pictures are made).
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO, need

CHROMIUM = "/usr/bin/chromium"
SEQ = "0630_76-2"   # a two-handed suitcase carry of the sample
CARRY_FRAME = 600   # both hands on the suitcase, lifted


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _View:
    """``forcekit view ARGS`` in the background, with a browser page on it."""

    def __init__(self, args: list[str], tmp_path: Path):
        self.port = _free_port()
        self.log = tmp_path / f"view-{self.port}.log"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "forcekit", "view", *args, "--port", str(self.port),
             "--seconds", "300"], cwd=REPO, stdout=self.log.open("w"), stderr=subprocess.STDOUT)

    def __enter__(self):
        from playwright.sync_api import sync_playwright

        self.pw = sync_playwright().start()
        self.browser = self.pw.chromium.launch(executable_path=CHROMIUM, args=[
            "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader"])
        self.page = self.browser.new_page(viewport={"width": 1200, "height": 800})
        deadline = time.monotonic() + 90
        while True:
            try:
                self.page.goto(f"http://127.0.0.1:{self.port}")
                break
            except Exception:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    raise AssertionError(f"forcekit view did not come up:\n"
                                         f"{self.log.read_text()}") from None
                time.sleep(0.5)
        self.page.get_by_text("Frame").first.wait_for(timeout=60_000)
        self.page.get_by_text("frame 0 /").wait_for(timeout=60_000)
        toast = self.page.locator(".mantine-Notification-closeButton")
        if toast.count():
            toast.first.click()
        return self

    def scrub(self, frame: int) -> None:
        box = self.page.locator("input.mantine-NumberInput-input").first
        box.fill(str(frame))
        box.press("Enter")
        self.page.get_by_text(f"frame {frame} /").wait_for(timeout=30_000)
        time.sleep(2.0)  # the bones' updates reach the client and it redraws

    def shot(self, path: Path) -> np.ndarray:
        from PIL import Image

        self.page.screenshot(path=str(path))
        if os.environ.get("FORCEKIT_SCREENSHOTS"):
            keep = Path(os.environ["FORCEKIT_SCREENSHOTS"])
            keep.mkdir(parents=True, exist_ok=True)
            shutil.copy(path, keep / path.name)
        return np.asarray(Image.open(path).convert("RGB")).astype(int)

    def __exit__(self, *exc):
        self.browser.close()
        self.pw.stop()
        self.proc.terminate()
        self.proc.wait(timeout=30)


def _masks(img: np.ndarray) -> dict[str, np.ndarray]:
    """Pixels of the 3D view (left of the panel) by the colour they are drawn in."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    view = np.zeros(r.shape, bool)
    view[:, :850] = True                       # the panel sits on the right
    return {"body": view & (b > r + 50) & (b > g + 10),
            "object": view & (r > b + 70) & (r > g + 20) & (g > b),
            "grey": view & (abs(r - g) < 8) & (abs(g - b) < 8) & (r > 120) & (r < 200)}


def _touching(a: np.ndarray, b: np.ndarray, reach: int = 3) -> int:
    """Pixels of ``a`` within ``reach`` pixels of ``b``."""
    from scipy.ndimage import binary_dilation

    return int((a & binary_dilation(b, iterations=reach)).sum())


@pytest.fixture(scope="module")
def viewable(imported_sample):
    need("chromium")
    pytest.importorskip("viser")
    return imported_sample["root"]


def test_a_sequence_plays_in_the_browser(viewable, tmp_path):
    with _View([str(viewable), "--sequence", SEQ], tmp_path) as v:
        page = v.page
        assert page.get_by_text(f"sequence: {SEQ}").count() == 1    # the picker's choice
        assert page.get_by_text("object: suitcase").count() == 1
        start = _masks(v.shot(tmp_path / "view_start.png"))
        assert start["body"].sum() > 2000 and start["object"].sum() > 500
        assert page.get_by_text("contact left no, right no").count() == 1
        v.scrub(CARRY_FRAME)
        assert page.get_by_text("contact left yes, right yes").count() == 1
        img = v.shot(tmp_path / "view_sequence.png")
        m = _masks(img)
        assert m["body"].sum() > 2000 and m["object"].sum() > 500
        assert _touching(m["body"], m["object"]) > 100     # the hands on the suitcase
        # the timeline plays: frames advance by themselves
        page.get_by_text("Play").first.click()
        time.sleep(2.0)
        text = page.locator("p", has_text=re.compile(r"^frame \d+ /")).first.inner_text()
        assert int(text.split()[1]) > CARRY_FRAME, text


def test_a_submission_beside_its_ground_truth(viewable, tmp_path):
    """A ground-truth replay shifted 40 cm sideways: two bodies, the error shown."""
    from benchmark.controller import GroundTruthReplay, offline_episode, run_protocol
    from benchmark.data import Dataset
    from core.atomic_io import atomic_save_npz

    ds = Dataset(viewable)
    sub = run_protocol(GroundTruthReplay(ds), [offline_episode(s)
                                               for s in ds.sequences("test")], "offline")
    name = ds.split("test")[0]
    shift = np.array([0.4, 0.0, 0.0], np.float32)
    sub[f"{name}/joints"] = sub[f"{name}/joints"] + shift
    sub[f"{name}/trans"] = sub[f"{name}/trans"] + shift
    path = atomic_save_npz(tmp_path / "shifted.npz", sub)
    with _View([str(path), "--compare", str(viewable), "--sequence", name], tmp_path) as v:
        page = v.page
        assert page.get_by_text("Scores of this sequence").count() == 1
        assert page.get_by_text("MPJPE: 40.0 cm").count() == 1
        assert page.get_by_text("mpjpe_cm: 40").count() == 1      # the scorer's row
        frame = int(np.flatnonzero(ds.sequence(name)["contacts"].any(axis=1))[0]) + 30
        v.scrub(frame)
        assert page.get_by_text("joint error 40.0 cm").count() == 1
        m = _masks(v.shot(tmp_path / "view_compare.png"))
        assert m["body"].sum() > 2000 and m["grey"].sum() > 2000


def test_bad_paths_and_names_are_clear_errors(tmp_path, capsys):
    from forcekit.cli import main

    assert main(["view", str(tmp_path / "nothing")]) == 2
    assert "no such file or folder" in capsys.readouterr().err
    (tmp_path / "sequences").mkdir()
    assert main(["view", str(tmp_path)]) == 2
    assert "no processed sequences" in capsys.readouterr().err
    assert main(["view", str(tmp_path), "--port", "0"]) == 2
    assert "--port 0" in capsys.readouterr().err


def test_unknown_sequence_is_refused(viewable, capsys):
    from forcekit.cli import main

    assert main(["view", str(viewable), "--sequence", "no-such-take"]) == 2
    assert "--sequence no-such-take: not among the 24 sequences" in capsys.readouterr().err
