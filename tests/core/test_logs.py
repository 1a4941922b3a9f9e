"""JSON log lines: one object per line with the event and its fields."""

from __future__ import annotations

import io
import json
import logging

from core.logs import event, setup_json_logging


def test_events_are_one_json_object_per_line():
    buf = io.StringIO()
    setup_json_logging("INFO", buf, loggers=("forcekit.test_logs",))
    setup_json_logging("INFO", buf, loggers=("forcekit.test_logs",))  # replaces, not adds
    log = logging.getLogger("forcekit.test_logs.child")
    event(log, "job done", job_id=3, reason='quote " and\nnewline')
    log.debug("hidden")
    try:
        raise ValueError("boom")
    except ValueError:
        log.exception("failed", extra={"fields": {"job_id": 4}})
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2
    first, second = (json.loads(x) for x in lines)
    assert first["event"] == "job done" and first["job_id"] == 3 and first["level"] == "info"
    assert first["reason"] == 'quote " and\nnewline' and first["ts"].endswith("Z")
    assert first["logger"] == "forcekit.test_logs.child"
    assert second["level"] == "error" and "ValueError: boom" in second["error"]
