"""Shared helpers of the benchmark scripts: medians of repeats, machine facts, Markdown tables.

Speed is measured here and only here (never by timed assertions in the tests): each script
times its candidates and a baseline in the same process and reports medians and ratios.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

from tabulate import tabulate


def median_time(fn: Callable[[], Any], *, repeat: int = 5, number: int = 1) -> float:
    """Median over ``repeat`` runs of the wall time of ``number`` calls, per call, in seconds."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - start) / number)
    return statistics.median(times)


def machine_info() -> dict[str, str]:
    """CPU, core count and the versions that matter for the numbers."""
    import casadi
    import numpy
    import scipy
    import sympy

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": str(os.cpu_count()),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "sympy": sympy.__version__,
        "casadi": casadi.__version__,
    }


def markdown_table(
    rows: Sequence[Sequence[Any]], headers: Sequence[str], floatfmt: str = ".4g"
) -> str:
    """A GitHub-flavoured Markdown table."""
    return tabulate(rows, headers=headers, tablefmt="github", floatfmt=floatfmt)


def machine_header() -> str:
    info = machine_info()
    return "Machine: " + ", ".join(f"{k} {v}" for k, v in info.items())
