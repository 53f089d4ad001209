"""Timing helper shared by the benchmarks (run as scripts: `python benchmarks/bench_*.py`)."""

import time
from collections.abc import Callable

import numpy as np


def best_of(run: Callable[[], int], repeats: int) -> tuple[int, float]:
    """(work items, best wall time [s]) of `run`, which returns its work items."""
    best, items = np.inf, 0
    for _ in range(repeats):
        start = time.perf_counter()
        items = run()
        best = min(best, time.perf_counter() - start)
    return items, best
