"""Structured logs: one JSON object per line through :mod:`logging`.

Long-running services (the benchmark server, its workers) log events as
``log.info("job", extra={"fields": {...}})``; :class:`JsonFormatter` writes
``{"ts": ..., "level": ..., "logger": ..., "event": ..., **fields}``. Nothing is
configured at import: a command calls :func:`setup_json_logging` once.
"""

from __future__ import annotations

import json
import logging
import sys
import time

HANDLER = "forcekit-log"
"""The name of the handler this module installs (replaced, never stacked)."""


class JsonFormatter(logging.Formatter):
    """A record as one JSON line: time (UTC, ISO 8601), level, logger, event (the
    message) and the record's ``fields`` dict."""

    def format(self, record: logging.LogRecord) -> str:
        doc = {"ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
               + f".{int(record.msecs):03d}Z", "level": record.levelname.lower(),
               "logger": record.name, "event": record.getMessage()}
        fields = getattr(record, "fields", None)
        if isinstance(fields, dict):
            doc.update(fields)
        if record.exc_info:
            doc["error"] = self.formatException(record.exc_info)
        return json.dumps(doc, default=str)


def setup_json_logging(level: str | int = "INFO", stream=None,
                       loggers: tuple[str, ...] = ("forcekit",)) -> logging.Handler:
    """Send ``loggers`` (and their children) to ``stream`` (default stderr) as JSON lines;
    returns the handler. Repeated calls replace the handler instead of adding one."""
    return _install(JsonFormatter(), level, stream, loggers)


def _install(formatter: logging.Formatter, level, stream, loggers: tuple[str, ...]
             ) -> logging.Handler:
    handler = logging.StreamHandler(stream or sys.stderr)
    handler.setFormatter(formatter)
    handler.set_name(HANDLER)
    for name in loggers:
        log = logging.getLogger(name)
        for h in list(log.handlers):
            if h.get_name() == HANDLER:
                log.removeHandler(h)
        log.addHandler(handler)
        log.setLevel(level)
        log.propagate = False
    return handler


PACKAGES = ("forcekit", "core", "schemas", "capture", "processing", "augmentation",
            "baselines", "benchmark")
"""The project's loggers: one per package (``logging.getLogger(__name__)`` inside it)."""


def setup_logging(level: str | int = "WARNING", json_lines: bool = False, stream=None
                  ) -> logging.Handler:
    """What the CLI calls once: every package's logger to ``stream`` (default stderr) at
    ``level``, as JSON lines or as ``forcekit: level: message`` lines."""
    if json_lines:
        return setup_json_logging(level, stream, PACKAGES)
    return _install(logging.Formatter("forcekit: %(levelname)s: %(name)s: %(message)s"),
                    level, stream, PACKAGES)


def event(logger: logging.Logger, name: str, level: int = logging.INFO, **fields) -> None:
    """Log event ``name`` with ``fields`` (JSON-serialisable values)."""
    logger.log(level, name, extra={"fields": fields})
