"""The switching-time problem of a bang-bang structure (:func:`solve_switching_times`).

The arc durations ``d_k >= 0`` are the variables of a small NLP, ``u = u_k = +-beta`` is fixed
per arc, the objective is ``sum d_k`` and the terminal constraint ``g(z(tf)) = 0``. The state
is integrated by the extrapolated midpoint steps of :mod:`~acrobot_ocp.optimal.flow`: explicit,
smooth in the durations (CasADi differentiates them exactly, Hessian included) and accurate to
~1e-12 with a few hundred steps. IPOPT searches on a coarse grid inside a trust box; collapsed
arcs are removed, equal neighbours merged and the problem solved again; Newton on the KKT
system polishes the result on the accurate grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import casadi as ca
import numpy as np

from ..caching import model_cache
from ..dynamics import ControlAffineModel
from ..interrupts import check_interrupted
from ..ipopt import IPOPT_OK, switching_time_ipopt_options
from ..parallel import Executor, Serial
from ..problem import Problem
from ..terminal import terminal_constraint
from .flow import (
    H_COARSE,
    H_FINE,
    STAGES,
    Floats,
    arc_flow,
    arc_states,
    steps_for,
    sto_gradient,
)
from .kkt import kkt_newton
from .multiple_shooting import (
    MS_ACCURATE,
    MS_HORIZON,
    AccurateMS,
    Layout,
    layout_for,
    node_states,
    node_times,
    solve_accurate_ms,
    solve_in_box_ms,
)
from .result import SwitchingTimeSolution
from .structure_edits import clean_structure, first_crossing

__all__ = [
    "IPOPT_OK",
    "clean_structure",
    "kkt_newton",
    "solve_switching_times",
]


@model_cache(maxsize=256)
def _sto_solver(
    model: ControlAffineModel, eps: float, steps: tuple[int, ...], stages: int, ipopt: tuple
) -> ca.Function:
    """IPOPT on ``min sum d s.t. g = 0`` with a limited-memory Hessian (cached per structure).

    The graph chains the cached arc flows, so building it costs milliseconds. The exact
    Hessian on this non-convex landscape lets IPOPT jump between basins; the quasi-Newton
    iteration stays near its start (the polish is exact Newton, see :func:`kkt_newton`).
    """
    nx = int(model.nx)
    g_fun, _ = terminal_constraint(model, eps)
    d = ca.MX.sym("d", len(steps))
    p = ca.MX.sym("p", nx + len(steps))  # z0, arc controls
    z = p[:nx]
    for k, n in enumerate(steps):
        z = arc_flow(model, n, False, stages)(z, d[k], p[nx + k])
    nlp: dict[str, Any] = {"x": d, "p": p, "f": ca.sum1(d), "g": g_fun(z)}
    opts: dict[str, Any] = {"ipopt": dict(ipopt), "print_time": False, "show_eval_warnings": False}
    return ca.nlpsol("sto", "ipopt", nlp, opts)


def _solve_in_box(
    problem: Problem,
    controls: Floats,
    centre: np.ndarray,
    steps: tuple[int, ...],
    stages: int,
    trust: float,
    tol: float,
    max_iter: int,
) -> tuple[np.ndarray, np.ndarray, str, int, bool, float]:
    """IPOPT from ``centre`` with the durations held in its trust box (see
    :func:`solve_switching_times`); returns ``d, nu, status, iterations, on_box`` (the
    solution touches a side of the box other than ``d = 0``) and ``max |g|`` there."""
    radius = trust * (centre + 0.2 * centre.sum() / centre.size)
    lb = np.maximum(centre - radius, 0.0)
    ub = centre + radius
    solver = _sto_solver(
        problem.model,
        float(problem.eps),
        steps,
        stages,
        switching_time_ipopt_options(tol, max_iter),
    )
    sol = solver(
        x0=centre, p=np.concatenate([problem.z0, controls]), lbx=lb, ubx=ub, lbg=0.0, ubg=0.0
    )
    check_interrupted()  # CasADi turns Ctrl-C into a failed solve; it must not end a round
    stats = solver.stats()
    d = np.array(sol["x"]).reshape(-1)
    slack = 1e-6 * np.maximum(radius, 1e-9)
    on_box = bool(((d >= ub - slack) | ((lb > 0.0) & (d <= lb + slack))).any())
    return (
        d,
        np.array(sol["lam_g"]).reshape(-1),
        str(stats.get("return_status", "unknown")),
        int(stats.get("iter_count", 0)),
        on_box,
        float(np.max(np.abs(np.array(sol["g"])))),
    )


def solve_switching_times(
    problem: Problem,
    arc_controls: Floats,
    durations: Floats,
    *,
    h_max: float = H_FINE,
    h_search: float = H_COARSE,
    stages: int = STAGES,
    tol: float = 1e-12,
    search_tol: float = 1e-8,
    max_iter: int = 200,
    trust: float = 0.5,
    collapse_tol: float = 1e-7,
    max_rounds: int = 12,
    polish: bool = True,
    max_failures: int = 3,
    nu: Floats | None = None,
    ms_horizon: float = MS_HORIZON,
    anchors: tuple[np.ndarray, np.ndarray] | None = None,
    executor: Executor | None = None,
) -> SwitchingTimeSolution:
    """Optimise the arc durations of a bang-bang structure for minimum time.

    Parameters
    ----------
    problem : Problem
        Model, ``z0``, ``beta`` and terminal constraint ``g(z) = 0``.
    arc_controls : sequence of float, length m
        Control on each arc; values are snapped to ``+-beta`` by sign.
    durations : sequence of float, length m
        Initial guess of the arc durations, s (non-negative).
    h_max : float
        Largest integration step of the accurate polish, s.
    h_search : float
        Largest step of the search phase (IPOPT), s.
    stages : int
        Extrapolation stages of the integrator (order ``2 stages``).
    tol : float
        Tolerance of the Newton polish on ``max |KKT residual|``.
    search_tol : float
        IPOPT ``tol`` and ``constr_viol_tol`` in the search phase.
    max_iter : int
        IPOPT iteration limit per solve.
    trust : float
        The durations are bounded to ``[d_k - r_k, d_k + r_k]`` around the current centre with
        ``r_k = trust (d_k + 0.2 tf / m)``; a solution on such a bound (not at ``d = 0``)
        re-centres the box and solves again. This keeps IPOPT in the basin of its start
        instead of wandering to absurd structures.
    collapse_tol : float
        Arcs shorter than ``collapse_tol * max(tf, 1)`` are removed and the problem re-solved.
    max_rounds : int
        Limit on re-solves (collapsed arcs, moved boxes, earlier crossings).
    polish : bool
        Run the Newton polish with the accurate integration (otherwise the search result is
        returned).
    max_failures : int
        Give up after this many rounds (in total) IPOPT did not solve -- infeasible in the box,
        or out of iterations -- without halving the smallest constraint violation ``max |g|``
        seen so far (at the start or after an unsolved round): such walks of the box rarely
        end at a solution and cost much of the search's time, while a limit of 2 can stop
        a walk that would have reached a case's best optimum.
    nu : sequence of float, shape (ng,), optional
        Multiplier of a KKT point close to ``durations`` (an earlier search's, or a polished
        solution's): the search is skipped and only the Newton polish runs from there, with
        its chord Hessian on the ``h_search`` grid. The structure must be clean (alternating
        controls, positive durations); the status is ``"warm_start"`` when not polished.
    ms_horizon : float
        A start longer than this (s) is searched by multiple shooting
        (:mod:`~acrobot_ocp.optimal.multiple_shooting`): the state at every segment start is a
        variable too, which keeps IPOPT's linearisations valid where the final state depends
        exponentially on the first switches. ``inf``: single shooting always.
    anchors : (times, states), optional
        States known near the start's trajectory (the feedback law's or a direct solution's
        samples, an earlier solution's nodes): the first multiple-shooting guess restarts the
        flow from them (:func:`~acrobot_ocp.optimal.multiple_shooting.node_states`), so that
        it stays near that trajectory instead of diverging from it.
    executor : Executor, optional
        Runs the polish's multiple-shooting backup beside its Newton chord, at the lowest
        priority (default :class:`~acrobot_ocp.parallel.Serial`: after a failed chord).

    Returns
    -------
    SwitchingTimeSolution

    Notes
    -----
    ``min sum_k d_k  s.t.  g(z(tf)) = 0,  d_k >= 0``, with ``z`` the flow of
    ``zdot = f(z) + b u_k`` over the arcs from ``z0``. At a solution with all ``d_k > 0`` the
    KKT conditions are ``1 + nu^T dg/dz Phi(tf, t_k) (f + b u_k)(t_k) = 0``: with
    ``lam(t) = Phi(tf, t)^T (dg/dz)^T nu`` this is ``H = -1`` on every arc, hence
    ``lam4 (u_k - u_{k+1}) = 0`` at the switches -- the Pontryagin conditions.
    """
    controls, ds, warm_nu = _checked_start(problem, arc_controls, durations, nu, max_failures)
    _, ng = terminal_constraint(problem.model, problem.eps)
    s = _Rounds(controls, ds, steps_for(ds, h_search), np.asarray(ds), warm_nu, "warm_start")
    s.anchors = anchors
    if warm_nu is None:
        s.controls, s.ds, s.removed = clean_structure(controls, ds, 0.0)
        s.status, s.nu = "not_solved", np.zeros(ng)
        s.steps, s.d_sol = steps_for(s.ds, h_search), np.asarray(s.ds)
        _search_rounds(
            problem, s, h_search=h_search, stages=stages, trust=trust, tol=search_tol,
            max_iter=max_iter, collapse_tol=collapse_tol, max_rounds=max_rounds,
            max_failures=max_failures, ms_horizon=ms_horizon,
        )  # fmt: skip
    if not s.controls:
        return SwitchingTimeSolution(
            (), np.zeros(0), math.nan, np.zeros(0), np.zeros(0),
            np.full(int(problem.model.nx), math.nan), math.inf, math.inf, (), h_max,
            s.iterations, s.removed, "empty", False,
            "every arc collapsed: no bang-bang structure left",
        )  # fmt: skip
    hess = None
    if polish and (s.status in IPOPT_OK or s.status == "warm_start"):
        hess = _polish(
            problem, s, h_max=h_max, stages=stages, tol=tol, trust=trust,
            search_tol=search_tol, max_iter=max_iter, ms_horizon=ms_horizon,
            executor=Serial() if executor is None else executor,
        )  # fmt: skip
    return _solution(problem, s, hess, h_max=h_max, h_search=h_search, stages=stages)


@dataclass
class _Rounds:
    """The state of one switching-time solve as its rounds change it."""

    controls: list[float]
    ds: list[float]  # the durations the next round starts from
    steps: tuple[int, ...]
    d_sol: np.ndarray  # the durations of the last solve
    nu: np.ndarray | None
    status: str
    iterations: int = 0
    removed: int = 0
    notes: list[str] = field(default_factory=list)
    # Multiple shooting (a long horizon): the layout and node states of the last solve.
    layout: Layout | None = None
    states: np.ndarray | None = None
    ms_violation: float | None = None  # max |constraint| of a last round by multiple shooting
    anchors: tuple[np.ndarray, np.ndarray] | None = None  # states known near the start

    def _has_nodes(self) -> bool:
        """A multiple-shooting solve left node states that belong to the current structure."""
        return (
            self.layout is not None
            and self.states is not None
            and len(self.layout.segments) == len(self.controls)
        )

    def arc_starts(self, z0: np.ndarray) -> list[np.ndarray] | None:
        """The state at every arc's start from the last round, if it shot multiply."""
        if not self._has_nodes() or self.ms_violation is None:
            return None
        assert self.layout is not None and self.states is not None
        first = np.cumsum(self.layout.segments)[:-1] - 1  # the node where arc k + 1 starts
        return [np.asarray(z0, dtype=float), *self.states[first]]

    def nodes(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The last multiple-shooting solve's node times and states, else the anchors."""
        if not self._has_nodes():
            return self.anchors
        assert self.layout is not None and self.states is not None
        return node_times(self.d_sol, self.layout), self.states


def _checked_start(
    problem: Problem,
    arc_controls: Floats,
    durations: Floats,
    nu: Floats | None,
    max_failures: int,
) -> tuple[list[float], list[float], np.ndarray | None]:
    """The controls snapped to ``+-beta``, the durations and a warm multiplier, validated."""
    beta = float(problem.beta)
    controls = [math.copysign(beta, float(u)) for u in arc_controls]
    ds = [max(float(d), 0.0) for d in durations]
    if len(controls) != len(ds) or not controls:
        raise ValueError(
            f"need one duration per arc, got {len(controls)} controls and {len(ds)} durations"
        )
    if not all(math.isfinite(d) for d in ds):
        raise ValueError(f"durations must be finite, got {ds}")
    if max_failures < 1:
        raise ValueError(f"max_failures must be >= 1, got {max_failures}")
    if nu is None:
        return controls, ds, None
    _, ng = terminal_constraint(problem.model, problem.eps)
    warm = np.asarray(nu, dtype=float).reshape(-1)
    if warm.size != ng or not np.all(np.isfinite(warm)):
        raise ValueError(f"nu must be finite with one entry per terminal constraint, got {warm}")
    if not all(d > 0.0 for d in ds) or clean_structure(controls, ds, 0.0)[2]:
        raise ValueError(
            "a warm start needs positive durations and alternating controls, "
            f"got {controls} and {ds}"
        )
    return controls, ds, warm


def _search_rounds(
    problem: Problem,
    s: _Rounds,
    *,
    h_search: float,
    stages: int,
    trust: float,
    tol: float,
    max_iter: int,
    collapse_tol: float,
    max_rounds: int,
    max_failures: int,
    ms_horizon: float,
) -> None:
    """IPOPT rounds on the search grid (see :func:`solve_switching_times`), updating ``s``."""
    g_fun, ng = terminal_constraint(problem.model, problem.eps)
    reference = math.inf  # the constraint violation a failed round has to halve
    if s.controls:
        z_end = arc_states(problem, s.controls, s.d_sol, s.steps, stages)[-1]
        reference = float(np.max(np.abs(np.array(g_fun(z_end)))))
        if not math.isfinite(reference):
            reference = math.inf
    failures = 0
    stale = False  # the structure changed after the last solve (a collapse or a truncation)
    for _ in range(max_rounds):
        if not s.controls:
            break
        if len(s.controls) < ng:
            # Fewer durations than terminal conditions (a point target): no solution in
            # general, and IPOPT would only report that it lacks degrees of freedom.
            s.notes.append(f"{len(s.controls)} arc(s) cannot meet {ng} terminal conditions")
            s.status, s.d_sol, s.nu = "too_few_arcs", np.asarray(s.ds), np.full(ng, math.nan)
            s.steps, stale = steps_for(s.ds, h_search), False
            break
        s.steps = steps_for(s.ds, h_search)
        if sum(s.ds) > ms_horizon:
            s.d_sol, s.nu, s.status, it, on_box, violation = _ms_round(
                problem, s, stale, h_search, stages, trust, tol, max_iter
            )
            s.ms_violation = violation
        else:
            s.ms_violation = None
            s.d_sol, s.nu, s.status, it, on_box, violation = _solve_in_box(
                problem, s.controls, np.asarray(s.ds), s.steps, stages, trust, tol, max_iter
            )
        stale = False
        s.iterations += it
        tf = float(np.sum(s.d_sol))
        if s.status not in IPOPT_OK:
            # A NaN violation (IPOPT's invalid numbers) counts as no progress.
            failures += not (violation <= 0.5 * reference)
            if violation < reference:
                reference = violation
            if failures >= max_failures:
                s.notes.append(f"gave up: {failures} unsolved round(s) without halving max |g|")
                break
            if on_box and s.iterations < 3 * max_iter:
                s.ds = list(s.d_sol)  # infeasible inside the box: move the box towards feasibility
                continue
            break  # infeasible or out of iterations away from the box: no round would help
        if s.iterations >= 3 * max_iter:
            s.notes.append(f"iteration budget {3 * max_iter} spent")
            break
        new_u, new_d, r = clean_structure(s.controls, s.d_sol, collapse_tol * max(tf, 1.0))
        if r:
            s.removed += r
            s.notes.append(f"{r} arc(s) collapsed or merged")
            s.controls, s.ds, stale = new_u, new_d, True
            continue
        starts = s.arc_starts(problem.z0)
        cut = first_crossing(problem, s.controls, s.d_sol, h_search, stages, starts)
        if cut is not None:
            s.notes.append(f"crossed g = 0 early: truncated to {len(cut[0])} arc(s)")
            s.removed += len(s.controls) - len(cut[0])
            (s.controls, s.ds), stale = cut, True
            continue
        if on_box:
            s.ds = list(s.d_sol)  # the box held the solution back: move it
            continue
        break
    else:
        s.notes.append(f"search stopped after {max_rounds} rounds")
    if stale and s.controls:
        # No round was left to solve the changed structure: report it, unsolved.
        s.status, s.d_sol, s.steps = "not_solved", np.asarray(s.ds), steps_for(s.ds, h_search)
        s.nu = np.full(ng, math.nan)  # the last multiplier belongs to the old structure


def _ms_round(
    problem: Problem,
    s: _Rounds,
    changed: bool,
    h_search: float,
    stages: int,
    trust: float,
    tol: float,
    max_iter: int,
) -> tuple[np.ndarray, np.ndarray, str, int, bool, float]:
    """One multiple-shooting round of :func:`_search_rounds`. The layout and the node states
    carry over while the structure stays; a changed structure gets a new layout whose node
    states restart from the last solution's nodes."""
    centre = np.asarray(s.ds, dtype=float)
    if s.layout is None or changed or len(s.layout.segments) != len(s.controls):
        anchors = s.anchors
        if s.layout is not None and s.states is not None:
            anchors = (node_times(s.d_sol, s.layout), s.states)
        s.layout = layout_for(centre, h_search)
        s.states = node_states(problem, s.controls, centre, s.layout, stages, anchors)
    d, nu, status, it, on_box, violation, s.states = solve_in_box_ms(
        problem, s.controls, centre, s.states, s.layout, stages, trust, tol, max_iter
    )
    return d, nu, status, it, on_box, violation


def _polish(
    problem: Problem,
    s: _Rounds,
    *,
    h_max: float,
    stages: int,
    tol: float,
    trust: float,
    search_tol: float,
    max_iter: int,
    ms_horizon: float,
    executor: Executor,
) -> np.ndarray | None:
    """Newton on the accurate grid from the search's solution, updating ``s``; returns the
    Hessian of the Lagrangian (``None`` when the polish failed)."""
    assert s.nu is not None  # set by the search or the warm start
    fine = steps_for(s.d_sol, h_max)
    # Long horizon, or a target of several conditions such as a point (the final state's
    # sensitivity to the durations, 1e4 and more on the acrobot, lifts the single flow's
    # round-off in g above Newton's tolerance): multiple shooting backs up the chord. It
    # does not depend on the chord's outcome, so it runs beside it, on idle time only: the
    # chord often converges, and the early polish runs while the search's last starts do.
    backed_up = float(np.sum(s.d_sol)) > ms_horizon or s.nu.size > 1
    accurate_ms = partial(
        solve_accurate_ms, problem, s.controls, s.d_sol, s.nodes(), h_max, stages,
        0.01 * search_tol, max_iter,
    )  # fmt: skip
    with (executor if backed_up else Serial()).beside(accurate_ms, idle_only=True) as later:
        d_new, nu_new, hess, it, _, _, nstatus = kkt_newton(
            problem, s.controls, s.d_sol, s.nu, fine, stages, hess_steps=s.steps, tol=tol
        )
        s.iterations += it
        s.notes.append(f"Newton polish {nstatus} in {it} iteration(s)")
        d_chord, nu_chord = d_new, nu_new
        if nstatus != "converged" and backed_up:
            # Newton with the accurate Hessian from the chord's iterate stalled wherever the
            # chord did on the long suite; the Newton from the multiple-shooting solution
            # reuses the chord's.
            d_new, nu_new, hess, nstatus = _polish_ms(
                problem, s, later.result(), fine, stages, tol, hess
            )
            if s.status == "converged_ms":
                return hess
    if nstatus != "converged":
        # The search grid's optimum can lie outside the chord iteration's reach (its tf
        # error reaches ~1e-4 s on long arcs): Newton again with the accurate Hessian from
        # the chord's last iterate, then, failing that, IPOPT on the accurate grid + Newton.
        d_new, nu_new, hess, it, _, _, nstatus = kkt_newton(
            problem, s.controls, d_chord, nu_chord, fine, stages, tol=tol
        )
        s.iterations += it
        s.notes.append(f"Newton with the accurate Hessian {nstatus} in {it} iteration(s)")
    if nstatus != "converged":
        d_re, nu_re, re_status, it, *_ = _solve_in_box(
            problem, s.controls, s.d_sol, fine, stages, trust, search_tol, max_iter
        )
        s.iterations += it
        d_new, nu_new, hess, it, _, _, nstatus = kkt_newton(
            problem, s.controls, d_re, nu_re, fine, stages, tol=tol
        )
        s.iterations += it
        s.notes.append(f"re-solved on the accurate grid ({re_status}): Newton {nstatus}")
    if nstatus == "converged":
        s.d_sol, s.nu, s.steps, s.status = d_new, nu_new, fine, "converged"
        s.ms_violation = None
        return hess
    s.status = f"polish_{nstatus}"
    return None


def _polish_ms(
    problem: Problem,
    s: _Rounds,
    ms: AccurateMS,
    fine: tuple[int, ...],
    stages: int,
    tol: float,
    chord_hessian: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Newton from the accurate multiple-shooting solution ``ms``, with the chord's Hessian
    (the search grid's, at the search's solution: close enough for a chord step of this
    size).

    Returns Newton's ``d, nu, H, status``. Where Newton stalls but the multiple-shooting
    solution is accurate (:data:`MS_ACCURATE`), that solution is the answer: ``s`` holds it,
    with the status ``"converged_ms"``.
    """
    s.iterations += ms.iterations
    d_new, nu_new, hess, it, _, _, nstatus = kkt_newton(
        problem, s.controls, ms.d, ms.nu, fine, stages, hessian=chord_hessian, tol=tol
    )
    s.iterations += it
    s.notes.append(f"multiple shooting on the accurate grid ({ms.status}): Newton {nstatus}")
    if nstatus != "converged" and ms.status in IPOPT_OK and ms.violation <= MS_ACCURATE:
        # The single flow from z0 cannot resolve g to the Newton tolerance over this
        # horizon; the multiple-shooting solution on the accurate grid is the answer.
        s.d_sol, s.nu, s.steps, s.status = ms.d, ms.nu, fine, "converged_ms"
        s.layout, s.states, s.ms_violation = ms.layout, ms.nodes, ms.violation
    return d_new, nu_new, hess, nstatus


def _solution(
    problem: Problem,
    s: _Rounds,
    hess: np.ndarray | None,
    *,
    h_max: float,
    h_search: float,
    stages: int,
) -> SwitchingTimeSolution:
    """The :class:`SwitchingTimeSolution` of the final state ``s``, with its residuals."""
    assert s.nu is not None
    g, A, xs = sto_gradient(problem, s.controls, s.d_sol, s.steps, stages)
    resid = float(np.max(np.abs(g)))
    kkt = float(np.max(np.abs(1.0 + A.T @ s.nu)))
    success = s.status in ("converged", "converged_ms") or s.status in IPOPT_OK
    ms_violation = s.ms_violation if success else None
    shot_multiply = ms_violation is not None
    if ms_violation is not None:
        # A multiple-shooting result: its own constraints are the measure, and IPOPT's (or
        # the accurate solve's) convergence stands for the KKT test. The single flow from z0
        # amplifies the difference of the grids by the horizon's sensitivity (to 1e-6 over
        # 10 s); |KKT| below is that flow's, reported but not tested.
        resid = ms_violation
        s.notes.append("multiple shooting: |g| is the largest node or terminal violation")
    success = success and resid <= 1e-8 and (shot_multiply or kkt <= 1e-6)
    success = success and bool(np.all(s.d_sol > 0.0))
    msg = (
        f"{s.status}: {len(s.controls)} arcs, tf = {np.sum(s.d_sol):.12g} s, |g| = {resid:.1e}, "
        f"|KKT| = {kkt:.1e}"
    )
    if s.notes:
        msg += "; " + "; ".join(s.notes)
    return SwitchingTimeSolution(
        arc_controls=tuple(s.controls),
        durations=s.d_sol,
        tf=float(np.sum(s.d_sol)),
        switch_times=np.cumsum(s.d_sol)[:-1],
        nu=s.nu,
        z_tf=xs[-1],
        terminal_residual=resid,
        kkt_residual=kkt,
        steps=s.steps,
        h_max=h_max if s.status in ("converged", "converged_ms") else h_search,
        iterations=s.iterations,
        removed=s.removed,
        status=s.status,
        success=success,
        message=msg,
        hessian=hess,
        nodes=s.nodes(),
    )
