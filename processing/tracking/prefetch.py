"""Items made ahead on a thread of their own: a take's frames are read and fused while
the tracker works on the frames before."""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator


def ahead(items: Iterator, depth: int = 8) -> Iterator:
    """``items`` made on a thread of their own, up to ``depth`` ahead of the loop that
    takes them, in their order; an error there is raised here, and leaving the loop
    early stops the thread. Worth it where the making lets go of the GIL (OpenCV, numpy)
    or the loop does (open3d's ICP)."""
    done = object()
    box: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(x) -> bool:
        while not stop.is_set():
            try:
                box.put(x, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def make() -> None:
        try:
            for x in items:
                if not put((True, x)):
                    return
        except BaseException as exc:  # handed to the consumer, raised there
            put((False, exc))
            return
        put((True, done))

    thread = threading.Thread(target=make, name="forcekit-ahead", daemon=True)
    thread.start()
    try:
        while True:
            ok, x = box.get()
            if not ok:
                raise x
            if x is done:
                return
            yield x
    finally:
        stop.set()
        thread.join()
