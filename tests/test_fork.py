"""One computation beside another in a forked child (acrobot_ocp._fork.side_by_side)."""

from __future__ import annotations

import os

import pytest

from acrobot_ocp._fork import side_by_side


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
