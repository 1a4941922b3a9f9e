"""The benchmark server's commands: ``serve``, ``worker``, ``admin ...`` and the client's
``submit``, ``status``, ``leaderboard``, ``download``."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

from benchmark.server.settings import DatabaseSettings, ServerSettings
from core.config import option
from core.errors import ConfigError
from core.logs import setup_json_logging
from forcekit.cli import Command

TOKEN_ENV = "FORCEKIT_TOKEN"


def settings_args(cfg: ServerSettings) -> list[str]:
    """The command-line options that recreate ``cfg``'s server settings (for workers)."""
    args = []
    for f in dataclasses.fields(ServerSettings):
        v = getattr(cfg, f.name)
        if f.name == "db":
            v = cfg.database_url
        if v is not None:
            args += ["--" + f.name.replace("_", "-"), str(v)]
    return args


# ------------------------------------------------------------------------- serve
@dataclass
class ServeConfig(ServerSettings):
    """Configuration of ``forcekit serve``."""

    host: str = option("127.0.0.1", "address to listen on", affects_output=False)
    port: int = option(8000, "port to listen on", affects_output=False)
    workers: int = option(1, "scoring worker processes started beside the API (0: none)")
    api_workers: int = option(1, "API processes serving the port (more than one needs no "
                              "proxy: uvicorn shares the socket)")
    migrate: bool = option(True, "apply the database migrations first")
    log_level: str = option("info", "level of the JSON log lines on stderr (debug, info, "
                            "warning, error)", affects_output=False)


def _check_data(cfg: ServerSettings) -> None:
    from benchmark.data import Dataset

    Dataset(cfg.data).split("test")


def run_serve(cfg: ServeConfig) -> int:
    import uvicorn

    from benchmark.server.app import create_app
    from benchmark.server.db import migrate

    _check_data(cfg)
    setup_json_logging(cfg.log_level.upper())
    if cfg.migrate:
        migrate(cfg.database_url)
    from benchmark.server.supervisor import WorkerSupervisor

    supervisor = WorkerSupervisor([sys.executable, "-m", "forcekit", "worker",
                                   *settings_args(cfg), "--log-level", cfg.log_level],
                                  cfg.workers)
    supervisor.start()
    print(f"forcekit server: http://{cfg.host}:{cfg.port}/leaderboard (API docs: /docs); "
          f"database {_safe_url(cfg.database_url)}; {cfg.api_workers} API process(es), "
          f"{cfg.workers} scoring worker(s); uploads in {Path(cfg.state) / 'submissions'}",
          flush=True)
    try:
        if cfg.api_workers > 1:
            from benchmark.server.app import SETTINGS_ENV

            settings = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(ServerSettings)}
            settings["db"] = cfg.database_url
            os.environ[SETTINGS_ENV] = json.dumps(settings, default=str)
            uvicorn.run("benchmark.server.app:app_from_environment", factory=True,
                        host=cfg.host, port=cfg.port, workers=cfg.api_workers,
                        log_level="warning")
        else:
            uvicorn.run(create_app(cfg, warm=True), host=cfg.host, port=cfg.port,
                        log_level="warning")
    finally:
        supervisor.stop()
    return 0


def _safe_url(url: str) -> str:
    """The URL without its password."""
    if "@" in url and "://" in url:
        scheme, rest = url.split("://", 1)
        creds, host = rest.rsplit("@", 1)
        return f"{scheme}://{creds.split(':')[0]}:***@{host}"
    return url


# ------------------------------------------------------------------------ worker
@dataclass
class WorkerConfig(ServerSettings):
    """Configuration of ``forcekit worker``."""

    poll_s: float = option(1.0, "seconds between looks at an empty queue", affects_output=False)
    max_jobs: int | None = option(None, "stop after this many jobs (default: run until "
                                  "SIGTERM / Ctrl-C)", affects_output=False)
    log_level: str = option("info", "level of the JSON log lines on stderr",
                            affects_output=False)
    exit_when_idle: bool = option(False, "stop once no job is queued or running (a running "
                                  "job whose worker died is taken over first)",
                                  affects_output=False)


def run_worker(cfg: WorkerConfig) -> int:
    import logging

    from benchmark.server.worker import Worker
    from core.logs import event

    _check_data(cfg)
    setup_json_logging(cfg.log_level.upper())
    log = logging.getLogger("forcekit.server.worker")
    worker = Worker(cfg)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    event(log, "worker ready", worker=worker.worker_id, pid=os.getpid(),
          database=_safe_url(cfg.database_url))
    from sqlalchemy.exc import OperationalError

    while not stop.is_set() and (cfg.max_jobs is None or worker.handled < cfg.max_jobs):
        try:
            worked = worker.run_once()
        except OperationalError as exc:  # the database is away: wait and try again
            event(log, "database unavailable", logging.WARNING, worker=worker.worker_id,
                  error=str(exc.orig)[:300])
            stop.wait(max(5.0, cfg.poll_s))
            continue
        if not worked:
            if cfg.exit_when_idle and worker.pending() == 0:
                break
            stop.wait(cfg.poll_s)
    event(log, "worker stopped", worker=worker.worker_id, jobs=worker.handled)
    return 0


# ------------------------------------------------------------------------- admin
def _db(cfg: DatabaseSettings):
    from benchmark.server.db import Database, migrate

    migrate(cfg.database_url)
    return Database(cfg.database_url)


@dataclass(kw_only=True)
class CreateUserConfig(DatabaseSettings):
    """Configuration of ``forcekit admin create-user``."""

    name: str = option(help="user name", positional=True)
    team: str = option(help="team (created if new)")
    admin: bool = option(False, "an administrator (its token has the admin scope)")
    scopes: str = option("read,submit,download", "the token's scopes "
                         "(read, submit, download, admin)")
    expires_days: float = option(90.0, "the token's lifetime in days (0: never expires)")


def run_create_user(cfg: CreateUserConfig) -> int:
    from benchmark.server import admin

    token = admin.create_user(_db(cfg), cfg.name, cfg.team, cfg.admin, cfg.scopes,
                              cfg.expires_days or None)
    print(token)
    return 0


@dataclass(kw_only=True)
class CreateTokenConfig(DatabaseSettings):
    """Configuration of ``forcekit admin create-token``."""

    name: str = option(help="user name", positional=True)
    scopes: str = option("read,submit,download", "the token's scopes")
    expires_days: float = option(90.0, "the token's lifetime in days (0: never expires)")


def run_create_token(cfg: CreateTokenConfig) -> int:
    from benchmark.server import admin

    print(admin.create_token(_db(cfg), cfg.name, cfg.scopes, cfg.expires_days or None))
    return 0


@dataclass(kw_only=True)
class CreatePhaseConfig(ServerSettings):
    """Configuration of ``forcekit admin create-phase``."""

    name: str = option(help="phase name (e.g. val, test)", positional=True)
    split: str = option(help="the dataset split it scores against")
    hidden: bool = option(True, "the split's ground truth stays hidden (test); "
                          "--no-hidden for a validation phase")
    daily: int = option(5, "submissions per team per UTC day")
    total: int = option(100, "submissions per team in all")
    description: str = option("", "shown with the phase")


def run_create_phase(cfg: CreatePhaseConfig) -> int:
    from benchmark.server import admin

    p = admin.create_phase(_db(cfg), cfg, cfg.name, cfg.split, cfg.hidden, cfg.daily,
                           cfg.total, cfg.description)
    print(f"phase {p.name}: split {p.split}, {'hidden' if p.hidden else 'public'}, "
          f"quota {p.daily_quota}/day, {p.total_quota} in all")
    return 0


def _license_text(path: Path) -> str:
    try:
        return Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the license ({exc})") from exc


@dataclass(kw_only=True)
class AddSplitConfig(ServerSettings):
    """Configuration of ``forcekit admin add-split``."""

    name: str = option(help="split to offer for download (train, val)", positional=True)
    license: Path = option(help="text file of the license users accept before downloading")


def run_add_split(cfg: AddSplitConfig) -> int:
    from benchmark.server import admin

    n = admin.add_split(_db(cfg), cfg, cfg.name, _license_text(cfg.license))
    print(f"split {cfg.name}: {n} files offered (checked against the manifest)")
    return 0


@dataclass
class SeedConfig(ServerSettings):
    """Configuration of ``forcekit admin seed-baselines``."""

    results: Path = option(Path("baselines/results.json"), "results of forcekit baselines")
    phase: str = option("test", "phase whose leaderboard gets the entries")


def run_seed(cfg: SeedConfig) -> int:
    from benchmark.server import admin

    res = admin.seed_baselines(_db(cfg), cfg, cfg.results, cfg.phase)
    print(f"{res['added']} baseline entries added to phase {cfg.phase} from {cfg.results}")
    _refusals(res, cfg.results)
    return 1 if res["refused"] and not res["added"] else 0


def _refusals(res: dict, results) -> None:
    """Say which baseline entries were not seeded, and why (stderr)."""
    for method, reason in sorted(res["refused"].items()):
        print(f"refused {method} from {results}: {reason}", file=sys.stderr)
    if res["refused"]:
        print("baseline entries are seeded only from results computed on the served dataset "
              "(run forcekit baselines --data on it, or serve the data they came from)",
              file=sys.stderr)


@dataclass
class RescoreConfig(ServerSettings):
    """Configuration of ``forcekit admin rescore``."""

    ids: list[int] | None = option(None, "submission ids (default: every one of the phase)")
    phase: str | None = option(None, "only this phase")


def run_rescore(cfg: RescoreConfig) -> int:
    from benchmark.server import admin

    ids = admin.rescore(_db(cfg), cfg, cfg.ids, cfg.phase)
    print(f"{len(ids)} submission(s) queued for a new score version: {ids}")
    return 0


@dataclass
class InitConfig(ServerSettings):
    """Configuration of ``forcekit admin init``."""

    license: Path | None = option(None, "license text users accept before downloading "
                                  "(default: the shipped template, to be replaced)")
    results: Path | None = option(None, "a forcekit baselines results file to seed the "
                                  "test leaderboard with (e.g. baselines/results.json)")
    references: bool = option(True, "score the two reference methods on the served data "
                              "and show them on every leaderboard as its bounds")


def run_init(cfg: InitConfig) -> int:
    from benchmark.server import admin

    text = None if cfg.license is None else _license_text(cfg.license)
    res = admin.init(_db(cfg), cfg, text, cfg.results, references=cfg.references)
    print(f"phases: {', '.join(res['phases'])}; downloads: {', '.join(res['downloads'])}; "
          f"{res['baselines']['added']} baseline entries and {res['bounds']} reference "
          "(bound) entries added")
    _refusals(res["baselines"], cfg.results)
    if res["license_template"]:
        print("warning: the downloads use the license template "
              f"({admin.LICENSE_TEMPLATE}); pass --license with your dataset's license",
              file=sys.stderr)
    if res["admin_token"]:
        print(f"host administrator's token: {res['admin_token']}")
    return 0


@dataclass
class MigrateConfig(DatabaseSettings):
    """Configuration of ``forcekit admin migrate``."""

    revision: str = option("head", "Alembic revision to migrate to")


def run_migrate(cfg: MigrateConfig) -> int:
    from benchmark.server.db import migrate

    migrate(cfg.database_url, cfg.revision)
    print(f"{_safe_url(cfg.database_url)}: at revision {cfg.revision}")
    return 0


# ------------------------------------------------------------------------ client
@dataclass
class ClientConfig:
    server: str = option("http://127.0.0.1:8000", "the benchmark server's URL")
    token: str | None = option(None, f"API token (default: ${TOKEN_ENV})")

    def client(self):
        from benchmark.client import Client

        return Client(self.server, self.token or os.environ.get(TOKEN_ENV))


@dataclass(kw_only=True)
class SubmitConfig(ClientConfig):
    """Configuration of ``forcekit submit``."""

    file: Path = option(help="submission .npz", positional=True)
    phase: str = option("test", "phase to submit to")
    method: str | None = option(None, "method name (default: the file's meta/method)")
    paper_url: str = option("", "link to the method's paper")
    code_url: str = option("", "link to the method's code")
    anonymous: bool = option(False, "hide the team name on the leaderboard")
    wait: bool = option(False, "wait for the score and print it")
    json: bool = option(False, "print the server's record as JSON")


def run_submit(cfg: SubmitConfig) -> int:
    with cfg.client() as c:
        rec = c.submit(cfg.file, cfg.phase, cfg.method, cfg.paper_url, cfg.code_url,
                       cfg.anonymous)
        if cfg.wait:
            rec = c.wait(rec["id"])
    if cfg.json:
        print(json.dumps(rec, indent=2))
    else:
        print(rec["id"])
        if rec.get("duplicate"):
            print("(the same file was submitted before: this is that submission)",
                  file=sys.stderr)
    return 0 if rec.get("state") not in ("failed", "dead") else 1


@dataclass(kw_only=True)
class StatusConfig(ClientConfig):
    """Configuration of ``forcekit status``."""

    id: int = option(help="submission id", positional=True)
    json: bool = option(False, "print JSON")
    wait: bool = option(False, "wait until it is scored, failed or dead")


def run_status(cfg: StatusConfig) -> int:
    with cfg.client() as c:
        st = c.wait(cfg.id) if cfg.wait else c.status(cfg.id)
    print(json.dumps(st, indent=2) if cfg.json else format_status(st))
    return 0


def _figure(v) -> str | None:
    """A score value as text: a number, or a number with its interval."""
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, int | float):
        return f"{v:.3f}"
    if isinstance(v, dict):
        mid = next((v[k] for k in ("mean", "value", "estimate") if isinstance(v.get(k),
                                                                              int | float)), None)
        ci = v.get("ci") or v.get("ci95")
        if mid is not None:
            return f"{mid:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if isinstance(ci, list | tuple)
                                   and len(ci) == 2 else "")
    return None


def format_status(st: dict) -> str:
    """A submission's status as the docs describe it: state (queue position, reason),
    every score figure and every score version (scorer version, the ground truth's hash
    or commitment, settings, seconds, source)."""
    pos = f", queue position {st['queue_position']}" if st.get("queue_position") else ""
    lines = [f"submission {st['id']} ({st['method']}, {st['protocol']}): {st['state']}{pos}"
             + (f": {st['reason']}" if st.get("reason") else "")]
    scores = st.get("scores") or {}
    figures = {k: _figure(v) for k, v in scores.items()}
    lines += [f"  {k}: {v}" for k, v in figures.items() if v is not None]
    for ver in st.get("score_versions") or []:
        gt = f"ground truth sha256 {ver['gt_sha256'][:12]}" if ver.get("gt_sha256") else \
            f"ground-truth commitment {str(ver.get('gt_commitment', ''))[:12]}"
        settings = ", ".join(f"{k}={v}" for k, v in (ver.get("settings") or {}).items())
        lines.append(f"  score version {ver['version']}: scorer {ver.get('scorer_version')}, "
                     f"{gt}, settings {{{settings}}}, {ver.get('seconds') or 0:.1f} s, "
                     f"{ver.get('source') or 'scored'}, {ver.get('created_at', '')}")
    return "\n".join(lines)


@dataclass
class LeaderboardConfig:
    """Configuration of ``forcekit leaderboard``."""

    server: str = option("http://127.0.0.1:8000", "the benchmark server's URL")
    phase: str = option("test", "phase")
    protocol: str = option("offline", "offline or online")
    json: bool = option(False, "print JSON")


def run_leaderboard(cfg: LeaderboardConfig) -> int:
    from benchmark.client import Client

    with Client(cfg.server) as c:
        board = c.leaderboard(cfg.phase, cfg.protocol)
    if cfg.json:
        print(json.dumps(board, indent=2))
        return 0
    print(format_leaderboard(board))
    return 0


def format_leaderboard(board: dict) -> str:
    """The leaderboard as a text table: every column as wide as its longest cell, so
    that no metric's name is cut (``non_collision_pct``, ``force_feasibility``)."""
    keys = [m["key"] for m in board["metrics"]]
    head = ["#", "method", *keys]
    rows = [[str(e["rank"]), e["method"], *("-" if e["scores"].get(k) is None
                                           else f"{e['scores'][k]:.2f}" for k in keys)]
            for e in board["entries"]]
    width = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]

    def line(cells: list[str]) -> str:
        return "  ".join(c.rjust(w) if i != 1 else c.ljust(w)
                         for i, (c, w) in enumerate(zip(cells, width, strict=True))).rstrip()

    return "\n".join([f"{board['phase']} / {board['protocol']}", line(head),
                      *(line(r) for r in rows)])


@dataclass
class DownloadConfig(ClientConfig):
    """Configuration of ``forcekit download``."""

    split: str = option("train", "split to download")
    inputs: bool = option(False, "download the split's inputs package instead (what the "
                          "offline protocol gives a method: control signals, first frame, "
                          "objects, online trials; the way to a hidden test split)")
    out: Path = option(Path("downloads"), "folder to download into")
    accept_license: bool = option(False, "accept the split's license (printed otherwise)")


def run_download(cfg: DownloadConfig) -> int:
    from core.progress import bar as progress_bar

    bars: dict = {}

    def progress(name: str, done: int, total: int) -> None:
        bar = bars.get(name) or bars.setdefault(
            name, progress_bar(total=total, unit="B", unit_scale=True, desc=name, leave=False))
        bar.n = done
        bar.refresh()

    from benchmark.inputs import INPUTS_DIR, package_name

    name = package_name(cfg.split) if cfg.inputs else cfg.split
    with cfg.client() as c:
        paths = c.download(name, cfg.out, cfg.accept_license, progress)
    for bar in bars.values():
        bar.close()
    print(f"{name}: {len(paths)} files in {cfg.out}, every SHA-256 verified")
    if cfg.inputs:
        print(f"run a method on {cfg.out / INPUTS_DIR / cfg.split}, e.g. forcekit benchmark "
              f"reference constant-velocity --inputs {cfg.out / INPUTS_DIR / cfg.split}")
    return 0


COMMANDS = [
    Command(("serve",), ServeConfig, run_serve, "run the benchmark server (API + workers)"),
    Command(("worker",), WorkerConfig, run_worker, "run a scoring worker"),
    Command(("admin", "create-user"), CreateUserConfig, run_create_user,
            "create a user (and team) and print a new API token"),
    Command(("admin", "create-token"), CreateTokenConfig, run_create_token,
            "print a new API token for a user"),
    Command(("admin", "create-phase"), CreatePhaseConfig, run_create_phase,
            "create or update a phase (split, hidden, quotas)"),
    Command(("admin", "add-split"), AddSplitConfig, run_add_split,
            "offer a split for download under a license"),
    Command(("admin", "seed-baselines"), SeedConfig, run_seed,
            "add the shipped methods' results to a leaderboard"),
    Command(("admin", "rescore"), RescoreConfig, run_rescore,
            "score submissions again (adds a score version)"),
    Command(("admin", "migrate"), MigrateConfig, run_migrate, "migrate the server database"),
    Command(("admin", "init"), InitConfig, run_init,
            "set up phases, downloads, baseline entries and a host admin (repeatable)"),
    Command(("submit",), SubmitConfig, run_submit, "submit a file to a benchmark server"),
    Command(("status",), StatusConfig, run_status, "a submission's state and scores"),
    Command(("leaderboard",), LeaderboardConfig, run_leaderboard, "a phase's leaderboard"),
    Command(("download",), DownloadConfig, run_download,
            "download a processed split (resumes, verifies SHA-256)"),
]
