"""Leaderboard entries (JSON) and the server-rendered HTML page with its chart."""

from __future__ import annotations

import asyncio
import html
import json
from dataclasses import dataclass, field
from urllib.parse import urlencode

from benchmark import registry
from benchmark.registry import Metric
from benchmark.server import views
from benchmark.server.models import Phase, Score, Submission, Team

METRICS = {p: registry.leaderboard(p) for p in ("offline", "online")}
"""Columns per protocol (from :mod:`benchmark.registry`); the first is the default ranking."""
DISPLAY_DECIMALS = 2


def entries(session, phase: Phase, protocol: str, commit_key: bytes = b"") -> list[dict]:
    """Every scored submission of ``phase`` / ``protocol`` with its latest score version,
    ranked by the protocol's first metric. A hidden phase shows the ground truth's
    commitment (:mod:`benchmark.server.views`), a public one its SHA-256."""
    from sqlalchemy import func, select

    latest = (select(Score.submission_id, func.max(Score.version).label("v"))
              .group_by(Score.submission_id).subquery())
    rows = session.execute(
        select(Submission, Score, Team.name)
        .join(latest, latest.c.submission_id == Submission.id)
        .join(Score, (Score.submission_id == Submission.id) & (Score.version == latest.c.v))
        .join(Team, Team.id == Submission.team_id)
        .where(Submission.phase_id == phase.id, Submission.protocol == protocol,
               Submission.state == "scored")).all()
    out = []
    for sub, score, team in rows:
        bound = (score.settings or {}).get("bound")
        kind = "bound" if bound else "baseline" if sub.baseline else \
            "anonymous" if sub.anonymous else "method"
        out.append({
            "id": sub.id, "method": sub.method, "team": None if sub.anonymous else team,
            "kind": kind, "bound": bound, "paper_url": sub.paper_url, "code_url": sub.code_url,
            "submitted_at": sub.created_at.isoformat(timespec="seconds") + "Z",
            "score_version": score.version, "scorer_version": score.scorer_version,
            **views.ground_truth_fields(commit_key, score.gt_sha256, phase.hidden),
            "source": score.source,
            "scores": {m.key: score.values.get(m.key) for m in METRICS[protocol]},
        })
    return sort_entries(out, protocol, METRICS[protocol][0].key)


def stamp(session, phase: Phase) -> tuple:
    """A cheap fingerprint of everything :func:`entries` reads for ``phase``: it changes
    whenever a score is added or a submission of the phase changes state."""
    from sqlalchemy import func, select

    scores = session.execute(select(func.count(Score.id), func.max(Score.id))
                             .join(Submission, Submission.id == Score.submission_id)
                             .where(Submission.phase_id == phase.id)).one()
    subs = session.execute(select(func.count(Submission.id), func.max(Submission.updated_at))
                           .where(Submission.phase_id == phase.id)).one()
    return (phase.id, phase.split, phase.hidden, *scores, *subs)


def _etag(body: bytes) -> str:
    import hashlib

    return '"' + hashlib.sha256(body).hexdigest()[:32] + '"'


@dataclass
class Board:
    """One leaderboard, rendered once: its entries, the JSON document and its ETag, and
    the HTML page per (sort, order), each with its ETag."""

    stamp: tuple
    phase: Phase
    phases: list[Phase]
    protocol: str
    rows: list[dict]
    json: bytes
    etag: str
    checked: float
    pages: dict = field(default_factory=dict)

    def page(self, sort: str | None, order: str | None) -> tuple[bytes, str]:
        """The HTML page sorted by ``sort`` / ``order`` and its ETag."""
        key = next((m.key for m in METRICS[self.protocol] if m.key == sort),
                   METRICS[self.protocol][0].key)
        order = order if order in ("asc", "desc") else None
        hit = self.pages.get((key, order))
        if hit is None:
            rows = sort_entries(self.rows, self.protocol, key, order)
            body = render_page(self.phase, self.phases, self.protocol, rows, key,
                               order).encode()
            hit = self.pages[(key, order)] = (body, _etag(body))
        return hit


class Cache:
    """Leaderboards by (phase, protocol), answered from rendered bytes.

    A board is re-validated against the database's :func:`stamp` at most every
    ``refresh_s`` seconds (0: on every request) and rebuilt only when the stamp
    changed; the stamp is read from the database, so several API processes stay
    consistent within ``refresh_s``."""

    def __init__(self, db, commit_key: bytes = b"", refresh_s: float = 1.0):
        import threading

        self.db, self.commit_key, self.refresh_s = db, commit_key, refresh_s
        self._lock = threading.Lock()
        self._store: dict[tuple[str, str], Board] = {}

    def fresh(self, phase: str, protocol: str) -> Board | None:
        """The cached board if it was checked less than ``refresh_s`` ago (no database
        access: what the fast path answers from)."""
        import time

        hit = self._store.get((phase, protocol))
        if hit is not None and time.monotonic() - hit.checked < self.refresh_s:
            return hit
        return None

    def peek(self, phase: str, protocol: str) -> Board | None:
        """The cached board however old (``None`` if there is none yet)."""
        return self._store.get((phase, protocol))

    def get(self, phase: str, protocol: str) -> Board | None:
        """The board of ``phase`` / ``protocol`` (``None``: no such phase)."""
        import time

        from sqlalchemy import select

        hit = self.fresh(phase, protocol)
        if hit is not None:
            return hit
        with self.db.read() as s:
            p = s.scalar(select(Phase).where(Phase.name == phase))
            if p is None:
                return None
            phases = list(s.scalars(select(Phase).order_by(Phase.id)))
            now = (stamp(s, p), tuple((x.id, x.name) for x in phases))
            with self._lock:
                hit = self._store.get((phase, protocol))
            if hit is not None and hit.stamp == now:
                hit.checked = time.monotonic()
                return hit
            rows = entries(s, p, protocol, self.commit_key)
            s.expunge_all()
        doc = json.dumps({
            "phase": p.name, "split": p.split, "hidden": p.hidden, "protocol": protocol,
            "metrics": [{"key": m.key, "label": m.header, "lower_is_better": m.lower_is_better}
                        for m in METRICS[protocol]],
            "entries": rows}).encode()
        board = Board(now, p, phases, protocol, rows, doc, _etag(doc), time.monotonic())
        with self._lock:
            self._store[(phase, protocol)] = board
        return board


def sort_entries(rows: list[dict], protocol: str, key: str, order: str | None = None
                 ) -> list[dict]:
    """Sort by metric ``key`` (missing values last) and number the ranks."""
    metric = next((m for m in METRICS[protocol] if m.key == key), METRICS[protocol][0])
    descending = (order == "desc") if order in ("asc", "desc") else not metric.lower_is_better
    have = [r for r in rows if r["scores"].get(metric.key) is not None]
    missing = [r for r in rows if r["scores"].get(metric.key) is None]
    have.sort(key=lambda r: (r["scores"][metric.key], r["id"]), reverse=descending)
    ranked = have + sorted(missing, key=lambda r: r["id"])
    return [{**r, "rank": i + 1} for i, r in enumerate(ranked)]


def _fmt(v) -> str:
    return "–" if v is None else f"{v:.{DISPLAY_DECIMALS}f}"


def _chart(rows: list[dict], metric: Metric) -> str:
    """An inline SVG bar chart of ``metric`` per entry, coloured by kind."""
    vals = [(r, r["scores"].get(metric.key)) for r in rows]
    vals = [(r, v) for r, v in vals if v is not None][:30]
    if not vals:
        return "<p>No scores to chart yet.</p>"
    top = max(abs(v) for _, v in vals) or 1.0
    bar_h, label_w, width = 18, 220, 640
    h = bar_h * len(vals) + 30
    parts = [f'<svg class="chart" role="img" aria-label="{html.escape(metric.header)}" '
             f'width="{label_w + width + 80}" height="{h}">']
    for i, (r, v) in enumerate(vals):
        y = 5 + i * bar_h
        w = max(1.0, width * abs(v) / top)
        parts.append(f'<text x="{label_w - 6}" y="{y + 13}" text-anchor="end">'
                     f'{html.escape(r["method"][:32])}</text>'
                     f'<rect class="{r["kind"]}" x="{label_w}" y="{y + 2}" width="{w:.1f}" '
                     f'height="{bar_h - 4}"/><text x="{label_w + w + 4:.1f}" y="{y + 13}">'
                     f'{_fmt(v)}</text>')
    parts.append(f'<text x="{label_w}" y="{h - 4}" class="axis">{html.escape(metric.header)}'
                 f' ({"lower" if metric.lower_is_better else "higher"} is better)</text></svg>')
    return "".join(parts)


STYLE = """
body{font-family:system-ui,sans-serif;margin:2rem;color:#222}
table{border-collapse:collapse;margin:1rem 0}th,td{padding:.3rem .6rem;border-bottom:1px solid #ddd}
th a{color:inherit}td.num{text-align:right;font-variant-numeric:tabular-nums}
tr.baseline td,tr.bound td{color:#555}tr.bound{font-style:italic}
.tag{font-size:.75rem;padding:0 .3rem;border-radius:3px;background:#eee}
svg text{font-size:12px}rect.method{fill:#1f77b4}rect.baseline{fill:#999}
rect.anonymous{fill:#ff7f0e}rect.bound{fill:#2ca02c}
.legend span{display:inline-block;width:.8rem;height:.8rem;margin:0 .3rem 0 1rem}
nav a{margin-right:1rem}
"""


def render_page(phase: Phase, phases: list[Phase], protocol: str, rows: list[dict],
                sort: str, order: str | None) -> str:
    """The leaderboard page: table (sortable by any column), chart and legend."""
    metrics = METRICS[protocol]
    metric = next((m for m in metrics if m.key == sort), metrics[0])
    e = html.escape

    def link(**q) -> str:
        return "/leaderboard?" + urlencode({"phase": phase.name, "protocol": protocol, **q})

    nav = " ".join(f'<a href="/leaderboard?{urlencode({"phase": p.name, "protocol": pr})}">'
                   f'{e(p.name)} / {pr}</a>' for p in phases for pr in METRICS)
    head = "".join(
        f'<th><a href="{e(link(sort=m.key, order=_flip(m, metric, order)))}" '
        f'data-key="{m.key}">{e(m.header)}{_arrow(m, metric, order)}</a></th>' for m in metrics)
    body = []
    for r in rows:
        links = " ".join(f'<a href="{e(u)}" rel="nofollow">{t}</a>' for t, u in
                         (("paper", r["paper_url"]), ("code", r["code_url"]))
                         if u and u.startswith(("https://", "http://")))
        label = f'{r["bound"]} bound' if r["kind"] == "bound" else r["kind"]
        tag = "" if r["kind"] == "method" else f' <span class="tag">{label}</span>'
        cells = "".join(f'<td class="num" data-key="{m.key}">{_fmt(r["scores"].get(m.key))}'
                        "</td>" for m in metrics)
        body.append(f'<tr class="{r["kind"]}" data-id="{r["id"]}"><td>{r["rank"]}</td>'
                    f'<td class="method">{e(r["method"])}{tag}</td>'
                    f'<td>{e(r["team"] or "anonymous")}</td>{cells}<td>{links}</td>'
                    f'<td>v{r["score_version"]}</td></tr>')
    hidden = "hidden test split" if phase.hidden else "public ground truth"
    return f"""<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>forcekit leaderboard: {e(phase.name)} ({protocol})</title><style>{STYLE}</style></head>
<body><h1>forcekit benchmark: {e(phase.name)} phase, {protocol} protocol</h1>
<nav>{nav} <a href="/splits">data: play the public splits' sequences</a></nav>
<p>Split <code>{e(phase.split)}</code> ({hidden}). {len(rows)} entries, sorted by
{e(metric.header)}. Scores rounded to {DISPLAY_DECIMALS} decimals; the JSON API
(<a href="/api/leaderboard?{urlencode({"phase": phase.name, "protocol": protocol})}">here</a>)
has full precision.</p>
<table id="leaderboard"><thead><tr><th>#</th><th>Method</th><th>Team</th>{head}
<th>Links</th><th>Score</th></tr></thead><tbody>{"".join(body)}</tbody></table>
<h2>{e(metric.header)}</h2><p class="legend"><span style="background:#1f77b4"></span>method
<span style="background:#999"></span>baseline<span style="background:#ff7f0e"></span>anonymous
<span style="background:#2ca02c"></span>reference method (the upper or lower bound)</p>
{_chart(rows, metric)}</body></html>"""


def _flip(m: Metric, current: Metric, order: str | None) -> str:
    default = "asc" if m.lower_is_better else "desc"
    if m.key != current.key:
        return default
    now = order or default
    return "desc" if now == "asc" else "asc"


def _arrow(m: Metric, current: Metric, order: str | None) -> str:
    if m.key != current.key:
        return ""
    now = order or ("asc" if m.lower_is_better else "desc")
    return " ▲" if now == "asc" else " ▼"


class FastPath:
    """ASGI middleware that answers ``GET /api/leaderboard`` and ``GET /leaderboard``
    straight from the :class:`Cache`'s rendered bytes, before FastAPI's routing and
    validation (about a tenth of the cost per request). Anything it does not
    recognise as a well-formed request for an existing phase goes on to the routes,
    which give the same answer or the error."""

    PATHS = {"/api/leaderboard": "json", "/leaderboard": "html"}
    STALE_PERIODS = 3
    """A board last checked within this many refresh periods may be answered while it
    is re-checked in the background; an older one is checked before the answer."""

    def __init__(self, app, cache: Cache):
        self.app, self.cache = app, cache
        self._refreshing: set[tuple[str, str]] = set()
        self._tasks: set = set()

    async def _refresh(self, phase: str, protocol: str) -> None:
        from fastapi.concurrency import run_in_threadpool

        try:
            await run_in_threadpool(self.cache.get, phase, protocol)
        finally:
            self._refreshing.discard((phase, protocol))
            self._tasks = {t for t in self._tasks if not t.done()}

    async def __call__(self, scope, receive, send):
        kind = self.PATHS.get(scope.get("path")) if scope["type"] == "http" else None
        if kind is None or scope.get("method") not in ("GET", "HEAD"):
            return await self.app(scope, receive, send)
        q = _query(scope.get("query_string", b""))
        if q is None:
            return await self.app(scope, receive, send)
        phase, protocol = q.get("phase", "test"), q.get("protocol", "offline")
        sort, order = q.get("sort"), q.get("order")
        if (protocol not in METRICS or len(phase) > 50 or (sort is not None and len(sort) > 50)
                or (order is not None and order not in ("asc", "desc"))
                or (kind == "json" and (sort is not None or order is not None))):
            return await self.app(scope, receive, send)
        board = self.cache.fresh(phase, protocol)
        if board is None:
            import time

            from fastapi.concurrency import run_in_threadpool

            stale = self.cache.peek(phase, protocol)
            if (stale is not None and self.cache.refresh_s > 0
                    and time.monotonic() - stale.checked < self.STALE_PERIODS
                    * self.cache.refresh_s):
                # a board checked moments ago: answer from it; one refresh at a time in
                # the background (under load no request waits on the database, and no
                # herd of refreshes). An older one (the first request after a quiet
                # spell) is checked first, so that a score that came in meanwhile shows.
                board = stale
                if (phase, protocol) not in self._refreshing:
                    self._refreshing.add((phase, protocol))
                    self._tasks.add(asyncio.ensure_future(self._refresh(phase, protocol)))
            else:
                board = await run_in_threadpool(self.cache.get, phase, protocol)
                if board is None:
                    return await self.app(scope, receive, send)
        if kind == "json":
            body, etag, media = board.json, board.etag, b"application/json"
        else:
            body, etag = board.page(sort, order)
            media = b"text/html; charset=utf-8"
        match = _header(scope, b"if-none-match")
        headers = [(b"etag", etag.encode()), (b"cache-control", b"no-cache")]
        if match is not None and etag in (t.strip() for t in match.split(",")):
            await send({"type": "http.response.start", "status": 304, "headers": headers})
            return await send({"type": "http.response.body", "body": b""})
        headers += [(b"content-type", media), (b"content-length", str(len(body)).encode())]
        await send({"type": "http.response.start", "status": 200, "headers": headers})
        await send({"type": "http.response.body",
                    "body": b"" if scope["method"] == "HEAD" else body})


def _query(raw: bytes) -> dict[str, str] | None:
    """The query string as a dict, or ``None`` when a key repeats or it does not decode."""
    from urllib.parse import parse_qsl

    try:
        pairs = parse_qsl(raw.decode("latin-1"), keep_blank_values=True, strict_parsing=False,
                          max_num_fields=20)
    except ValueError:
        return None
    out = dict(pairs)
    return out if len(out) == len(pairs) else None


def _header(scope, name: bytes) -> str | None:
    for k, v in scope.get("headers", ()):
        if k == name:
            return v.decode("latin-1")
    return None
