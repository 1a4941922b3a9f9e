"""Timing helper for the benchmarks."""

import time


def best_of(fn, repeats: int = 5) -> float:
    """Fastest wall-clock time of ``repeats`` calls of ``fn`` (seconds), after one warm-up."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best
