"""The HTTP API and the leaderboard page (FastAPI).

``create_app(settings)`` builds the application; ``forcekit serve`` runs it
with uvicorn beside scoring workers. Routes (``/docs`` shows the schema):

- ``GET /api/health``, ``GET /api/phases``, ``GET /api/leaderboard``, ``GET /leaderboard``:
  public.
- ``POST /api/submissions`` (scope submit): the .npz as the request body.
- ``GET /api/submissions``, ``GET /api/submissions/{id}``, ``GET /api/phases/{name}/quota``
  (scope read): a team sees only its own submissions.
- ``GET /api/splits``, ``GET|POST /api/splits/{name}/license``,
  ``GET /api/splits/{name}/manifest``, ``GET /api/splits/{name}/files/{path}``
  (scope download; the license accepted first; HTTP range requests).
"""

# no "from __future__ import annotations": FastAPI reads the routes' annotations at run time


import dataclasses
import html
import json
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

from benchmark.client import FILENAME_HEADER
from benchmark.server import leaderboard, player, queue, views
from benchmark.server.auth import AuthError, authenticate
from benchmark.server.db import Database
from benchmark.server.downloads import resolve, split_files
from benchmark.server.models import (
    DownloadSplit,
    Job,
    LicenseAcceptance,
    Phase,
    Score,
    Submission,
    User,
)
from benchmark.server.quotas import quota_of
from benchmark.server.settings import ServerSettings
from benchmark.server.submissions import (
    UploadError,
    UploadSlots,
    check,
    clean_incoming,
    find_duplicate,
    quota_error,
    receive,
    store,
    upload_name,
)
from core.optional import require

MAX_TEXT = 300
CHECK_RETRY_S = 5
SETTINGS_ENV = "FORCEKIT_SERVER_SETTINGS"
"""Set by ``forcekit serve --api-workers N`` for the API processes it starts."""


def app_from_environment():
    """The app for an API process that ``forcekit serve --api-workers N`` started: its
    settings come as JSON in ``$FORCEKIT_SERVER_SETTINGS`` (read when the process builds
    the app, not at import)."""
    import os

    from core.errors import ConfigError

    raw = os.environ.get(SETTINGS_ENV)
    if not raw:
        raise ConfigError(f"${SETTINGS_ENV} is not set (start API processes with forcekit "
                          "serve --api-workers N)")
    doc = json.loads(raw)
    fields = {f.name for f in dataclasses.fields(ServerSettings)}
    for key in ("state", "data"):
        doc[key] = Path(doc[key])
    return create_app(ServerSettings(**{k: v for k, v in doc.items() if k in fields}),
                      warm=True)


def create_app(settings: ServerSettings, db: Database | None = None, warm: bool = False):
    """The application. ``warm``: load what checking a submission needs (each phase's
    expected sequences and frame counts, the body model's size) in a background thread
    at once, so that the first uploads do not pay for it."""
    require("fastapi", "the benchmark server", "forcekit[server]")
    from fastapi import Depends, FastAPI, Header, HTTPException, Query, Request
    from fastapi import Path as PathParam
    from fastapi.concurrency import run_in_threadpool
    from fastapi.responses import (
        FileResponse,
        HTMLResponse,
        JSONResponse,
        RedirectResponse,
        Response,
    )
    from sqlalchemy import func, select

    db = db or Database(settings.database_url)
    clean_incoming(settings)
    Path(settings.uploads).mkdir(parents=True, exist_ok=True)
    app = FastAPI(title="forcekit benchmark server", version="1",
                  description="Submissions, scoring queue, leaderboard and downloads of the "
                  "forcekit (FORCE) benchmark.")
    app.state.db, app.state.settings = db, settings
    commit_key = views.commitment_key(settings.state)
    targets: dict[tuple[str, str], dict[str, int]] = {}
    lock = threading.Lock()

    def expected(split: str, protocol: str) -> dict[str, int]:
        """Names and frame counts a submission for ``split`` / ``protocol`` must have."""
        from benchmark.data import Dataset
        from benchmark.scoring import protocol_targets

        with lock:
            if (split, protocol) not in targets:
                targets[(split, protocol)] = protocol_targets(Dataset(settings.data),
                                                              protocol, split)[1]
            return targets[(split, protocol)]

    betas: list[int] = []

    def num_betas() -> int:
        """Shape coefficients of the served dataset's body model."""
        from benchmark.data import Dataset
        from benchmark.scoring import dataset_num_betas

        with lock:
            if not betas:
                betas.append(dataset_num_betas(Dataset(settings.data)))
            return betas[0]

    def hidden_splits() -> set[str]:
        with db.read() as s:
            return set(s.scalars(select(Phase.split).where(Phase.hidden.is_(True))))

    @app.exception_handler(UploadError)
    async def _upload_error(_request, exc: UploadError):
        body = {"detail": exc.message, "problems": exc.problems}
        if exc.quota is not None:
            body["quota"] = exc.quota.as_dict()
        return JSONResponse(body, status_code=exc.status, headers=exc.headers)

    def caller(scope: str):
        def dep(authorization: Annotated[str | None, Header()] = None
                ) -> tuple[User, int]:
            with db.read() as s:
                try:
                    user, token = authenticate(s, authorization, scope)
                except AuthError as exc:
                    raise HTTPException(exc.status, exc.message,
                                        headers={"WWW-Authenticate": "Bearer"}) from exc
                s.expunge(user)
                return user, token.id
        return dep

    def auth(scope: str):
        inner = caller(scope)

        def dep(authorization: Annotated[str | None, Header()] = None) -> User:
            return inner(authorization)[0]
        return dep

    checks = threading.BoundedSemaphore(max(1, settings.max_concurrent_checks))

    @contextmanager
    def check_slot():
        """One of the value-check slots, or 503: value checks hold arrays in memory."""
        if not checks.acquire(blocking=False):
            raise UploadError(503, "the server is checking as many submissions as it can; "
                              "send it again shortly",
                              headers={"Retry-After": str(CHECK_RETRY_S)})
        try:
            yield
        finally:
            checks.release()
    uploads = UploadSlots(settings.max_uploads_per_token)

    def phase_named(s, name: str) -> Phase:
        phase = s.scalar(select(Phase).where(Phase.name == name))
        if phase is None:
            known = ", ".join(s.scalars(select(Phase.name))) or "none"
            raise HTTPException(404, f"no phase {name!r} (phases: {known})")
        return phase

    # ----------------------------------------------------------------- public
    @app.get("/api/health")
    def health() -> dict:
        with db.read() as s:
            queued = s.scalar(select(func.count()).select_from(Job)
                              .where(Job.state == "queued"))
        return {"status": "ok", "queued_jobs": queued}

    @app.get("/api/phases")
    def phases() -> list[dict]:
        with db.read() as s:
            return [{"name": p.name, "split": p.split, "hidden": p.hidden,
                     "daily_quota": p.daily_quota, "total_quota": p.total_quota,
                     "description": p.description}
                    for p in s.scalars(select(Phase).order_by(Phase.id))]

    Protocol = Annotated[str, Query(pattern="^(offline|online)$")]

    boards = leaderboard.Cache(db, commit_key, settings.leaderboard_refresh_s)
    app.add_middleware(leaderboard.FastPath, cache=boards)

    def board(phase: str, protocol: str) -> leaderboard.Board:
        b = boards.get(phase, protocol)
        if b is None:
            with db.read() as s:
                phase_named(s, phase)  # 404 naming the phases there are
        return b

    def cached(body: bytes, etag: str, media: str, if_none_match: str | None) -> Response:
        headers = {"ETag": etag, "Cache-Control": "no-cache"}
        if if_none_match and etag in (t.strip() for t in if_none_match.split(",")):
            return Response(status_code=304, headers=headers)
        return Response(body, media_type=media, headers=headers)

    @app.get("/api/leaderboard", responses={200: {"content": {"application/json": {}}}})
    def leaderboard_json(phase: Annotated[str, Query(max_length=50)] = "test",
                         protocol: Protocol = "offline",
                         if_none_match: Annotated[str | None, Header()] = None):
        """Ranked entries with full-precision scores, from rendered bytes with an ETag
        (304 on a match)."""
        b = board(phase, protocol)
        return cached(b.json, b.etag, "application/json", if_none_match)

    @app.get("/leaderboard", response_class=HTMLResponse)
    def leaderboard_page(phase: Annotated[str, Query(max_length=50)] = "test",
                         protocol: Protocol = "offline",
                         sort: Annotated[str | None, Query(max_length=50)] = None,
                         order: Annotated[str | None, Query(pattern="^(asc|desc)$")] = None,
                         if_none_match: Annotated[str | None, Header()] = None):
        body, etag = board(phase, protocol).page(sort, order)
        return cached(body, etag, "text/html; charset=utf-8", if_none_match)

    @app.get("/", include_in_schema=False)
    def root():
        return RedirectResponse("/leaderboard")

    # ------------------------------------------------------------ submissions
    @app.post("/api/submissions", status_code=201, openapi_extra={"requestBody": {
        "required": True, "content": {"application/octet-stream": {
            "schema": {"type": "string", "format": "binary"}}}}})
    async def submit(request: Request,
                     who: Annotated[tuple[User, int], Depends(caller("submit"))],
                     phase: Annotated[str, Query(max_length=50)],
                     method: Annotated[str | None, Query(max_length=100)] = None,
                     paper_url: Annotated[str, Query(max_length=MAX_TEXT)] = "",
                     code_url: Annotated[str, Query(max_length=MAX_TEXT)] = "",
                     anonymous: bool = False):
        """Upload a submission .npz as the request body (streamed; size-capped; a body
        that arrives too slowly is dropped)."""
        user, token_id = who

        def before() -> tuple[Phase, object]:
            with db.read() as s:
                p = phase_named(s, phase)
                s.expunge(p)
                return p, quota_of(s, p, user.team_id)

        # the database and the checker run in the thread pool: the event loop only moves
        # bytes, so the leaderboard and other uploads never wait on them
        p, quota = await run_in_threadpool(before)
        if not quota.available:
            raise quota_error(quota)
        declared = request.headers.get("content-length")
        with uploads.slot(token_id):
            upload = await receive(request.stream(), settings,
                                   int(declared) if declared and declared.isdigit() else None)
        upload.name = upload_name(request.headers.get(FILENAME_HEADER))

        def checked_and_stored() -> tuple[Submission, bool]:
            with db.read() as s:
                dup = find_duplicate(s, user.team_id, p.id, upload.sha256)
            if dup is not None:
                return dup, True
            meta = check(upload, settings, lambda proto: expected(p.split, proto),
                         num_betas(), check_slot)
            fields = {"method": (method or meta.get("method") or "unnamed")[:100],
                      "protocol": meta["protocol"], "paper_url": _url(paper_url),
                      "code_url": _url(code_url), "anonymous": anonymous}
            return store(db, settings, upload, user.id, p.id, fields)

        def after(sub: Submission, duplicate: bool) -> dict:
            body = _submission_view(sub)
            body["duplicate"] = duplicate
            with db.read() as s:
                body["queue_position"] = queue.position(s, sub.id)
                body["quota"] = quota_of(s, p, user.team_id).as_dict()
            return body

        try:
            sub, duplicate = await run_in_threadpool(checked_and_stored)
        finally:
            upload.path.unlink(missing_ok=True)
        body = await run_in_threadpool(after, sub, duplicate)
        return JSONResponse(body, status_code=200 if duplicate else 201)

    @app.get("/api/submissions")
    def my_submissions(user: Annotated[User, Depends(auth("read"))]) -> list[dict]:
        with db.read() as s:
            subs = s.scalars(select(Submission).where(Submission.team_id == user.team_id)
                             .order_by(Submission.id))
            return [_submission_view(x) for x in subs]

    @app.get("/api/submissions/{submission_id}")
    def submission_status(submission_id: Annotated[int, PathParam(ge=1, le=2**31 - 1)],
                          user: Annotated[User, Depends(auth("read"))]
                          ) -> dict:
        with db.read() as s:
            sub = s.get(Submission, submission_id)
            if sub is None or (sub.team_id != user.team_id and not user.is_admin
                               and not sub.baseline):
                raise HTTPException(404, f"no submission {submission_id} of your team")
            body = _submission_view(sub)
            body["queue_position"] = queue.position(s, sub.id)
            job = s.scalar(select(Job).where(Job.submission_id == sub.id)
                           .order_by(Job.id.desc()))
            body["attempts"] = job.attempts if job else 0
            phase = s.get(Phase, sub.phase_id)
            scores = list(s.scalars(select(Score).where(Score.submission_id == sub.id)
                                    .order_by(Score.version)))
            body["scores"] = views.public_scores(scores[-1].values if scores else None,
                                                 sub.protocol, phase.hidden)
            body["score_versions"] = [
                {"version": x.version, "scorer_version": x.scorer_version,
                 **views.ground_truth_fields(commit_key, x.gt_sha256, phase.hidden),
                 "settings": x.settings, "seconds": x.seconds,
                 "source": x.source, "created_at": x.created_at.isoformat() + "Z"}
                for x in scores]
            body["phase"] = phase.name
        return body

    @app.get("/api/phases/{name}/quota")
    def phase_quota(name: str, user: Annotated[User, Depends(auth("read"))]
                    ) -> dict:
        with db.read() as s:
            return quota_of(s, phase_named(s, name), user.team_id).as_dict()

    # -------------------------------------------------------------- downloads
    def offered(name: str) -> tuple[DownloadSplit, list[dict]]:
        if name in hidden_splits():
            raise HTTPException(403, f"split {name!r} is scored in a hidden phase and is "
                                "never served")
        with db.read() as s:
            row = s.scalar(select(DownloadSplit).where(DownloadSplit.name == name))
        if row is None:
            raise HTTPException(404, f"no downloadable split {name!r}")
        from benchmark.inputs import package_files

        files = package_files(settings.data, name)  # a hidden split's inputs package
        return row, files if files is not None else split_files(settings.data, name)

    def accepted(user: User, row: DownloadSplit) -> bool:
        with db.read() as s:
            return s.scalar(select(LicenseAcceptance).where(
                LicenseAcceptance.user_id == user.id, LicenseAcceptance.split_id == row.id,
                LicenseAcceptance.license_sha256 == row.license_sha256)) is not None

    @app.get("/api/splits")
    def splits(user: Annotated[User, Depends(auth("download"))]) -> list[dict]:
        with db.read() as s:
            rows = list(s.scalars(select(DownloadSplit).order_by(DownloadSplit.id)))
        hidden = hidden_splits()
        return [{"name": r.name, "license_sha256": r.license_sha256,
                 "license_accepted": accepted(user, r)} for r in rows if r.name not in hidden]

    @app.get("/api/splits/{name}/license")
    def license_text(name: str, user: Annotated[User, Depends(auth("download"))]) -> dict:
        row, _ = offered(name)
        return {"split": name, "license": row.license_text,
                "license_sha256": row.license_sha256, "accepted": accepted(user, row)}

    @app.post("/api/splits/{name}/license")
    def accept_license(name: str, user: Annotated[User, Depends(auth("download"))]) -> dict:
        row, _ = offered(name)
        if not accepted(user, row):
            with db.write() as s:
                s.add(LicenseAcceptance(user_id=user.id, split_id=row.id,
                                        license_sha256=row.license_sha256))
        return {"split": name, "accepted": True, "license_sha256": row.license_sha256}

    def need_license(user: User, row: DownloadSplit) -> None:
        if not accepted(user, row):
            raise HTTPException(403, f"accept the license of split {row.name!r} first "
                                f"(POST /api/splits/{row.name}/license)")

    @app.get("/api/splits/{name}/manifest")
    def manifest(name: str, user: Annotated[User, Depends(auth("download"))]) -> dict:
        row, files = offered(name)
        need_license(user, row)
        return {"split": name, "files": files, "bytes": sum(f["size"] for f in files)}

    @app.get("/api/splits/{name}/files/{path:path}")
    def download(name: str, path: str, user: Annotated[User, Depends(auth("download"))]):
        row, files = offered(name)
        need_license(user, row)
        target = resolve(settings.data, files, path)
        if target is None:
            raise HTTPException(404, f"split {name!r} offers no file {path[:100]!r} (see its "
                                "manifest)")
        entry = next(f for f in files if f["path"] == path)
        return FileResponse(target, filename=Path(path).name,
                            headers={"X-Checksum-SHA256": entry["sha256"]})

    # -------------------------------------------------- the sequence player pages
    @app.get("/splits", response_class=HTMLResponse, include_in_schema=False)
    def splits_page():
        with db.read() as s:
            names = [r.name for r in s.scalars(select(DownloadSplit).order_by(DownloadSplit.id))]
        hidden = hidden_splits()
        items = "".join(f'<li><a href="/splits/{html.escape(n)}">{html.escape(n)}</a></li>'
                        for n in names if n not in hidden)
        return HTMLResponse('<!doctype html><html lang="en"><head><meta charset="utf-8">'
                            "<title>forcekit: public splits</title></head><body><h1>Public "
                            f'splits</h1><ul id="splits">{items}</ul><p><a href="/leaderboard">'
                            "Leaderboard</a></p></body></html>")

    @app.get("/splits/{name}", response_class=HTMLResponse, include_in_schema=False)
    def split_page(name: str):
        _, files = offered(name)
        return HTMLResponse(player.index_page(name, player.playable(files)))

    @app.get("/splits/{name}/sequences/{seq}", response_class=HTMLResponse,
             include_in_schema=False)
    def sequence_page(name: str, seq: str):
        _, files = offered(name)
        if seq not in player.playable(files):
            raise HTTPException(404, f"split {name!r} offers no sequence {seq[:100]!r}")
        return HTMLResponse(player.player_page(name, seq))

    @app.get("/api/splits/{name}/sequences/{seq}/player")
    def sequence_player(name: str, seq: str,
                        user: Annotated[User, Depends(auth("download"))]) -> dict:
        row, files = offered(name)
        need_license(user, row)
        data = player.player_data(settings.data, files, seq)
        if data is None:
            raise HTTPException(404, f"split {name!r} offers no sequence {seq[:100]!r}")
        return data

    def warm_up() -> None:
        import logging

        try:
            num_betas()
            with db.read() as s:
                splits = set(s.scalars(select(Phase.split)))
            for split in splits:
                for protocol in ("offline", "online"):
                    expected(split, protocol)
        except Exception:  # noqa: BLE001 - a cold start only costs the first upload time
            logging.getLogger("forcekit.server").exception("warm-up failed")

    if warm:
        threading.Thread(target=warm_up, name="warm-up", daemon=True).start()

    from benchmark.server.requestlog import RequestLog

    app.add_middleware(RequestLog)  # outermost: every answer is logged, the fast path's too
    return app


def _url(u: str) -> str:
    return u if u.startswith(("https://", "http://")) else ""


def _submission_view(sub: Submission) -> dict:
    return {"id": sub.id, "method": sub.method, "protocol": sub.protocol, "state": sub.state,
            "reason": sub.reason, "refunded": sub.refunded, "sha256": sub.sha256,
            "size_bytes": sub.size_bytes, "anonymous": sub.anonymous, "baseline": sub.baseline,
            "created_at": sub.created_at.isoformat(timespec="seconds") + "Z"}
