"""The server's API on SQLite and PostgreSQL: submission to score, idempotency, quotas
and refunds, score versions, the leaderboard, downloads, admin CLI, migrations."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from benchmark.server import admin, queue
from benchmark.server.models import Job, Score, Submission
from tests.benchmark.server.conftest import variant

ROOT = Path(__file__).resolve().parents[3]


def _score_all(server) -> int:
    w = server.worker()
    n = 0
    while w.run_once():
        n += 1
    return n


def test_submission_is_queued_scored_and_ranked(server, reference_submission, tmp_path):
    first = server.upload(variant(reference_submission, tmp_path, 1), paper_url="https://x.org/p")
    second = server.upload(variant(reference_submission, tmp_path, 30))
    assert first.status_code == second.status_code == 201
    a, b = first.json(), second.json()
    assert (a["state"], a["queue_position"], b["queue_position"]) == ("queued", 1, 2)
    assert a["quota"]["daily_used"] == 1 and b["quota"]["daily_used"] == 2
    assert _score_all(server) == 2
    st = server.client.get(f"/api/submissions/{a['id']}", headers=server.auth("alice")).json()
    assert st["state"] == "scored" and st["attempts"] == 1 and st["queue_position"] is None
    # offset 1 mm on every joint of the ground truth: MPJPE = sqrt(3) mm
    assert st["scores"]["mpjpe_cm"] == pytest.approx(0.1 * 3 ** 0.5, abs=1e-5)  # float32
    ver = st["score_versions"][0]
    # a hidden phase shows the ground truth's commitment, never its hash
    assert ver["version"] == 1 and len(ver["gt_commitment"]) == 64 and "metrics v" in \
        ver["scorer_version"] and "gt_sha256" not in ver
    assert ver["settings"] == {"protocol": "offline", "split": "test", "tolerance_m": 0.02}
    assert "per_sequence" not in st["scores"]  # aggregates only for a hidden split
    board = server.client.get("/api/leaderboard", params={"phase": "test"}).json()
    assert [e["method"] for e in board["entries"]] == ["method-1", "method-30"]
    assert board["entries"][0]["paper_url"] == "https://x.org/p"
    assert board["entries"][0]["team"] == "A" and board["entries"][0]["rank"] == 1
    page = server.client.get("/leaderboard", params={"sort": "mpjpe_cm", "order": "desc"})
    assert page.status_code == 200 and "<svg" in page.text
    assert page.text.index("method-30") < page.text.index("method-1<")
    # another team cannot see it
    assert server.client.get(f"/api/submissions/{a['id']}",
                             headers=server.auth("bob")).status_code == 404


def test_same_file_twice_is_one_submission(server, reference_submission, tmp_path):
    path = variant(reference_submission, tmp_path, 2)
    r1, r2 = server.upload(path), server.upload(path)
    assert (r1.status_code, r2.status_code) == (201, 200)
    assert r2.json()["duplicate"] and r2.json()["id"] == r1.json()["id"]
    assert r2.json()["quota"]["total_used"] == 1
    # another team's identical file is its own submission
    r3 = server.upload(path, user="bob")
    assert r3.status_code == 201 and r3.json()["id"] != r1.json()["id"]
    with server.db.read() as s:
        from sqlalchemy import func, select

        assert s.scalar(select(func.count()).select_from(Submission)) == 2
        assert s.scalar(select(func.count()).select_from(Job)) == 2


def test_daily_quota_next_slot_and_checker_before_quota(server, reference_submission,
                                                        tmp_path):
    val = dict(reference_submission)
    # a validation-phase file: predictions for the val split instead of test
    from benchmark.controller import GroundTruthReplay, offline_episode, run_protocol
    from benchmark.data import Dataset

    ds = Dataset(server.data)
    val = run_protocol(GroundTruthReplay(ds), [offline_episode(s) for s in ds.sequences("val")],
                       "offline")
    bad = server.upload(variant(reference_submission, tmp_path, 3), phase="val")
    assert bad.status_code == 422 and any("not in it" in p or "missing" in p
                                          for p in bad.json()["problems"])
    quota = server.client.get("/api/phases/val/quota", headers=server.auth("alice")).json()
    assert quota["daily_used"] == 0  # refused by the checker: not counted
    for i in range(2):
        assert server.upload(variant(val, tmp_path, 10 + i), phase="val").status_code == 201
    over = server.upload(variant(val, tmp_path, 12), phase="val")
    assert over.status_code == 429
    body = over.json()
    assert body["quota"]["remaining_today"] == 0 and body["quota"]["next_slot_at"].endswith(
        "T00:00:00Z")
    assert 0 < int(over.headers["Retry-After"]) <= 86400
    # another team has its own quota
    assert server.upload(variant(val, tmp_path, 12), phase="val", user="bob").status_code == 201


@pytest.mark.parametrize("limit,value,reason", [("score_timeout_s", 0.05, "time limit"),
                                                ("score_memory_mb", 100, "memory limit")])
def test_a_limit_reached_twice_fails_and_counts(server, reference_submission, tmp_path, limit,
                                                value, reason):
    setattr(server.settings, limit, value)  # every attempt runs out of time / memory
    r = server.upload(variant(reference_submission, tmp_path, 4))
    sid = r.json()["id"]
    w = server.worker()
    assert w.run_once()
    st = server.client.get(f"/api/submissions/{sid}", headers=server.auth("alice")).json()
    assert st["state"] == "queued"  # the first time may be a busy machine: tried again
    assert _score_all(server) == 1
    st = server.client.get(f"/api/submissions/{sid}", headers=server.auth("alice")).json()
    assert st["state"] == "failed" and not st["refunded"] and st["attempts"] == 2
    assert reason in st["reason"] and "/" not in st["reason"]
    quota = server.client.get("/api/phases/test/quota", headers=server.auth("alice")).json()
    assert quota["total_used"] == 1


def test_an_internal_error_is_retried_without_stopping_the_worker(server, reference_submission,
                                                                   tmp_path, monkeypatch):
    from benchmark.server.worker import Worker

    sid = server.upload(variant(reference_submission, tmp_path, 8)).json()["id"]
    calls = []

    def flaky(self, protocol, split):
        calls.append(1)
        if len(calls) == 1:
            raise OSError("disk hiccup")
        return "f" * 64

    monkeypatch.setattr(Worker, "_gt_sha256", flaky)
    assert _score_all(server) == 2  # the first attempt failed, the worker went on
    st = server.client.get(f"/api/submissions/{sid}", headers=server.auth("alice")).json()
    assert st["state"] == "scored" and st["attempts"] == 2
    from benchmark.server.views import commitment, commitment_key

    assert st["score_versions"][0]["gt_commitment"] == commitment(
        commitment_key(server.settings.state), "f" * 64)


def test_a_submission_the_scorer_refuses_fails_and_counts(server, reference_submission,
                                                          tmp_path):
    sid = server.upload(variant(reference_submission, tmp_path, 5)).json()["id"]
    # the phase now scores another split: the stored file no longer fits it
    with server.db.write() as s:
        from sqlalchemy import update

        from benchmark.server.models import Phase

        s.execute(update(Phase).where(Phase.name == "test").values(split="val"))
    _score_all(server)
    st = server.client.get(f"/api/submissions/{sid}", headers=server.auth("alice")).json()
    assert st["state"] == "failed" and not st["refunded"]
    assert "submission" in st["reason"] and str(server.settings.state) not in st["reason"]
    assert str(server.data) not in st["reason"]


def test_rescoring_adds_a_version(server, reference_submission, tmp_path):
    sid = server.upload(variant(reference_submission, tmp_path, 6)).json()["id"]
    _score_all(server)
    assert admin.rescore(server.db, server.settings, [sid]) == [sid]
    assert server.client.get(f"/api/submissions/{sid}",
                             headers=server.auth("alice")).json()["queue_position"] == 1
    _score_all(server)
    st = server.client.get(f"/api/submissions/{sid}", headers=server.auth("alice")).json()
    assert [v["version"] for v in st["score_versions"]] == [1, 2]
    with server.db.read() as s:
        from sqlalchemy import select

        first, second = s.scalars(select(Score).where(Score.submission_id == sid)
                                  .order_by(Score.version))
        assert first.values["mpjpe_cm"] == second.values["mpjpe_cm"]
        assert first.job_id != second.job_id
    board = server.client.get("/api/leaderboard").json()
    assert board["entries"][0]["score_version"] == 2


def test_only_aggregate_numbers_are_read_back():
    from benchmark.server.score_job import numbers_only

    res = {"mpjpe_cm": 1.5, "foot_slide_cm": float("nan"), "method": "x; DROP TABLE",
           "sequences": 2, "per_sequence": [{"sequence": "s1", "mpjpe_cm": 1.0}],
           "dataset": {"foot_slide_cm": 3.0, "note": "text"},
           "per_action": {"carry": {"n": 2, "mpjpe_cm": 1.5, "bad key": 1},
                          "<script>": {"n": 1}}}
    assert numbers_only(res) == {"mpjpe_cm": 1.5, "foot_slide_cm": None, "sequences": 2.0,
                                 "dataset": {"foot_slide_cm": 3.0},
                                 "per_action": {"carry": {"n": 2.0, "mpjpe_cm": 1.5}}}


def test_lost_lease_writes_nothing(server, reference_submission, tmp_path):
    sid = server.upload(variant(reference_submission, tmp_path, 7)).json()["id"]
    c1 = queue.claim(server.db, "w1", lease_s=-1)  # a lease that has already run out
    c2 = queue.claim(server.db, "w2", lease_s=60)
    assert c1.job_id == c2.job_id and c2.attempt == 2
    assert not queue.heartbeat(server.db, c1, "w1", 60)
    assert queue.complete(server.db, c1, "w1", {"mpjpe_cm": 1.0}, "v", "0" * 64, {}, 0) is None
    assert queue.complete(server.db, c2, "w2", {"mpjpe_cm": 2.0}, "v", "0" * 64, {}, 0) == 1
    with server.db.read() as s:
        from sqlalchemy import select

        assert [x.values for x in s.scalars(select(Score).where(Score.submission_id == sid))] \
            == [{"mpjpe_cm": 2.0}]


def test_downloads_need_the_license_and_serve_ranges(server):
    h = server.auth("alice")
    assert server.client.get("/api/splits/train/manifest", headers=h).status_code == 403
    lic = server.client.get("/api/splits/train/license", headers=h).json()
    assert lic["license"].startswith("FORCE sample license") and not lic["accepted"]
    assert server.client.post("/api/splits/train/license", headers=h).json()["accepted"]
    files = server.client.get("/api/splits/train/manifest", headers=h).json()["files"]
    paths = [f["path"] for f in files]
    assert "archives/train.tar.gz" in paths and any(p.startswith("objects/") for p in paths)
    test_names = json.loads((server.data / "splits.json").read_text())["test"]
    assert not any(n in p for n in test_names for p in paths)
    entry = next(f for f in files if f["path"] == "archives/train.tar.gz")
    whole = server.client.get("/api/splits/train/files/archives/train.tar.gz", headers=h)
    assert hashlib.sha256(whole.content).hexdigest() == entry["sha256"]
    part = server.client.get("/api/splits/train/files/archives/train.tar.gz",
                             headers={**h, "Range": "bytes=100-199"})
    assert part.status_code == 206 and part.content == whole.content[100:200]
    # acceptance is per user: bob has not accepted
    assert server.client.get("/api/splits/train/manifest",
                             headers=server.auth("bob")).status_code == 403


def test_baselines_seed_the_leaderboard(server, tmp_path):
    """Only results computed on the served data become entries: the committed file
    (trained on the full release) is refused with its reason; the same figures on the
    served data are seeded once; a protocol scored against other ground truth is
    refused."""
    from benchmark.data import Dataset, split_hash
    from tests.benchmark.server.conftest import results_for

    committed = json.loads((ROOT / "baselines" / "results.json").read_text())["methods"]
    res = admin.seed_baselines(server.db, server.settings, ROOT / "baselines" / "results.json",
                               "test")
    served = split_hash(Dataset(server.settings.data), "train")
    assert res["added"] == 0 and set(res["refused"]) == set(committed)
    trained = committed["force"]["training"]["data_hash"]
    assert res["refused"]["force"] == (f"trained on data {trained[:12]}, not the served "
                                       f"train split ({served[:12]})")
    ours = results_for(server.settings.data, tmp_path / "results.json")
    res = admin.seed_baselines(server.db, server.settings, ours, "test")
    assert res == {"added": 2 * len(committed), "refused": {}} and len(committed) >= 2
    assert admin.seed_baselines(server.db, server.settings, ours, "test")["added"] == 0
    board = server.client.get("/api/leaderboard", params={"protocol": "online"}).json()
    kinds = {e["kind"] for e in board["entries"]}
    assert kinds == {"baseline"} and len(board["entries"]) == len(committed)
    force = next(e for e in board["entries"] if e["method"] == "force")
    assert force["scores"]["success_rate_pct"] == committed["force"]["online"]["success_rate_pct"]
    assert force["paper_url"].startswith("https://") and "imported" in force["scorer_version"]
    assert served[:12] in force["source"]
    html = server.client.get("/leaderboard", params={"protocol": "online"}).text
    assert "baseline" in html and all(m in html for m in committed)
    # figures that say they were scored against other ground truth stay out
    doc = json.loads(ours.read_text())
    doc["methods"] = {"force": {**doc["methods"]["force"], "scored_on": {
        "offline": "0" * 64}}}
    doc["methods"]["force"]["online"]["success_rate_pct"] = 1.0  # a new entry otherwise
    other = tmp_path / "other.json"
    other.write_text(json.dumps(doc))
    res = admin.seed_baselines(server.db, server.settings, other, "test")
    assert res["added"] == 1 and list(res["refused"]) == ["force offline"]
    assert "scored against ground truth 000000000000" in res["refused"]["force offline"]


def test_reference_methods_are_the_leaderboards_bounds(server):
    n = admin.seed_references(server.db, server.settings, "val")
    assert n == 4 and admin.seed_references(server.db, server.settings, "val") == 0
    for protocol in ("offline", "online"):
        board = server.client.get("/api/leaderboard",
                                  params={"phase": "val", "protocol": protocol}).json()
        bounds = {e["method"]: e["bound"] for e in board["entries"] if e["kind"] == "bound"}
        assert bounds == {"ground-truth replay": "upper", "constant velocity": "lower"}
        gt = next(e for e in board["entries"] if e["method"] == "ground-truth replay")
        assert "computed by the server" in gt["source"]
        if protocol == "offline":
            assert gt["scores"]["mpjpe_cm"] < 0.01  # the data itself
    html = server.client.get("/leaderboard", params={"phase": "val"}).text
    assert "upper bound" in html and "lower bound" in html

def test_admin_cli_and_migrations(db_url, tmp_path, bench_data, capsys):
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from benchmark.server.db import Database
    from benchmark.server.models import Base
    from forcekit.cli import main

    state = str(tmp_path / "state")
    assert main(["admin", "create-user", "carol", "--team", "C", "--db", db_url,
                 "--state", state]) == 0
    token = capsys.readouterr().out.strip()
    assert token.startswith("fk_") and len(token) > 40
    assert main(["admin", "create-user", "carol", "--team", "C", "--db", db_url]) == 2
    assert "exists already" in capsys.readouterr().err
    assert main(["admin", "create-phase", "test", "--split", "nope", "--data", str(bench_data),
                 "--db", db_url]) == 1
    assert "split" in capsys.readouterr().err
    db = Database(db_url)
    with db.engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == [], f"models.py and the migrations disagree: {diff}"
    with db.read() as s:
        from benchmark.server.auth import authenticate

        user, tok = authenticate(s, f"Bearer {token}", "submit")
        assert user.name == "carol" and tok.token_hash != token and token not in tok.token_hash
    db.dispose()


def test_leaderboard_after_a_quiet_spell_shows_new_scores(bench_data, tmp_path, db_url):
    """With the live server's refresh period, a board answered long ago is checked
    before it is answered again: the first look after a score came in shows it (the
    fast path used to answer the board built at start-up, however old)."""
    import time

    from fastapi.testclient import TestClient

    from benchmark.server.app import create_app
    from tests.benchmark.server.conftest import make_settings, prepare

    settings = make_settings(bench_data, tmp_path / "state", db_url,
                             leaderboard_refresh_s=0.2)
    prep = prepare(settings)
    with TestClient(create_app(settings)) as client:
        get = lambda: client.get("/api/leaderboard", params={"phase": "val"}).json()  # noqa: E731
        assert get()["entries"] == []
        assert admin.seed_references(prep["db"], settings, "val") == 4
        time.sleep(0.2 * 3 + 0.3)  # longer ago than the fast path answers from
        assert {e["method"] for e in get()["entries"]} == {"ground-truth replay",
                                                           "constant velocity"}
        html = client.get("/leaderboard", params={"phase": "val"}).text
        assert "ground-truth replay" in html
