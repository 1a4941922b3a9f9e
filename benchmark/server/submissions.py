"""Receiving a submission: stream to a temp file under a size cap, inspect and check
it, then store it and queue it in one transaction (idempotent on content hash).

Nothing is stored until every check passed: the upload is written to
``<state>/incoming/<pid>-<random>.part`` and moved into
``<state>/submissions/<sha256>.npz`` only when the database row is made, so a
server killed mid-upload leaves at most a ``.part`` file that the next start
removes.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from benchmark.server import queue
from benchmark.server.models import Phase, Submission, Team, User
from benchmark.server.quotas import Quota, quota_of
from benchmark.server.settings import ServerSettings
from core.errors import SchemaError

CHUNK = 1 << 20


class UploadError(Exception):
    """An upload refused: HTTP status, message, and the checker's problems if any."""

    def __init__(self, status: int, message: str, problems: list[str] | None = None,
                 headers: dict | None = None, quota: Quota | None = None):
        super().__init__(message)
        self.status, self.message = status, message
        self.problems = problems or []
        self.headers = headers or {}
        self.quota = quota


@dataclass
class Upload:
    path: Path
    sha256: str
    size: int
    meta: dict = field(default_factory=dict)
    name: str = "the upload"
    """the client's name for the file (:func:`upload_name`), for messages"""


def incoming_path(settings: ServerSettings) -> Path:
    d = Path(settings.incoming)
    d.mkdir(parents=True, exist_ok=True)
    return d / f"{os.getpid()}-{uuid.uuid4().hex}.part"


def clean_incoming(settings: ServerSettings) -> int:
    """Remove ``.part`` files of API processes that are no longer running."""
    d = Path(settings.incoming)
    removed = 0
    for p in d.glob("*.part") if d.is_dir() else ():
        try:
            pid = int(p.name.split("-", 1)[0])
            os.kill(pid, 0)
            alive = pid != os.getpid()  # a file of our own pid is a reused, stale pid
        except (ValueError, ProcessLookupError):
            alive = False
        except PermissionError:
            alive = True
        if not alive:
            p.unlink(missing_ok=True)
            removed += 1
    return removed


class UploadSlots:
    """At most ``per_token`` uploads in flight per API token (in this API process)."""

    def __init__(self, per_token: int):
        import threading

        self.per_token = max(1, int(per_token))
        self._lock = threading.Lock()
        self._busy: dict[int, int] = {}

    @contextmanager
    def slot(self, token_id: int):
        with self._lock:
            if self._busy.get(token_id, 0) >= self.per_token:
                raise UploadError(429, f"this token already has {self.per_token} upload(s) in "
                                  "flight; wait for one to finish",
                                  headers={"Retry-After": "10"})
            self._busy[token_id] = self._busy.get(token_id, 0) + 1
        try:
            yield
        finally:
            with self._lock:
                self._busy[token_id] -= 1
                if not self._busy[token_id]:
                    del self._busy[token_id]


async def receive(stream, settings: ServerSettings, declared: int | None) -> Upload:
    """Write the request body to a temp file, hashing it; 413 past the size cap, 408
    (and the ``.part`` removed) when the body stalls for ``upload_idle_s`` or falls
    behind ``upload_min_rate_kbs`` once ``upload_grace_s`` have passed."""
    import asyncio

    cap = int(settings.max_upload_mb * 2**20)
    if declared is not None and declared > cap:
        raise UploadError(413, f"upload of {declared} bytes is over the "
                          f"{settings.max_upload_mb:g} MB limit")
    rate = max(1.0, settings.upload_min_rate_kbs * 1024.0)
    path = incoming_path(settings)
    h, size = hashlib.sha256(), 0
    start = time.monotonic()
    chunks = stream.__aiter__()
    try:
        with open(path, "wb") as fh:
            while True:
                # the next chunk must come within the idle limit and in time for the rate
                due = settings.upload_grace_s + size / rate - (time.monotonic() - start)
                wait = min(settings.upload_idle_s, max(due, 0.0))
                try:
                    chunk = await asyncio.wait_for(chunks.__anext__(), timeout=wait)
                except StopAsyncIteration:
                    break
                except TimeoutError:
                    raise UploadError(408, f"the upload stalled or came slower than "
                                      f"{settings.upload_min_rate_kbs:g} KiB/s after "
                                      f"{size} bytes in {time.monotonic() - start:.0f} s; "
                                      "the connection is closed",
                                      headers={"Connection": "close"}) from None
                size += len(chunk)
                if size > cap:
                    raise UploadError(413, f"upload is over the {settings.max_upload_mb:g} MB "
                                      "limit")
                h.update(chunk)
                fh.write(chunk)
        if size == 0:
            raise UploadError(400, "empty upload: send the submission .npz as the body")
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    return Upload(path, h.hexdigest(), size)


def upload_name(header: str | None) -> str:
    """The uploaded file's name for messages, from the ``FILENAME_HEADER``: its last
    path part, only letters, digits and ``. _ - + ( )`` kept, at most 80 characters;
    ``the upload`` when the client sent none (or nothing usable)."""
    import re
    from urllib.parse import unquote

    name = unquote(header or "")[-400:].replace("\\", "/").rsplit("/", 1)[-1]
    name = re.sub(r"[^A-Za-z0-9._+()-]", "", name).lstrip(".")[:80]
    return name or "the upload"


def check(upload: Upload, settings: ServerSettings, expected_of,
          num_betas: int | None = None, gate=contextlib.nullcontext) -> dict:
    """Check the upload headers first, then values one array at a time
    (:func:`benchmark.checker.check_file`); its ``meta/*`` strings on success.

    expected_of : ``protocol -> {name: frames}`` of the phase's split
    num_betas : shape coefficients of the dataset's body model
    gate : entered around the value checks (see :func:`benchmark.checker.check_file`)
    """
    from benchmark.checker import check_file

    limit = int(settings.max_unpacked_mb * 2**20)
    meta, errors = check_file(upload.path, expected_of, None, limit, num_betas, gate)
    if errors:
        raise UploadError(422, f"{upload.name} has {len(errors)} problem(s)",
                          [_public(e, upload.name) for e in errors[:50]])
    return meta


def _public(err: SchemaError, name: str = "the upload") -> str:
    """A checker problem naming the uploaded file (not the server's temp path)."""
    where = name + (f": key '{err.key}'" if err.key is not None else "")
    if err.frame is not None:
        where += f", frame {err.frame}"
    return f"{where}: expected {err.expected}, found {err.actual}"


def find_duplicate(session, team_id: int, phase_id: int, sha256: str) -> Submission | None:
    from sqlalchemy import select

    return session.scalar(select(Submission).where(
        Submission.team_id == team_id, Submission.phase_id == phase_id,
        Submission.sha256 == sha256))


def store(db, settings: ServerSettings, upload: Upload, user_id: int, phase_id: int,
          fields: dict) -> tuple[Submission, bool]:
    """Count the quota, move the file into place and insert the submission and its job
    in one transaction. Returns ``(submission, duplicate)``."""
    from sqlalchemy import select
    from sqlalchemy.exc import IntegrityError

    final = Path(settings.uploads) / f"{upload.sha256}.npz"
    final.parent.mkdir(parents=True, exist_ok=True)
    try:
        with db.write() as s:
            user = s.get(User, user_id)
            # serialise this team's submissions (SQLite: the IMMEDIATE transaction does)
            s.scalar(select(Team).where(Team.id == user.team_id).with_for_update())
            phase = s.get(Phase, phase_id)
            dup = find_duplicate(s, user.team_id, phase.id, upload.sha256)
            if dup is not None:
                return dup, True
            quota = quota_of(s, phase, user.team_id)
            if not quota.available:
                raise quota_error(quota)
            sub = Submission(team_id=user.team_id, user_id=user.id, phase_id=phase.id,
                             sha256=upload.sha256, size_bytes=upload.size,
                             stored_name=final.name, **fields)
            s.add(sub)
            s.flush()
            queue.enqueue(s, sub, settings.max_attempts)
            os.replace(upload.path, final)  # the row commits only after the file is there
        return sub, False
    except IntegrityError:  # the same file raced in from another request
        with db.read() as s:
            user = s.get(User, user_id)
            return find_duplicate(s, user.team_id, phase_id, upload.sha256), True
    finally:
        upload.path.unlink(missing_ok=True)


def quota_error(quota: Quota) -> UploadError:
    d = quota.as_dict()
    if d["exhausted"]:
        return UploadError(429, f"the total quota of {quota.total_quota} submissions for this "
                           "phase is used up", quota=quota)
    from benchmark.server.models import utcnow

    wait = int((quota.next_slot_at - utcnow()).total_seconds()) + 1
    return UploadError(429, f"the daily quota of {quota.daily_quota} is used up; the next slot "
                       f"opens at {d['next_slot_at']}", headers={"Retry-After": str(wait)},
                       quota=quota)
