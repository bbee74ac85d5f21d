"""Timing helper shared by the ``bench_*.py`` files (``benchmarks/run.py`` puts this folder on sys.path)."""

from __future__ import annotations

import time


def timings(fn, repeats: int) -> list[float]:
    """Wall-clock seconds of ``repeats`` calls of ``fn()`` (``time.perf_counter``)."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def cpu_timings(fn, repeats: int) -> list[float]:
    """Process CPU seconds of ``repeats`` calls of ``fn()`` (``time.process_time``; all threads)."""
    out = []
    for _ in range(repeats):
        c0 = time.process_time()
        fn()
        out.append(time.process_time() - c0)
    return out
