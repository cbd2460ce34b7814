"""The direct minimum-time solve: options, warm start, the strategy chain, the result."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from ..options import DirectOptions
from ..parallel import default_processes, executor_for
from ..problem import Problem
from .attempt import Attempt, Session, ipopt_options
from .result import OCPResult
from .strategies import DEFAULT_CHAIN, STRATEGIES
from .transcription import CVODES, RK4, Method, accurate_substeps, terminal_in_eps
from .warmstart import Guess, feedback_guess, guess_from, knot_grid, state_scale, switch_knots

__all__ = ["solve_min_time"]

#: Tolerance of the acceptance test on the unscaled constraints (continuity defects and the
#: terminal constraint), independent of IPOPT's own scaled convergence test.
_FEAS_TOL = 1e-9
#: CPU-time cap of one IPOPT call, s: a bad problem ends with a status, never a hang.
_MAX_CPU = 60.0


def _options(problem: Problem, method: Method | None, **given: Any) -> tuple[DirectOptions, Method]:
    """The call's arguments over the problem's ``[direct]`` options, and the integrator."""
    opts = problem.options("direct").merged(source="solve_min_time", **given)
    if method is None:
        method = RK4(substeps=opts.substeps) if opts.integrator == "rk4" else CVODES()
    if not isinstance(method, (RK4, CVODES)):
        raise ValueError(f"method must be RK4(...) or CVODES(...), got {method!r}")
    return opts, method


def _sized_for(
    method: Method,
    problem: Problem,
    guess: Any,
    opts: DirectOptions,
    knots: np.ndarray | None = None,
) -> Method:
    """The default RK4 with as many substeps as the warm start needs on its grid (``[direct]
    substep_tol``); any other method, or no warm start to measure, as it is."""
    if not isinstance(method, RK4) or guess is None:
        return method
    g = guess_from(guess, problem, opts.N, None if knots is None else knot_grid(knots, opts.N))
    substeps = accurate_substeps(
        problem.model, g, state_scale(g, problem), method.substeps, opts.substep_tol
    )
    return method if substeps == method.substeps else replace(method, substeps=substeps)


def _bang_arcs(guess: Any, problem: Problem, N: int) -> int:
    """The number of bang arcs of a warm start: its switch times where it has them (a
    feedback or an optimal trajectory), else the sign changes of its control on ``N``
    intervals."""
    switches = getattr(guess, "switch_times", None)
    if switches is not None:
        return int(np.size(switches)) + 1
    u = np.sign(np.asarray(guess_from(guess, problem, N).u, dtype=float))
    u = u[u != 0.0]
    return 1 + int(np.count_nonzero(u[1:] != u[:-1]))


#: A warm start with more bang arcs than this is a long swing-up to the direct solve.
MANY_ARCS = 10
#: IPOPT's ceiling on the constraint violation for a long swing-up, and on a grid with a
#: node on every switch of the warm start (see :func:`~acrobot_ocp.ipopt.ipopt_options`).
LONG_CEILING = 1e-2


def _grid_for(problem: Problem, guess: Any, opts: DirectOptions) -> tuple[DirectOptions, bool]:
    """``opts`` for a warm start of more than :data:`MANY_ARCS` bang arcs (a long swing-up),
    and whether it is one.

    A long swing-up gets at least ``intervals_per_arc`` intervals and ``iterations_per_arc``
    IPOPT iterations per arc (and :data:`LONG_CEILING`), and by default a node on every
    switch of the warm start; any other keeps ``N`` and ``max_iter``. A grid trajectory
    switches on a node (or holds a mean control over the interval in between), so a coarse
    grid's best time lies above the exact optimum by about the number of switches times the
    interval: on an 18.8 s swing-up with 18 arcs, N = 100 leaves no grid trajectory
    faster than the energy law (``tf_max``). A uniform grid also holds a warm start only
    approximately, through the mean control of every interval with a switch: along a long
    swing-up the grid flow from ``z0`` under those controls drifts far from the warm start,
    and IPOPT often fails from it.
    """
    if guess is None:
        return opts, False
    arcs = _bang_arcs(guess, problem, opts.N)
    if arcs <= MANY_ARCS:
        return opts, False
    return replace(
        opts,
        N=max(opts.N, arcs * opts.intervals_per_arc),
        max_iter=max(opts.max_iter, arcs * opts.iterations_per_arc),
    ), True


def _warm_start(problem: Problem, guess: Any, opts: DirectOptions) -> tuple[Any, float]:
    """The warm-start source (the feedback trajectory by default) and the bound ``tf_max``.

    A feedback trajectory proves its own final time feasible, so it is the default bound; a
    direct solution passes on its own bound.
    """
    tf_max = opts.tf_max
    if guess is None and opts.warm_start == "feedback":
        guess = feedback_guess(problem)
    if guess is not None and not isinstance(guess, (Guess, OCPResult)):
        if getattr(guess, "success", True) is False:
            raise ValueError("guess trajectory did not reach the terminal surface (success=False)")
        if tf_max is None:
            tf_max = float(guess.tf)
    elif isinstance(guess, OCPResult) and tf_max is None:
        tf_max = float(guess.stats.get("tf_max", guess.tf))
    if tf_max is None:
        raise ValueError("tf_max is required when no feedback trajectory is given as guess")
    if not (math.isfinite(tf_max) and tf_max > 0.0):
        raise ValueError(f"tf_max must be a positive finite time, got {tf_max!r}")
    return guess, tf_max


def _run_chain(
    session: Session, strategies: tuple[str, ...] | None, fallback: bool
) -> Attempt | None:
    """Try the strategies in turn (only the first without ``fallback``) until one succeeds."""
    order = tuple(strategies) if strategies is not None else DEFAULT_CHAIN
    unknown = [k for k in order if k not in STRATEGIES]
    if unknown:
        raise ValueError(f"unknown strategies {unknown}; choose from {sorted(STRATEGIES)}")
    if not fallback:
        order = order[:1]
    for name in order:
        accepted = STRATEGIES[name](session)
        if accepted is not None:
            return accepted
    return None


def _outcome(session: Session, accepted: Attempt | None) -> tuple[Attempt, bool, str, str]:
    """The attempt reported, whether it succeeded, the strategy named, and the message.

    When nothing converged it is the attempt with the smallest violation (feasible ones
    first, then the fastest) on the problem's grid, flagged as a failure.
    """
    attempts, tf_max = session.attempts, session.tf_max
    if accepted is not None:
        chosen, strategy = accepted, accepted.strategy
        message = (
            f"{strategy}: tf = {chosen.tf:.10g} s (tf_max {tf_max:.10g}), max defect "
            f"{chosen.max_defect:.2e}, |g(z_N)| {chosen.terminal:.2e}"
        )
        if len(attempts) > 1:
            message += "; earlier attempts: " + ", ".join(
                f"{a.strategy}/N={a.N}: {a.status}" for a in attempts if a is not chosen
            )
        return chosen, True, strategy, message
    at_N = [a for a in attempts if a.N == session.N] or attempts
    chosen = min(at_N, key=lambda a: (not a.feasible, max(a.max_defect, a.terminal), a.tf))
    tried = ", ".join(f"{a.strategy}/N={a.N}: {a.status}" for a in attempts)
    message = (
        f"IPOPT did not converge ({tried}); "
        f"returning the least-violating iterate: tf = {chosen.tf:.6g} s, max defect "
        f"{chosen.max_defect:.2e}, |g(z_N)| {chosen.terminal:.2e}"
    )
    if any(a.status == "Infeasible_Problem_Detected" for a in attempts):
        message += (
            f"; IPOPT reports the problem locally infeasible: the terminal set may be "
            f"unreachable within tf_max = {tf_max:.6g} s with |u| <= {session.problem.beta:g}"
        )
    return chosen, False, "best-iterate", message


def _result(session: Session, accepted: Attempt | None, total: float) -> OCPResult:
    """The :class:`OCPResult` of a finished session."""
    chosen, success, strategy, message = _outcome(session, accepted)
    N = session.N
    return OCPResult(
        problem=session.problem,
        N=N,
        t_nodes=chosen.as_guess().nodes,
        z_nodes=chosen.z,
        u=chosen.u,
        tf=chosen.tf,
        lam_nodes=chosen.lam,
        nu=chosen.nu,
        mu_u=chosen.mu_u,
        status=chosen.status,
        success=success,
        message=message,
        iterations=sum(a.iterations for a in session.attempts),
        solve_time=total,
        stats={
            "tf_max": session.tf_max,
            "tf_guess": session.g_N.tf,
            "max_defect": chosen.max_defect,
            "terminal_residual": chosen.terminal,
            "build_time": session.build_time,
            "method": repr(session.method),
            "attempts": [a.summary() for a in session.attempts],
        },
        strategy=strategy,
    )


def _knots(guess: Any, opts: DirectOptions, long: bool) -> np.ndarray | None:
    """The warm start's switches that the grid has nodes on (``[direct] align_switches``; by
    default those of a long swing-up), or ``None`` for a uniform grid."""
    align = long if opts.align_switches is None else opts.align_switches
    return switch_knots(guess) if guess is not None and align else None


def _session(
    problem: Problem,
    opts: DirectOptions,
    method: Method,
    tf_max: float,
    guess: Any,
    knots: np.ndarray | None,
    long: bool,
    feas_tol: float,
    processes: int | None,
) -> Session:
    """The :class:`Session` of one solve: its IPOPT options, terminal key and executor."""
    eps_key = None if terminal_in_eps(problem.model) else problem.eps
    # On a grid with nodes on the switches the warm start is a grid trajectory up to RK4's
    # error, and the smaller ceiling keeps IPOPT next to it (a uniform short one needs 1).
    ceiling = LONG_CEILING if long or knots is not None else 1.0
    return Session(
        problem, opts.N, method, tf_max, guess,
        ipopt_options(opts.tol, opts.max_iter, _MAX_CPU, ceiling=ceiling),
        ipopt_options(opts.tol, opts.max_iter, _MAX_CPU, warm=True, ceiling=ceiling),
        eps_key, feas_tol, executor_for(default_processes() if processes is None else processes),
        knots,
    )  # fmt: skip


def solve_min_time(
    problem: Problem,
    guess: Any = None,
    *,
    N: int | None = None,
    method: Method | None = None,
    tf_max: float | None = None,
    tol: float | None = None,
    max_iter: int | None = None,
    fallback: bool | None = None,
    strategies: tuple[str, ...] | None = None,
    feas_tol: float = _FEAS_TOL,
    processes: int | None = None,
    align_switches: bool | None = None,
) -> OCPResult:
    """Minimum-time transfer to the terminal set by direct multiple shooting and IPOPT.

    Parameters
    ----------
    problem : Problem
        Model, ``z0``, ``beta``, ``eps``; its ``[direct]`` table may set ``N``, ``substeps``,
        ``substep_tol``, ``integrator`` (``"rk4"``/``"cvodes"``), ``tf_max``, ``tol``,
        ``max_iter``, ``intervals_per_arc``, ``iterations_per_arc``, ``fallback``. Explicit
        arguments win over the table.
    guess : Trajectory, OCPResult or None
        Warm start. A feedback ``Trajectory`` (``t``, ``z``, ``u``, ``tf``, optionally ``arcs``
        and ``sample``) is sampled at the scaled nodes and gives the default ``tf_max`` (its
        final time, which it proves feasible); an optimal solution's ``trajectory``
        (:class:`~acrobot_ocp.optimal.OptimalTrajectory`) serves too, with an explicit
        ``tf_max`` (the grid's optimum lies above the exact one). ``None``: the feedback law
        is simulated for an :class:`~acrobot_ocp.dynamics.Acrobot`; other models get a
        constant guess and need ``tf_max``.
    N : int
        Number of control intervals (default 100). A warm start of more than
        :data:`MANY_ARCS` bang arcs (a long swing-up) gets at least ``intervals_per_arc`` (10)
        per arc, at least ``iterations_per_arc`` (50) IPOPT iterations per arc, the filter
        ceiling :data:`LONG_CEILING` and a grid with a node on each of its switches (see
        :func:`_grid_for`).
    method : RK4 or CVODES
        Integrator over one interval, used as given. Default: RK4 with the ``[direct]``
        ``substeps`` (4), doubled until its error over one interval along the warm start is at
        most ``substep_tol`` (1e-3 of the state scale; see
        :func:`~acrobot_ocp.ocp.transcription.accurate_substeps`): long swing-ups move fast
        near the energy surface.
    tf_max : float
        Upper bound on ``tf``, s.
    tol : float
        IPOPT tolerance (``tol`` and ``constr_viol_tol``), default 1e-10.
    max_iter : int
        IPOPT iteration cap per attempt (default 200).
    fallback : bool
        Run the strategies after the first when it fails (default True).
    strategies : tuple of str
        Order of the strategies (default: all four, in the order of the Notes).
    feas_tol : float
        Acceptance tolerance on the unscaled continuity defects and ``|g(z_N)|``.
    processes : int, optional
        With more than one, the regularised homotopy from the later first-stage weights is
        solved in a forked child while a weight's first stage runs, and used only if that
        stage fails: the same result as trying the weights in turn, without waiting for each
        failure first. Default :func:`~acrobot_ocp.parallel.default_processes` (1 in any
        multiprocessing child, such as a sweep's worker).
    align_switches : bool
        Whether the grid has a node on every switch of the warm start (see
        :func:`~acrobot_ocp.ocp.warmstart.knot_grid`). Default: for a long swing-up only.

    Returns
    -------
    OCPResult
        ``success`` is False with a message when nothing converged; the point returned is
        then the attempt with the smallest constraint violation.

    Raises
    ------
    ValueError
        One line: ``z0`` already on the target (the minimum time is 0), an invalid argument or
        ``[direct]`` value (named), or a guess without a positive final time.

    Notes
    -----
    With ``tau = t / tf`` in ``[0, 1]`` and the intervals ``h_k = c_k tf`` (``c_k = 1 / N``
    on a uniform grid), the NLP is

    .. math::

        \\min_{tf, z_k, u_k} tf \\quad\\text{s.t.}\\quad z_0 = z0,\\;
        F_{h_k}(z_k, u_k) - z_{k+1} = 0,\\; g(z_N) = 0,\\; |u_k| \\le \\beta,\\;
        0 < tf \\le tf_{max},

    with ``F_h`` one RK4 (or CVODES) step over ``h`` of ``zdot = f(z) + b u``. Variables are
    scaled (``tf = T_ref s``, ``z = D zs``, ``u = beta v``; ``T_ref`` the warm start's time,
    ``D`` its largest state magnitudes). Strategies (:mod:`acrobot_ocp.ocp.strategies`),
    tried in turn until one converges: ``"regularised-homotopy"`` (``tf / T_ref + rho
    mean(v^2)`` from ``rho = 0.1``, or ``1``, ``10``, ``30``, ``3`` if IPOPT fails there,
    continued over ``(30, 10, 1, 0.1, 1e-2, 1e-3)`` below it, a failed step halved in
    ``log rho`` at most twice; then ``rho = 0`` with the switching structure held, freeing
    held intervals whose bound multiplier has the wrong sign, and a polish of the full
    problem), ``"direct"`` (the plain problem), ``"tf-continuation"`` (a floor on ``tf``
    lowered by 3 % per stage), ``"grid-continuation"`` (``N/4 -> N/2 -> N``). Every stage
    keeps ``tf <= tf_max``, so no strategy returns a slower answer than the warm start.
    Costates:
    ``lam_{k+1} = T_ref lam_g[k] / D`` (the continuity multiplier of interval ``k`` is the
    costate at its right node), ``lam_0 = -`` the multiplier of ``z_0 = z0``,
    ``nu = T_ref lam_g[terminal]``.
    """
    problem.require_unreached("solve_min_time")
    opts, method_v = _options(
        problem, method, N=N, tf_max=tf_max, tol=tol, max_iter=max_iter, fallback=fallback,
        align_switches=align_switches,
    )  # fmt: skip
    guess, tf_max_v = _warm_start(problem, guess, opts)
    opts, long = _grid_for(problem, guess, opts)
    knots = _knots(guess, opts, long)
    if method is None:  # an explicit method is the caller's own choice
        method_v = _sized_for(method_v, problem, guess, opts, knots)
    start = time.perf_counter()
    session = _session(problem, opts, method_v, tf_max_v, guess, knots, long, feas_tol, processes)
    accepted = _run_chain(session, strategies, opts.fallback)
    return _result(session, accepted, time.perf_counter() - start)
