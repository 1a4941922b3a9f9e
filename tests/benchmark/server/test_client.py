"""The client commands against a live server: submit, status, leaderboard, download
(license, resume with range requests, SHA-256 verification)."""

from __future__ import annotations

import json

import pytest

from benchmark.client import Client, ClientError
from core.hashing import sha256_file
from forcekit.cli import main
from tests.benchmark.server.conftest import variant


@pytest.mark.slow
def test_submit_status_leaderboard_and_download(live, reference_submission, tmp_path, capsys):
    token = live.tokens["alice"]
    sub = variant(reference_submission, tmp_path, 1, method="my-method")
    assert main(["submit", str(sub), "--server", live.url, "--token", token,
                 "--phase", "test", "--code-url", "https://example.org/code"]) == 0
    sid = int(capsys.readouterr().out.strip())
    assert main(["status", str(sid), "--server", live.url, "--token", token, "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    assert st["state"] == "queued" and st["queue_position"] == 1
    worker = live.worker("--exit-when-idle")
    assert worker.wait(timeout=120) == 0
    assert main(["status", str(sid), "--server", live.url, "--token", token, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["state"] == "scored"
    assert main(["leaderboard", "--server", live.url, "--phase", "test", "--json"]) == 0
    board = json.loads(capsys.readouterr().out)
    assert board["entries"][0]["method"] == "my-method"
    assert board["entries"][0]["code_url"] == "https://example.org/code"
    assert main(["leaderboard", "--server", live.url, "--phase", "test"]) == 0
    assert "my-method" in capsys.readouterr().out
    # a refused submission: the checker's problems reach the user, exit code 1
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    assert main(["submit", str(bad), "--server", live.url, "--token", token]) == 1
    assert "HTTP 422" in capsys.readouterr().err

    out = tmp_path / "dl"
    assert main(["download", "--split", "train", "--server", live.url, "--token", token,
                 "--out", str(out)]) == 1
    assert "license" in capsys.readouterr().err
    assert main(["download", "--split", "train", "--server", live.url, "--token", token,
                 "--out", str(out), "--accept-license"]) == 0
    manifest = json.loads((live.settings.data / "manifest.json").read_text())
    offered = [e for e in manifest["files"] if e.get("split") == "train"
               or e["path"] == "archives/train.tar.gz" or e["path"].startswith("objects/")]
    for e in offered:
        assert sha256_file(out / e["path"]) == e["sha256"]
    assert not (out / "archives" / "test.tar.gz").exists()
    assert not list(out.rglob("*.part"))
    # the download is a dataset folder: its splits.json names the split it holds, its
    # manifest every file, and --data commands take it
    from benchmark.data import Dataset

    served = Dataset(live.settings.data)
    assert Dataset(out).split("train") == served.split("train")
    assert json.loads((out / "splits.json").read_text())["downloaded"]["train"]["server"] \
        == live.url
    got = {e["path"]: e["sha256"] for e in json.loads((out / "manifest.json").read_text())[
        "files"]}
    assert got == {e["path"]: e["sha256"] for e in offered}
    ref = tmp_path / "gt_train.npz"
    assert main(["benchmark", "reference", "gt-replay", "--data", str(out), "--split", "train",
                 "--out", str(ref)]) == 0
    assert main(["score", str(ref), "--data", str(out), "--split", "train"]) == 0
    assert "mpjpe" in capsys.readouterr().out.lower()

    # resume: half an archive is left from an interrupted download
    archive = out / "archives" / "train.tar.gz"
    data = archive.read_bytes()
    archive.unlink()
    part = archive.with_name(archive.name + ".part")
    part.write_bytes(data[: len(data) // 2])
    first_seen = {}
    with Client(live.url, token) as c:
        c.download("train", out, progress=lambda n, done, total: first_seen.setdefault(n, done))
    assert first_seen["archives/train.tar.gz"] > len(data) // 2  # continued, not restarted
    assert archive.read_bytes() == data and not part.exists()
    # a corrupt partial file is detected and fetched again
    archive.unlink()
    part.write_bytes(b"x" * (len(data) // 2))
    with Client(live.url, token) as c:
        c.download("train", out)
    assert archive.read_bytes() == data
    with Client(live.url, "fk_wrong") as c, pytest.raises(ClientError, match="HTTP 401"):
        c.download("train", out)
