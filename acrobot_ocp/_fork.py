"""Forked worker processes: whether one is safe to start here, how a worker sets itself up, how
to stop a pool's at once (the sweep's pool and the optimal search's), and one computation run
beside another (the optimal chain's checks)."""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")
U = TypeVar("U")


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


def become_worker(parent: int) -> None:
    """Set up the signals of a forked worker of process ``parent``.

    Ctrl-C reaches the whole process group: the parent stops its workers, so a worker ignores
    it instead of printing a traceback. A CLI's SIGTERM handler (raise KeyboardInterrupt) is
    inherited by the fork: a worker should just die. And it dies with the parent (Linux
    ``PR_SET_PDEATHSIG``): killed, the parent could not stop it, and a pool's worker would wait
    on the task queue forever (it holds its write end).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG
    except (AttributeError, OSError):  # no prctl: the parent's interrupt handling remains
        pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(0)


def _send_result(there: Callable[[], Any], conn: Any, parent: int) -> None:
    become_worker(parent)
    try:
        conn.send(there())
    except Exception:  # the parent computes it again and sees the error there
        pass
    finally:
        conn.close()


def side_by_side(here: Callable[[], T], there: Callable[[], U], *, fork: bool) -> tuple[T, U]:
    """``(here(), there())``, with ``there`` in a forked child while ``here`` runs in this process.

    The child is forked at the call, so it inherits every model, compiled function and cache
    built so far, and ``there`` may be any closure; only its result is pickled back. Without
    ``fork``, or should the fork fail or the child die or raise, ``there`` runs here after
    ``here`` -- the results are the same either way. An interrupt kills the child.
    """
    if not fork:
        return here(), there()
    ctx = multiprocessing.get_context("fork")
    receive, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_send_result, args=(there, send, os.getpid()), daemon=True)
    try:
        child.start()
    except OSError:
        receive.close()
        send.close()
        return here(), there()
    send.close()
    try:
        first = here()
        try:
            second = receive.recv()
        except EOFError:  # the child died or raised: no result came
            second = there()
    except BaseException:
        child.kill()
        raise
    finally:
        child.join()
        receive.close()
    return first, second
