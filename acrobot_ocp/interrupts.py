"""Ctrl-C that reaches the caller, through solvers that swallow it.

CasADi checks for signals inside IPOPT's iteration callback. When Python's SIGINT handler
raises there, CasADi catches the ``KeyboardInterrupt``, prints a warning, and returns from the
solve with the status ``NonIpopt_Exception_Thrown``. To the solver's caller this looks like
one more failed solve, so it would go on to its next fallback strategy. A handler that only
records the signal without raising is no better: IPOPT then runs to the end of the solve.

So :func:`catch_interrupts` installs a handler that does both. It records the interrupt, so
nothing downstream can lose it. It also raises ``KeyboardInterrupt``, so that pure-Python code
stops at once and IPOPT aborts its current iteration. The solvers call
:func:`check_interrupted` after every NLP solve and between independent work items. That call
raises ``KeyboardInterrupt`` again if an interrupt was recorded, and costs nothing when none
was. Outside :func:`catch_interrupts`, nothing is ever recorded, and
:func:`check_interrupted` does nothing.

As a second line of defence, for code paths without such a check, the handler also starts a
timer (SIGALRM, every :data:`REPEAT` seconds) that raises ``KeyboardInterrupt`` again until
the block exits. Each repeat either aborts the IPOPT solve that is running, or stops the
Python code between two solves.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["REPEAT", "catch_interrupts", "check_interrupted", "interrupted"]

#: Interval, s, at which a recorded interrupt is raised again until the caller stops. It leaves
#: time for ``finally`` blocks (closing worker pools) to run between two repeats.
REPEAT = 0.25

#: ``since``: the time (``time.monotonic()``) of the first interrupt recorded; ``armed``:
#: whether the handlers may raise (False once the block is left, so a late repeat is a no-op).
_STATE: dict[str, float | bool | None] = {"since": None, "armed": False}


def _record(signum: int, frame: FrameType | None) -> None:
    if not _STATE["armed"]:
        return
    if _STATE["since"] is None:
        _STATE["since"] = time.monotonic()
        signal.setitimer(signal.ITIMER_REAL, REPEAT, REPEAT)
    raise KeyboardInterrupt


def _disarm(previous: dict[int, object]) -> None:
    _STATE["armed"] = False  # first: from here on a pending repeat returns without raising
    signal.setitimer(signal.ITIMER_REAL, 0.0, 0.0)
    for s, handler in previous.items():
        signal.signal(s, handler)  # type: ignore[arg-type]
    _STATE["since"] = None


def interrupted() -> bool:
    """Whether an interrupt was recorded since :func:`catch_interrupts` was entered."""
    return _STATE["since"] is not None


def check_interrupted() -> None:
    """Raise ``KeyboardInterrupt`` if an interrupt was recorded, even if a solver caught it.

    Call this after every solver call that may swallow the interrupt, such as an IPOPT solve
    through CasADi, and between independent work items. The record stays set, so every later
    check raises again, until :func:`catch_interrupts` exits.
    """
    if _STATE["since"] is not None:
        raise KeyboardInterrupt


@contextmanager
def catch_interrupts(signals: tuple[int, ...] = (signal.SIGINT,)) -> Iterator[None]:
    """Record and raise on ``signals`` (default: SIGINT) while the block runs.

    The previous handlers (of ``signals`` and of SIGALRM, used by the repeats) are restored,
    the repeat timer is stopped and the record is cleared on exit. In a thread other than the
    main one, signal handlers cannot be installed, so the block runs unchanged.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _STATE["since"] = None
    _STATE["armed"] = True
    previous: dict[int, object] = {}
    try:
        for s in (*signals, signal.SIGALRM):
            previous[s] = signal.signal(s, _record)
        yield
    finally:
        while True:  # a repeat may land inside _disarm before the flag is cleared: once more
            try:
                _disarm(previous)
                break
            except KeyboardInterrupt:
                continue
