"""Frames made ahead on a thread (what track-objects reads its frames with)."""

import threading
import time

import pytest

from processing.tracking.prefetch import ahead


def test_frames_made_ahead_come_in_order_errors_and_all():
    """ahead: the frames of a slow producer come in their order while the consumer
    works (the producer is ahead by then), an error in the producer is raised in the
    consumer after the frames before it, and leaving early stops the producer's thread."""
    made = []

    def slow(n, fail_at=None):
        for k in range(n):
            if k == fail_at:
                raise ValueError(f"frame {k}: unreadable")
            time.sleep(0.01)
            made.append(k)
            yield k

    got = []
    for k in ahead(slow(20), depth=4):
        if k == 0:
            time.sleep(0.2)  # the consumer is busy: the producer runs on, up to the depth
            assert len(made) >= 4, made
        got.append(k)
    assert got == list(range(20))
    got.clear()
    with pytest.raises(ValueError, match="frame 5: unreadable"):
        for k in ahead(slow(20, fail_at=5)):
            got.append(k)
    assert got == [0, 1, 2, 3, 4]
    before = threading.active_count()
    it = ahead(slow(1000), depth=2)
    assert next(it) == 0
    it.close()  # leaving the loop: the thread ends
    assert threading.active_count() <= before
