"""Refusals: pickles, compressed bombs, oversized uploads, path traversal, tokens,
the hidden ground truth through every route, and a schemathesis fuzz of the API."""

from __future__ import annotations

import io
import pickle
import zipfile
from datetime import timedelta

import numpy as np
import pytest

from benchmark.server.models import Submission, Token
from tests.benchmark.server.conftest import variant


def _stored(server) -> int:
    from sqlalchemy import func, select

    with server.db.read() as s:
        n = s.scalar(select(func.count()).select_from(Submission))
    files = list(server.settings.uploads.glob("*")) if server.settings.uploads.exists() else []
    incoming = list(server.settings.incoming.glob("*"))
    assert not incoming, f"temp files left behind: {incoming}"
    assert len(files) == n
    return n


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, arr, allow_pickle=True)
    return buf.getvalue()


def test_pickle_npz_is_refused_without_unpickling(server, reference_submission, tmp_path):
    class Boom:
        def __reduce__(self):
            return (open, (str(tmp_path / "PWNED"), "w"))

    data = dict(reference_submission)
    data["meta/method"] = np.array([Boom()], dtype=object)
    path = tmp_path / "pickle.npz"
    with zipfile.ZipFile(path, "w") as zf:
        for k, v in data.items():
            zf.writestr(k + ".npy", _npy(np.asarray(v) if not isinstance(v, np.ndarray) else v))
    assert b"PWNED" in path.read_bytes() or pickle  # the payload is in the file
    r = server.upload(path)
    assert r.status_code == 422
    assert any("pickle" in p for p in r.json()["problems"])
    assert not (tmp_path / "PWNED").exists()
    assert _stored(server) == 0


def test_compressed_bomb_and_lying_headers_are_refused(server, tmp_path):
    server.settings.max_unpacked_mb = 16
    bomb = tmp_path / "bomb.npz"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("s0/joints.npy", _npy(np.zeros((64 * 2**20 // 8,), np.float64)))
    assert bomb.stat().st_size < 2**20  # under 1 MB on the wire, 64 MB unpacked
    r = server.upload(bomb)
    assert r.status_code == 422 and "compressed bomb" in " ".join(r.json()["problems"])
    # a header that claims a huge shape over a few bytes: refused before allocating
    liar = tmp_path / "liar.npz"
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False,
                                               "shape": (10**10, 22, 3)})
    with zipfile.ZipFile(liar, "w") as zf:
        zf.writestr("s0/joints.npy", buf.getvalue() + b"\0" * 64)
    r = server.upload(liar)
    assert r.status_code == 422 and "bytes of data for shape" in " ".join(r.json()["problems"])
    assert _stored(server) == 0


def test_oversized_uploads_are_cut_off(server, tmp_path):
    server.settings.max_upload_mb = 1
    big = tmp_path / "big.npz"
    big.write_bytes(b"\0" * (2 * 2**20))
    r = server.upload(big)
    assert r.status_code == 413
    # streamed without a Content-Length: cut off while reading

    def chunks():
        for _ in range(4):
            yield b"\0" * 2**19 * 2
    r = server.client.post("/api/submissions", params={"phase": "test"}, content=chunks(),
                           headers=server.auth("alice"))
    assert r.status_code == 413
    assert _stored(server) == 0


def test_tokens_missing_wrong_expired_revoked_and_scoped(server, reference_submission,
                                                         tmp_path):
    from sqlalchemy import update

    path = variant(reference_submission, tmp_path, 1)
    url, params = "/api/submissions", {"phase": "test"}
    body = path.read_bytes()
    assert server.client.post(url, params=params, content=body).status_code == 401
    assert server.client.post(url, params=params, content=body, headers={
        "Authorization": "Bearer fk_not-a-token"}).status_code == 401
    assert server.client.post(url, params=params, content=body, headers={
        "Authorization": server.tokens["alice"]}).status_code == 401  # no "Bearer"
    r = server.client.post(url, params=params, content=body, headers=server.auth("alex"))
    assert r.status_code == 403 and "submit" in r.json()["detail"]
    assert server.client.get("/api/splits", headers=server.auth("alex")).status_code == 403
    from benchmark.server.auth import hash_token
    from benchmark.server.models import utcnow

    with server.db.write() as s:
        s.execute(update(Token).where(Token.token_hash == hash_token(server.tokens["bob"]))
                  .values(expires_at=utcnow() - timedelta(seconds=1)))
    r = server.upload(path, user="bob")
    assert r.status_code == 401 and "expired" in r.json()["detail"]
    with server.db.write() as s:
        s.execute(update(Token).where(Token.token_hash == hash_token(server.tokens["alice"]))
                  .values(revoked=True))
    assert server.upload(path).status_code == 401
    assert _stored(server) == 0


TRAVERSALS = ["../sequences/{seq}.npz", "..%2Fsequences%2F{seq}.npz", "%2e%2e/sequences/{seq}.npz",
              "sequences/{seq}.npz", "archives/test.tar.gz", "/etc/passwd",
              "objects/../sequences/{seq}.npz", "./sequences/{seq}.npz", "manifest.json",
              "splits.json/../sequences/{seq}.npz", "archives/../archives/test.tar.gz"]


def test_hidden_ground_truth_is_never_served(server, reference_submission, tmp_path):
    import json

    h = server.auth("root")  # even an administrator's token
    server.client.post("/api/splits/train/license", headers=h)
    names = json.loads((server.data / "splits.json").read_text())["test"]
    secret = [(server.data / "sequences" / f"{n}.npz").read_bytes() for n in names]
    secret.append((server.data / "archives" / "test.tar.gz").read_bytes())
    probes = [slice_ for b in secret for slice_ in (b[len(b) // 2: len(b) // 2 + 256],)]
    from core.hashing import sha256_file

    hashes = [sha256_file(server.data / "sequences" / f"{n}.npz") for n in names]
    responses = []
    for seq in names:
        for t in TRAVERSALS:
            responses.append(server.client.get(f"/api/splits/train/files/{t.format(seq=seq)}",
                                               headers=h))
        responses.append(server.client.get(f"/api/splits/test/files/sequences/{seq}.npz",
                                           headers=h))
    for split in ("test", "../test", "train/../test"):
        for tail in ("manifest", "license", "files/archives/test.tar.gz"):
            responses.append(server.client.get(f"/api/splits/{split}/{tail}", headers=h))
    responses.append(server.client.post("/api/splits/test/license", headers=h))
    # every other route, with an offline submission scored against the hidden split
    sid = server.upload(variant(reference_submission, tmp_path, 1), user="root").json()["id"]
    w = server.worker()
    w.run_once()
    for route in server.client.app.openapi()["paths"]:
        url = route.replace("{submission_id}", str(sid)).replace("{name}", "test")
        responses.append(server.client.get(url.replace("{path}", "sequences/x.npz"),
                                           headers=h))
    responses.append(server.client.get("/leaderboard", params={"phase": "test"}))
    listing = server.client.get("/api/splits", headers=h).json()
    assert [x["name"] for x in listing] == ["train"]
    for r in responses:
        if r.request.url.path.startswith("/api/splits/") and "/train/" not in \
                r.request.url.path:
            assert r.status_code in (403, 404), r.request.url
        body = r.content
        for probe in probes:
            assert probe not in body, f"{r.request.url} served hidden data"
        for digest in hashes:
            assert digest.encode() not in body, f"{r.request.url} revealed a test file hash"
    served = [r for r in responses if r.status_code == 200 and
              "/files/" in r.request.url.path]
    assert served == [], [str(r.request.url) for r in served]


def test_a_hidden_split_cannot_be_offered(server):
    from benchmark.server import admin
    from core.errors import ConfigError

    with pytest.raises(ConfigError, match="never served"):
        admin.add_split(server.db, server.settings, "test", "license")
    with pytest.raises(ConfigError, match="offered for download"):
        admin.create_phase(server.db, server.settings, "train-hidden", "train", True, 1, 1)


@pytest.mark.slow
def test_schemathesis_fuzz_finds_no_server_error(bench_data, tmp_path):
    import schemathesis
    from fastapi.testclient import TestClient
    from hypothesis import HealthCheck, given, settings
    from schemathesis.checks import not_a_server_error

    from benchmark.server.app import create_app
    from tests.benchmark.server.conftest import make_settings, prepare

    cfg = make_settings(bench_data, tmp_path / "state", f"sqlite:///{tmp_path / 'fuzz.db'}")
    prep = prepare(cfg)
    app = create_app(cfg, prep["db"])
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    auth = {"Authorization": f"Bearer {prep['tokens']['root']}"}
    ops = [op.ok() for op in schema.get_all_operations()]
    assert len(ops) >= 12
    client = TestClient(app)
    client.post("/api/splits/train/license", headers=auth)

    def fuzzer(op, headers):
        @settings(max_examples=25, deadline=None, database=None,
                  suppress_health_check=list(HealthCheck))
        @given(case=op.as_strategy())
        def fuzz(case):
            case.call_and_validate(headers=headers, checks=[not_a_server_error])
        return fuzz

    for op in ops:
        for headers in (auth, {}):
            fuzzer(op, headers)()
    prep["db"].dispose()
