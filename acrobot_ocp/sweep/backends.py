"""Back ends of a sweep: strategies that evaluate a list of points and yield their records.

Each back end is a small class registered in :data:`REGISTRY` under its name; the engine asks
the registry for one (:func:`make_backend`) and never branches on the name. A back end's
:meth:`~Backend.start` does its set-up at once -- the process pool is started and every
point submitted, the Dask scheduler connected -- so that a failure (an unreachable scheduler)
is raised before the progress bar, and no thread exists yet when a pool forks. It returns a
:class:`PointStream`: the ``(point id, record)`` pairs in completion order, and a ``close()``
that releases the workers (at once when the stream was not drained: an interrupt).

Every back end runs :func:`~acrobot_ocp.sweep.points.run_point` on the same plain-data
points, so the numbers do not depend on the back end.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Generator, Iterator, Mapping, Sequence
from types import MappingProxyType
from typing import Any, ClassVar, Protocol

from .. import parallel
from .points import PointFunction, run_point

__all__ = [
    "BACKENDS",
    "REGISTRY",
    "Backend",
    "DaskBackend",
    "PointStream",
    "ProcessBackend",
    "SchedulerUnreachableError",
    "SerialBackend",
    "make_backend",
]

#: A finished point: its id and its record.
Outcome = tuple[str, dict[str, Any]]


class SchedulerUnreachableError(ConnectionError, ValueError):
    """No Dask scheduler answers at the address given, within the connect timeout.

    A :class:`ConnectionError`, and a :class:`ValueError` of the address: a caller that
    reports bad input in one line (the command line) reports this one too.
    """


class PointStream(Protocol):
    """The records of the submitted points as they finish."""

    def __iter__(self) -> Iterator[Outcome]: ...

    def close(self) -> None: ...


class Backend(Protocol):
    """A strategy that evaluates points: ``start(fn, todo)`` -> a :class:`PointStream`."""

    name: ClassVar[str]

    def start(self, fn: PointFunction, todo: Sequence[Mapping[str, Any]]) -> PointStream: ...


# -------------------------------------------------------------------------------------- serial
class SerialBackend:
    """Evaluate the points one after the other in this process.

    A point during which Ctrl-C or a kill arrived is dropped and the sweep stops. CasADi
    checks for Ctrl-C inside long solves and turns it into a failed solve (IPOPT's
    ``User_Requested_Stop``), swallowing the ``KeyboardInterrupt``: without a watch the kill
    would be ignored and the interrupted point's degraded result written as a row. Here the
    signal is noted before the previous handler runs, and the point's record is not trusted
    (a resume recomputes it).
    """

    name: ClassVar[str] = "serial"

    def __init__(self, workers: int = 1, scheduler: str | None = None) -> None:
        del workers, scheduler  # one process; the options of the other back ends do not apply

    def start(self, fn: PointFunction, todo: Sequence[Mapping[str, Any]]) -> PointStream:
        return _serial(fn, todo)


def _serial(fn: PointFunction, todo: Sequence[Mapping[str, Any]]) -> Generator[Outcome, None, None]:
    import signal

    seen: list[int] = []
    previous: dict[int, Any] = {}

    def note(signum: int, frame: Any) -> None:
        seen.append(signum)
        previous[signum](signum, frame)

    for sig in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(sig)
        if callable(handler):  # only Python handlers (SIG_DFL kills at once, rows are flushed)
            try:
                signal.signal(sig, note)
            except ValueError:  # not the main thread: signals are not ours to watch
                break
            previous[sig] = handler
    try:
        for point in todo:
            result = run_point(fn, point)
            if seen:
                raise KeyboardInterrupt
            yield result
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


# ----------------------------------------------------------------------------------- processes
def _process_context() -> Any:
    """``fork`` when it is safe (:func:`~acrobot_ocp.parallel.fork_is_safe`), else ``spawn``.

    A forked worker inherits the parent's built models (the sympy derivation and code
    generation take seconds per process); spawned workers rebuild the model once each.
    """
    import multiprocessing

    return multiprocessing.get_context("fork" if parallel.fork_is_safe() else "spawn")


def _worker_init() -> None:
    """Workers die on SIGTERM: a forked worker would otherwise inherit a handler the parent
    installed (the CLI turns SIGTERM into KeyboardInterrupt), and the pool would catch that
    as the point's exception and keep the worker computing."""
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_DFL)


class _PoolStream:
    """The futures of a process pool, yielded as they complete."""

    def __init__(self, pool: Any, futures: list[Any]) -> None:
        self._pool = pool
        self._futures = futures
        self._drained = False

    def __iter__(self) -> Iterator[Outcome]:
        from concurrent.futures import FIRST_COMPLETED, wait

        pending = set(self._futures)
        while pending:
            # Wake up twice a second: a signal delivered to a helper thread (a kill) is only
            # handled when the main thread runs, not while it blocks indefinitely.
            finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            for fut in finished:
                yield fut.result()
        self._drained = True

    def close(self) -> None:
        """Shut the pool down; when interrupted (Ctrl-C, a kill turned into
        KeyboardInterrupt, an error), stop the running points now instead of waiting up to a
        point's duration for them: their rows are not written and a resume recomputes them."""
        if not self._drained:
            parallel.terminate_workers(self._pool)
        self._pool.shutdown(wait=True, cancel_futures=True)


class ProcessBackend:
    """A :class:`concurrent.futures.ProcessPoolExecutor` of ``workers`` processes (forked
    when safe, else spawned)."""

    name: ClassVar[str] = "processes"

    def __init__(self, workers: int = 1, scheduler: str | None = None) -> None:
        del scheduler
        self.workers = workers

    def start(self, fn: PointFunction, todo: Sequence[Mapping[str, Any]]) -> PointStream:
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(
            max_workers=min(self.workers, len(todo)),
            mp_context=_process_context(),
            initializer=_worker_init,
        )
        try:
            futures = [pool.submit(run_point, fn, p) for p in todo]
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        return _PoolStream(pool, futures)


# ---------------------------------------------------------------------------------------- dask
class _DaskStream:
    """The futures of a Dask client, yielded as they complete."""

    def __init__(self, client: Any, cluster: Any, futures: list[Any]) -> None:
        self._client = client
        self._cluster = cluster
        self._futures = futures

    def __iter__(self) -> Iterator[Outcome]:
        from dask.distributed import as_completed

        for fut in as_completed(self._futures):
            yield fut.result()

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


class DaskBackend:
    """A ``dask.distributed`` client on a running scheduler, or on a ``LocalCluster`` of
    ``workers`` single-threaded processes (CasADi/IPOPT solvers are not shared between
    threads).

    Attributes
    ----------
    connect_timeout : float
        Seconds to wait for the scheduler before giving up with a
        :class:`SchedulerUnreachableError`.
    """

    name: ClassVar[str] = "dask"
    connect_timeout: ClassVar[float] = 5.0

    def __init__(self, workers: int = 1, scheduler: str | None = None) -> None:
        self.workers = workers
        self.scheduler = scheduler

    def start(self, fn: PointFunction, todo: Sequence[Mapping[str, Any]]) -> PointStream:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ImportError(
                "backend 'dask' needs dask.distributed: pip install 'acrobot_ocp[dask]'"
            ) from None
        cluster = None
        if self.scheduler:
            client = self._connect(Client, self.scheduler)
        else:
            cluster = LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
            )
            client = Client(cluster)
        try:
            futures = [client.submit(run_point, fn, p, pure=False) for p in todo]
        except BaseException:
            _DaskStream(client, cluster, []).close()
            raise
        return _DaskStream(client, cluster, futures)

    def _connect(self, client_type: Callable[..., Any], address: str) -> Any:
        """A client on ``address``, or one line saying why not.

        Raises
        ------
        ValueError
            The address is malformed (no port, an unknown scheme).
        SchedulerUnreachableError
            No scheduler answered within :attr:`connect_timeout` (a ``ConnectionError``).
        """
        try:
            return client_type(address, timeout=self.connect_timeout)
        except ValueError as exc:
            raise ValueError(f"dask scheduler {address!r}: {_one_line(exc)}") from None
        except Exception as exc:  # OSError on a timeout; other errors from a non-Dask peer
            raise SchedulerUnreachableError(
                f"dask scheduler {address} is unreachable: {_one_line(exc)}"
            ) from None


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


# ------------------------------------------------------------------------------------ registry
#: Back-end name -> its class; constructed as ``cls(workers=..., scheduler=...)``.
REGISTRY: Mapping[str, Callable[..., Backend]] = MappingProxyType(
    {cls.name: cls for cls in (SerialBackend, ProcessBackend, DaskBackend)}
)

#: The back-end names, in the order the command line offers them.
BACKENDS: tuple[str, ...] = tuple(REGISTRY)


def make_backend(name: str, *, workers: int | None = None, scheduler: str | None = None) -> Backend:
    """The back end called ``name``, with its options checked.

    Parameters
    ----------
    name : str
        A key of :data:`REGISTRY`.
    workers : int, optional
        Worker processes of ``processes`` and of a local Dask cluster (default: all cores).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); only with ``dask``.

    Raises
    ------
    ValueError
        Unknown name, a worker count that is not a positive integer, or a scheduler address
        for a back end other than ``dask``.
    """
    if name not in REGISTRY:
        raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
    if workers is not None and (
        isinstance(workers, bool) or int(workers) != workers or workers < 1
    ):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if scheduler and name != DaskBackend.name:
        raise ValueError(f"a scheduler address needs backend 'dask', got backend {name!r}")
    count = int(workers) if workers else (os.cpu_count() or 1)
    return REGISTRY[name](workers=count, scheduler=scheduler)
