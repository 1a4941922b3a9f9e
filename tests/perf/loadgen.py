"""A small HTTP/1.1 keep-alive load generator, run in its own process so that the
client's cost is not counted in the server's process:
``python -m tests.perf.loadgen URL CLIENTS SECONDS [HEADER=VALUE ...]`` prints JSON
(requests, errors, statuses, rps, p50 / p99 / max latency in ms).

Each client is one connection sending one GET at a time and reading the whole
answer (Content-Length bodies only), as a browser or a polling script does.
"""

from __future__ import annotations

import asyncio
import json
import sys
import time
from urllib.parse import urlsplit


async def _client(host: str, port: int, request: bytes, end: float, lat: list, statuses: dict):
    reader, writer = await asyncio.open_connection(host, port)
    try:
        while time.perf_counter() < end:
            t = time.perf_counter()
            writer.write(request)
            head = await reader.readuntil(b"\r\n\r\n")
            status = int(head[9:12])
            length = 0
            for line in head.split(b"\r\n"):
                if line[:15].lower() == b"content-length:":
                    length = int(line[15:])
            if length:
                await reader.readexactly(length)
            lat.append(time.perf_counter() - t)
            statuses[status] = statuses.get(status, 0) + 1
    finally:
        writer.close()


async def run(url: str, clients: int, seconds: float, headers: dict[str, str]) -> dict:
    u = urlsplit(url)
    path = u.path + (f"?{u.query}" if u.query else "")
    extra = "".join(f"{k}: {v}\r\n" for k, v in headers.items())
    request = (f"GET {path} HTTP/1.1\r\nHost: {u.hostname}\r\n{extra}\r\n").encode()
    lat: list[float] = []
    statuses: dict[int, int] = {}
    start = time.perf_counter()
    end = start + seconds
    await asyncio.gather(*(_client(u.hostname, u.port, request, end, lat, statuses)
                           for _ in range(clients)))
    wall = time.perf_counter() - start
    lat.sort()
    n = len(lat)
    return {"clients": clients, "requests": n, "rps": n / wall, "statuses": statuses,
            "errors": sum(v for k, v in statuses.items() if k >= 400),
            "p50_ms": 1000 * lat[n // 2] if n else None,
            "p99_ms": 1000 * lat[min(n - 1, int(0.99 * n))] if n else None,
            "max_ms": 1000 * lat[-1] if n else None}


def main(argv: list[str]) -> int:
    url, clients, seconds, *hdrs = argv
    headers = dict(h.split("=", 1) for h in hdrs)
    coro = run(url, int(clients), float(seconds), headers)
    try:
        import uvloop

        res = uvloop.run(coro)
    except ImportError:
        res = asyncio.run(coro)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
