"""Benchmark server on loopback: leaderboard API requests per second and latency at 1, 10
and 50 concurrent clients, with the load generator in its own process
(:mod:`tests.perf.loadgen`; one uvicorn process; SQLite, and PostgreSQL when the local
server runs), the same with a matching ETag and for the HTML page; 10 parallel uploads
each unpacking to 2 GiB (the API's peak memory, the leaderboard's latency meanwhile);
and upload throughput for a large valid submission (stream, size cap,
bomb inspection, checker, store) and for the streaming alone (a file the checker
refuses). The leaderboard holds the 18 seeded baseline entries plus 30 scored
submissions."""

from __future__ import annotations

import io
import tempfile
import time
from pathlib import Path

import numpy as np

from core.config import RunOptions

ROOT = Path(__file__).resolve().parents[2]
CLIENTS = (1, 10, 50)
ROUNDS = 5
PROBE_S = 6.0
"""At least 5 rounds of the 10 parallel bombs while a client in another process polls
the leaderboard for 6 s."""
SECONDS = 5.0


def _dataset(tmp: Path) -> Path:
    from processing.import_force import ImportForceConfig, import_force
    from processing.splits import SplitsConfig, run_splits
    from tests.processing.release_builder import synthetic_sequence, write_release

    seqs = {f"s{i}": synthetic_sequence(frames=200, seed=i) for i in range(5)}
    ann = [(n, 1 if i % 2 else 2, "B", "F", 1, 5 * i) for i, n in enumerate(seqs)]
    out = tmp / "data"
    import_force(ImportForceConfig(release=write_release(tmp / "release", seqs, ann), out=out,
                                   model="standin", run=RunOptions(progress=False)))
    run_splits(SplitsConfig(data=out, test_fraction=0.4, val_fraction=0.2))
    return out


def _fill(settings, prep, reference, tmp: Path) -> None:
    """30 scored submissions (scored directly, without the scoring queue)."""
    from benchmark.server import admin, queue
    from benchmark.server.db import Database
    from tests.benchmark.server.conftest import variant

    db = prep["db"]
    from tests.benchmark.server.conftest import results_for

    admin.seed_baselines(db, settings, results_for(settings.data, tmp / "results.json"),
                         "test")
    from fastapi.testclient import TestClient

    from benchmark.server.app import create_app

    with TestClient(create_app(settings, db)) as c:
        for i in range(30):
            r = c.post("/api/submissions", params={"phase": "test"},
                       content=variant(reference, tmp, i).read_bytes(),
                       headers={"Authorization": f"Bearer {prep['tokens']['alice']}"})
            assert r.status_code == 201, r.text
    db2 = Database(settings.database_url)
    while (claim := queue.claim(db2, "bench", 60)) is not None:
        queue.complete(db2, claim, "bench", {"mpjpe_cm": float(claim.job_id), "foot_slide_cm":
                       1.0}, "bench", "0" * 64, {}, 0.0)
    db2.dispose()


def _load(url: str, clients: int, seconds: float, headers: dict | None = None) -> dict:
    """The load generator (:mod:`tests.perf.loadgen`) in its own process."""
    import json
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "tests.perf.loadgen", url, str(clients), str(seconds),
           *(f"{k}={v}" for k, v in (headers or {}).items())]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT,
                         timeout=seconds + 120)
    return json.loads(out.stdout)


def _bombs(live, prep, tmp: Path, data: Path, count: int = 10) -> list[dict]:
    """``count`` uploads at once, each unpacking to 2 GiB (the test split's names, one
    joints array with far too many frames), from ``count`` users: the API process's
    peak resident memory and the leaderboard's worst latency meanwhile."""
    import threading
    import zipfile

    import httpx

    from benchmark.data import Dataset
    from benchmark.server import admin

    name = Dataset(data).split("test")[0]
    bomb = tmp / "bomb.npz"
    frames = 2 * 2**30 // (64 * 66 * 8)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                                  "shape": (64, frames, 22, 3)})
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("meta/method.npy", _npy(np.array("bomb")))
        zf.writestr("meta/protocol.npy", _npy(np.array("offline")))
        with zf.open(f"{name}/joints.npy", "w", force_zip64=True) as fh:
            fh.write(header.getvalue())
            zero = bytes(1 << 22)
            for _ in range(64 * frames * 66 * 8 // len(zero)):
                fh.write(zero)
    tokens = [admin.create_user(prep["db"], f"attacker{i}", f"evil{i}") for i in range(count)]
    pid = live.proc.pid
    peak = {"rss": 0}
    stop = threading.Event()

    def watch_memory():
        while not stop.is_set():
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    peak["rss"] = max(peak["rss"], int(line.split()[1]) * 1024)
            stop.wait(0.02)

    codes = []

    def attack(token):
        with open(bomb, "rb") as fh:
            r = httpx.post(f"{live.url}/api/submissions", params={"phase": "test"},
                           content=fh.read(), timeout=300,
                           headers={"Authorization": f"Bearer {token}"})
        codes.append(r.status_code)

    # the leaderboard probe: one client in its own process, polling throughout
    probe: dict = {}
    prober = threading.Thread(target=lambda: probe.update(
        _load(f"{live.url}/api/leaderboard?phase=test", 1, PROBE_S)))
    watcher = threading.Thread(target=watch_memory)
    watcher.start()
    prober.start()
    time.sleep(1.0)  # the probe's process is up and polling
    t0 = time.perf_counter()
    rounds = 0
    while prober.is_alive() and (rounds < ROUNDS or time.perf_counter() - t0 < 1.0):
        threads = [threading.Thread(target=attack, args=(t,)) for t in tokens]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        rounds += 1
    wall = (time.perf_counter() - t0) / rounds
    prober.join()
    stop.set()
    watcher.join()
    assert set(codes) == {422}, codes  # refused from the headers, before any check slot
    return [{"name": f"{count} parallel uploads each unpacking to 2 GiB "
             f"({bomb.stat().st_size / 2**20:.1f} MB on the wire): API peak resident memory",
             "value": round(peak["rss"] / 2**20, 1), "unit": "MiB", "target": "< 1024",
             "refused_in_s": round(wall, 2), "rounds": rounds},
            {"name": f"{count} parallel 2 GiB bombs: worst leaderboard latency meanwhile "
             "(one polling client in its own process)",
             "value": round(probe["max_ms"], 1), "unit": "ms", "target": "< 100",
             "p99_ms": round(probe["p99_ms"], 1), "polls": probe["requests"]}]


def _npy(arr) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(arr), allow_pickle=False)
    return buf.getvalue()


def _upload_rate(live, token: str, path: Path, phase: str = "test") -> tuple[float, int]:
    import httpx

    size = path.stat().st_size
    t = time.perf_counter()
    with open(path, "rb") as fh:
        r = httpx.post(f"{live.url}/api/submissions", params={"phase": phase}, content=fh,
                       headers={"Authorization": f"Bearer {token}",
                                "Content-Type": "application/octet-stream",
                                "Content-Length": str(size)}, timeout=600)
    return size / 2**20 / (time.perf_counter() - t), r.status_code


def _one_database(name: str, db_url: str, data: Path, tmp: Path, reference) -> list[dict]:
    import httpx

    from core.atomic_io import atomic_save_npz
    from tests.benchmark.server.conftest import LiveServer, make_settings, prepare

    settings = make_settings(data, tmp / f"state-{name}", db_url, max_upload_mb=1024,
                             leaderboard_refresh_s=1.0)
    prep = prepare(settings)
    _fill(settings, prep, reference, tmp)
    live = LiveServer(settings, tmp)
    live.start()
    figures = []
    try:
        url = f"{live.url}/api/leaderboard?phase=test&protocol=offline"
        _load(url, 10, 1.0)  # warm-up
        for n in CLIENTS:
            res = _load(url, n, SECONDS)
            assert res["errors"] == 0, res
            figures += [
                {"name": f"leaderboard API, {n} client(s), {name}: requests per second",
                 "value": round(res["rps"], 1), "unit": "req/s", "requests": res["requests"],
                 **({"target": ">= 1000"} if n == 50 else {})},
                {"name": f"leaderboard API, {n} client(s), {name}: p99 latency",
                 "value": round(res["p99_ms"], 1), "unit": "ms",
                 "p50_ms": round(res["p50_ms"], 1), **({"target": "< 50"} if n == 50 else {})}]
        etag = httpx.get(url).headers["ETag"]
        res = _load(url, 50, SECONDS, {"If-None-Match": etag})
        assert set(res["statuses"]) == {"304"}, res
        figures.append({"name": f"leaderboard API, 50 clients with a matching ETag (304), "
                        f"{name}: requests per second", "value": round(res["rps"], 1),
                        "unit": "req/s", "p99_ms": round(res["p99_ms"], 1)})
        page = f"{live.url}/leaderboard?phase=test&protocol=offline"
        res = _load(page, 50, SECONDS)
        assert res["errors"] == 0, res
        figures.append({"name": f"leaderboard HTML page, 50 clients, {name}: requests per "
                        "second", "value": round(res["rps"], 1), "unit": "req/s",
                        "p99_ms": round(res["p99_ms"], 1)})
        if name == "SQLite":
            figures += _bombs(live, prep, tmp, data)
            two = LiveServer(settings, tmp, api_workers=2).start()
            try:
                _load(url.replace(live.url, two.url), 10, 1.0)  # warm-up, both processes
                res = _load(url.replace(live.url, two.url), 50, SECONDS)
            finally:
                two.stop()
            figures += [{"name": "leaderboard API, 50 clients, serve --api-workers 2, "
                         f"{name}: requests per second", "value": round(res["rps"], 1),
                         "unit": "req/s", "p99_ms": round(res["p99_ms"], 1)}]
        # a large valid submission: the reference with 64 samples (poses included)
        big = {k: (np.repeat(np.asarray(v)[None], 64, axis=0) + np.float32(1e-3) *
                   np.random.default_rng(0).standard_normal((64, *np.shape(v))).astype(
                       np.float32)) if k.rsplit("/", 1)[-1] in ("joints", "poses", "trans")
               else v for k, v in reference.items()}
        path = atomic_save_npz(tmp / f"big-{name}.npz", big, compress=False)
        rate, status = _upload_rate(live, prep["tokens"]["bob"], path)
        assert status == 201, status
        size_mb = path.stat().st_size / 2**20
        figures.append({"name": f"upload, valid {size_mb:.0f} MB submission (stream + inspect "
                        f"+ check + store), {name}", "value": round(rate, 1), "unit": "MB/s"})
        junk = tmp / "junk.bin"
        junk.write_bytes(np.random.default_rng(1).bytes(int(size_mb * 2**20)))
        rate, status = _upload_rate(live, prep["tokens"]["bob"], junk)
        assert status == 422, status
        figures.append({"name": f"upload, {size_mb:.0f} MB streamed then refused by the "
                        f"checker, {name}", "value": round(rate, 1), "unit": "MB/s"})
    finally:
        live.stop()
        prep["db"].dispose()
    return figures


def run() -> list[dict]:
    from benchmark.controller import GroundTruthReplay, offline_episode, run_protocol
    from benchmark.data import Dataset
    from tests.benchmark.server.conftest import _pg_available

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        data = _dataset(tmp)
        ds = Dataset(data)
        reference = run_protocol(GroundTruthReplay(ds),
                                 [offline_episode(s) for s in ds.sequences("test")], "offline")
        figures = _one_database("SQLite", f"sqlite:///{tmp / 'bench.db'}", data, tmp, reference)
        if _pg_available():
            import uuid

            import psycopg

            from tests.benchmark.server.conftest import PG_SERVER

            name = f"fk_bench_{uuid.uuid4().hex[:8]}"
            with psycopg.connect(PG_SERVER, autocommit=True) as c:
                c.execute(f"CREATE DATABASE {name}")
            try:
                url = PG_SERVER.rsplit("/", 1)[0].replace("postgresql://",
                                                          "postgresql+psycopg://")
                figures += _one_database("PostgreSQL", f"{url}/{name}", data, tmp, reference)
            finally:
                with psycopg.connect(PG_SERVER, autocommit=True) as c:
                    c.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")
    return figures
