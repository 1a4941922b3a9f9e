"""One JSON log line per HTTP request (ASGI middleware): request id, method, route,
status, latency and bytes sent; the id is returned as ``X-Request-ID``."""

from __future__ import annotations

import logging
import time
import uuid

from core.logs import event

LOG = logging.getLogger("forcekit.server.http")
MAX_PATH = 200


class RequestLog:
    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        rid = uuid.uuid4().hex[:16]
        start = time.perf_counter()
        status, sent = 500, 0

        async def send_logged(message):
            nonlocal status, sent
            if message["type"] == "http.response.start":
                status = message["status"]
                message = {**message, "headers": [*message.get("headers", ()),
                                                  (b"x-request-id", rid.encode())]}
            elif message["type"] == "http.response.body":
                sent += len(message.get("body", b""))
            await send(message)

        try:
            await self.app(scope, receive, send_logged)
        finally:
            if LOG.isEnabledFor(logging.INFO):
                event(LOG, "request", request_id=rid, method=scope.get("method"),
                      route=scope.get("path", "")[:MAX_PATH], status=status,
                      latency_ms=round(1000 * (time.perf_counter() - start), 2), bytes=sent,
                      client=(scope.get("client") or ("?",))[0])
