"""The server's settings: one dataclass shared by the API, the workers and the admin CLI."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from core.config import option


@dataclass
class DatabaseSettings:
    """Where the server keeps its state."""

    state: Path = option(Path("server_state"), "folder for uploads (and the SQLite "
                         "database when no --db / FORCEKIT_DATABASE_URL is given)")
    db: str | None = option(None, "database URL (sqlite:///FILE or postgresql://...); "
                            "default $FORCEKIT_DATABASE_URL, else <state>/server.db")

    @property
    def database_url(self) -> str:
        from benchmark.server.db import database_url

        return database_url(self.db, Path(self.state))


@dataclass
class ServerSettings(DatabaseSettings):
    """The served dataset and the limits the server enforces."""

    data: Path = option(Path("data/force"), "processed dataset folder (splits.json, "
                        "sequences/, objects/); its test split never leaves the server")
    max_upload_mb: float = option(256.0, "largest submission upload accepted (MB)")
    max_unpacked_mb: float = option(2048.0, "largest total size of a submission's arrays "
                                    "once decompressed (MB): compressed bombs are refused")
    upload_idle_s: float = option(20.0, "an upload whose body stops for this long is "
                                  "dropped (s)")
    upload_grace_s: float = option(30.0, "time an upload may take before the minimum "
                                   "rate applies (s)")
    upload_min_rate_kbs: float = option(64.0, "slowest average upload rate accepted once "
                                        "the grace time has passed (KiB/s)")
    max_uploads_per_token: int = option(2, "uploads in flight at once per API token (per "
                                        "API process)")
    max_concurrent_checks: int = option(2, "submissions checked at once per API process; "
                                        "more get 503 with Retry-After")
    score_timeout_s: float = option(900.0, "wall-clock limit of one scoring run (s)")
    score_cpu_s: int = option(1800, "CPU-time limit of one scoring run (s)")
    score_memory_mb: int = option(8192, "address-space limit of one scoring run (MB)")
    lease_s: float = option(60.0, "a claimed job's lease; heartbeats renew it, and a job "
                            "whose lease ran out goes back to the queue (s)")
    heartbeat_s: float = option(10.0, "interval of a worker's heartbeats (s)")
    max_attempts: int = option(3, "scoring attempts before a job is dead-lettered")
    tolerance_m: float = option(0.02, "penetration tolerance of the mesh metrics (m)")
    leaderboard_refresh_s: float = option(1.0, "how often an API process checks the "
                                          "database for a changed leaderboard (s; 0: on "
                                          "every request)")

    @property
    def uploads(self) -> Path:
        return Path(self.state) / "submissions"

    @property
    def incoming(self) -> Path:
        return Path(self.state) / "incoming"

