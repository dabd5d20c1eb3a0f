"""Shared by the benchmarks: a stopwatch that wraps functions and accumulates their wall time."""

from __future__ import annotations

import time
from collections.abc import Callable


class Stopwatch:
    """``sw.wrap(fn)`` returns ``fn`` timed into ``sw.total`` (s) and counted in ``sw.calls``."""

    def __init__(self):
        self.total = 0.0
        self.calls = 0

    def reset(self) -> None:
        self.total, self.calls = 0.0, 0

    def wrap(self, fn: Callable) -> Callable:
        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.total += time.perf_counter() - t
                self.calls += 1

        return timed
