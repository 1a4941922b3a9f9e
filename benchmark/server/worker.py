"""A scoring worker: claims jobs, scores each in a limited subprocess, records numbers.

Several workers (processes, machines) may share one database; see
:mod:`benchmark.server.queue` for how a job is claimed once and re-run when
its worker dies.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

from benchmark.server import queue
from benchmark.server.db import Database
from benchmark.server.models import Phase, Submission
from benchmark.server.score_job import EXIT_FILE as EXIT_INVALID
from benchmark.server.score_job import EXIT_MEMORY
from benchmark.server.settings import ServerSettings
from core.logs import event

LIMIT_STRIKES = 2
"""A scoring run that hits its time, CPU or memory limit this many times (its attempts
so far) is the file's doing: ``failed``, counted against the quota."""
MEMORY_MARKERS = ("memoryerror", "memory allocation", "cannot allocate memory",
                  "failed to map segment")
"""What a scorer out of address space prints (Python, OpenBLAS, libc, the loader)."""
REASON_CHARS = 500
LOG = logging.getLogger("forcekit.server.worker")


def scorer_version() -> str:
    from benchmark import metrics
    from core.provenance import code_version

    return f"{code_version()} metrics v{metrics.METRICS_VERSION}"


def sanitise(text: str, secret_paths: tuple[str, ...] = ()) -> str:
    """A reason safe to show a submitter: server paths replaced, printable, bounded."""
    for p in secret_paths:
        if p:
            text = text.replace(p, "<submission>" if p.endswith(".npz") else "<server>")
    text = "".join(c if c.isprintable() else " " for c in text)
    return text[:REASON_CHARS]


def _limits(cpu_s: int, memory_mb: int):
    def apply() -> None:
        import resource

        resource.setrlimit(resource.RLIMIT_CPU, (cpu_s, cpu_s + 5))
        mem = int(memory_mb) * 2**20
        resource.setrlimit(resource.RLIMIT_AS, (mem, mem))
        try:  # die with the worker, even when it is SIGKILLed
            import ctypes

            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except OSError:
            pass
    return apply


class Worker:
    """One scoring worker process."""

    def __init__(self, settings: ServerSettings, worker_id: str | None = None):
        self.settings = settings
        self.db = Database(settings.database_url)
        self.worker_id = worker_id or f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"
        self._gt_cache: dict[tuple, str] = {}
        self.handled = 0

    # ------------------------------------------------------------------ loop
    def run(self, stop: threading.Event | None = None, poll_s: float = 1.0,
            max_jobs: int | None = None) -> int:
        """Score jobs until ``stop`` is set (or ``max_jobs`` are done); returns the count."""
        stop = stop or threading.Event()
        while not stop.is_set() and (max_jobs is None or self.handled < max_jobs):
            if not self.run_once():
                stop.wait(poll_s)
        return self.handled

    def run_once(self) -> bool:
        """Claim and process one job; ``False`` when the queue is empty."""
        claim = queue.claim(self.db, self.worker_id, self.settings.lease_s)
        if claim is None:
            return False
        event(LOG, "job claimed", worker=self.worker_id, job_id=claim.job_id,
              submission_id=claim.submission_id, attempt=claim.attempt)
        start = time.monotonic()
        try:
            self._process(claim)
        except Exception as exc:  # a bug or an outage here must not take the worker down
            LOG.exception("job error", extra={"fields": {"worker": self.worker_id,
                                                         "job_id": claim.job_id}})
            queue.retry_or_dead(self.db, claim, self.worker_id,
                                f"internal error in the worker ({type(exc).__name__})")
        self._log_outcome(claim, time.monotonic() - start)
        self.handled += 1
        return True

    def _log_outcome(self, claim: queue.Claim, seconds: float) -> None:
        from benchmark.server.models import Job

        try:
            with self.db.read() as s:
                job = s.get(Job, claim.job_id)
                state, error = job.state, job.last_error
        except Exception:  # noqa: BLE001 - logging must not fail the job
            state, error = "unknown", ""
        event(LOG, "job " + state, worker=self.worker_id, job_id=claim.job_id,
              submission_id=claim.submission_id, attempt=claim.attempt, state=state,
              reason=error[:REASON_CHARS], seconds=round(seconds, 3))

    def pending(self) -> int:
        """Jobs queued or running (under any worker's lease): work that may still come."""
        from sqlalchemy import func, select

        from benchmark.server.models import Job

        with self.db.read() as s:
            return s.scalar(select(func.count()).select_from(Job)
                            .where(Job.state.in_(("queued", "running"))))

    # --------------------------------------------------------------- one job
    def _process(self, claim: queue.Claim) -> None:
        s = self.settings
        with self.db.read() as session:
            sub = session.get(Submission, claim.submission_id)
            phase = session.get(Phase, sub.phase_id)
            stored, protocol, split = sub.stored_name, sub.protocol, phase.split
        if stored is None:
            queue.reject(self.db, claim, self.worker_id, "nothing to score: an imported entry")
            return
        path = Path(s.uploads) / stored
        if not path.is_file():
            queue.retry_or_dead(self.db, claim, self.worker_id, "the stored file is missing")
            return
        with tempfile.TemporaryDirectory(prefix="fk-score-") as tmp:
            out = Path(tmp) / "result.json"
            cmd = [sys.executable, "-m", "benchmark.server.score_job", str(path),
                   str(Path(s.data).resolve()), split, repr(s.tolerance_m), str(out)]
            env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
            start = time.monotonic()
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                    env=env, start_new_session=True,
                                    preexec_fn=_limits(s.score_cpu_s, s.score_memory_mb))
            outcome = self._watch(proc, claim, start)
            stderr = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
            proc.stderr.close()
            if outcome == "lost":
                return
            secrets = (str(path), str(Path(s.data).resolve()), str(Path(s.state).resolve()))
            if outcome == "timeout":
                self._limit_reached(claim, "scoring exceeded the time limit of "
                                    f"{s.score_timeout_s:g} s")
                return
            rc = proc.returncode
            if rc == 0:
                doc = json.loads(out.read_text())
                gt = self._gt_sha256(protocol, split)
                queue.complete(self.db, claim, self.worker_id, doc["scores"], scorer_version(),
                               gt, {"protocol": protocol, "split": split,
                                    "tolerance_m": s.tolerance_m}, float(doc["seconds"]))
            elif rc == EXIT_INVALID:
                msg = json.loads(out.read_text()).get("error", "invalid submission")
                queue.reject(self.db, claim, self.worker_id, sanitise(str(msg), secrets))
            else:
                low = stderr.lower()
                if rc == EXIT_MEMORY or any(m in low for m in MEMORY_MARKERS):
                    self._limit_reached(claim, "scoring ran out of its "
                                        f"{s.score_memory_mb} MB memory limit")
                    return
                if rc == -signal.SIGXCPU:
                    self._limit_reached(claim, "scoring exceeded its CPU-time limit of "
                                        f"{s.score_cpu_s} s")
                    return
                if rc < 0:
                    why = f"the scoring process was killed by signal {-rc}"
                else:
                    why = f"the scoring process failed (exit code {rc})"
                queue.retry_or_dead(self.db, claim, self.worker_id, why)

    def _limit_reached(self, claim: queue.Claim, why: str) -> None:
        """A limit reached: tried again once (the machine may have been busy), then the
        file's fault."""
        if claim.attempt >= LIMIT_STRIKES:
            queue.reject(self.db, claim, self.worker_id, f"{why} in {claim.attempt} attempts")
        else:
            queue.retry_or_dead(self.db, claim, self.worker_id, why)

    def _watch(self, proc: subprocess.Popen, claim: queue.Claim, start: float) -> str:
        """Wait for the scorer while heartbeating; ``done``, ``timeout`` or ``lost``."""
        s = self.settings
        while True:
            left = s.score_timeout_s - (time.monotonic() - start)
            try:
                proc.wait(timeout=max(0.01, min(s.heartbeat_s, left)))
                return "done"
            except subprocess.TimeoutExpired:
                pass
            if time.monotonic() - start >= s.score_timeout_s:
                self._kill(proc)
                return "timeout"
            if not queue.heartbeat(self.db, claim, self.worker_id, s.lease_s):
                self._kill(proc)
                return "lost"

    @staticmethod
    def _kill(proc: subprocess.Popen) -> None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()

    def _gt_sha256(self, protocol: str, split: str) -> str:
        from benchmark.scoring import targets_sha256

        root = Path(self.settings.data)
        stamp = tuple(sorted((p.name, p.stat().st_mtime_ns, p.stat().st_size)
                             for d in ("sequences", "objects") for p in (root / d).glob("*")))
        key = (protocol, split, stamp)
        if key not in self._gt_cache:
            self._gt_cache[key] = targets_sha256(root, protocol, split)
        return self._gt_cache[key]
