"""``forcekit view`` started in the background and driven in Debian's chromium.

The pictures are checked by colour: the body is drawn blue, the ground truth's body
grey, the object orange; "touching" means body pixels right beside object pixels.
Each test keeps its screenshot (``tmp_path``; also under ``$FORCEKIT_SCREENSHOTS``
when set, which is how the docs' pictures are made). The session view is tested
on the library (``tests/processing/test_viewer.py``).
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO, ViewerPage, free_port, need

SEQ = "0630_76-2"   # a two-handed suitcase carry of the sample
CARRY_FRAME = 600   # both hands on the suitcase, lifted


class _View(ViewerPage):
    """``forcekit view ARGS`` in the background, with a browser page on it."""

    def __init__(self, args: list[str], tmp_path: Path):
        port = free_port()
        log = tmp_path / f"view-{port}.log"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "forcekit", "view", *args, "--port", str(port),
             "--seconds", "300"], cwd=REPO, stdout=log.open("w"), stderr=subprocess.STDOUT)
        super().__init__(f"http://127.0.0.1:{port}", lambda: self.proc.poll() is None,
                         str(log))

    def __exit__(self, *exc):
        super().__exit__(*exc)
        self.proc.terminate()
        self.proc.wait(timeout=30)


@pytest.fixture(scope="module")
def viewable(imported_sample):
    need("chromium")
    import viser  # noqa: F401  (the view extra: make setup installs it)
    return imported_sample["root"]


def test_a_sequence_plays_in_the_browser(viewable, tmp_path):
    with _View([str(viewable), "--sequence", SEQ], tmp_path) as v:
        page = v.page
        assert page.get_by_text(f"sequence: {SEQ}").count() == 1    # the picker's choice
        assert page.get_by_text("object: suitcase").count() == 1
        start = ViewerPage.masks(v.shot(tmp_path / "view_start.png"))
        assert start["body"].sum() > 2000 and start["object"].sum() > 500
        assert page.get_by_text("contact left no, right no").count() == 1
        v.scrub(CARRY_FRAME)
        assert page.get_by_text("contact left yes, right yes").count() == 1
        img = v.shot(tmp_path / "view_sequence.png")
        m = ViewerPage.masks(img)
        assert m["body"].sum() > 2000 and m["object"].sum() > 500
        assert ViewerPage.touching(m["body"], m["object"]) > 100     # the hands on the suitcase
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
        m = ViewerPage.masks(v.shot(tmp_path / "view_compare.png"))
        assert m["body"].sum() > 2000 and m["grey"].sum() > 2000


def test_a_tracked_session_opens_take_by_take(calibrated_session, tmp_path):
    """``forcekit view SESSION``: the rig, the fused depth, the box and the body fit."""
    need("chromium")
    import viser  # noqa: F401  (the view extra: make setup installs it)

    from processing.session_pipeline import process_session

    process_session(calibrated_session)     # up to date when the tracking tests ran first
    with _View([str(calibrated_session)], tmp_path) as v:
        page = v.page
        assert page.get_by_text("take: take_000").count() == 1
        assert page.get_by_text("tracking quality per frame").count() == 1
        v.scrub(40)
        assert page.get_by_text("object ICP RMSE (cm)").count() >= 1
        m = ViewerPage.masks(v.shot(tmp_path / "view_session.png"))
        assert m["cloud"].sum() > 2000       # the fused depth of the frame
        assert m["object"].sum() > 300       # the tracked box
        assert m["body"].sum() > 200         # the body fit (inside the cloud)
        assert m["camera"].sum() > 300       # the rig's frusta
        assert ViewerPage.touching(m["cloud"], m["object"]) > 100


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
