"""One IPOPT call on the transcribed NLP (:class:`Attempt`), and the session of one solve.

An attempt starts from a warm start or from the primal-dual point of a previous attempt (the
next stage of a homotopy), and turns IPOPT's answer into physical quantities: ``tf``, node
states, controls, costates from the continuity multipliers, bound multipliers of the control,
and the unscaled defects of the acceptance test. A :class:`Session` holds what the strategies
of one :func:`~acrobot_ocp.ocp.solve_min_time` call share: the problem, the grid, the bound
``tf_max``, the warm start, the attempts made so far, the time spent building NLPs, and the
executor a strategy may run independent attempts on.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from ..interrupts import check_interrupted
from ..ipopt import ipopt_options
from ..parallel import Executor, Serial
from ..problem import Problem
from .transcription import Method, _Built, build_nlp
from .warmstart import Guess, constant_guess, guess_from, knot_grid, state_scale

__all__ = ["Attempt", "Session", "ipopt_options"]

T = TypeVar("T")


@dataclass(frozen=True)
class Attempt:
    """The outcome of one IPOPT call, in physical units."""

    strategy: str
    N: int
    status: str
    ipopt_ok: bool
    iterations: int
    time: float
    tf: float
    z: np.ndarray
    u: np.ndarray
    lam: np.ndarray
    nu: np.ndarray
    mu_u: np.ndarray
    max_defect: float
    terminal: float
    feasible: bool
    # Raw NLP primal-dual point and its scaling, to warm-start the next stage of a homotopy.
    raw: tuple[np.ndarray, ...] = field(repr=False, default=())
    T_ref: float = 1.0
    scale: np.ndarray = field(repr=False, default_factory=lambda: np.ones(1))
    #: Node times as fractions of ``tf`` (see :class:`~.warmstart.Guess`); ``None``: uniform.
    grid: np.ndarray | None = field(repr=False, default=None)

    def summary(self) -> dict[str, Any]:
        """The entry of ``OCPResult.stats["attempts"]``."""
        return {
            "strategy": self.strategy,
            "N": self.N,
            "status": self.status,
            "iterations": self.iterations,
            "time": self.time,
            "tf": self.tf,
            "max_defect": self.max_defect,
            "terminal_residual": self.terminal,
        }

    def as_guess(self) -> Guess:
        """States, controls and horizon of this attempt as a warm start."""
        return Guess(self.tf, self.z, self.u, self.grid)


def _start_point(
    built: _Built,
    guess: Guess,
    beta: float,
    *,
    tf_max: float,
    tf_min: float,
    T_ref: float,
    scale: np.ndarray,
    fix: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scaled initial point and variable bounds ``(w0, lbx, ubx)``."""
    N, nx = built.N, built.nx
    s0 = min(guess.tf, tf_max) / T_ref
    w0 = np.concatenate(
        [[s0], (guess.z / scale).ravel(), np.clip(guess.u / beta, -1.0, 1.0)]
    )  # ravel of (N+1, nx) row-major = vec of the (nx, N+1) column-major block
    n_w = 1 + nx * (N + 1) + N
    lbx = np.full(n_w, -np.inf)
    ubx = np.full(n_w, np.inf)
    # 0 < tf <= tf_max: a strictly positive floor keeps the intervals away from zero.
    lbx[0], ubx[0] = max(1e-6 * tf_max, tf_min) / T_ref, tf_max / T_ref
    lbx[-N:], ubx[-N:] = -1.0, 1.0
    if fix is not None:
        # Fixed switching structure: the intervals marked +-1 are held on that bound.
        held = fix != 0
        lbx[-N:][held] = ubx[-N:][held] = fix[held]
        w0[-N:][held] = fix[held]
    return w0, lbx, ubx


def _multipliers(
    built: _Built, w: np.ndarray, p: np.ndarray, lam_g: np.ndarray, *, T_ref: float,
    scale: np.ndarray, beta: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Costates at the nodes, terminal multiplier and control-bound multipliers.

    CasADi's Lagrangian is ``J + lam_g^T g`` with ``J = tf / T_ref`` and the constraints
    scaled by ``1/D``, so the physical multiplier of ``F(z_k) - z_{k+1} = 0`` in
    ``tf + sum lam^T (F - z)`` is ``T_ref lam_g / D``. Stationarity in ``z_{k+1}`` gives the
    discrete adjoint ``lam_{k+1} = Phi_{k+1}^T lam_{k+2}``: the multiplier of interval ``k``
    is the costate at node ``k+1`` (its right end), and the terminal row gives
    ``lam_N = nu grad g(z_N)``. Stationarity in ``z_0`` gives ``lam_0 = -`` (multiplier of
    ``z_0 - z0 = 0``). The bound multipliers of ``v = u / beta`` come from the reduced
    gradient ``-(dJ/dv + lam_g^T dg/dv)``, which equals IPOPT's ``lam_x`` at a KKT point and
    is also defined for controls held fixed on a bound; they are rescaled to the bound on u.
    """
    N, nx = built.N, built.nx
    mult = T_ref * lam_g[: nx * (N + 1)].reshape(N + 1, nx) / scale
    lam = np.vstack([-mult[0], mult[1:]])
    nu = T_ref * lam_g[nx * (N + 1) :]
    grad_v = np.array(built.grad_v(w, p, lam_g)).ravel()
    mu_u = -T_ref * grad_v / beta
    return lam, nu, mu_u


def solve_once(
    built: _Built,
    problem: Problem,
    guess: Guess,
    *,
    tf_max: float,
    scale: np.ndarray,
    rho: float,
    strategy: str,
    feas_tol: float,
    T_ref: float | None = None,
    mult: tuple[np.ndarray, np.ndarray] | None = None,
    tf_min: float = 0.0,
    fix: np.ndarray | None = None,
) -> Attempt:
    """One IPOPT call from ``guess`` (or from the primal-dual point ``mult``)."""
    N, nx = built.N, built.nx
    beta = problem.beta
    T_ref = guess.tf if T_ref is None else T_ref
    p = np.concatenate([problem.z0, [beta, problem.eps, T_ref], scale, [rho], guess.fractions])
    w0, lbx, ubx = _start_point(
        built, guess, beta, tf_max=tf_max, tf_min=tf_min, T_ref=T_ref, scale=scale, fix=fix
    )
    n_g = nx * (N + 1) + built.ng
    start = time.perf_counter()
    kw = {} if mult is None else {"lam_x0": mult[0], "lam_g0": mult[1]}
    sol = built.solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=np.zeros(n_g), ubg=np.zeros(n_g), **kw)
    check_interrupted()  # CasADi turns Ctrl-C into a failed solve; it must not be a fallback
    elapsed = time.perf_counter() - start
    st = built.solver.stats()
    status = str(st.get("return_status", "unknown"))
    w = np.array(sol["x"]).ravel()
    lam_g = np.array(sol["lam_g"]).ravel()
    lam_x = np.array(sol["lam_x"]).ravel()
    tf = float(w[0] * T_ref)
    z = (w[1 : 1 + nx * (N + 1)].reshape(N + 1, nx)) * scale
    u = beta * w[-N:]
    defect = np.array(built.defects(w, p))
    max_defect = float(np.max(np.abs(defect))) if np.all(np.isfinite(defect)) else math.inf
    gT = np.array(problem.terminal_function()(z[-1])).ravel()
    terminal = float(np.max(np.abs(gT))) if np.all(np.isfinite(gT)) else math.inf
    lam, nu, mu_u = _multipliers(built, w, p, lam_g, T_ref=T_ref, scale=scale, beta=beta)
    ipopt_ok = bool(st.get("success", False)) and status in ("Solve_Succeeded",)
    feasible = (
        max_defect <= feas_tol
        and terminal <= feas_tol
        and tf <= tf_max * (1.0 + 1e-12)
        and bool(np.all(np.abs(u) <= beta * (1.0 + 1e-9)))
    )
    return Attempt(
        strategy=strategy, N=N, status=status, ipopt_ok=ipopt_ok,
        iterations=int(st.get("iter_count", 0)), time=elapsed, tf=tf, z=z, u=u, lam=lam,
        nu=nu, mu_u=mu_u, max_defect=max_defect, terminal=terminal, feasible=feasible,
        raw=(w, lam_x, lam_g), T_ref=T_ref, scale=scale, grid=guess.grid,
    )  # fmt: skip


class Session:
    """What the strategies of one direct solve share, and the log of its attempts.

    Parameters
    ----------
    problem : Problem
        The problem solved.
    N : int
        Grid of the problem proper.
    method : RK4 or CVODES
        Integrator over one interval.
    tf_max : float
        Upper bound on ``tf``, s.
    guess : object
        The caller's warm start (``None``: a constant guess), kept for strategies that
        resample it on other grids.
    ipopt, ipopt_warm : tuple
        IPOPT options of a cold and of a warm (primal-dual) start.
    eps_key : float or None
        Cache key of the terminal constraint (see :func:`~.transcription.build_nlp`).
    feas_tol : float
        Acceptance tolerance of the unscaled defects and terminal residual.
    executor : Executor
        Where a strategy may run work that does not depend on the attempt under way (see
        :class:`~.strategies.RegularisedHomotopy`); default :class:`~acrobot_ocp.parallel.Serial`.
    knots : numpy.ndarray or None
        Times (fractions of ``tf``) that every grid of the session has a node on (see
        :func:`~.warmstart.knot_grid`): the warm start's switches. ``None``: uniform grids.
    """

    def __init__(
        self,
        problem: Problem,
        N: int,
        method: Method,
        tf_max: float,
        guess: Any,
        ipopt: tuple[tuple[str, Any], ...],
        ipopt_warm: tuple[tuple[str, Any], ...],
        eps_key: float | None,
        feas_tol: float,
        executor: Executor | None = None,
        knots: np.ndarray | None = None,
    ) -> None:
        self.problem, self.N, self.method, self.tf_max = problem, N, method, tf_max
        self.guess, self.ipopt, self.ipopt_warm = guess, ipopt, ipopt_warm
        self.eps_key, self.feas_tol = eps_key, feas_tol
        self.executor: Executor = Serial() if executor is None else executor
        self.knots = knots
        self.attempts: list[Attempt] = []
        self.build_time = 0.0
        #: The warm start on the grid of the problem proper.
        self.g_N = self.warm(N, guess)

    def warm(self, n: int, source: Any) -> Guess:
        """Warm start on ``n`` intervals from ``source`` (``None``: constant at ``z0``), on the
        session's grid of ``n`` intervals."""
        if source is None:
            return constant_guess(self.problem, n, self.tf_max)
        return guess_from(source, self.problem, n, self.grid(n))

    def grid(self, n: int) -> np.ndarray | None:
        """The session's grid of ``n`` intervals (``None``: uniform)."""
        return None if self.knots is None else knot_grid(self.knots, n)

    def build(self, n: int, opts: tuple[tuple[str, Any], ...]) -> _Built:
        """The NLP of ``n`` intervals with the IPOPT options ``opts``; its time is logged."""
        t0 = time.perf_counter()
        built = build_nlp(self.problem.model, n, self.method, opts, self.eps_key)
        self.build_time += time.perf_counter() - t0
        return built

    def apart(self, work: Callable[[], T]) -> tuple[T, list[Attempt], float]:
        """``work()`` run as a branch of this session that may be dropped: its result, its
        attempts and its build time are returned instead of logged (:meth:`adopt` logs
        them), and it forks nothing. This is what a forked child runs, so a branch run here
        and one run in a child leave the same log."""
        n_before, build_before, executor = len(self.attempts), self.build_time, self.executor
        self.executor = Serial()
        try:
            out = work()
            return out, self.attempts[n_before:], self.build_time - build_before
        finally:
            del self.attempts[n_before:]
            self.build_time, self.executor = build_before, executor

    def adopt(self, branch: tuple[T, list[Attempt], float]) -> T:
        """The result of a branch run :meth:`apart`, its attempts and build time now logged."""
        out, attempts, build_time = branch
        self.attempts.extend(attempts)
        self.build_time += build_time
        return out

    def run(
        self,
        n: int,
        g: Guess,
        rho: float,
        strategy: str,
        *,
        prev: Attempt | None = None,
        cap: float | None = None,
        floor: float = 0.0,
        fix: np.ndarray | None = None,
    ) -> Attempt:
        """One attempt, appended to :attr:`attempts` and returned.

        With ``prev`` it is the next stage of a homotopy on the same grid: the previous
        primal-dual point in the previous scaling, so that its multipliers carry over.
        ``cap`` (default ``tf_max``) and ``floor`` bound ``tf``; ``fix`` holds intervals on
        their bounds.
        """
        cap = self.tf_max if cap is None else cap
        if prev is not None:
            built = self.build(n, self.ipopt_warm)
            a = solve_once(
                built, self.problem, prev.as_guess(), tf_max=cap, scale=prev.scale, rho=rho,
                strategy=strategy, feas_tol=self.feas_tol, T_ref=prev.T_ref,
                mult=(prev.raw[1], prev.raw[2]), tf_min=floor,
            )  # fmt: skip
        else:
            built = self.build(n, self.ipopt)
            a = solve_once(
                built, self.problem, g, tf_max=cap, scale=state_scale(g, self.problem),
                rho=rho, strategy=strategy, feas_tol=self.feas_tol, tf_min=floor, fix=fix,
            )  # fmt: skip
        self.attempts.append(a)
        return a

    def ok(self, a: Attempt) -> bool:
        """Whether an attempt is acceptable: IPOPT converged, feasible, ``tf <= tf_max``."""
        return a.ipopt_ok and a.feasible and a.tf <= self.tf_max * (1.0 + 1e-12)
