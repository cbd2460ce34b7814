"""Indirect shooting: Newton on the Pontryagin boundary-value problem of a bang-bang structure.

The unknowns are ``(lam(0), t_1..t_{m-1}, tf, nu)``; the residuals ``g(z(tf)) = 0``,
``lam(tf) - (dg/dz)^T nu = 0``, ``lam4(t_i) = 0`` and ``H(tf) = -1`` are integrated with the
state-and-costate arc flows of :mod:`~acrobot_ocp.optimal.flow` and differentiated exactly by
CasADi. :func:`costate_from_multiplier` gives the start: the costate integrated back from the
switching-time solution's multiplier.

:func:`shoot_indirect_ms` solves the same boundary-value problem by multiple shooting, for
flows whose final state depends on ``lam(0)`` and the switch times too strongly for one flow
(a long horizon, or an arrival at the upright equilibrium): the state and costate at the start
of every segment of at most :data:`~acrobot_ocp.optimal.multiple_shooting.SEGMENT` s are
unknowns too, tied by continuity conditions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from ..caching import model_cache
from ..dynamics import ControlAffineModel
from ..problem import Problem
from ..terminal import terminal_constraint, terminal_jacobian
from .flow import H_FINE, STAGES, Floats, arc_flow, steps_for
from .multiple_shooting import Layout, layout_for, node_states, node_times
from .result import IndirectSolution, SwitchingTimeSolution

__all__ = ["costate_from_multiplier", "shoot_indirect", "shoot_indirect_ms"]


@model_cache(maxsize=128)
def _shooting_function(
    model: ControlAffineModel, eps: float, steps: tuple[int, ...], stages: int
) -> tuple[ca.Function, ca.Function]:
    """``(w, p) -> F`` and ``(w, p) -> dF/dw`` of the indirect shooting residuals.

    ``w = (lam0, t_1..t_{m-1}, tf, nu)``, ``p = (z0, u_1..u_m)``.
    """
    nx = int(model.nx)
    m = len(steps)
    g_fun, ng = terminal_constraint(model, eps)
    b = ca.DM(np.asarray(model.b, dtype=float))
    w = ca.MX.sym("w", nx + m + ng)
    p = ca.MX.sym("p", nx + m)
    lam0, times, nu = w[:nx], w[nx : nx + m], w[nx + m :]
    x = ca.vertcat(p[:nx], lam0)
    t_prev: Any = 0
    res = []
    for k, n in enumerate(steps):
        x = arc_flow(model, n, True, stages)(x, times[k] - t_prev, p[nx + k])
        t_prev = times[k]
        if k < m - 1:
            res.append(ca.dot(b, x[nx:]))  # lam4 = 0 at the switch
    zf, lamf = x[:nx], x[nx:]
    zs = ca.MX.sym("zs", nx)
    G = ca.Function("G", [zs], [ca.jacobian(g_fun(zs), zs)])
    H_tf = ca.dot(lamf, model.casadi["f"](zf) + b * p[nx + m - 1])
    F = ca.vertcat(g_fun(zf), lamf - ca.mtimes(G(zf).T, nu), *res, H_tf + 1.0)
    return (
        ca.Function("shoot", [w, p], [F]),
        ca.Function("shoot_jac", [w, p], [ca.jacobian(F, w)]),
    )


@model_cache(maxsize=128)
def _backward_costate(
    model: ControlAffineModel, eps: float, steps: tuple[int, ...], stages: int
) -> ca.Function:
    """``(z_tf, nu, d, u) -> (lam(0), lam(tf))``: costate integrated back from transversality."""
    nx = int(model.nx)
    m = len(steps)
    g_fun, ng = terminal_constraint(model, eps)
    zf = ca.MX.sym("zf", nx)
    nu = ca.MX.sym("nu", ng)
    d = ca.MX.sym("d", m)
    u = ca.MX.sym("u", m)
    lamf = ca.mtimes(ca.jacobian(g_fun(zf), zf).T, nu)
    x = ca.vertcat(zf, lamf)
    for k in reversed(range(m)):
        x = arc_flow(model, steps[k], True, stages)(x, -d[k], u[k])
    return ca.Function("back", [zf, nu, d, u], [x[nx:], lamf])


def shoot_indirect(
    problem: Problem,
    arc_controls: Floats,
    switch_times: Floats,
    tf: float,
    lam0: Floats,
    nu: Floats,
    *,
    h_max: float = H_FINE,
    stages: int = STAGES,
    tol: float = 1e-12,
    floor: float = 1e-9,
    max_iter: int = 30,
    steps: tuple[int, ...] | None = None,
) -> IndirectSolution:
    """Newton's method on the Pontryagin boundary-value problem of a bang-bang structure.

    Parameters
    ----------
    problem : Problem
    arc_controls : sequence of float, length m
        Control on each arc.
    switch_times, tf : initial guesses, s.
    lam0 : array_like, shape (nx,)
        Initial guess of ``lam(0)``.
    nu : array_like, shape (ng,)
        Initial guess of the terminal multiplier.
    h_max, stages : integration step bound (s) and extrapolation stages.
    tol : float
        Convergence when ``max |F| <= tol`` (the residuals are O(1) quantities).
    floor : float
        Round-off floor: when Newton stops reducing ``max |F|`` below ``floor`` it has
        converged as far as the integration allows (``max |F|`` is then ~1e-12).
    max_iter : int
    steps : tuple of int, optional
        Integration steps per arc (default from the initial durations and ``h_max``).

    Notes
    -----
    Unknowns ``w = (lam(0), t_1..t_{m-1}, tf, nu)`` (``nx + m + ng``), residuals
    ``F = (g(z(tf)), lam(tf) - (dg/dz)^T nu, lam4(t_1..t_{m-1}), H(tf) + 1)`` (as many). With
    ``lam4(t_i) = 0`` the Hamiltonian is continuous at the switches and constant on each arc,
    so ``H = -1`` on the whole horizon. Newton steps are damped (backtracking on ``max |F|``).
    """
    controls, times = _controls_and_times(problem, arc_controls, switch_times, tf)
    nx = int(problem.model.nx)
    if steps is None:
        steps = steps_for(np.diff(np.concatenate([[0.0], times])), h_max)
    fn_F, fn_J = _shooting_function(problem.model, float(problem.eps), tuple(steps), stages)
    p = np.concatenate([np.asarray(problem.z0, dtype=float), controls])
    w = np.concatenate([np.asarray(lam0, dtype=float), times, np.asarray(nu, dtype=float)])
    return _newton(
        fn_F, fn_J, p, w, controls, nx, tuple(steps), positive=False, tol=tol, floor=floor,
        max_iter=max_iter, label="Newton", where="",
    )  # fmt: skip


@model_cache(maxsize=128)
def _ms_shooting_function(
    model: ControlAffineModel, eps: float, layout: Layout, stages: int
) -> tuple[ca.Function, ca.Function]:
    """``(w, p) -> F`` and ``(w, p) -> dF/dw`` of the multiple-shooting indirect residuals.

    ``w = (lam0, t_1..t_{m-1}, tf, nu, X)``, ``X`` the state and costate at the start of every
    segment but the first (``2 nx`` per node, node by node); ``p = (z0, u_1..u_m)``.
    """
    nx = int(model.nx)
    m = len(layout.segments)
    g_fun, ng = terminal_constraint(model, eps)
    b = ca.DM(np.asarray(model.b, dtype=float))
    w = ca.MX.sym("w", nx + m + ng + 2 * nx * layout.n_nodes)
    p = ca.MX.sym("p", nx + m)
    lam0, times, nu = w[:nx], w[nx : nx + m], w[nx + m : nx + m + ng]
    nodes = ca.reshape(w[nx + m + ng :], 2 * nx, layout.n_nodes)
    x: Any = ca.vertcat(p[:nx], lam0)
    t_prev: Any = 0
    switching, defects = [], []
    j = 0
    for k, (n, steps) in enumerate(zip(layout.segments, layout.steps, strict=True)):
        flow = arc_flow(model, steps, True, stages)
        for _ in range(n):
            end = flow(x, (times[k] - t_prev) / n, p[nx + k])
            if j < layout.n_nodes:
                defects.append(end - nodes[:, j])
                x = nodes[:, j]
            j += 1
        if k < m - 1:
            switching.append(ca.dot(b, end[nx:]))  # lam4 = 0 at the switch
        t_prev = times[k]
    zf, lamf = end[:nx], end[nx:]
    zs = ca.MX.sym("zs", nx)
    G = ca.Function("G", [zs], [ca.jacobian(g_fun(zs), zs)])
    H_tf = ca.dot(lamf, model.casadi["f"](zf) + b * p[nx + m - 1])
    F = ca.vertcat(g_fun(zf), lamf - ca.mtimes(G(zf).T, nu), *switching, H_tf + 1.0, *defects)
    return (
        ca.Function("shoot_ms", [w, p], [F]),
        ca.Function("shoot_ms_jac", [w, p], [ca.jacobian(F, w)]),
    )


def _ms_costate_guess(
    problem: Problem,
    controls: tuple[float, ...],
    durations: np.ndarray,
    layout: Layout,
    z_nodes: np.ndarray,
    nu: np.ndarray,
    stages: int,
) -> np.ndarray:
    """The costate at every segment start, ``(n_nodes + 1, nx)`` (``lam(0)`` first): from
    ``lam(tf) = (dg/dz)^T nu`` back over one segment at a time, each from the state at its end
    (the next node), so that no backward flow of the state runs longer than a segment."""
    model = problem.model
    nx = int(model.nx)
    starts = np.vstack([np.asarray(problem.z0, dtype=float), z_nodes])
    seg = [(k, float(durations[k]) / n, steps)
           for k, (n, steps) in enumerate(zip(layout.segments, layout.steps, strict=True))
           for _ in range(n)]  # fmt: skip
    k_last, h_last, steps_last = seg[-1]
    zf = np.array(
        arc_flow(model, steps_last, False, stages)(starts[-1], h_last, controls[k_last])
    ).reshape(-1)
    _, G = terminal_jacobian(model, problem.eps, zf)
    lam = G.T @ np.asarray(nu, dtype=float)
    ends = [*starts[1:], zf]
    out = np.zeros((len(seg), nx))
    for i in range(len(seg) - 1, -1, -1):
        k, h, steps = seg[i]
        x = arc_flow(model, steps, True, stages)(np.concatenate([ends[i], lam]), -h, controls[k])
        lam = np.array(x).reshape(-1)[nx:]
        out[i] = lam
    return out


def shoot_indirect_ms(
    problem: Problem,
    arc_controls: Floats,
    switch_times: Floats,
    tf: float,
    nu: Floats,
    *,
    nodes: tuple[np.ndarray, np.ndarray] | None = None,
    h_max: float = H_FINE,
    stages: int = STAGES,
    tol: float = 1e-12,
    floor: float = 1e-9,
    max_iter: int = 30,
) -> IndirectSolution:
    """Newton's method on the Pontryagin boundary-value problem by multiple shooting.

    Parameters
    ----------
    problem : Problem
    arc_controls : sequence of float, length m
    switch_times, tf : initial guesses, s.
    nu : array_like, shape (ng,)
        Initial guess of the terminal multiplier (a switching-time solution's).
    nodes : (times, states), optional
        States known near the trajectory, ``(k,)`` and ``(k, nx)`` (a multiple-shooting
        switching-time solution's nodes): the node states' guess restarts from them.
    h_max, stages, tol, floor, max_iter
        As for :func:`shoot_indirect`.

    Notes
    -----
    Each arc is cut into segments of at most
    :data:`~acrobot_ocp.optimal.multiple_shooting.SEGMENT` s
    (:func:`~acrobot_ocp.optimal.multiple_shooting.layout_for`). The unknowns are those of
    :func:`shoot_indirect` and the state and costate ``X_j`` at the start of every segment
    but the first; the residuals are those of :func:`shoot_indirect` and the continuity
    ``x_j(h_j) - X_{j+1} = 0`` (as many). The guess of the node states is the flow of the
    arcs restarted at ``nodes``; that of the costates comes back from ``lam(tf)`` one segment
    at a time (:func:`_ms_costate_guess`). Where one flow amplifies round-off in ``lam(0)``
    by ``cond(J)`` above 1e9, each segment's flow amplifies it only over its own length.
    """
    controls, times = _controls_and_times(problem, arc_controls, switch_times, tf)
    nx = int(problem.model.nx)
    durations = np.diff(np.concatenate([[0.0], times]))
    layout = layout_for(durations, h_max)
    z_nodes = node_states(problem, controls, durations, layout, stages, nodes)
    nu = np.asarray(nu, dtype=float).reshape(-1)
    lam_nodes = _ms_costate_guess(problem, controls, durations, layout, z_nodes, nu, stages)
    fn_F, fn_J = _ms_shooting_function(problem.model, float(problem.eps), layout, stages)
    p = np.concatenate([np.asarray(problem.z0, dtype=float), controls])
    X = np.hstack([z_nodes, lam_nodes[1:]]).reshape(-1)
    w = np.concatenate([lam_nodes[0], times, nu, X])

    def extremal_nodes(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = np.diff(np.concatenate([[0.0], w[nx : nx + len(controls)]]))
        first = np.concatenate([np.asarray(problem.z0, dtype=float), w[:nx]])
        rest = w[nx + len(controls) + nu.size :].reshape(-1, 2 * nx)
        return np.concatenate([[0.0], node_times(d, layout)]), np.vstack([first, rest])

    return _newton(
        fn_F, fn_J, p, w, controls, nx, tuple(layout.steps), positive=True, tol=tol,
        floor=floor, max_iter=max_iter, label="multiple-shooting Newton",
        where=f" over {sum(layout.segments)} segments", ng=nu.size, nodes=extremal_nodes,
    )  # fmt: skip


def _controls_and_times(
    problem: Problem, arc_controls: Floats, switch_times: Floats, tf: float
) -> tuple[tuple[float, ...], np.ndarray]:
    """The arc controls snapped to ``+-beta`` and the arc end times ``(t_1..t_{m-1}, tf)``."""
    controls = tuple(math.copysign(float(problem.beta), float(u)) for u in arc_controls)
    m = len(controls)
    times = np.append(np.asarray(switch_times, dtype=float), float(tf))
    if times.size != m:
        raise ValueError(f"{m} arcs need {m - 1} switch times, got {times.size - 1}")
    return controls, times


def _newton(
    fn_F: ca.Function,
    fn_J: ca.Function,
    p: np.ndarray,
    w: np.ndarray,
    controls: tuple[float, ...],
    nx: int,
    steps: tuple[int, ...],
    *,
    positive: bool,
    tol: float,
    floor: float,
    max_iter: int,
    label: str,
    where: str,
    ng: int | None = None,
    nodes: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
) -> IndirectSolution:
    """Damped Newton on ``F(w, p) = 0`` from ``w = (lam0, t_1..t_m, nu, ...)``, and its
    solution: the switch times must stay ordered (``positive``: arcs of positive length).
    ``ng`` is the size of ``nu`` (default: the rest of ``w``); ``nodes`` gives the node times
    and states of a multiple-shooting ``w``."""
    m = len(controls)
    nu_end = None if ng is None else nx + m + ng

    def evaluate_F(w: np.ndarray) -> np.ndarray:
        return np.array(fn_F(w, p)).reshape(-1)

    def evaluate_J(w: np.ndarray) -> np.ndarray:
        return np.array(fn_J(w, p))

    def valid(w: np.ndarray) -> bool:
        d = np.diff(np.concatenate([[0.0], w[nx : nx + m]]))
        return bool(np.all(d > 0.0) if positive else np.all(d >= 0.0))

    w, history, status, it, J = _damped_newton(
        evaluate_F, evaluate_J, valid, w, tol=tol, floor=floor, max_iter=max_iter
    )
    t_nodes, x_nodes = (np.zeros(0), np.zeros((0, 0))) if nodes is None else nodes(w)
    try:
        cond = float(np.linalg.cond(J))
    except np.linalg.LinAlgError:
        cond = math.inf
    return IndirectSolution(
        arc_controls=controls,
        lam0=w[:nx].copy(),
        switch_times=w[nx : nx + m - 1].copy(),
        tf=float(w[nx + m - 1]),
        nu=w[nx + m : nu_end].copy(),
        residual=history[-1],
        residual_history=tuple(history),
        iterations=it,
        jacobian_cond=cond,
        steps=steps,
        status=status,
        success=status == "converged",
        message=f"{label} {status} in {it} iteration(s){where}: max |F| {history[0]:.1e} -> "
        f"{history[-1]:.1e}, cond(J) = {cond:.1e}",
        node_times=t_nodes,
        node_states=x_nodes,
    )


def _damped_newton(
    evaluate_F: Callable[[np.ndarray], np.ndarray],
    evaluate_J: Callable[[np.ndarray], np.ndarray],
    valid: Callable[[np.ndarray], bool],
    w: np.ndarray,
    *,
    tol: float,
    floor: float,
    max_iter: int,
) -> tuple[np.ndarray, list[float], str, int, np.ndarray]:
    """Newton with backtracking on ``max |F|`` (steps that leave ``valid`` are shortened).

    Returns the last iterate, ``max |F|`` per iteration, the status, the iteration count and
    the Jacobian at (or next to) the last iterate (see :func:`shoot_indirect` for ``floor``).
    """
    F = evaluate_F(w)
    history = [float(np.max(np.abs(F)))]
    status, it, J = "max_iter", 0, None
    for it in range(1, max_iter + 1):
        if history[-1] <= tol:
            status, it = "converged", it - 1
            break
        J = evaluate_J(w)
        try:
            dw = np.linalg.solve(J, -F)
        except np.linalg.LinAlgError:
            dw = np.linalg.lstsq(J, -F, rcond=None)[0]
        step, accepted = 1.0, False
        while step >= 1e-4:
            w_new = w + step * dw
            if valid(w_new):
                F_new = evaluate_F(w_new)
                r_new = float(np.max(np.abs(F_new)))
                if np.isfinite(r_new) and r_new < history[-1]:
                    accepted = True
                    break
            step *= 0.5
        if not accepted:
            # No decrease: at the round-off floor of the integration the residual cannot drop.
            status = "converged" if history[-1] <= floor else "stalled"
            it -= 1
            break
        w, F = w_new, F_new
        history.append(r_new)
        if r_new > 0.5 * history[-2] and r_new <= floor:
            status = "converged"  # progress has stalled at the round-off floor
            break
    else:
        if history[-1] <= floor:
            status = "converged"
    if J is None:
        J = evaluate_J(w)
    return w, history, status, it, J


def costate_from_multiplier(
    problem: Problem, sto: SwitchingTimeSolution, *, stages: int = STAGES
) -> tuple[np.ndarray, np.ndarray]:
    """``lam(0)`` and ``lam(tf)`` integrated back from ``lam(tf) = (dg/dz)^T nu`` (s-t solution)."""
    fn = _backward_costate(problem.model, float(problem.eps), sto.steps, stages)
    lam0, lamf = fn(sto.z_tf, sto.nu, sto.durations, np.asarray(sto.arc_controls))
    return np.array(lam0).reshape(-1), np.array(lamf).reshape(-1)
