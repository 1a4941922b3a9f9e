"""Attacks on a running server, each of which worked before: the hidden split's figures
through every route, bombs that the checker decompressed, zip oddities that gave HTTP
500, failures the file caused that were refunded, files the checker passed and the
scorer crashed on, slow uploads that were never dropped, and a leaderboard label cut
inside an HTML entity."""

from __future__ import annotations

import html
import io
import re
import struct
import threading
import zipfile

import numpy as np
import pytest

from benchmark.server import queue
from benchmark.server.models import Submission
from core.atomic_io import atomic_save_npz
from tests.benchmark.server.conftest import variant

HIDDEN_KEYS = ("per_action", "per_mass", "per_sequence", "dataset", "gt_sha256", "rows",
               "bootstrap")
"""What must never appear in an answer about a hidden phase."""


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(arr), allow_pickle=False)
    return buf.getvalue()


def _keys(doc, path=""):
    """Every key of a JSON document, with its path."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield k, f"{path}.{k}"
            yield from _keys(v, f"{path}.{k}")
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _keys(v, f"{path}[{i}]")


def _full_values() -> dict:
    """What the scoring subprocess stores: aggregates plus the breakdowns and the data's
    own figures (public phases show them)."""
    return {"mpjpe_cm": 3.0, "mpjpe_cm_ci95": [2.0, 4.0], "foot_slide_cm": 1.0,
            "sequences": 2.0, "dataset": {"foot_slide_cm": 7.0},
            "per_action": {"carry": {"n": 1.0, "mpjpe_cm": 91.9}},
            "per_mass": {"0": {"n": 1.0, "mpjpe_cm": 3.0}}}


def _val_submission(server, tmp_path):
    from benchmark.controller import GroundTruthReplay, offline_episode, run_protocol
    from benchmark.data import Dataset

    ds = Dataset(server.data)
    arrays = run_protocol(GroundTruthReplay(ds), [offline_episode(s) for s in
                                                  ds.sequences("val")], "offline")
    return atomic_save_npz(tmp_path / "val.npz", arrays)


def _score_directly(server, values: dict, gt: str = "a" * 64) -> None:
    while (claim := queue.claim(server.db, "t", 60)) is not None:
        queue.complete(server.db, claim, "t", values, "v", gt, {"protocol": "offline"}, 0.1)


# ------------------------------------------------------------- hidden is hidden
def test_a_hidden_phase_shows_aggregates_only_on_every_route(server, reference_submission,
                                                             tmp_path):
    from benchmark.server.views import commitment, commitment_key, published_keys

    hid = server.upload(variant(reference_submission, tmp_path, 1)).json()["id"]
    pub = server.upload(_val_submission(server, tmp_path), phase="val").json()["id"]
    _score_directly(server, _full_values())
    a, root = server.auth("alice"), server.auth("root")
    answers = {
        "status": server.client.get(f"/api/submissions/{hid}", headers=a).json(),
        "status (admin)": server.client.get(f"/api/submissions/{hid}", headers=root).json(),
        "list": server.client.get("/api/submissions", headers=a).json(),
        "leaderboard": server.client.get("/api/leaderboard", params={"phase": "test"}).json(),
        "phases": server.client.get("/api/phases").json(),
        "quota": server.client.get("/api/phases/test/quota", headers=a).json(),
        "health": server.client.get("/api/health").json(),
    }
    for name, doc in answers.items():
        leaked = [p for k, p in _keys(doc) if k in HIDDEN_KEYS]
        assert not leaked, f"{name} returns {leaked}"
    st = answers["status"]
    assert set(st["scores"]) <= set(published_keys("offline"))
    assert st["scores"]["mpjpe_cm_ci95"] == [2.0, 4.0] and st["scores"]["sequences"] == 2.0
    key = commitment_key(server.settings.state)
    assert st["score_versions"][0]["gt_commitment"] == commitment(key, "a" * 64)
    assert answers["leaderboard"]["entries"][0]["gt_commitment"] == commitment(key, "a" * 64)
    page = server.client.get("/leaderboard", params={"phase": "test"}).text
    assert "91.9" not in page and "a" * 64 not in page
    assert (server.settings.state / "commitment.key").stat().st_mode & 0o077 == 0
    # a public phase keeps its breakdowns and the plain hash
    val = server.client.get(f"/api/submissions/{pub}", headers=a).json()
    assert val["scores"]["per_action"]["carry"]["mpjpe_cm"] == 91.9
    assert val["score_versions"][0]["gt_sha256"] == "a" * 64


def test_the_commitment_changes_with_the_ground_truth_only(server, reference_submission,
                                                           tmp_path):
    ids = [server.upload(variant(reference_submission, tmp_path, i)).json()["id"]
           for i in (1, 2)]
    _score_directly(server, {"mpjpe_cm": 1.0}, gt="b" * 64)
    third = server.upload(variant(reference_submission, tmp_path, 3)).json()["id"]
    _score_directly(server, {"mpjpe_cm": 1.0}, gt="c" * 64)
    a = server.auth("alice")
    got = [server.client.get(f"/api/submissions/{i}", headers=a).json()["score_versions"][0]
           ["gt_commitment"] for i in (*ids, third)]
    assert got[0] == got[1] != got[2]


# ----------------------------------------------------------- checker: headers first
def _bomb(path, members: dict[str, np.ndarray]) -> None:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for k, v in members.items():
            zf.writestr(k + ".npy", _npy(v))


def _meta() -> dict:
    return {"meta/method": np.array("bomb"), "meta/protocol": np.array("offline")}


@pytest.mark.parametrize("case", ["wrong names", "wrong frames", "too many samples",
                                  "huge extra", "huge meta"])
def test_bombs_are_refused_from_the_headers_before_any_decompression(
        server, tmp_path, monkeypatch, case):
    from schemas.npz_contract import NpzContract

    def never(*a, **k):
        raise AssertionError("values were decompressed")

    monkeypatch.setattr(NpzContract, "check_values", never)
    names = _test_names(server)
    t = _frames(server, names[0])
    big = 4 * 2**20 // 8  # each bomb unpacks to tens of MB from a few KB
    members = {**_meta(), **{f"{n}/joints": np.zeros((1, t, 22, 3), np.float32)
                             for n in names}}
    if case == "wrong names":
        members = {**_meta(), **{f"x{i}/joints": np.zeros((64, 200, 22, 3)) for i in range(3)}}
    elif case == "wrong frames":
        members[f"{names[0]}/joints"] = np.zeros((64, t * 8, 22, 3))
    elif case == "too many samples":
        members[f"{names[0]}/joints"] = np.zeros((65, t, 22, 3), np.float32)
    elif case == "huge extra":
        members["extra/pad"] = np.zeros(big * 8)
    else:
        members["meta/pad"] = np.zeros(big * 8)
    path = tmp_path / "bomb.npz"
    _bomb(path, members)
    assert path.stat().st_size < 2**20
    r = server.upload(path)
    assert r.status_code == 422, r.text
    text = " ".join(r.json()["problems"])
    expect = {"wrong names": "not in it", "wrong frames": f"{t} frames",
              "too many samples": "found shape (65,", "huge extra": "KiB", "huge meta": "KiB"}[case]
    assert expect in text, text
    assert not list(server.settings.incoming.glob("*"))


def _test_names(server) -> list[str]:
    from benchmark.data import Dataset

    return Dataset(server.data).split("test")


def _frames(server, name: str) -> int:
    from benchmark.data import Dataset

    return Dataset(server.data).sequence(name).frames


def _zip_with(tmp_path, name: str, mutate) -> bytes:
    """The reference-like archive of one member with its bytes changed by ``mutate``."""
    path = tmp_path / name
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("meta/method.npy", _npy(np.array("odd")))
        zf.writestr("meta/protocol.npy", _npy(np.array("offline")))
        zf.writestr("s0/joints.npy", _npy(np.random.default_rng(0).random((200, 22, 3))))
    raw = bytearray(buf.getvalue())
    mutate(raw)
    path.write_bytes(bytes(raw))
    return path


def _set_all(raw: bytearray, member: bytes, offset_local: int, offset_central: int,
             value: bytes) -> None:
    """Patch a field of ``member``'s local header and central-directory record."""
    for sig, off, name_at in ((b"PK\x03\x04", offset_local, 30), (b"PK\x01\x02",
                                                                   offset_central, 46)):
        for m in re.finditer(re.escape(sig), raw):
            start = m.start()
            if raw[start + name_at:start + name_at + len(member)] == member:
                raw[start + off:start + off + len(value)] = value


def _deflate64(raw):
    _set_all(raw, b"s0/joints.npy", 8, 10, struct.pack("<H", 9))


def _encrypted(raw):
    _set_all(raw, b"s0/joints.npy", 6, 8, struct.pack("<H", 1))


def _corrupt(raw):
    m = re.search(re.escape(b"PK\x03\x04"), raw[re.search(b"s0/joints.npy", raw).start() - 30:])
    start = re.search(b"s0/joints.npy", raw).end() + 400  # inside the deflate stream
    raw[start:start + 64] = b"\xff" * 64
    assert m is not None


@pytest.mark.parametrize("mutate,reason", [(_deflate64, "compression method 9"),
                                           (_encrypted, "encrypted"),
                                           (_corrupt, "unreadable data")])
def test_zip_oddities_get_422_with_a_reason(server, tmp_path, mutate, reason):
    from benchmark.checker import check_file

    path = _zip_with(tmp_path, f"{mutate.__name__}.npz", mutate)
    r = server.upload(path)
    assert r.status_code == 422, r.text
    assert reason in " ".join(r.json()["problems"])
    _, errors = check_file(path)  # check-submission says the same, without a traceback
    assert errors and reason in " ".join(e.message() for e in errors)
    assert not list(server.settings.incoming.glob("*"))


def test_checks_beyond_the_limit_get_503_with_retry_after(server, reference_submission,
                                                          tmp_path, monkeypatch):
    from schemas.npz_contract import NpzContract

    release, entered = threading.Event(), threading.Event()
    real = NpzContract.check_values

    def slow(self, *a, **k):  # the value checks, which hold a check slot
        entered.set()
        release.wait(30)
        return real(self, *a, **k)

    monkeypatch.setattr(NpzContract, "check_values", slow)
    server.settings.max_concurrent_checks = 2  # the app was built with 2 slots
    results = []
    threads = [threading.Thread(target=lambda i=i: results.append(
        server.upload(variant(reference_submission, tmp_path, i)))) for i in (1, 2)]
    for t in threads:
        t.start()
    for _ in range(100):
        if entered.is_set() and len([1 for t in threads if t.is_alive()]) == 2:
            break
        threading.Event().wait(0.05)
    threading.Event().wait(0.3)
    busy = server.upload(variant(reference_submission, tmp_path, 3), user="bob")
    release.set()
    for t in threads:
        t.join()
    assert busy.status_code == 503 and int(busy.headers["Retry-After"]) > 0
    assert sorted(r.status_code for r in results) == [201, 201]
    with server.db.read() as s:
        from sqlalchemy import func, select

        assert s.scalar(select(func.count()).select_from(Submission)) == 2


# ------------------------------------------------- checker and scorer agree
def test_betas_the_checker_passes_the_scorer_scores_and_the_rest_it_refuses(
        server, reference_submission, tmp_path, bench_data):
    from benchmark.checker import check_file
    from benchmark.scoring import score

    names = _test_names(server)
    empty = dict(reference_submission)
    for n in names:
        empty[f"{n}/betas"] = np.zeros((0,), np.float32)  # what a stand-in sequence holds
    path = atomic_save_npz(tmp_path / "betas0.npz", empty)
    res = score(path, bench_data, "test")
    assert res["mpjpe_cm"] == pytest.approx(0.0, abs=1e-4)
    assert res["non_collision_pct"] is not None
    long = dict(reference_submission)
    long[f"{names[0]}/betas"] = np.zeros((1000,), np.float32)
    path = atomic_save_npz(tmp_path / "betas1000.npz", long)
    r = server.upload(path)
    assert r.status_code == 422 and "shape coefficients" in " ".join(r.json()["problems"])
    from benchmark.data import Dataset
    from benchmark.scoring import dataset_num_betas

    ds = Dataset(bench_data)
    _, errors = check_file(path, {n: ds.sequence(n).frames for n in names},
                           num_betas=dataset_num_betas(ds))
    assert errors and errors[0].key == f"{names[0]}/betas"


# ------------------------------------------------------------- fault attribution
def test_a_scorer_exception_is_the_files_fault_a_missing_ground_truth_the_servers(
        bench_data, reference_submission, tmp_path, monkeypatch):
    import json
    import shutil

    from benchmark import scoring
    from benchmark.server import score_job

    path = atomic_save_npz(tmp_path / "ok.npz", reference_submission)
    out = tmp_path / "out.json"

    def boom(*a, **k):
        raise ValueError("cannot reshape array of size 0")

    monkeypatch.setattr(scoring, "score", boom)
    assert score_job.main([str(path), str(bench_data), "test", "0.02", str(out)]) == \
        score_job.EXIT_FILE
    assert "ValueError" in json.loads(out.read_text())["error"]

    def disk(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(scoring, "score", disk)
    assert score_job.main([str(path), str(bench_data), "test", "0.02", str(out)]) == \
        score_job.EXIT_SERVER
    broken = tmp_path / "broken"
    shutil.copytree(bench_data, broken)
    for p in (broken / "sequences").glob("*.npz"):
        p.write_bytes(b"not a zip")
    assert score_job.main([str(path), str(broken), "test", "0.02", str(out)]) == \
        score_job.EXIT_SERVER


def test_a_server_side_failure_is_retried_and_refunded(server, reference_submission, tmp_path):
    sid = server.upload(variant(reference_submission, tmp_path, 6)).json()["id"]
    with server.db.read() as s:
        stored = server.settings.uploads / s.get(Submission, sid).stored_name
    stored.unlink()  # the server lost the file: not the team's fault
    w = server.worker()
    while w.run_once():
        pass
    st = server.client.get(f"/api/submissions/{sid}", headers=server.auth("alice")).json()
    assert st["state"] == "dead" and st["refunded"] and st["attempts"] == 3


# ---------------------------------------------------------------- the page
def test_chart_labels_are_cut_before_escaping(server, reference_submission, tmp_path):
    name = "x" * 30 + "<b>&</b>"  # cut at 32 characters: inside '&lt;' if escaped first
    server.upload(variant(reference_submission, tmp_path, 1, method=name))
    _score_directly(server, {"mpjpe_cm": 1.0})
    page = server.client.get("/leaderboard", params={"phase": "test"}).text
    assert "<b>" not in page
    labels = re.findall(r'text-anchor="end">([^<]*)</text>', page)
    assert labels == ["x" * 30 + "&lt;b"]  # whole entities only
    assert html.unescape(labels[0]) == name[:32]


# ------------------------------------------------------------- leaderboard ETag
def test_leaderboard_answers_304_until_a_score_changes(server, reference_submission, tmp_path):
    for route in ("/api/leaderboard", "/leaderboard"):
        first = server.client.get(route, params={"phase": "test"})
        tag = first.headers["ETag"]
        again = server.client.get(route, params={"phase": "test"},
                                  headers={"If-None-Match": tag})
        assert again.status_code == 304 and again.headers["ETag"] == tag and not again.content
    server.upload(variant(reference_submission, tmp_path, 1))
    _score_directly(server, {"mpjpe_cm": 1.0})
    for route in ("/api/leaderboard", "/leaderboard"):
        r = server.client.get(route, params={"phase": "test"},
                              headers={"If-None-Match": tag})
        assert r.status_code == 200
    changed = server.client.get("/api/leaderboard", params={"phase": "test"})
    assert changed.json()["entries"][0]["method"] == "method-1"
    # errors still come from the routes
    assert server.client.get("/api/leaderboard", params={"phase": "nope"}).status_code == 404
    assert server.client.get("/api/leaderboard",
                             params={"protocol": "bogus"}).status_code == 422


# ------------------------------------------------------ connections and supervision
@pytest.fixture
def live_sqlite(bench_data, tmp_path):
    """``forcekit serve`` with one supervised worker and tight upload limits (SQLite)."""
    from tests.benchmark.server.conftest import LiveServer, make_settings, prepare

    settings = make_settings(bench_data, tmp_path / "state", f"sqlite:///{tmp_path / 's.db'}",
                             upload_grace_s=4.0, upload_min_rate_kbs=10.0, upload_idle_s=5.0,
                             max_uploads_per_token=2)
    prep = prepare(settings)
    srv = LiveServer(settings, tmp_path, workers=1)
    srv.tokens, srv.db = prep["tokens"], prep["db"]
    yield srv.start()
    srv.stop()
    prep["db"].dispose()


class SlowUpload:
    """A client that declares a large body and sends one byte every ``interval_s``."""

    def __init__(self, live, token: str, declared: int = 100_000):
        import socket
        import time

        self.sock = socket.create_connection(("127.0.0.1", live.port), timeout=30)
        self.opened = time.monotonic()
        self.sock.sendall(
            f"POST /api/submissions?phase=test HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            f"Authorization: Bearer {token}\r\nContent-Type: application/octet-stream\r\n"
            f"Content-Length: {declared}\r\n\r\n".encode())

    def answered(self) -> bool:
        """Whether the server has answered (or closed) the connection yet; no wait."""
        import select

        return bool(select.select([self.sock], [], [], 0)[0])

    def answer(self, interval_s: float = 0.3, within_s: float = 20.0) -> bytes:
        """Trickle bytes until the server answers; its status line and headers."""
        import select
        import time

        end = time.monotonic() + within_s
        while time.monotonic() < end:
            if select.select([self.sock], [], [], interval_s)[0]:
                data = self.sock.recv(4096)
                self.sock.close()
                return data
            try:
                self.sock.sendall(b"P")
            except OSError:
                pass
        self.sock.close()
        return b""


def test_slow_uploads_are_dropped_and_a_token_holds_few_slots(live_sqlite, reference_submission,
                                                              tmp_path):
    import time

    import httpx

    token = live_sqlite.tokens["alice"]
    slow = [SlowUpload(live_sqlite, token) for _ in range(2)]
    time.sleep(0.5)
    path = variant(reference_submission, tmp_path, 1)
    third = httpx.post(f"{live_sqlite.url}/api/submissions", params={"phase": "test"},
                       content=path.read_bytes(), headers={"Authorization": f"Bearer {token}"},
                       timeout=30)
    assert third.status_code == 429 and "in flight" in third.json()["detail"]
    # the leaderboard answers while they are held: a server that the stalled bodies
    # blocked would answer it only once it had dropped them (upload_grace_s = 4 s)
    assert httpx.get(f"{live_sqlite.url}/api/leaderboard", timeout=5).status_code == 200
    held = [not s.answered() for s in slow]
    assert all(held), (f"the slow uploads were answered {time.monotonic() - slow[0].opened:.1f}"
                       " s after they opened, before the leaderboard")
    start = time.monotonic()
    answers = [s.answer() for s in slow]
    assert all(a.startswith(b"HTTP/1.1 408") for a in answers), answers
    assert time.monotonic() - start < 10
    assert not list(live_sqlite.settings.incoming.glob("*"))  # no .part left behind
    ok = httpx.post(f"{live_sqlite.url}/api/submissions", params={"phase": "test"},
                    content=path.read_bytes(), headers={"Authorization": f"Bearer {token}"},
                    timeout=30)
    assert ok.status_code == 201, ok.text


def _log_events(path) -> list[dict]:
    import json

    out = []
    for line in path.read_text(errors="replace").splitlines():
        try:
            doc = json.loads(line)
        except ValueError:
            continue
        if isinstance(doc, dict) and "event" in doc:
            out.append(doc)
    return out


def test_serve_restarts_a_dead_worker_and_logs_json_lines(live_sqlite, reference_submission,
                                                          tmp_path):
    import os
    import signal
    import time

    import httpx

    log = tmp_path / "server.log"

    def started() -> list[dict]:
        return [e for e in _log_events(log) if e["event"] == "worker started"]

    end = time.monotonic() + 30
    while not started() and time.monotonic() < end:
        time.sleep(0.2)
    first = started()[0]["pid"]
    os.kill(first, signal.SIGKILL)
    while len(started()) < 2 and time.monotonic() < end + 30:
        time.sleep(0.2)
    events = _log_events(log)
    assert any(e["event"] == "worker exited" and e["pid"] == first for e in events)
    second = started()[1]["pid"]
    assert second != first
    # the new worker scores
    r = httpx.post(f"{live_sqlite.url}/api/submissions", params={"phase": "test"},
                   content=variant(reference_submission, tmp_path, 2).read_bytes(),
                   headers={"Authorization": f"Bearer {live_sqlite.tokens['alice']}"},
                   timeout=30)
    assert r.status_code == 201
    sid, rid = r.json()["id"], r.headers["X-Request-ID"]
    end = time.monotonic() + 120
    while time.monotonic() < end:
        st = httpx.get(f"{live_sqlite.url}/api/submissions/{sid}", timeout=10,
                       headers={"Authorization": f"Bearer {live_sqlite.tokens['alice']}"}).json()
        if st["state"] == "scored":
            break
        time.sleep(0.5)
    assert st["state"] == "scored"
    time.sleep(1.0)
    events = _log_events(log)
    req = [e for e in events if e["event"] == "request" and e.get("request_id") == rid]
    assert req and req[0]["route"] == "/api/submissions" and req[0]["status"] == 201
    assert req[0]["latency_ms"] > 0
    jobs = [e for e in events if e["event"] == "job done" and e["submission_id"] == sid]
    assert jobs and jobs[0]["attempt"] == 1 and jobs[0]["worker"]


# ------------------------------------------------------------ the inputs package
def test_a_method_author_goes_from_downloads_alone_to_a_scored_test_submission(
        live_sqlite, tmp_path, bench_data):
    import httpx

    from benchmark.client import Client
    from benchmark.controller import ConstantVelocity, offline_episode, run_protocol
    from benchmark.data import Dataset
    from benchmark.inputs import read_episodes
    from benchmark.server import admin
    from tests.benchmark.server.conftest import LICENSE

    admin.add_split(live_sqlite.db, live_sqlite.settings, "test-inputs", LICENSE)
    token = live_sqlite.tokens["alice"]
    out = tmp_path / "downloads"
    from forcekit.cli import main

    assert main(["download", "--split", "test", "--inputs", "--server", live_sqlite.url,
                 "--token", token, "--out", str(out), "--accept-license"]) == 0
    assert (out / "inputs" / "test" / "trials.json").is_file() and (out / "objects").is_dir()
    # no body motion of a test sequence is anywhere in what came down
    ds = Dataset(bench_data)
    gts = ds.sequences("test")
    for p in out.rglob("*.npz"):
        with np.load(p, allow_pickle=False) as z:
            for key in z.files:
                a = np.asarray(z[key])
                for seq in gts:
                    for motion in ("joints", "poses", "contact_points"):
                        gt = np.asarray(seq[motion])
                        assert a.shape != gt.shape or not np.allclose(a, gt), (p, key)
                        if a.dtype.kind == "f" and a.size >= 66 and motion == "joints":
                            later = np.asarray(gt[1:], a.dtype).reshape(-1)
                            assert not np.isin(later[:66], a).all(), (p, key)
    # the hidden split itself stays out of reach through every download route
    h = {"Authorization": f"Bearer {token}"}
    name = gts[0].name
    for route in ("/api/splits/test/license", "/api/splits/test/manifest",
                  f"/api/splits/test/files/sequences/{name}.npz"):
        assert httpx.get(live_sqlite.url + route, headers=h).status_code == 403, route
    for route in (f"/api/splits/test-inputs/files/sequences/{name}.npz",
                  "/api/splits/test-inputs/files/../sequences/" + name + ".npz",
                  "/api/splits/test-inputs/files/splits.json"):
        assert httpx.get(live_sqlite.url + route, headers=h).status_code == 404, route
    # the package holds exactly what the offline protocol gives a method
    episodes = read_episodes(out / "inputs" / "test")
    assert [e.name for e in episodes] == sorted(s.name for s in gts)
    for ep, seq in zip(episodes, sorted(gts, key=lambda s: s.name), strict=True):
        ref = offline_episode(seq)
        assert ep.frames == ref.frames and ep.fps == ref.fps and ep.object == ref.object
        np.testing.assert_allclose(ep.init_joints, ref.init_joints, atol=1e-6)
        for k, v in ref.control.items():
            np.testing.assert_allclose(np.asarray(ep.control[k], np.float64),
                                       np.asarray(v, np.float64), atol=1e-6, err_msg=k)
    sub = atomic_save_npz(tmp_path / "cv.npz", run_protocol(ConstantVelocity(), episodes,
                                                            "offline"))
    # the download folder works as --data too: its splits.json names the test split's
    # sequences, and the offline protocol runs from the package
    assert Dataset(out).split("test") == sorted(s.name for s in gts)
    via_data = tmp_path / "cv_data.npz"
    assert main(["benchmark", "reference", "constant-velocity", "--data", str(out),
                 "--out", str(via_data)]) == 0
    with np.load(sub) as a, np.load(via_data) as b:
        motion = sorted(k for k in a.files if not k.startswith("meta/"))
        assert motion == sorted(k for k in b.files if not k.startswith("meta/")) and motion
        for k in motion:
            if a[k].dtype.kind == "f":
                np.testing.assert_allclose(a[k], b[k], atol=1e-6, err_msg=k)
    with Client(live_sqlite.url, token) as c:
        rec = c.wait(c.submit(sub, "test")["id"], timeout_s=180, poll_s=0.5)
    assert rec["state"] == "scored", rec
    assert 0 < rec["scores"]["mpjpe_cm"] < 500


@pytest.mark.parametrize("header,shown", [
    ("my%20run%20v2.npz", "myrunv2.npz"),                    # spaces dropped
    ("..%2F..%2Fetc%2Fpasswd", "passwd"),                     # no path, only the last part
    ("C:%5Cusers%5Cx%5Cbest.npz", "best.npz"),                # nor a Windows one
    ("%1b%5B31mred%0d%0aSet-Cookie:%20x", "31mredSet-Cookiex"),  # no escapes, no CR/LF
    ("a" * 5000 + ".npz", "a" * 80),                          # at most 80 characters
    ("%2e%2e", "the upload"),                                 # nothing usable left
])
def test_problems_name_the_uploaded_file_safely(server, tmp_path, header, shown):
    """The server's 422 names the file the client sent (not ``submission.npz`` for
    every upload), from a header a stranger controls: only its last path part, no
    control characters, bounded."""
    from benchmark.client import FILENAME_HEADER

    path = _zip_with(tmp_path, "x.npz", _encrypted)
    r = server.client.post("/api/submissions", params={"phase": "test"},
                           content=path.read_bytes(),
                           headers={**server.auth("alice"), FILENAME_HEADER: header})
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["problems"][0].startswith(shown + ": "), body["problems"][0]
    assert "\n" not in r.text.replace("\\n", "") and "\x1b" not in r.text
    r = server.upload(path)  # no header: "the upload"
    assert r.json()["problems"][0].startswith("the upload: ")
