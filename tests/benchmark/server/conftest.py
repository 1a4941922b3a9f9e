"""Fixtures of the server tests: a database per test on SQLite and on the local
PostgreSQL (127.0.0.1:5432, trust auth; the PostgreSQL cases skip when it is not
running), a migrated server with phases, users and a downloadable split, and
submission files built from the benchmark's reference methods."""

from __future__ import annotations

import os
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from benchmark.controller import GroundTruthReplay, offline_episode, run_protocol
from benchmark.data import Dataset
from core.atomic_io import atomic_save_npz
from tests.conftest import PG_URL, _have_postgres, free_port, need

PG_SERVER = PG_URL
LICENSE = "FORCE sample license: research use only.\n"
COMMITTED_RESULTS = Path(__file__).resolve().parents[3] / "baselines" / "results.json"


def results_for(data: Path, out: Path) -> Path:
    """The committed baselines results as if computed on ``data``: their training hash
    set to ``data``'s train split and the ground truth they were scored on to ``data``'s
    test phase (what :func:`benchmark.server.admin.seed_baselines` checks), so that pages
    and loads can show seeded entries on the tests' small data. The refusal of the
    committed file itself is tested on its own."""
    import json

    from benchmark.data import split_hash
    from benchmark.scoring import targets_sha256

    doc = json.loads(COMMITTED_RESULTS.read_text())
    served = split_hash(Dataset(data), "train")
    scored_on = {p: targets_sha256(data, p, "test") for p in ("offline", "online")}
    for entry in doc["methods"].values():
        entry["training"]["data_hash"] = served
        entry["scored_on"] = scored_on
    out.write_text(json.dumps(doc))
    return out
"""The local PostgreSQL the database cases use ($FORCEKIT_TEST_POSTGRES)."""


def _pg_available() -> bool:
    return _have_postgres() is None


@contextmanager
def postgres_database():
    """A new, empty PostgreSQL database on the local server (skips when it is down)."""
    need("postgres")
    import psycopg

    name = f"fk_test_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(PG_SERVER, autocommit=True) as c:
        c.execute(f"CREATE DATABASE {name}")
    base = PG_SERVER.rsplit("/", 1)[0]
    try:
        yield f"postgresql+psycopg://{base.split('://', 1)[1]}/{name}"
    finally:
        with psycopg.connect(PG_SERVER, autocommit=True) as c:
            c.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path):
    """A fresh, empty database: a SQLite file, or a new PostgreSQL database."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'server.db'}"
        return
    with postgres_database() as url:
        yield url


@pytest.fixture
def pg_url():
    """A fresh, empty PostgreSQL database only."""
    with postgres_database() as url:
        yield url


@dataclass
class Server:
    """A migrated server: the app under a TestClient plus what the tests need."""

    settings: object
    db: object
    client: object
    tokens: dict
    data: Path

    def auth(self, user: str) -> dict:
        return {"Authorization": f"Bearer {self.tokens[user]}"}

    def upload(self, path, user="alice", phase="test", **params):
        return self.client.post("/api/submissions", params={"phase": phase, **params},
                                content=Path(path).read_bytes(), headers=self.auth(user))

    def worker(self):
        from benchmark.server.worker import Worker

        return Worker(self.settings)


def make_settings(data: Path, state: Path, db_url: str, **kw):
    from benchmark.server.settings import ServerSettings

    opts = dict(lease_s=3.0, heartbeat_s=0.5, score_timeout_s=120.0, max_attempts=3,
                leaderboard_refresh_s=0.0)
    opts.update(kw)
    return ServerSettings(data=data, state=state, db=db_url, **opts)


def prepare(settings) -> dict:
    """Migrate; phases test (hidden) and val (public); train offered for download;
    users alice (team A), alex (team A, read only), bob (team B), and an admin."""
    from benchmark.server import admin
    from benchmark.server.db import Database, migrate

    migrate(settings.database_url)
    db = Database(settings.database_url)
    admin.create_phase(db, settings, "test", "test", True, daily=100, total=200)
    admin.create_phase(db, settings, "val", "val", False, daily=2, total=3)
    admin.add_split(db, settings, "train", LICENSE)
    tokens = {"alice": admin.create_user(db, "alice", "A"),
              "alex": admin.create_user(db, "alex", "A", scopes=("read",)),
              "bob": admin.create_user(db, "bob", "B"),
              "root": admin.create_user(db, "root", "hosts", admin=True)}
    return {"db": db, "tokens": tokens}


@pytest.fixture
def server(bench_data, tmp_path, db_url):
    from fastapi.testclient import TestClient

    from benchmark.server.app import create_app

    settings = make_settings(bench_data, tmp_path / "state", db_url)
    prep = prepare(settings)
    app = create_app(settings, prep["db"])
    with TestClient(app) as client:
        yield Server(settings, prep["db"], client, prep["tokens"], bench_data)
    prep["db"].dispose()


@pytest.fixture(scope="session")
def reference_submission(bench_data, tmp_path_factory) -> dict[str, np.ndarray]:
    """The ground-truth replay of the test split (offline), as arrays."""
    ds = Dataset(bench_data)
    eps = [offline_episode(s) for s in ds.sequences("test")]
    return run_protocol(GroundTruthReplay(ds), eps, "offline")


def variant(reference: dict, tmp_path: Path, i: int, method: str | None = None) -> Path:
    """A distinct valid submission: the reference with joints offset by ``i`` mm."""
    data = dict(reference)
    for k in data:
        if k.endswith("/joints"):
            data[k] = np.asarray(data[k]) + 0.001 * i
    data["meta/method"] = np.array(method or f"method-{i}")
    return atomic_save_npz(tmp_path / f"sub_{i}.npz", data)


def forcekit_process(*args: str, log: Path | None = None):
    """``python -m forcekit ARGS`` in its own process group."""
    import subprocess
    import sys

    out = open(log, "ab") if log else subprocess.DEVNULL  # noqa: SIM115
    return subprocess.Popen([sys.executable, "-m", "forcekit", *args], stdout=out,
                            stderr=subprocess.STDOUT, start_new_session=True)


def settings_cli(settings) -> list[str]:
    from forcekit.commands.server import settings_args

    return settings_args(settings)


class LiveServer:
    """``forcekit serve`` (API only) on a free loopback port, plus worker processes."""

    def __init__(self, settings, log_dir: Path, workers: int = 0, api_workers: int = 1):
        self.settings, self.log_dir, self.n_workers = settings, log_dir, workers
        self.n_api = api_workers
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc = None
        self.workers = []

    def start(self, timeout_s: float = 60.0) -> LiveServer:
        import time

        import httpx

        self.proc = forcekit_process("serve", "--workers", str(self.n_workers),
                                     "--api-workers", str(self.n_api), "--port", str(self.port),
                                     "--no-migrate", *settings_cli(self.settings),
                                     log=self.log_dir / "server.log")
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                if httpx.get(self.url + "/api/health", timeout=1).status_code == 200:
                    return self
            except httpx.HTTPError:
                time.sleep(0.2)
            if self.proc.poll() is not None:
                break
        raise RuntimeError("the server did not start: " +
                           (self.log_dir / "server.log").read_text()[-2000:])

    def worker(self, *extra: str):
        p = forcekit_process("worker", "--poll-s", "0.2", *settings_cli(self.settings), *extra,
                             log=self.log_dir / f"worker{len(self.workers)}.log")
        self.workers.append(p)
        return p

    def kill(self, proc=None) -> None:
        import signal

        proc = proc or self.proc
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()

    def stop(self) -> None:
        for p in [self.proc, *self.workers]:
            if p is not None and p.poll() is None:
                self.kill(p)


@pytest.fixture
def live(bench_data, tmp_path, db_url):
    """A migrated database with phases and users, served by a real ``forcekit serve``."""
    settings = make_settings(bench_data, tmp_path / "state", db_url)
    prep = prepare(settings)
    srv = LiveServer(settings, tmp_path)
    srv.tokens, srv.db = prep["tokens"], prep["db"]
    yield srv.start()
    srv.stop()
    prep["db"].dispose()


def post_submission(url: str, path: Path, token: str, phase: str = "test", tries: int = 200):
    """Upload as a well-behaved client does: on 503 (checks busy) or 429 for uploads in
    flight (not for a used-up quota) it waits (at most 0.5 s here) and sends it again."""
    import time

    import httpx

    body = Path(path).read_bytes()
    for _ in range(tries):
        with httpx.Client(timeout=120) as c:
            r = c.post(f"{url}/api/submissions", params={"phase": phase}, content=body,
                       headers={"Authorization": f"Bearer {token}",
                                "Content-Type": "application/octet-stream"})
        busy = r.status_code == 503 or (r.status_code == 429 and "quota" not in r.json())
        if not busy:
            return r
        time.sleep(min(0.5, float(r.headers.get("Retry-After", 1))))
    return r
