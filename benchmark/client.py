"""The benchmark server's client: submit, status, leaderboard, download (httpx).

Used by ``forcekit submit | status | leaderboard | download``; every call
raises :class:`ClientError` with the server's message on a refused request.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from urllib.parse import quote

from core.errors import ForcekitError
from core.hashing import sha256_file
from core.optional import require

FILENAME_HEADER = "X-Forcekit-Filename"
"""The header a client names its upload in (URL-quoted), for the server's messages."""

CHUNK = 1 << 20
DONE_STATES = ("scored", "failed", "dead")
BUSY_TRIES, MAX_WAIT_S = 5, 30.0
"""A submission refused because the server is busy (503, or 429 for uploads in flight)
is sent again up to this many times, waiting as ``Retry-After`` says (at most 30 s)."""


class ClientError(ForcekitError):
    """The server refused a request (or could not be reached)."""

    def __init__(self, message: str, status: int | None = None, body: dict | None = None,
                 retry_after: str | None = None):
        super().__init__(message)
        self.status, self.body = status, body or {}
        self.retry_after = retry_after


class Client:
    def __init__(self, server: str, token: str | None = None, timeout_s: float = 300.0):
        httpx = require("httpx", "the benchmark client", "forcekit[server]")
        self.server = server.rstrip("/")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=self.server, headers=headers,
                                  timeout=httpx.Timeout(timeout_s, connect=10.0))

    def close(self) -> None:
        self._http.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _call(self, method: str, url: str, **kw):
        import httpx

        try:
            r = self._http.request(method, url, **kw)
        except httpx.HTTPError as exc:
            raise ClientError(f"{self.server}{url}: {exc.__class__.__name__}: {exc}") from exc
        if r.status_code >= 400:
            try:
                body = r.json()
            except ValueError:
                body = {"detail": r.text[:500]}
            msg = body.get("detail", r.reason_phrase)
            problems = body.get("problems") or []
            text = f"{method} {url}: HTTP {r.status_code}: {msg}" + "".join(
                f"\n  problem: {p}" for p in problems)
            raise ClientError(text, r.status_code, body, r.headers.get("Retry-After"))
        return r

    # ---------------------------------------------------------------- calls
    def submit(self, path: str | Path, phase: str, method: str | None = None,
               paper_url: str = "", code_url: str = "", anonymous: bool = False) -> dict:
        """Upload ``path`` (streamed) to ``phase``; the server's record of it."""
        path = Path(path)
        if not path.is_file():
            raise ClientError(f"{path}: no such submission file")
        params = {"phase": phase, "paper_url": paper_url, "code_url": code_url,
                  "anonymous": str(bool(anonymous)).lower()}
        if method:
            params["method"] = method

        def body() -> Iterator[bytes]:
            with open(path, "rb") as fh:
                while chunk := fh.read(CHUNK):
                    yield chunk

        for attempt in range(BUSY_TRIES):
            try:
                r = self._call("POST", "/api/submissions", params=params, content=body(),
                               headers={"Content-Type": "application/octet-stream",
                                        "Content-Length": str(path.stat().st_size),
                                        FILENAME_HEADER: quote(path.name)})
                return r.json()
            except ClientError as exc:  # the server is busy: wait as it asks, then again
                busy = exc.status == 503 or (exc.status == 429 and "quota" not in exc.body)
                if not busy or attempt == BUSY_TRIES - 1:
                    raise
                time.sleep(min(MAX_WAIT_S, _seconds(exc.retry_after)))
        raise AssertionError("unreachable")

    def status(self, submission_id: int) -> dict:
        return self._call("GET", f"/api/submissions/{int(submission_id)}").json()

    def wait(self, submission_id: int, timeout_s: float = 600.0, poll_s: float = 1.0) -> dict:
        """Poll until the submission is scored, failed or dead (or ``timeout_s``)."""
        end = time.monotonic() + timeout_s
        while True:
            st = self.status(submission_id)
            if st["state"] in DONE_STATES or time.monotonic() > end:
                return st
            time.sleep(poll_s)

    def leaderboard(self, phase: str, protocol: str = "offline") -> dict:
        return self._call("GET", "/api/leaderboard",
                          params={"phase": phase, "protocol": protocol}).json()

    def quota(self, phase: str) -> dict:
        return self._call("GET", f"/api/phases/{phase}/quota").json()

    def download(self, split: str, out: str | Path, accept_license: bool = False,
                 progress: Callable[[str, int, int], None] | None = None) -> list[Path]:
        """Download every file of ``split`` into ``out``: files already there with the
        right SHA-256 are kept, partial ones (``.part``) resumed with range requests,
        and each file is verified before it is renamed into place."""
        out = Path(out)
        lic = self._call("GET", f"/api/splits/{split}/license").json()
        if not lic["accepted"]:
            if not accept_license:
                raise ClientError(f"split {split!r} has a license to accept first; read it "
                                  f"(GET {self.server}/api/splits/{split}/license) and pass "
                                  f"--accept-license:\n\n{lic['license']}")
            self._call("POST", f"/api/splits/{split}/license")
        manifest = self._call("GET", f"/api/splits/{split}/manifest").json()
        if not manifest.get("files"):
            raise ClientError(f"split {split!r} lists no files on {self.server}: nothing was "
                              "downloaded")
        paths = []
        for entry in manifest["files"]:
            rel = Path(entry["path"])
            if rel.is_absolute() or ".." in rel.parts:
                raise ClientError(f"the server's manifest names an unsafe path {rel}")
            target = out / rel
            paths.append(target)
            if target.is_file() and sha256_file(target) == entry["sha256"]:
                continue
            self._fetch(split, entry, target, progress)
        record_download(out, split, manifest["files"], self.server)
        return paths

    def _fetch(self, split: str, entry: dict, target: Path, progress) -> None:
        import httpx

        target.parent.mkdir(parents=True, exist_ok=True)
        part = target.with_name(target.name + ".part")
        for _ in range(3):
            have = part.stat().st_size if part.exists() else 0
            if have > entry["size"]:
                part.unlink()
                have = 0
            if have < entry["size"]:
                headers = {"Range": f"bytes={have}-"} if have else {}
                try:
                    with self._http.stream("GET", f"/api/splits/{split}/files/{entry['path']}",
                                           headers=headers) as r:
                        if r.status_code >= 400:
                            r.read()
                            raise ClientError(f"GET {entry['path']}: HTTP {r.status_code}: "
                                              f"{r.text[:300]}", r.status_code)
                        mode = "ab" if r.status_code == 206 else "wb"
                        with open(part, mode) as fh:
                            done = have if mode == "ab" else 0
                            for chunk in r.iter_bytes(CHUNK):
                                fh.write(chunk)
                                done += len(chunk)
                                if progress:
                                    progress(entry["path"], done, entry["size"])
                except httpx.HTTPError:
                    continue  # resume from what arrived
            if sha256_file(part) == entry["sha256"]:
                os.replace(part, target)
                return
            part.unlink()
        raise ClientError(f"{entry['path']}: the download does not match its SHA-256 "
                          f"{entry['sha256'][:12]}... after 3 tries")


def record_download(out: str | Path, package: str, files: list[dict], server: str) -> None:
    """Make a download folder usable by every ``--data`` command: ``splits.json`` gets
    the split the download holds (its sequence names, from the ``sequences/`` files of
    a split or the inputs files of a ``<split>-inputs`` package; other splits already
    downloaded there are kept) and ``manifest.json`` every downloaded file with its
    size, SHA-256 and split. Both are written atomically."""
    import json

    from benchmark.inputs import INPUTS_DIR, SUFFIX
    from core.atomic_io import atomic_write_json

    out = Path(out)
    split = package[:-len(SUFFIX)] if package.endswith(SUFFIX) else package
    under = f"{INPUTS_DIR}/{split}/" if package.endswith(SUFFIX) else "sequences/"
    names = sorted(Path(e["path"]).stem for e in files
                   if e["path"].startswith(under) and e["path"].endswith(".npz")
                   and "/" not in e["path"][len(under):])

    def load(name: str) -> dict:
        try:
            doc = json.loads((out / name).read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return {}
        return doc if isinstance(doc, dict) else {}

    splits = load("splits.json")
    splits[split] = names
    origin = splits.get("downloaded") if isinstance(splits.get("downloaded"), dict) else {}
    splits["downloaded"] = {**origin, package: {"server": server, "files": len(files)}}
    atomic_write_json(out / "splits.json", splits)
    manifest = load("manifest.json")
    entries = {e["path"]: e for e in manifest.get("files", []) if isinstance(e, dict)
               and "path" in e}
    for e in files:
        entries[e["path"]] = {"path": e["path"], "size": int(e["size"]),
                              "sha256": e["sha256"], "split": split}
    atomic_write_json(out / "manifest.json", {"files": [entries[k] for k in sorted(entries)]})


def _seconds(retry_after: str | None, default: float = 5.0) -> float:
    """A ``Retry-After`` header in seconds (an HTTP date or garbage: the default)."""
    try:
        return max(0.0, float(retry_after))
    except (TypeError, ValueError):
        return default
