"""Multiple shooting of the switching-time problem, for long horizons.

Over a long horizon the final state of the acrobot's chaotic flow depends on the first
switching times with a sensitivity that grows like ``exp(L tf)``: on a 10 s swing-up with weak
torque a change of 1e-6 s in the first switch moves the final energy by more than the whole
tolerance, and the single-shooting problem of :mod:`~acrobot_ocp.optimal.switching` (the
durations only) has a landscape that IPOPT cannot descend. Here every arc is cut into
segments of at most :data:`SEGMENT` seconds and the state at the start of every segment is a
variable, tied to the end of the previous segment by a continuity constraint: each constraint
depends on one short segment only, so its linearisation holds over the step IPOPT takes.

The solution is the same problem's (the continuity constraints eliminate the node states), so
its durations and the multiplier of ``g`` feed the single-shooting Newton polish and every later
stage unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..caching import model_cache
from ..dynamics import ControlAffineModel
from ..interrupts import check_interrupted
from ..ipopt import IPOPT_OK, multiple_shooting_ipopt_options
from ..problem import Problem
from ..terminal import terminal_constraint
from .flow import STAGES, Floats, arc_flow, steps_for
from .result import SwitchingTimeSolution

__all__ = [
    "CHORD_ITERATIONS",
    "MS_ACCURATE",
    "MS_HORIZON",
    "MS_MAX_ITER",
    "SEGMENT",
    "AccurateMS",
    "Layout",
    "layout_for",
    "ms_halved_step_change",
    "ms_reduced_hessian",
    "node_states",
    "node_times",
    "solve_accurate_ms",
    "solve_in_box_ms",
]

#: Starts whose horizon (the sum of their durations, s) exceeds this are solved by multiple
#: shooting; shorter ones by single shooting, where it is as robust and cheaper.
MS_HORIZON = 6.0

#: The longest shooting segment, s.
SEGMENT = 0.5

#: The largest node or terminal violation of a multiple-shooting solution on the accurate grid
#: that is accepted when Newton's single flow cannot resolve ``g`` (status ``"converged_ms"``).
MS_ACCURATE = 1e-10

#: Chord steps of the step-halving check (:func:`ms_halved_step_change`) before it leaves the
#: halved grid's problem to IPOPT. Where the grids agree (the accurate grid of the long
#: suite), one step reaches the residual's floor; on Table I case 1 at 0.08 s steps a step
#: divides the residual by about 4 only.
CHORD_ITERATIONS = 6

#: IPOPT's iteration limit per multiple-shooting solve. A start in a basin converges in tens
#: of iterations; one that wanders rarely ends at a solution, and its iterations (each with an
#: exact Hessian over every segment) are most of a long search's cost.
MS_MAX_ITER = 80


@dataclass(frozen=True)
class Layout:
    """Segments per arc and integration steps per segment of arc ``k``."""

    segments: tuple[int, ...]
    steps: tuple[int, ...]

    @property
    def n_nodes(self) -> int:
        """The node states that are variables: every segment start but the first (``z0``)."""
        return sum(self.segments) - 1


def layout_for(durations: Floats, h_max: float, segment: float = SEGMENT) -> Layout:
    """Segments of at most ``segment`` s per arc, and steps of at most ``h_max`` s in each."""
    segs = tuple(max(1, math.ceil(max(float(d), 0.0) / segment)) for d in durations)
    steps = tuple(steps_for([float(d) / n], h_max)[0] for d, n in zip(durations, segs, strict=True))
    return Layout(segs, steps)


def node_times(d: Floats, layout: Layout) -> np.ndarray:
    """The start time of every segment but the first, shape ``(n_nodes,)``."""
    ends = [
        t0 + (i + 1) * float(dk) / n
        for t0, dk, n in zip(np.cumsum([0.0, *d[:-1]]), d, layout.segments, strict=True)
        for i in range(n)
    ]
    return np.array(ends[:-1])


def node_states(
    problem: Problem,
    controls: Floats,
    d: Floats,
    layout: Layout,
    stages: int,
    anchors: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """A guess of the node states, shape ``(n_nodes, nx)``: the flow of the arcs from ``z0``,
    restarted from every anchor ``(times, states)`` it passes (the nodes of an earlier
    solution), so that a structure changed by a round inherits the earlier solution's states
    instead of a forward flow that diverges from it over a long horizon."""
    t_anchor, z_anchor = (np.zeros(0), np.zeros((0, 0))) if anchors is None else anchors
    z = np.asarray(problem.z0, dtype=float)
    t = 0.0
    out = []
    for k, (n, steps) in enumerate(zip(layout.segments, layout.steps, strict=True)):
        flow = arc_flow(problem.model, steps, False, stages)
        h = float(d[k]) / n
        for _ in range(n):
            inside = np.nonzero((t_anchor > t + 1e-12) & (t_anchor <= t + h))[0]
            if inside.size:
                a = int(inside[-1])
                z = np.array(flow(z_anchor[a], t + h - t_anchor[a], float(controls[k])))
            else:
                z = np.array(flow(z, h, float(controls[k])))
            z = z.reshape(-1)
            t += h
            out.append(z)
    return np.array(out[:-1]).reshape(-1, int(problem.model.nx))


def _ms_graph(
    model: ControlAffineModel, eps: float, layout: Layout, stages: int
) -> tuple[ca.MX, ca.MX, ca.MX, ca.MX]:
    """``x = (d, S)``, ``p = (z0, u)``, the objective ``sum d`` and the constraints:
    continuity at the nodes, then ``g = 0``."""
    nx = int(model.nx)
    m = len(layout.segments)
    g_fun, _ = terminal_constraint(model, eps)
    d = ca.MX.sym("d", m)
    S = ca.MX.sym("S", nx, layout.n_nodes)
    p = ca.MX.sym("p", nx + m)  # z0, arc controls
    z: Any = p[:nx]
    cons = []
    j = 0
    for k, (n, steps) in enumerate(zip(layout.segments, layout.steps, strict=True)):
        flow = arc_flow(model, steps, False, stages)
        for _ in range(n):
            end = flow(z, d[k] / n, p[nx + k])
            if j < layout.n_nodes:
                cons.append(end - S[:, j])
                z = S[:, j]
            else:
                cons.append(g_fun(end))
            j += 1
    return ca.vertcat(d, ca.vec(S)), p, ca.sum1(d), ca.vertcat(*cons)


@model_cache(maxsize=128)
def _ms_solver(
    model: ControlAffineModel, eps: float, layout: Layout, stages: int, ipopt: tuple
) -> ca.Function:
    """IPOPT on ``min sum d`` over ``x = (d, S)``: continuity at the nodes and ``g = 0``."""
    x, p, f, g = _ms_graph(model, eps, layout, stages)
    nlp = {"x": x, "p": p, "f": f, "g": g}
    opts: dict[str, Any] = {"ipopt": dict(ipopt), "print_time": False, "show_eval_warnings": False}
    return ca.nlpsol("sto_ms", "ipopt", nlp, opts)


@model_cache(maxsize=64)
def _ms_jacobian(model: ControlAffineModel, eps: float, layout: Layout, stages: int) -> ca.Function:
    """``(x, p) -> dc/dx``: the Jacobian of the multiple-shooting problem's constraints."""
    x, p, _, c = _ms_graph(model, eps, layout, stages)
    return ca.Function("ms_jacobian", [x, p], [ca.jacobian(c, x)])


@model_cache(maxsize=64)
def _ms_hessian(model: ControlAffineModel, eps: float, layout: Layout, stages: int) -> ca.Function:
    """``(x, p, mu) -> d^2 (mu^T c)/dx^2``: the Hessian of the multiple-shooting problem's
    Lagrangian (its objective ``sum d`` is linear)."""
    x, p, _, c = _ms_graph(model, eps, layout, stages)
    mu = ca.MX.sym("mu", c.size1())
    return ca.Function("ms_hessian", [x, p, mu], [ca.hessian(ca.dot(mu, c), x)[0]])


@model_cache(maxsize=64)
def _ms_residual(model: ControlAffineModel, eps: float, layout: Layout, stages: int) -> ca.Function:
    """``(x, p, mu) -> (c, (dc/dx)^T mu)`` by one reverse sweep: the KKT residual's parts,
    without the Jacobian."""
    x, p, _, c = _ms_graph(model, eps, layout, stages)
    mu = ca.MX.sym("mu", c.size1())
    return ca.Function("ms_residual", [x, p, mu], [c, ca.gradient(ca.dot(mu, c), x)])


def _ms_point(
    problem: Problem, controls: Floats, durations: Floats, states: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The variables ``x = (d, S)``, the parameters ``p = (z0, u)`` and the objective's
    gradient of a multiple-shooting point."""
    d = np.asarray(durations, dtype=float)
    x = np.concatenate([d, np.asarray(states, dtype=float).reshape(-1)])
    p = np.concatenate([np.asarray(problem.z0, dtype=float), np.asarray(controls, dtype=float)])
    return x, p, np.concatenate([np.ones(d.size), np.zeros(x.size - d.size)])


def ms_reduced_hessian(
    problem: Problem,
    controls: Floats,
    durations: Floats,
    states: np.ndarray,
    layout: Layout,
    stages: int = STAGES,
) -> tuple[np.ndarray, float, int, int]:
    """The Hessian of the Lagrangian of the multiple-shooting problem on the tangent space of
    its constraints: its eigenvalues, the largest ``|eigenvalue|`` of the full Hessian, the
    rank of the constraint Jacobian and the tangent dimension.

    Parameters
    ----------
    problem : Problem
    controls, durations : sequence of float, length m
        The structure and its optimal durations, s.
    states : numpy.ndarray, shape (layout.n_nodes, nx)
        The node states at that optimum.
    layout : Layout
    stages : int

    Notes
    -----
    The node states and the continuity constraints eliminate to the switching-time problem,
    so the two reduced Hessians have the same inertia. Over a long horizon the single flow's
    Hessian in the durations alone spans 15 orders of magnitude (its largest eigenvalue grows
    with the flow's sensitivity), and the sign of its small eigenvalues is lost; each block
    of this one spans one segment. The multipliers ``mu`` solve ``J^T mu = -grad (sum d)`` in
    the least-squares sense (exactly at a KKT point).
    """
    model, eps = problem.model, float(problem.eps)
    x, p, grad = _ms_point(problem, controls, durations, states)
    J = np.array(_ms_jacobian(model, eps, layout, stages)(x, p))
    mu = np.linalg.lstsq(J.T, -grad, rcond=None)[0]
    H = np.array(_ms_hessian(model, eps, layout, stages)(x, p, mu))
    _, sv, vt = np.linalg.svd(J)
    rank = int(np.sum(sv > 1e-10 * max(sv.max(initial=0.0), 1.0)))
    Z = vt[rank:].T
    reduced = Z.T @ H @ Z
    eig = np.linalg.eigvalsh(0.5 * (reduced + reduced.T)) if reduced.size else np.zeros(0)
    scale = max(float(np.max(np.abs(np.linalg.eigvalsh(0.5 * (H + H.T))))), 1e-300)
    return eig, scale, rank, int(Z.shape[1])


def solve_in_box_ms(
    problem: Problem,
    controls: Floats,
    centre: np.ndarray,
    states: np.ndarray | None,
    layout: Layout,
    stages: int,
    trust: float | None,
    tol: float,
    max_iter: int,
    *,
    from_solution: bool = False,
    mu_init: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray, str, int, bool, float, np.ndarray]:
    """IPOPT on the multiple-shooting problem from ``centre`` (durations) and ``states``.

    Returns ``d, nu, status, iterations, on_box, max |constraint|, node states``, as
    :func:`~acrobot_ocp.optimal.switching.solve_switching_times`' single-shooting round does,
    plus the node states of the solution. ``trust`` bounds the durations as there (``None``:
    only ``d >= 0``); the momenta are bounded by three times the largest of the start, which
    keeps IPOPT's trial points where the fixed-step flow is accurate. ``from_solution``: the
    start is a solution on another grid, ``mu_init`` the barrier's start then (see
    :func:`~acrobot_ocp.ipopt.multiple_shooting_ipopt_options`).
    """
    nx = int(problem.model.nx)
    m = len(layout.segments)
    _, ng = terminal_constraint(problem.model, problem.eps)
    S0 = node_states(problem, controls, centre, layout, stages) if states is None else states
    p_bound = 3.0 * max(float(np.max(np.abs(S0[:, 2:]), initial=0.0)), 1.0)
    node_ub = np.tile(np.r_[np.full(2, np.inf), np.full(nx - 2, p_bound)], layout.n_nodes)
    lb = np.zeros(m)
    ub = np.full(m, np.inf)
    radius = np.zeros(m)
    if trust is not None:
        radius = trust * (centre + 0.2 * centre.sum() / centre.size)
        lb, ub = np.maximum(centre - radius, 0.0), centre + radius
    ipopt = multiple_shooting_ipopt_options(
        tol, min(max_iter, MS_MAX_ITER), from_solution=from_solution, mu_init=mu_init
    )
    solver = _ms_solver(problem.model, float(problem.eps), layout, stages, ipopt)
    x0, p, _ = _ms_point(problem, controls, centre, S0)
    sol = solver(
        x0=x0,
        p=p,
        lbx=np.concatenate([lb, -node_ub]),
        ubx=np.concatenate([ub, node_ub]),
        lbg=0.0,
        ubg=0.0,
    )
    check_interrupted()  # CasADi turns Ctrl-C into a failed solve; it must not end a round
    stats = solver.stats()
    x = np.array(sol["x"]).reshape(-1)
    d = x[:m]
    on_box = False
    if trust is not None:
        slack = 1e-6 * np.maximum(radius, 1e-9)
        on_box = bool(((d >= ub - slack) | ((lb > 0.0) & (d <= lb + slack))).any())
    return (
        d,
        np.array(sol["lam_g"]).reshape(-1)[-ng:],
        str(stats.get("return_status", "unknown")),
        int(stats.get("iter_count", 0)),
        on_box,
        float(np.max(np.abs(np.array(sol["g"])))),
        x[m:].reshape(-1, nx),
    )


@dataclass(frozen=True)
class AccurateMS:
    """IPOPT's multiple-shooting solution on the accurate grid (:func:`solve_accurate_ms`)."""

    layout: Layout
    d: np.ndarray
    nu: np.ndarray
    status: str
    iterations: int
    violation: float
    nodes: np.ndarray


def solve_accurate_ms(
    problem: Problem,
    controls: Floats,
    durations: np.ndarray,
    anchors: tuple[np.ndarray, np.ndarray] | None,
    h_max: float,
    stages: int,
    tol: float,
    max_iter: int,
) -> AccurateMS:
    """IPOPT on the accurate grid (steps <= ``h_max``) from a search's solution ``durations``
    and its node states ``anchors`` (no trust box: the start is already in the basin), first
    as a start at a solution, then with the adaptive barrier."""
    layout = layout_for(durations, h_max)
    states = node_states(problem, controls, durations, layout, stages, anchors)
    iterations = 0
    for from_solution in (True, False):
        d, nu, status, it, _, violation, nodes = solve_in_box_ms(
            problem, controls, durations, states, layout, stages, None, tol, max_iter,
            from_solution=from_solution,
        )  # fmt: skip
        iterations += it
        if status in IPOPT_OK:
            break
    return AccurateMS(layout, d, nu, status, iterations, violation, nodes)


def ms_halved_step_change(
    problem: Problem,
    solution: SwitchingTimeSolution,
    *,
    h_max: float | None = None,
    stages: int = STAGES,
    search_tol: float = 1e-8,
) -> float:
    """``|tf(h_max / 2) - tf|`` of a multiple-shooting answer (status ``"converged_ms"``).

    The answer is re-solved by multiple shooting on a grid of halved steps, from its own
    durations and node states, and accepted by the same rule as the answer (every node and
    terminal violation <= :data:`MS_ACCURATE`, the KKT conditions met): by Newton's chord
    with the answer grid's KKT matrix, and where that does not converge, by IPOPT. The
    single flow from ``z0`` cannot serve here: over such a horizon it does not resolve ``g``
    to that tolerance.

    Parameters
    ----------
    problem : Problem
        The problem ``solution`` solves.
    solution : SwitchingTimeSolution
        The answer: its structure, durations and node states (:attr:`nodes`).
    h_max : float, optional
        The largest step the answer was solved with, s (default ``solution.h_max``); the check
        solves with half of it.
    stages : int
        Extrapolation stages of the integrator, as for the answer.
    search_tol : float
        The search tolerance of the answer's solve (IPOPT's is a hundredth of it, as in the
        accurate multiple-shooting solve).

    Returns
    -------
    float
        The change of ``tf``, s; NaN when the halved-step solve is not accepted.
    """
    h = solution.h_max if h_max is None else h_max
    layout = layout_for(solution.durations, h / 2)
    controls = np.asarray(solution.arc_controls, dtype=float)
    states = node_states(problem, controls, solution.durations, layout, stages, solution.nodes)
    durations = np.asarray(solution.durations, dtype=float)
    tol = 0.01 * search_tol
    chord = _chord_to_finer_grid(
        problem, controls, durations, states, (layout_for(durations, h), layout), stages, tol
    )
    if chord is not None:
        return abs(float(np.sum(chord)) - solution.tf)
    for from_solution, mu_init in ((True, 0.1 * tol), (True, 1e-6), (False, 1e-6)):
        # The answer is a solution of the halved grid's problem to within its discretisation
        # error: started as such, with the barrier already below the tolerance, IPOPT stays
        # there (2 iterations on bm_b1_rest, 22 arcs over 19.7 s, each with an exact Hessian
        # over every segment; 7 from a barrier at 1e-6, more with the adaptive one, which is
        # the last fallback, as in the accurate solve).
        d, _, status, _, _, violation, _ = solve_in_box_ms(
            problem, controls, durations, states, layout, stages, None, tol, MS_MAX_ITER,
            from_solution=from_solution, mu_init=mu_init,
        )  # fmt: skip
        if status in IPOPT_OK and violation <= MS_ACCURATE:
            return abs(float(np.sum(d)) - solution.tf)
    return math.nan


def _chord_to_finer_grid(
    problem: Problem,
    controls: np.ndarray,
    durations: np.ndarray,
    states: np.ndarray,
    grids: tuple[Layout, Layout],
    stages: int,
    tol: float,
) -> np.ndarray | None:
    """The durations of the KKT point of the ``(coarse, fine)`` grids' fine problem, by
    Newton's chord iteration from the coarse problem's solution ``(durations, states)`` with
    the coarse problem's KKT matrix; ``None`` when the iteration does not meet the answer's
    rule (every node and terminal violation <= :data:`MS_ACCURATE`, stationarity <= ``tol``)
    within :data:`CHORD_ITERATIONS`, or leaves ``d > 0``.

    Notes
    -----
    The two problems differ by the integrator's discretisation error, far below the distance
    over which the KKT matrix changes: each chord step divides the residual by the relative
    difference of the two matrices. The iteration costs one Jacobian and one Hessian on the
    coarse grid and a reverse sweep on the fine one per step, where an interior-point
    re-solve evaluates the fine grid's Jacobian and Hessian at every iteration.
    """
    coarse, fine = grids
    model, eps = problem.model, float(problem.eps)
    x, p, grad = _ms_point(problem, controls, durations, states)
    J = np.array(_ms_jacobian(model, eps, coarse, stages)(x, p))
    mu = np.linalg.lstsq(J.T, -grad, rcond=None)[0]
    H = np.array(_ms_hessian(model, eps, coarse, stages)(x, p, mu))
    kkt = np.block([[H, J.T], [J, np.zeros((J.shape[0], J.shape[0]))]])
    residual = _ms_residual(model, eps, fine, stages)
    m = durations.size
    for k in range(CHORD_ITERATIONS + 1):
        c_dm, jt_mu = residual(x, p, mu)
        c = np.array(c_dm).reshape(-1)
        r = grad + np.array(jt_mu).reshape(-1)
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(r))) or np.any(x[:m] <= 0.0):
            return None
        # The start may meet the rule already: one step at least, so that the change of tf
        # is the fine problem's own and not the coarse solve's tolerance.
        if k and np.max(np.abs(c)) <= MS_ACCURATE and np.max(np.abs(r)) <= tol:
            return x[:m]
        if k == CHORD_ITERATIONS:
            return None
        try:
            step = np.linalg.solve(kkt, -np.concatenate([r, c]))
        except np.linalg.LinAlgError:  # a degenerate KKT point: the interior point decides
            return None
        x, mu = x + step[: x.size], mu + step[x.size :]
    return None
