"""Shared timing helper of the benchmark scripts (run as `python benchmarks/<name>.py`)."""

from __future__ import annotations

import time


def best_of(fn, repeats: int = 3) -> float:
    """Best wall time in seconds of `repeats` calls of fn (warm: call it once before if it compiles)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)
