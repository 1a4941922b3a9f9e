"""Benchmark server on loopback: leaderboard API requests per second and latency at 1, 10
and 50 concurrent clients (one uvicorn process; SQLite, and PostgreSQL when the local
server runs), and upload throughput for a large valid submission (stream, size cap,
bomb inspection, checker, store) and for the streaming alone (a file the checker
refuses). The leaderboard holds the 18 seeded baseline entries plus 30 scored
submissions."""

from __future__ import annotations

import asyncio
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
CLIENTS = (1, 10, 50)
SECONDS = 5.0


def _dataset(tmp: Path) -> Path:
    from forcekit.commands.import_force import import_force
    from processing.import_force import ImportForceConfig
    from processing.splits import SplitsConfig, run_splits
    from tests.processing.release_builder import synthetic_sequence, write_release

    seqs = {f"s{i}": synthetic_sequence(frames=200, seed=i) for i in range(5)}
    ann = [(n, 1 if i % 2 else 2, "B", "F", 1, 5 * i) for i, n in enumerate(seqs)]
    out = tmp / "data"
    import_force(ImportForceConfig(release=write_release(tmp / "release", seqs, ann), out=out,
                                   model="standin", progress=False))
    run_splits(SplitsConfig(data=out, test_fraction=0.4, val_fraction=0.2))
    return out


def _fill(settings, prep, reference, tmp: Path) -> None:
    """30 scored submissions (scored directly, without the scoring queue)."""
    from benchmark.server import admin, queue
    from benchmark.server.db import Database
    from tests.benchmark.server.conftest import variant

    db = prep["db"]
    admin.seed_baselines(db, settings, ROOT / "baselines" / "results.json", "test")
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


async def _load(url: str, clients: int, seconds: float) -> dict:
    import httpx

    lat: list[float] = []
    errors = 0
    end = time.perf_counter() + seconds

    async def one(client):
        nonlocal errors
        while time.perf_counter() < end:
            t = time.perf_counter()
            r = await client.get(url, params={"phase": "test", "protocol": "offline"})
            lat.append(time.perf_counter() - t)
            errors += r.status_code != 200

    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    async with httpx.AsyncClient(limits=limits, timeout=60) as client:
        await client.get(url, params={"phase": "test"})  # warm-up
        start = time.perf_counter()
        await asyncio.gather(*(one(client) for _ in range(clients)))
        wall = time.perf_counter() - start
    lat.sort()
    return {"requests": len(lat), "rps": len(lat) / wall, "errors": errors,
            "p50_ms": 1000 * statistics.median(lat),
            "p99_ms": 1000 * lat[min(len(lat) - 1, int(0.99 * len(lat)))]}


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
    from core.atomic_io import atomic_save_npz
    from tests.benchmark.server.conftest import LiveServer, make_settings, prepare

    settings = make_settings(data, tmp / f"state-{name}", db_url, max_upload_mb=1024)
    prep = prepare(settings)
    _fill(settings, prep, reference, tmp)
    live = LiveServer(settings, tmp)
    live.start()
    figures = []
    try:
        for n in CLIENTS:
            res = asyncio.run(_load(f"{live.url}/api/leaderboard", n, SECONDS))
            assert res["errors"] == 0
            figures += [
                {"name": f"leaderboard API, {n} client(s), {name}: requests per second",
                 "value": round(res["rps"], 1), "unit": "req/s", "requests": res["requests"]},
                {"name": f"leaderboard API, {n} client(s), {name}: p99 latency",
                 "value": round(res["p99_ms"], 1), "unit": "ms",
                 "p50_ms": round(res["p50_ms"], 1)}]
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
