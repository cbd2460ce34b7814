"""Forked worker processes, chosen as a strategy: :class:`Serial` or :class:`ForkedProcesses`.

The algorithms (the multi-start search, the field of extremals, the checks of the optimal
chain, the direct solve's first stage) take an executor and call the same operations
whatever it is:

- ``executor.pool(task, width)``: a context manager giving a map ``jobs -> [task(job) ...]``
  that lives for several batches (the search's rounds). Forked workers inherit ``task``
  (any closure: models and compiled solvers cannot be pickled cheaply, a fork inherits them
  for free); only the jobs and the results are pickled. Results come back in the jobs' order.
- ``executor.side_by_side(here, there)``: ``(here(), there())``, ``there`` in a forked child.
- ``executor.first_accepted(first, accept, fallback)``: ``first()`` if ``accept`` takes it,
  else ``fallback()``, which a forked child has been computing since the call.
- ``with executor.beside(there) as later: ...; later.result()``: ``there()`` computed in a
  forked child while the block runs.

A task's result depends only on its job, so both strategies give the same numbers. Should a
worker die or a fork fail, the work is done in this process (the map's ``lost`` says why).
The module also holds the process-level helpers the sweep's pool uses: whether a fork is
safe here, a worker's signal set-up, stopping a pool's workers at once.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import threading
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from multiprocessing.connection import Connection, wait
from typing import Any, Generic, Protocol, TypeVar, cast

__all__ = [
    "Executor",
    "ForkedProcesses",
    "Later",
    "OnDrain",
    "Serial",
    "TaskMap",
    "become_worker",
    "beside",
    "default_processes",
    "executor_for",
    "first_accepted",
    "fork_is_safe",
    "side_by_side",
    "terminate_workers",
]

T = TypeVar("T")
U = TypeVar("U")
J = TypeVar("J")
R = TypeVar("R")
J_contra = TypeVar("J_contra", contravariant=True)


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


def default_processes() -> int:
    """Number of processes used when ``processes`` is not given (the optimal chain, the
    direct solve, :func:`~acrobot_ocp.compare.compare_cases`).

    Returns
    -------
    int
        The usable CPUs where forking is safe (see :func:`fork_is_safe`), else 1, and 1 in
        any multiprocessing child (a sweep's workers already use every core).
    """
    if multiprocessing.parent_process() is not None or not fork_is_safe():
        return 1
    usable = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    return len(usable) if usable else (os.cpu_count() or 1)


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


def _send_result(there: Callable[[], Any], conn: Any, parent: int, idle_only: bool) -> None:
    become_worker(parent)
    if idle_only:
        with contextlib.suppress(OSError):
            os.nice(19)  # the lowest priority: it runs on the time the parent leaves idle
    try:
        conn.send(there())
    except Exception:  # the parent computes it again and sees the error there
        pass
    finally:
        conn.close()


def _start_child(there: Callable[[], Any], idle_only: bool) -> tuple[Any, Connection] | None:
    """A child forked now, running ``there`` (at the lowest priority if ``idle_only``) and
    sending its result, and the end of the pipe it sends on; ``None`` when no pipe or no
    child can be made (out of file descriptors or processes)."""
    ctx = multiprocessing.get_context("fork")
    try:
        receive, send = ctx.Pipe(duplex=False)
    except OSError:
        return None
    child = ctx.Process(
        target=_send_result, args=(there, send, os.getpid(), idle_only), daemon=True
    )
    try:
        child.start()
    except OSError:
        receive.close()
        return None
    finally:
        send.close()
    return child, receive


class Later(Generic[U]):
    """The result of a computation started by :func:`beside`, to be had by :meth:`result`."""

    def __init__(self, there: Callable[[], U], receive: Connection | None) -> None:
        self._there, self._receive = there, receive

    def result(self) -> U:
        """The child's result, else ``there()`` computed here: no child was made, or no
        result came whole (the child died or raised, or mid-send)."""
        if self._receive is not None:
            try:
                return cast(U, self._receive.recv())
            except Exception:
                pass
        return self._there()


@contextmanager
def beside(there: Callable[[], U], *, fork: bool, idle_only: bool = False) -> Iterator[Later[U]]:
    """``there()`` computed while the block runs: in a child forked on entry (with ``fork``),
    else here, when its :meth:`Later.result` is asked for.

    Parameters
    ----------
    there : callable
        Any closure: the child inherits every model, compiled function and cache built so
        far; only its result is pickled back.
    fork : bool
        Compute it in a forked child. Should the fork fail or the child die or raise, it is
        computed here instead: the result is the same either way.
    idle_only : bool
        The child runs at the lowest priority (``nice 19``): on the CPU time that this
        process, and the processes it forks, leave idle.

    Yields
    ------
    Later
        The child is killed when the block ends, for whatever reason (its result was
        received by then, or it is no longer wanted: an interrupt, an early exit).
    """
    started = _start_child(there, idle_only) if fork else None
    if started is None:
        yield Later(there, None)
        return
    child, receive = started
    try:
        yield Later(there, receive)
    finally:
        child.kill()
        child.join()
        receive.close()


def side_by_side(
    here: Callable[[], T], there: Callable[[], U], *, fork: bool, idle_only: bool = False
) -> tuple[T, U]:
    """``(here(), there())``, with ``there`` in a forked child while ``here`` runs in this process.

    The child is forked at the call, so it inherits every model, compiled function and cache
    built so far, and ``there`` may be any closure; only its result is pickled back. Without
    ``fork``, or should the fork fail or the child die or raise, ``there`` runs here after
    ``here`` -- the results are the same either way. An interrupt kills the child.
    ``idle_only``: see :func:`beside`.
    """
    with beside(there, fork=fork, idle_only=idle_only) as later:
        first = here()
        return first, later.result()


def first_accepted(
    first: Callable[[], T],
    accept: Callable[[T], bool],
    fallback: Callable[[], U],
    *,
    fork: bool,
) -> T | U:
    """``first()`` if ``accept`` takes it, else ``fallback()``.

    Parameters
    ----------
    first, fallback : callable
        ``fallback`` must not depend on ``first``'s outcome.
    accept : callable
        ``accept(first())`` says whether ``first``'s result is the answer.
    fork : bool
        Start ``fallback`` in a forked child at the call, beside ``first``: when ``first()``
        is refused, the fallback's result is ready or under way instead of only beginning;
        when it is accepted, the child is killed. Should the fork fail or the child die or
        raise, ``fallback`` runs here after ``first``: the result is the same either way.

    Returns
    -------
    object
        ``first()``'s result or ``fallback()``'s. An interrupt kills the child.
    """
    with beside(fallback, fork=fork) as later:
        out = first()
        return out if accept(out) else later.result()


#: Called by a map, in this process, once its last jobs are all running (see :class:`TaskMap`).
OnDrain = Callable[[dict[int, Any]], None]


class TaskMap(Protocol[J_contra, R]):
    """``jobs -> [task(job) for job in jobs]``; ``lost`` says why workers were given up.

    ``on_drain(done)`` is called at most once per call, in this process, when every job has
    been handed to a worker, some are still running and a worker is idle: ``done`` maps the
    indices of the jobs finished by then to their results. This process would only wait,
    beside an idle core; the call may use that time (the results of the jobs still running
    are kept until it returns). A call that runs its jobs here (no workers, a single job,
    workers lost) never makes it.
    """

    @property
    def lost(self) -> str | None: ...

    def __call__(self, jobs: Sequence[J_contra], on_drain: OnDrain | None = None) -> list[R]: ...


class _InProcess(Generic[J, R]):
    """The map of :class:`Serial`: every job in this process."""

    def __init__(self, task: Callable[[J], R]) -> None:
        self.task = task
        self.lost: str | None = None

    def __call__(self, jobs: Sequence[J], on_drain: OnDrain | None = None) -> list[R]:
        return [self.task(job) for job in jobs]


def _serve(task: Callable[[Any], Any], conn: Connection, parent: int) -> None:
    """A forked worker's loop: ``(index, job)`` in, ``(index, ok, task(job))`` out."""
    become_worker(parent)
    while True:
        try:
            message = conn.recv()
        except EOFError:  # the parent closed the pool
            break
        if message is None:
            break
        index, job = message
        try:
            reply = (index, True, task(job))
        except Exception:  # the parent computes it again and sees the error there
            reply = (index, False, None)
        conn.send(reply)


class _ForkedMap(_InProcess[J, R]):
    """Forked workers that each run ``task`` on the jobs sent to them, one at a time."""

    def __init__(self, task: Callable[[J], R], workers: int) -> None:
        super().__init__(task)
        self._workers: list[tuple[Any, Connection]] = []
        ctx = multiprocessing.get_context("fork")
        try:
            for _ in range(workers):
                mine, theirs = ctx.Pipe()
                proc = ctx.Process(target=_serve, args=(task, theirs, os.getpid()), daemon=True)
                proc.start()
                theirs.close()  # the worker holds the only other end: EOF here if it dies
                self._workers.append((proc, mine))
        except OSError as exc:
            self._give_up(exc)

    def __call__(self, jobs: Sequence[J], on_drain: OnDrain | None = None) -> list[R]:
        # A single job runs here: a round trip to a worker would only add latency.
        if self._workers and len(jobs) > 1:
            try:
                return self._in_workers(jobs, on_drain)
            except (EOFError, OSError) as exc:  # a worker died: no result came
                self._give_up(exc)
        return super().__call__(jobs)

    def _in_workers(self, jobs: Sequence[J], on_drain: OnDrain | None) -> list[R]:
        results: dict[int, R] = {}
        pending = deque(enumerate(jobs))
        idle = [conn for _, conn in self._workers]
        busy: set[Any] = set()
        while pending or busy:
            while pending and idle:
                conn = idle.pop()
                conn.send(pending.popleft())
                busy.add(conn)
            if on_drain is not None and not pending and busy and idle:
                drain, on_drain = on_drain, None
                try:
                    drain(dict(results))
                except (EOFError, OSError) as exc:  # the caller's own error, not a lost worker
                    raise RuntimeError(f"on_drain failed: {exc}") from exc
            for ready in wait(list(busy)):
                conn = cast(Connection, ready)
                index, ok, value = conn.recv()
                busy.remove(conn)
                idle.append(conn)
                results[index] = value if ok else self.task(jobs[index])
        return [results[i] for i in range(len(jobs))]

    def _give_up(self, exc: BaseException) -> None:
        self.lost = str(exc) or type(exc).__name__
        self.close()

    def close(self) -> None:
        """Stop the workers now (they hold no state worth waiting for)."""
        for proc, conn in self._workers:
            proc.kill()
            proc.join()
            conn.close()
        self._workers = []


class Executor(Protocol):
    """How an algorithm runs its independent pieces of work (see the module docstring)."""

    processes: int

    def pool(self, task: Callable[[J], R], width: int) -> AbstractContextManager[TaskMap[J, R]]: ...

    def side_by_side(
        self, here: Callable[[], T], there: Callable[[], U], *, idle_only: bool = False
    ) -> tuple[T, U]: ...

    def first_accepted(
        self, first: Callable[[], T], accept: Callable[[T], bool], fallback: Callable[[], U]
    ) -> T | U: ...

    def beside(
        self, there: Callable[[], U], *, idle_only: bool = False
    ) -> AbstractContextManager[Later[U]]: ...


class Serial:
    """Everything in this process, in order."""

    processes = 1

    @contextmanager
    def pool(self, task: Callable[[J], R], width: int) -> Iterator[TaskMap[J, R]]:
        """A map of ``task`` over batches of jobs (``width`` is ignored)."""
        yield _InProcess(task)

    def side_by_side(
        self, here: Callable[[], T], there: Callable[[], U], *, idle_only: bool = False
    ) -> tuple[T, U]:
        """``(here(), there())``: :func:`side_by_side`, forked with more than one process."""
        return side_by_side(here, there, fork=self.processes > 1, idle_only=idle_only)

    def first_accepted(
        self, first: Callable[[], T], accept: Callable[[T], bool], fallback: Callable[[], U]
    ) -> T | U:
        """``first()`` if ``accept`` takes it, else ``fallback()``: :func:`first_accepted`,
        forked with more than one process."""
        return first_accepted(first, accept, fallback, fork=self.processes > 1)

    def beside(
        self, there: Callable[[], U], *, idle_only: bool = False
    ) -> AbstractContextManager[Later[U]]:
        """:func:`beside`, forked with more than one process."""
        return beside(there, fork=self.processes > 1, idle_only=idle_only)


class ForkedProcesses(Serial):
    """Up to ``processes`` forked worker processes (Linux ``fork`` start method).

    Parameters
    ----------
    processes : int
        Largest number of processes working at once, this one included for
        :meth:`side_by_side`.
    """

    def __init__(self, processes: int) -> None:
        self.processes = int(processes)

    @contextmanager
    def pool(self, task: Callable[[J], R], width: int) -> Iterator[TaskMap[J, R]]:
        """``min(processes, width)`` workers forked now, running ``task`` on the jobs of every
        batch; stopped when the block ends (at once on an interrupt)."""
        workers = min(self.processes, int(width))
        if workers <= 1:
            yield _InProcess(task)
            return
        forked = _ForkedMap(task, workers)
        try:
            yield forked
        finally:
            forked.close()


def executor_for(processes: int) -> Serial:
    """:class:`ForkedProcesses` for more than one process, else :class:`Serial`."""
    return ForkedProcesses(processes) if processes > 1 else Serial()
