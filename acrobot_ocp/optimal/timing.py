"""Wall time per stage of the optimal chain (``OptimalResult.stage_times``)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

__all__ = ["Stopwatch", "timed"]

T = TypeVar("T")


class Stopwatch:
    """Seconds per named stage, summed over every time a stage runs, in first-run order."""

    def __init__(self) -> None:
        self.times: dict[str, float] = {}

    def add(self, stage: str, seconds: float) -> None:
        """Count ``seconds`` more for ``stage``."""
        self.times[stage] = self.times.get(stage, 0.0) + seconds

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        """Time the block as (part of) ``stage`` when it completes."""
        start = time.perf_counter()
        yield
        self.add(stage, time.perf_counter() - start)


def timed(fn: Callable[[], T]) -> tuple[T, float]:
    """``fn()`` and its wall time, s (for work timed in another process)."""
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start
