"""The strategies of the direct solve, as a registry of named strategy objects.

:func:`~acrobot_ocp.ocp.solve_min_time` tries the strategies of its chain in turn until one
returns an accepted attempt. Each strategy is a small frozen object with a ``name`` and a
call ``strategy(session) -> Attempt | None`` on the shared :class:`~.attempt.Session`; the
registry :data:`STRATEGIES` maps the names a caller may list to them.

1. ``"regularised-homotopy"`` (:class:`RegularisedHomotopy`): ``tf / T_ref + rho mean(v^2)``
   from the warm start, continued in ``rho`` down to a small weight, then ``rho = 0`` with the
   switching structure held (:func:`fixed_structure`), then a polish of the full problem;
2. ``"direct"`` (:class:`Direct`): the plain problem from the warm start;
3. ``"tf-continuation"`` (:class:`HorizonContinuation`): a floor ``tf >= tf_floor`` lowered by
   3 % per stage;
4. ``"grid-continuation"`` (:class:`GridContinuation`): ``N/4 -> N/2 -> N``, each level
   interpolated into the next.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Any, Protocol

import numpy as np

from .attempt import Attempt, Session

__all__ = [
    "DEFAULT_CHAIN",
    "STRATEGIES",
    "Direct",
    "GridContinuation",
    "HorizonContinuation",
    "RegularisedHomotopy",
    "Strategy",
    "fixed_structure",
]


class Strategy(Protocol):
    """A way to reach an accepted solution of the direct problem."""

    @property
    def name(self) -> str: ...

    def __call__(self, session: Session) -> Attempt | None: ...


@dataclass(frozen=True)
class Direct:
    """The plain solve from the warm start."""

    name: str = "direct"

    def __call__(self, session: Session) -> Attempt | None:
        a = session.run(session.N, session.g_N, 0.0, self.name)
        return a if session.ok(a) else None


@dataclass(frozen=True)
class HorizonContinuation:
    """A floor ``tf >= tf_floor`` below the warm start's time as a trust region on the horizon.

    Each stage is a modest step from a feasible point, and the first stage whose floor is
    inactive at the solution solves the original problem. The floor is lowered by the factor
    ``1 - step`` per stage, each stage warm-started with the previous primal-dual point.
    """

    name: str = "tf-continuation"
    step: float = 0.03
    stages: int = 12

    def __call__(self, session: Session) -> Attempt | None:
        prev: Attempt | None = None
        floor = min(session.g_N.tf, session.tf_max)
        for _ in range(self.stages):
            floor *= 1.0 - self.step
            a = session.run(session.N, session.g_N, 0.0, self.name, prev=prev, floor=floor)
            if not (a.ipopt_ok and a.feasible):
                return None
            prev = a
            if a.tf > floor * (1.0 + 1e-6):
                return a if session.ok(a) else None
        return None


#: Weights of the regularised homotopy's continuation (the problem proper, rho = 0, follows
#: with the switching structure held).
RHOS = (30.0, 10.0, 1.0, 1e-1, 1e-2, 1e-3)
#: Weights tried in turn for the homotopy's first, cold stage: IPOPT from the feedback start
#: fails (iteration cap) on a sizeable share of the cases for any one weight, and on different
#: cases for different weights, so several are tried.
RHO_START = (1e-1, 1.0, 10.0, 30.0, 3.0)
#: Halvings (in log rho) of a failed continuation step before the homotopy gives up.
BISECT = 2


def _solved(a: Attempt) -> bool:
    """IPOPT converged and the unscaled constraints hold: a stage to continue from."""
    return a.ipopt_ok and a.feasible


@dataclass(frozen=True)
class RegularisedHomotopy:
    """``J = tf / T_ref + rho mean(v^2)``, smooth and strictly convex in the controls.

    The first stage starts from the warm start with the weights of ``rho_start`` in turn
    (two at a time: the homotopy from the second weight of a pair runs beside the first's
    stage, on the session's executor, and is used only when that stage fails); each later
    stage starts from the previous primal-dual point, down to ``rhos[-1]``, then the
    fixed-structure stage (:func:`fixed_structure`). A failed step is retried from the
    previous stage's states and controls only (the primal-dual point can be too close to the
    bounds for a stage that moves far), then halved in ``log rho``, at most ``bisect`` times
    per step.
    """

    name: str = "regularised-homotopy"
    rhos: tuple[float, ...] = RHOS
    rho_start: tuple[float, ...] = RHO_START
    bisect: int = BISECT

    def __call__(self, session: Session) -> Attempt | None:
        return self._from(session, self.rho_start)

    def _from(self, session: Session, weights: tuple[float, ...]) -> Attempt | None:
        """The homotopy from the first of ``weights`` whose cold stage IPOPT solves.

        The weights go two at a time: while the first one's cold stage runs, the homotopy
        from the second runs beside it on the session's executor, so a pair of weights that
        fail (mostly at the iteration cap) costs no more than its slower stage; the result,
        and the log of attempts, are those of trying the weights in turn.
        """
        if not weights:
            return None
        if len(weights) == 1:
            return self._from_one(session, weights[0])[1]
        first = partial(session.run, session.N, session.g_N, weights[0], self.name)
        if session.executor.processes > 1:
            # Built before the fork, so that the child inherits the solvers of both starts.
            session.build(session.N, session.ipopt)
            session.build(session.N, session.ipopt_warm)
        second = partial(session.apart, partial(self._from_one, session, weights[1]))
        out = session.executor.first_accepted(first, _solved, second)
        if isinstance(out, Attempt):
            return self._continue(session, out, weights[0])
        cold_solved, result = session.adopt(out)
        return result if cold_solved else self._from(session, weights[2:])

    def _from_one(self, session: Session, rho: float) -> tuple[bool, Attempt | None]:
        """Whether the cold stage of weight ``rho`` solved, and the homotopy from it."""
        a = session.run(session.N, session.g_N, rho, self.name)
        return (True, self._continue(session, a, rho)) if _solved(a) else (False, None)

    def _continue(self, session: Session, prev: Attempt, rho: float) -> Attempt | None:
        """The continuation from the solved stage ``prev`` of weight ``rho``."""
        todo = [r for r in self.rhos if r < rho]
        halvings = 0
        while todo:
            target = todo[0]
            a = session.run(session.N, session.g_N, target, self.name, prev=prev)
            if not _solved(a):
                a = session.run(session.N, prev.as_guess(), target, self.name)
            if _solved(a):
                prev, rho = a, target
                todo.pop(0)
                halvings = 0
                continue
            if halvings >= self.bisect:
                return None
            halvings += 1
            todo.insert(0, math.sqrt(rho * target))
        return fixed_structure(session, prev, self.name)


def fixed_structure(session: Session, src: Attempt, strategy: str) -> Attempt | None:
    """``rho = 0`` with the switching structure of ``src`` held, then a polish.

    Intervals on a bound in ``src`` (and not next to a switch) are fixed on it, the others
    and ``tf`` stay free: a near-square Newton problem that converges in a few iterations. It
    is a KKT point of the full problem when every held interval's bound multiplier has the
    sign of its bound (``mu_u u >= 0``); an interval with the wrong sign is freed and the
    stage repeated. A final unconstrained polish from the primal-dual point confirms it on
    the problem proper.
    """
    N = session.N
    v = src.u / session.problem.beta
    fix = np.where(v >= 1 - 1e-3, 1.0, np.where(v <= -1 + 1e-3, -1.0, 0.0))
    free = fix == 0
    near = free | np.r_[free[1:], False] | np.r_[False, free[:-1]]
    fix[near] = 0.0
    cur = src
    for _ in range(4):
        a = session.run(N, cur.as_guess(), 0.0, strategy, fix=fix)
        if not (a.ipopt_ok and a.feasible):
            return None
        wrong = (fix != 0) & (a.mu_u * fix < 0)
        cur = a
        if not wrong.any():
            break
        fix[wrong] = 0.0
    else:
        return None
    polish = session.run(N, session.g_N, 0.0, strategy, prev=cur)
    if session.ok(polish):
        return polish
    return cur if session.ok(cur) else None


@dataclass(frozen=True)
class GridContinuation:
    """``N/4 -> N/2 -> N``, each level interpolated into the next.

    A coarse grid is a restriction of the fine one and may not reach the terminal set within
    ``tf_max``, so the coarse levels get a longer horizon (``coarse_cap`` times ``tf_max``).
    """

    name: str = "grid-continuation"
    coarse_cap: float = 1.25

    def __call__(self, session: Session) -> Attempt | None:
        N = session.N
        src: Any = session.guess
        for n in [n for n in (N // 4, N // 2) if n >= 4]:
            a = session.run(
                n, session.warm(n, src), 0.0, self.name, cap=self.coarse_cap * session.tf_max
            )
            if a.feasible:
                src = a.as_guess()
        a = session.run(N, session.warm(N, src), 0.0, self.name)
        return a if session.ok(a) else None


#: The registry: strategy name -> strategy object.
STRATEGIES: dict[str, Strategy] = {
    s.name: s for s in (RegularisedHomotopy(), Direct(), HorizonContinuation(), GridContinuation())
}
#: The strategies tried in turn by default.
DEFAULT_CHAIN = ("regularised-homotopy", "direct", "tf-continuation", "grid-continuation")
