"""Keeping ``forcekit serve``'s scoring workers running: :class:`WorkerSupervisor`
restarts a worker that exited, with back-off, and logs each start and exit."""

from __future__ import annotations

import logging
import signal
import subprocess
import threading
import time

from core.logs import event


class WorkerSupervisor:
    """Keeps ``count`` scoring workers running beside ``serve``: a worker that exits is
    started again after a back-off (1 s, doubling up to 60 s while workers keep dying
    within a minute of their start), and every start and exit is logged."""

    BACKOFF_S, MAX_BACKOFF_S, HEALTHY_S = 1.0, 60.0, 60.0

    def __init__(self, cmd: list[str], count: int, poll_s: float = 0.5):
        self.cmd, self.count, self.poll_s = cmd, count, poll_s
        self.procs: list[subprocess.Popen | None] = [None] * count
        self._started = [0.0] * count
        self._due = [0.0] * count
        self._backoff = [self.BACKOFF_S] * count
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="worker-supervisor",
                                        daemon=True)
        self.log = logging.getLogger("forcekit.server.supervisor")

    def start(self) -> None:
        for i in range(self.count):
            self._spawn(i)
        if self.count:
            self._thread.start()

    def _spawn(self, i: int) -> None:
        p = subprocess.Popen(self.cmd, preexec_fn=_die_with_parent)
        self.procs[i], self._started[i] = p, time.monotonic()
        event(self.log, "worker started", slot=i, pid=p.pid)

    def _run(self) -> None:
        while not self._stop.wait(self.poll_s):
            now = time.monotonic()
            for i, p in enumerate(self.procs):
                if p is not None and p.poll() is not None:
                    lived = now - self._started[i]
                    if lived >= self.HEALTHY_S:
                        self._backoff[i] = self.BACKOFF_S
                    event(self.log, "worker exited", logging.WARNING, slot=i, pid=p.pid,
                          returncode=p.returncode, ran_s=round(lived, 1),
                          restart_in_s=self._backoff[i])
                    self.procs[i], self._due[i] = None, now + self._backoff[i]
                    self._backoff[i] = min(self.MAX_BACKOFF_S, 2 * self._backoff[i])
                elif p is None and now >= self._due[i] and not self._stop.is_set():
                    self._spawn(i)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        live = [p for p in self.procs if p is not None]
        for p in live:
            p.send_signal(signal.SIGTERM)
        for p in live:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


def _die_with_parent() -> None:
    """In a worker started by ``serve``: get SIGTERM when ``serve`` ends, however it ends
    (uvicorn re-raises the signal that stopped it, so a ``finally`` may never run)."""
    import ctypes

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass
