"""The executors of acrobot_ocp.parallel: forked maps, one computation beside another, and
where a fork is safe."""

from __future__ import annotations

import os

import pytest

import acrobot_ocp.parallel as parallel
from acrobot_ocp.parallel import (
    ForkedProcesses,
    Serial,
    executor_for,
    first_accepted,
    fork_is_safe,
    side_by_side,
)


def _pid() -> int:
    return os.getpid()


def test_there_runs_in_a_child_beside_here():
    here, there = side_by_side(_pid, _pid, fork=True)
    assert here == os.getpid()
    assert there != os.getpid()  # computed in the child, pickled back
    assert side_by_side(_pid, _pid, fork=False) == (os.getpid(), os.getpid())


def test_a_child_that_dies_costs_time_not_the_result():
    parent = os.getpid()

    def dies_in_the_child() -> int:
        if os.getpid() != parent:
            os._exit(3)  # killed (out of memory, a signal): no result, no exception
        return 42

    assert side_by_side(lambda: 1, dies_in_the_child, fork=True) == (1, 42)


def _unpicklable_here() -> None:
    raise ValueError("cannot rebuild this here")


class _ArrivesBroken:
    """Pickles in the child, fails to unpickle in the parent."""

    def __reduce__(self):
        return (_unpicklable_here, ())


def test_a_result_that_does_not_arrive_whole_is_computed_here():
    parent = os.getpid()

    def result():
        return _ArrivesBroken() if os.getpid() != parent else "computed here"

    assert side_by_side(lambda: 1, result, fork=True) == (1, "computed here")


def test_an_error_in_the_child_is_raised_here():
    calls = []

    def fails() -> None:
        calls.append(os.getpid())  # only this process's list is seen here
        raise ValueError("bad input")

    with pytest.raises(ValueError, match="bad input"):
        side_by_side(lambda: 1, fails, fork=True)
    assert calls == [os.getpid()]  # the child's attempt left no trace; this one raised


def test_an_interrupt_here_kills_the_child(tmp_path):
    import time

    pid_file = tmp_path / "child.pid"

    def sleeps() -> None:
        pid_file.write_text(str(os.getpid()))
        time.sleep(60)

    def interrupted() -> None:
        while not pid_file.exists() or not pid_file.read_text():
            time.sleep(0.01)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        side_by_side(interrupted, sleeps, fork=True)
    with pytest.raises(ProcessLookupError):  # killed and reaped, not left to sleep
        os.kill(int(pid_file.read_text()), 0)


def test_an_idle_only_child_runs_at_the_lowest_priority():
    mine = os.nice(0)
    here, there = side_by_side(lambda: os.nice(0), lambda: os.nice(0), fork=True, idle_only=True)
    assert (here, there) == (mine, 19)
    assert side_by_side(lambda: 1, lambda: os.nice(0), fork=True)[1] == mine


@pytest.mark.parametrize("fork", [True, False])
def test_a_refused_first_result_gives_the_fallback(fork):
    result = first_accepted(lambda: -1, lambda x: x > 0, _pid, fork=fork)
    assert (result != os.getpid()) == fork  # the fallback ran in the child when forked
    assert first_accepted(lambda: 5, lambda x: x > 0, _pid, fork=fork) == 5


def test_an_accepted_first_result_does_not_wait_for_the_fallback(tmp_path):
    import time

    pid_file = tmp_path / "child.pid"

    def slow_fallback() -> str:
        pid_file.write_text(str(os.getpid()))
        time.sleep(60)
        return "fallback"

    def first() -> str:
        while not pid_file.exists() or not pid_file.read_text():
            time.sleep(0.01)
        return "first"

    start = time.perf_counter()
    assert first_accepted(first, lambda x: x == "first", slow_fallback, fork=True) == "first"
    assert time.perf_counter() - start < 30.0
    with pytest.raises(ProcessLookupError):  # the fallback's child is killed and reaped
        os.kill(int(pid_file.read_text()), 0)


def test_a_fallback_whose_child_dies_is_computed_here():
    parent = os.getpid()

    def dies_in_the_child() -> int:
        if os.getpid() != parent:
            os._exit(3)
        return 42

    assert first_accepted(lambda: 0, lambda x: x > 0, dies_in_the_child, fork=True) == 42
    assert Serial().first_accepted(lambda: 0, lambda x: x > 0, lambda: 7) == 7


def _square_and_pid(x: int) -> tuple[int, int]:
    return x * x, os.getpid()


def test_a_forked_map_gives_the_serial_results_in_order():
    jobs = list(range(7))
    with Serial().pool(_square_and_pid, 3) as run:
        serial = run(jobs)
    with ForkedProcesses(2).pool(_square_and_pid, 3) as run:
        forked = run(jobs)
        again = run(jobs[:1])  # a single job runs here
        assert run.lost is None
    assert [r for r, _ in forked] == [r for r, _ in serial] == [x * x for x in jobs]
    assert {pid for _, pid in forked} - {os.getpid()}  # computed in the workers
    assert again == [(0, os.getpid())]


def test_a_closure_is_a_task():
    """Workers inherit the task by the fork: it need not be picklable."""
    offset = {"value": 10}
    with ForkedProcesses(2).pool(lambda x: x + offset["value"], 4) as run:
        assert run([1, 2, 3]) == [11, 12, 13]


def test_a_dead_worker_costs_time_not_the_results():
    parent = os.getpid()

    def dies_in_a_worker(x: int) -> int:
        if os.getpid() != parent:
            os._exit(3)
        return -x

    with ForkedProcesses(2).pool(dies_in_a_worker, 2) as run:
        assert run([1, 2, 3]) == [-1, -2, -3]
        assert run.lost is not None
        assert run([4, 5]) == [-4, -5]  # later batches run here


def test_an_error_in_a_worker_is_raised_here():
    def fails(x: int) -> int:
        raise ValueError(f"bad job {x}")

    with pytest.raises(ValueError, match="bad job"), ForkedProcesses(2).pool(fails, 2) as run:
        run([1, 2])


def test_executor_for():
    assert type(executor_for(1)) is Serial and executor_for(1).processes == 1
    forked = executor_for(3)
    assert isinstance(forked, ForkedProcesses) and forked.processes == 3


def test_default_processes_inside_a_pool_worker_or_where_a_fork_is_unsafe(monkeypatch):
    """One process per usable CPU, but 1 inside a pool's worker (a sweep's workers already use
    every core) and 1 where a fork is unsafe."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(4)), raising=False)
    monkeypatch.setattr(parallel, "fork_is_safe", lambda: True)
    assert parallel.default_processes() == 4
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork")) as pool:
        assert pool.submit(parallel.default_processes).result() == 1  # the patches carry over
    monkeypatch.setattr(parallel, "fork_is_safe", lambda: False)
    assert parallel.default_processes() == 1


def test_a_fork_beside_another_thread_is_unsafe():
    """A thread (a Jupyter kernel's, a progress bar's) may hold a lock at the fork and
    deadlock the child."""
    import threading

    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert not fork_is_safe()
    finally:
        stop.set()
        other.join()


def _sleep_then_square(x: float) -> float:
    import time

    time.sleep(x)
    return x * x


def test_a_map_calls_on_drain_once_its_last_jobs_run():
    """With the last job handed out and a worker still busy, the map calls on_drain once,
    with the results already in (the slow job is not among them)."""
    calls = []
    jobs = [0.0, 0.0, 0.0, 0.5]
    with ForkedProcesses(2).pool(_sleep_then_square, 2) as run:
        out = run(jobs, on_drain=lambda done: calls.append(dict(done)))
    assert out == [x * x for x in jobs]
    assert len(calls) == 1 and 3 not in calls[0] and set(calls[0]) <= {0, 1, 2}
    assert all(calls[0][i] == jobs[i] ** 2 for i in calls[0])
    with Serial().pool(_sleep_then_square, 2) as run:  # no worker: nothing to wait for
        assert run(jobs, on_drain=calls.append) == out and len(calls) == 1
