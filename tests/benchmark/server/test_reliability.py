"""Reliability on real processes: 50 concurrent uploads each scored once, a worker
SIGKILLed mid-scoring, a server SIGKILLed mid-upload."""

from __future__ import annotations

import socket
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np
import pytest
from sqlalchemy import func, select

from benchmark.server.models import Job, Score, Submission
from core.atomic_io import atomic_save_npz
from schemas.submission import MAX_SAMPLES
from tests.benchmark.server.conftest import variant


def _wait(pred, timeout_s: float, what: str, poll_s: float = 0.05):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(poll_s)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.mark.slow
def test_fifty_concurrent_uploads_are_stored_and_scored_once(live, reference_submission,
                                                             tmp_path):
    files = [variant(reference_submission, tmp_path, i) for i in range(50)]
    from tests.benchmark.server.conftest import post_submission

    def post(path):  # 50 at once: most wait for a check or upload slot and come back
        return post_submission(live.url, path, live.tokens["alice"])

    with ThreadPoolExecutor(50) as pool:
        responses = list(pool.map(post, files))
    assert [r.status_code for r in responses] == [201] * 50, [r.text for r in responses
                                                              if r.status_code != 201][:3]
    assert len({r.json()["id"] for r in responses}) == 50
    workers = [live.worker("--exit-when-idle"), live.worker("--exit-when-idle")]
    for w in workers:
        assert w.wait(timeout=600) == 0
    with live.db.read() as s:
        assert s.scalar(select(func.count()).select_from(Submission)
                        .where(Submission.state == "scored")) == 50
        per_sub = s.execute(select(Score.submission_id, func.count())
                            .group_by(Score.submission_id)).all()
        assert len(per_sub) == 50 and {n for _, n in per_sub} == {1}
        assert set(s.scalars(select(Job.attempts))) == {1}
        assert len(set(s.scalars(select(Job.worker_id)))) == 2  # both workers took jobs
    assert len(list(live.settings.uploads.glob("*.npz"))) == 50


@pytest.mark.slow
def test_a_worker_killed_mid_scoring_has_its_job_rerun(live, reference_submission, tmp_path):
    # a slow submission: the most samples a submission may hold (64), each with
    # body-model poses (mesh metrics per sample): 1.9-4 s of scoring on 2 cores, by host
    data = {}
    for k, v in reference_submission.items():
        v = np.asarray(v)
        data[k] = np.repeat(v[None], MAX_SAMPLES, axis=0) if k.rsplit("/", 1)[-1] in (
            "joints", "poses", "trans") else v
    slow = atomic_save_npz(tmp_path / "slow.npz", data)
    r = httpx.post(f"{live.url}/api/submissions", params={"phase": "test"},
                   content=slow.read_bytes(),
                   headers={"Authorization": f"Bearer {live.tokens['alice']}"}, timeout=60)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    first = live.worker()

    def running():
        with live.db.read() as s:
            job = s.scalar(select(Job).where(Job.submission_id == sid))
            return job if job.state == "running" else None

    job = _wait(running, 60, "the first worker to claim the job")
    # kill the worker while its scoring subprocess runs (how long scoring takes varies
    # with the host, so the kill waits for the subprocess, not for a fixed time)
    child = _wait(lambda: _score_job_of(first.pid), 60, "the worker's scoring subprocess")
    time.sleep(0.3)
    assert _score_job_of(first.pid) == child      # still scoring when the worker dies
    live.kill(first)
    with live.db.read() as s:
        assert s.scalar(select(func.count()).select_from(Score)) == 0
    second = live.worker("--exit-when-idle")
    assert second.wait(timeout=300) == 0
    with live.db.read() as s:
        job2 = s.scalar(select(Job).where(Job.submission_id == sid))
        scores = list(s.scalars(select(Score).where(Score.submission_id == sid)))
        sub = s.get(Submission, sid)
    assert sub.state == "scored" and len(scores) == 1
    assert job2.attempts == 2 and job2.worker_id != job.worker_id
    assert scores[0].seconds > 0


def _score_job_of(pid: int) -> int | None:
    """The pid of the scoring subprocess (``benchmark.server.score_job``) that process
    ``pid`` runs, or None (read from /proc)."""
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            cmd = (stat.parent / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == pid and b"benchmark.server.score_job" in cmd:
            return int(stat.parent.name)
    return None


@pytest.mark.slow
def test_a_server_killed_mid_upload_leaves_no_partial_submission(live, reference_submission,
                                                                 tmp_path):
    body = variant(reference_submission, tmp_path, 1).read_bytes()
    sock = socket.create_connection(("127.0.0.1", live.port))
    head = (f"POST /api/submissions?phase=test HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            f"Authorization: Bearer {live.tokens['alice']}\r\n"
            f"Content-Type: application/octet-stream\r\nContent-Length: {len(body)}\r\n\r\n")
    sock.sendall(head.encode() + body[: len(body) // 2])
    _wait(lambda: list(live.settings.incoming.glob("*.part")), 30, "the upload to start")
    live.kill()
    sock.close()
    with live.db.read() as s:
        assert s.scalar(select(func.count()).select_from(Submission)) == 0
        assert s.scalar(select(func.count()).select_from(Job)) == 0
    assert not list(live.settings.uploads.glob("*"))
    live.start()  # a restart removes the dead process's partial upload
    assert not list(live.settings.incoming.glob("*"))
    r = httpx.post(f"{live.url}/api/submissions", params={"phase": "test"}, content=body,
                   headers={"Authorization": f"Bearer {live.tokens['alice']}"}, timeout=60)
    assert r.status_code == 201 and r.json()["id"] == 1


def _children(pid: int) -> list[int]:
    from pathlib import Path

    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_serve_takes_its_workers_with_it(bench_data, tmp_path, sig):
    import os
    import signal

    from tests.benchmark.server.conftest import (
        forcekit_process,
        free_port,
        make_settings,
        prepare,
        settings_cli,
    )

    settings = make_settings(bench_data, tmp_path / "state", f"sqlite:///{tmp_path / 'w.db'}")
    prepare(settings)["db"].dispose()
    proc = forcekit_process("serve", "--workers", "2", "--port", str(free_port()),
                            *settings_cli(settings), log=tmp_path / "serve.log")
    workers = _wait(lambda: (lambda c: c if len(c) == 2 else None)(_children(proc.pid)), 60,
                    "two workers")
    os.kill(proc.pid, getattr(signal, sig))
    proc.wait(timeout=30)
    _wait(lambda: not any(Path(f"/proc/{w}").exists() and "Z" not in
                          Path(f"/proc/{w}/stat").read_text().rsplit(")", 1)[1].split()[0]
                          for w in workers), 30, "the workers to end")


@pytest.mark.slow
def test_two_api_processes_and_two_workers_on_postgresql_score_each_once(
        bench_data, tmp_path, reference_submission, pg_url):
    """Server at scale: serve --api-workers 2 --workers 2 on one PostgreSQL database."""
    import signal

    from tests.benchmark.server.conftest import (
        forcekit_process,
        free_port,
        make_settings,
        post_submission,
        prepare,
        settings_cli,
    )

    settings = make_settings(bench_data, tmp_path / "state", pg_url)
    prep = prepare(settings)
    port = free_port()
    proc = forcekit_process("serve", "--api-workers", "2", "--workers", "2", "--port",
                            str(port), *settings_cli(settings), log=tmp_path / "serve.log")
    url = f"http://127.0.0.1:{port}"
    try:
        _wait(lambda: _up(url), 90, "the API processes")
        assert len(_children(proc.pid)) >= 4  # 2 API processes + 2 scoring workers
        files = [variant(reference_submission, tmp_path, i) for i in range(20)]
        with ThreadPoolExecutor(10) as pool:
            codes = list(pool.map(lambda p: post_submission(
                url, p, prep["tokens"]["alice"]).status_code, files))
        assert codes == [201] * 20
        db = prep["db"]

        def all_scored():
            with db.read() as s:
                return s.scalar(select(func.count()).select_from(Submission)
                                .where(Submission.state == "scored")) == 20
        _wait(all_scored, 300, "20 scored submissions", poll_s=0.5)
        with db.read() as s:
            per_sub = s.execute(select(Score.submission_id, func.count())
                                .group_by(Score.submission_id)).all()
            assert len(per_sub) == 20 and {n for _, n in per_sub} == {1}
            assert set(s.scalars(select(Job.attempts))) == {1}
            assert len(set(s.scalars(select(Job.worker_id)))) == 2
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        prep["db"].dispose()


def _up(url: str) -> bool:
    try:
        return httpx.get(url + "/api/health", timeout=1).status_code == 200
    except httpx.HTTPError:
        return False
