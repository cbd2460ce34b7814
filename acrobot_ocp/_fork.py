"""Forked worker processes: whether one is safe to start here, and how to stop a pool's at once
(the sweep's pool and the optimal search's)."""

from __future__ import annotations

import multiprocessing
import threading


def fork_is_safe() -> bool:
    """True when ``fork`` exists, no other Python thread runs and no OpenMP runtime is loaded.

    A forked worker inherits the parent's built models and compiled solvers for free, but a
    fork is only safe when no other thread exists (tqdm's monitor, a Dask client or a Jupyter
    kernel's threads may hold a lock at the fork and deadlock the child) and no OpenMP runtime
    is loaded (GNU OpenMP pools do not survive a fork). OpenBLAS's native threads are
    fork-safe (it re-creates them in the child with ``pthread_atfork``).
    """
    if threading.active_count() != 1 or "fork" not in multiprocessing.get_all_start_methods():
        return False
    try:
        with open("/proc/self/maps") as fh:
            maps = fh.read()
    except OSError:  # not Linux: do not guess
        return False
    return "libgomp" not in maps and "libiomp" not in maps


def terminate_workers(pool: object) -> None:
    """Terminate a process pool's workers now (public API from Python 3.14 on): on an
    interrupt, ``shutdown`` alone would wait for every running task."""
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
        return
    # Before 3.14 the worker processes are only reachable through this attribute.
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        if proc.is_alive():
            proc.terminate()
