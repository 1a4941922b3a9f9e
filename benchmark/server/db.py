"""Database engines, sessions and migrations.

SQLite (a file, the default) runs in WAL mode with a busy timeout, and a
transaction opened with :func:`write_session` starts with ``BEGIN
IMMEDIATE`` so that claiming a job or counting a quota and inserting happen
under the database's write lock. PostgreSQL (``postgresql+psycopg://...``)
uses row locks (``FOR UPDATE``, ``SKIP LOCKED``) for the same.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from core.errors import ConfigError

ENV_URL = "FORCEKIT_DATABASE_URL"
MIGRATIONS = Path(__file__).with_name("migrations")


def database_url(db: str | None, state: Path) -> str:
    """The database URL: ``db`` if given, else ``$FORCEKIT_DATABASE_URL``, else a SQLite
    file ``<state>/server.db``. ``postgresql://`` URLs get the psycopg 3 driver."""
    url = db or os.environ.get(ENV_URL) or f"sqlite:///{Path(state).resolve() / 'server.db'}"
    if url.startswith("postgresql://") or url.startswith("postgres://"):
        url = "postgresql+psycopg://" + url.split("://", 1)[1]
    if not (url.startswith("sqlite") or url.startswith("postgresql")):
        raise ConfigError(f"database URL {url!r}: expected sqlite:///FILE or postgresql://...")
    return url


def make_engine(url: str):
    """An engine for ``url`` (SQLite gets WAL, a 30 s busy timeout and IMMEDIATE writes)."""
    from sqlalchemy import create_engine, event

    if url.startswith("sqlite"):
        path = url.split("///", 1)[-1]
        if path and path != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(url, connect_args={"timeout": 30, "check_same_thread": False})

        @event.listens_for(engine, "connect")
        def _connect(dbapi_conn, _record):
            dbapi_conn.isolation_level = None  # we emit BEGIN ourselves
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.close()

        @event.listens_for(engine, "begin")
        def _begin(conn):
            mode = conn.get_execution_options().get("sqlite_begin", "DEFERRED")
            conn.exec_driver_sql(f"BEGIN {mode}")

        return engine
    return create_engine(url, pool_size=10, max_overflow=20, pool_pre_ping=True)


class Database:
    """An engine plus session factories: ``read()`` for queries, ``write()`` for
    transactions that must hold the write lock from their first statement."""

    def __init__(self, url: str):
        from sqlalchemy.orm import sessionmaker

        self.url = url
        self.engine = make_engine(url)
        self.is_sqlite = url.startswith("sqlite")
        self._read = sessionmaker(self.engine, expire_on_commit=False)
        self._write = sessionmaker(self.engine.execution_options(sqlite_begin="IMMEDIATE"),
                                   expire_on_commit=False)

    @contextmanager
    def read(self) -> Iterator:
        with self._read() as s:
            yield s

    @contextmanager
    def write(self) -> Iterator:
        """A session in one transaction, committed on success, rolled back on error."""
        with self._write() as s, s.begin():
            yield s

    def dispose(self) -> None:
        self.engine.dispose()


def alembic_config(url: str):
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return cfg


def migrate(url: str, revision: str = "head") -> None:
    """Bring the database at ``url`` to ``revision`` (creates it on first use)."""
    from alembic import command

    engine = make_engine(url)
    try:
        with engine.begin() as conn:
            cfg = alembic_config(url)
            cfg.attributes["connection"] = conn
            command.upgrade(cfg, revision)
    finally:
        engine.dispose()
