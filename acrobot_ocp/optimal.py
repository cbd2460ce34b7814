"""The true time-optimal bang-bang solution: switching-time optimisation, indirect shooting,
second-order check and a multi-start global search.

A direct solution on ``N`` intervals places its switches on the grid, so its ``tf`` carries an
``O(1/N)`` error. This module turns a guessed switching *structure* (the sign of the control
on each arc) into the exact extremal of that structure and checks it:

1. **Switching-time optimisation** (:func:`solve_switching_times`): the arc durations
   ``d_k >= 0`` are the variables of a small NLP, ``u = u_k = +-beta`` is fixed per arc, the
   objective is ``sum d_k`` and the terminal constraint ``g(z(tf)) = 0``. The state is
   integrated by extrapolated explicit midpoint steps (Gragg-Bulirsch-Stoer with a fixed step
   sequence, order 12 by default): explicit, smooth in the durations (CasADi differentiates
   it exactly, Hessian included) and accurate to ~1e-12 with a few hundred steps. Collapsed
   arcs are removed, equal neighbours merged and the problem solved again.
2. **Indirect polish** (:func:`shoot_indirect`): Newton on ``(lam(0), t_1..t_{m-1}, tf, nu)``
   with the exact CasADi Jacobian of the PMP residuals ``g(z(tf)) = 0``,
   ``lam(tf) - (dg/dz)^T nu = 0``, ``lam4(t_i) = 0``, ``H(tf) = -1``.
3. **Second-order check** (:func:`second_order_check`): strict bang-bang property on a dense
   grid and positive definiteness of the reduced Hessian of the Lagrangian of the
   switching-time problem on the tangent space of the terminal constraint.
4. **Global search and the chain** (:func:`refine`): multi-start from the feedback law, the
   direct solutions and the earliest extremals of a sampled field
   (:mod:`~acrobot_ocp.extremals`), then -- without such a field -- rounds over structures
   (perturbations, +-1 and +2 arcs); every distinct local optimum kept, the best one
   returned as :class:`OptimalResult`.

Everything is generic over models with the ``ControlAffineModel`` interface (``nx``, ``b``,
``casadi["f"]``, ``casadi["jac_f"]``, ``terminal_function(eps)``): the acrobot with the energy
surface and the double integrator with the target ``z = 0``.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import casadi as ca
import numpy as np

from ._fork import become_worker, fork_is_safe, side_by_side, terminate_workers
from .caching import model_cache
from .io import to_plain
from .problem import Problem

__all__ = [
    "IndirectSolution",
    "OptimalResult",
    "OptimalTrajectory",
    "SwitchingTimeSolution",
    "costate_from_multiplier",
    "default_processes",
    "dense_trajectory",
    "refine",
    "second_order_check",
    "shoot_indirect",
    "solve_switching_times",
]

#: Default step-size bound of the accurate integration, s (tf moves < 1e-10 when halved).
H_FINE = 0.005
#: Step-size bound of the search phase (multi-start candidates), s; states to ~1e-6 there.
H_COARSE = 0.03
#: Default number of stages of the extrapolation (order 2 * stages).
STAGES = 6
#: Horizon of the field of extremals, in units of the better known ``tf`` (feedback, direct).
FIELD_HORIZON = 1.05


# --------------------------------------------------------------------------------- integration
def _extrapolated_midpoint(rhs: Any, x: Any, H: Any, stages: int) -> Any:
    """One Gragg-Bulirsch-Stoer step of size ``H``: midpoint rule + Aitken-Neville.

    Notes
    -----
    With ``n_j = 2 j`` midpoint substeps (``j = 1..stages``) the explicit midpoint rule has an
    error expansion in even powers of ``H / n_j`` (Gragg); extrapolating the ``stages`` values
    to zero step gives order ``2 stages``. The step sequence is fixed, so the map is smooth in
    ``x`` and ``H`` and CasADi's derivatives are exact derivatives of the discrete flow.
    """
    seq = [2 * (j + 1) for j in range(stages)]
    f0 = rhs(x)
    table: list[list[Any]] = []
    for n in seq:
        h = H / n
        prev, cur = x, x + h * f0
        for _ in range(n - 1):
            prev, cur = cur, prev + 2 * h * rhs(cur)
        row = [cur]
        for k in range(1, len(table) + 1):
            ratio = (n / seq[len(table) - k]) ** 2 - 1.0
            row.append(row[k - 1] + (row[k - 1] - table[-1][k - 1]) / ratio)
        table.append(row)
    return table[-1][-1]


def _step_sx(model: Any, costate: bool, stages: int) -> ca.Function:
    """SX step ``(x, h, u) -> x(h)`` of the state (or the state and costate) equations."""
    nx = int(model.nx)
    b = ca.DM(np.asarray(model.b, dtype=float))
    f, jac = model.casadi["f"], model.casadi["jac_f"]
    dim = 2 * nx if costate else nx
    x = ca.SX.sym("x", dim)
    h = ca.SX.sym("h")
    u = ca.SX.sym("u")

    def rhs(y: Any) -> Any:
        z = y[:nx]
        zdot = f(z) + b * u
        if not costate:
            return zdot
        # lamdot = -(df/dz)^T lam: the costate of H = lam^T (f + b u).
        return ca.vertcat(zdot, -ca.mtimes(jac(z).T, y[nx:]))

    return ca.Function("step", [x, h, u], [_extrapolated_midpoint(rhs, x, h, stages)])


@model_cache(maxsize=64)
def _step(model: Any, costate: bool, stages: int) -> ca.Function:
    """The step of :func:`_step_sx` compiled to C with the derivatives the chain uses.

    Every flow, gradient, Hessian-vector product and shooting Jacobian of this module is a
    chain of calls of this step and of its first (and, for the state, forward-over-adjoint)
    derivatives; compiled they run 2.5-5x faster than CasADi's virtual machine. The library
    is cached on disk by content hash (see :func:`~acrobot_ocp.codegen.compile_functions`);
    without a C compiler the SX step is used, with the same results.
    """
    sx = _step_sx(model, costate, stages)
    derivatives = [sx.forward(1), sx.reverse(1)]
    if not costate:
        derivatives.append(sx.reverse(1).forward(1))
    from .codegen import compile_functions

    lib = compile_functions(
        {f.name(): f for f in (sx, *derivatives)},
        tag=f"gbs{stages}_{'costate' if costate else 'state'}",
        optimization="-O1",
    )
    return lib[sx.name()] if lib is not None else sx


@model_cache(maxsize=512)
def _arc_flow(model: Any, n: int, costate: bool, stages: int, nodes: bool = False) -> ca.Function:
    """``(x0, d, u) -> x(d)`` by ``n`` equal steps (``nodes``: all ``n`` step ends, ``dim x n``)."""
    step = _step(model, costate, stages)
    dim = step.size1_in(0)
    x0 = ca.MX.sym("x0", dim)
    d = ca.MX.sym("d")
    u = ca.MX.sym("u")
    hs, us = ca.repmat(d / n, 1, n), ca.repmat(u, 1, n)
    out = step.mapaccum(n)(x0, hs, us) if nodes else step.fold(n)(x0, hs, us)
    return ca.Function("arc_flow", [x0, d, u], [out])


def _bucket(n: float) -> int:
    """Smallest of ``4, 6, 8, 12, 16, 24, ...`` not below ``n`` (few distinct cached graphs)."""
    k = 4
    while True:
        if k >= n:
            return k
        if 1.5 * k >= n:
            return int(1.5 * k)
        k *= 2


def _steps_for(durations: Sequence[float], h_max: float) -> tuple[int, ...]:
    return tuple(_bucket(max(float(d), 0.0) / h_max) for d in durations)


# --------------------------------------------------------------------- switching-time problem
@dataclass(frozen=True)
class _ArcDerivatives:
    """Flow of one arc of ``n`` steps and its exact discrete derivatives (cached per ``n``).

    ``w = (x0, d)``: ``adjoint`` is ``d(lam^T x(d))/dw``, ``tangent`` the directional
    derivative of ``x(d)`` along ``dw`` and ``hvp`` the directional derivative of ``adjoint``
    along ``(dw, dlam)`` (forward over reverse). None depends on the switching structure, so a
    structure is evaluated by chaining calls instead of building a graph per structure.
    """

    flow: ca.Function  # (x0, d, u) -> x(d)
    adjoint: ca.Function  # (x0, d, u, lam) -> (nx + 1,)
    tangent: ca.Function  # (x0, d, u, dx0, dd) -> (nx,)
    hvp: ca.Function  # (x0, d, u, lam, dx0, dd, dlam) -> (nx + 1,)


@model_cache(maxsize=256)
def _arc_derivatives(model: Any, n: int, stages: int) -> _ArcDerivatives:
    flow = _arc_flow(model, n, False, stages)
    nx = int(model.nx)
    x0, d, u = ca.MX.sym("x0", nx), ca.MX.sym("d"), ca.MX.sym("u")
    lam, dx, dd, dlam = (
        ca.MX.sym("lam", nx),
        ca.MX.sym("dx", nx),
        ca.MX.sym("dd"),
        ca.MX.sym("dlam", nx),
    )
    xe = flow(x0, d, u)
    w = ca.vertcat(x0, d)
    adj = ca.gradient(ca.dot(lam, xe), w)
    return _ArcDerivatives(
        flow=flow,
        adjoint=ca.Function("arc_adjoint", [x0, d, u, lam], [adj]),
        tangent=ca.Function(
            "arc_tangent", [x0, d, u, dx, dd], [ca.jtimes(xe, w, ca.vertcat(dx, dd))]
        ),
        hvp=ca.Function(
            "arc_hvp",
            [x0, d, u, lam, dx, dd, dlam],
            [ca.jtimes(adj, ca.vertcat(w, lam), ca.vertcat(dx, dd, dlam))],
        ),
    )


def _terminal(model: Any, eps: float) -> tuple[ca.Function, int]:
    g = model.terminal_function(eps)
    return g, int(g.size1_out(0))


@model_cache(maxsize=64)
def _terminal_derivatives(model: Any, eps: float) -> tuple[ca.Function, ca.Function]:
    """``z -> (g, dg/dz)`` and ``(z, nu) -> d^2 (nu^T g)/dz^2`` of the terminal constraint."""
    g_fun, ng = _terminal(model, eps)
    z, nu = ca.SX.sym("z", int(model.nx)), ca.SX.sym("nu", ng)
    g = g_fun(z)
    return (
        ca.Function("g_G", [z], [g, ca.jacobian(g, z)]),
        ca.Function("g_W", [z, nu], [ca.hessian(ca.dot(nu, g), z)[0]]),
    )


def _arc_states(
    problem: Problem, controls: Sequence[float], d: np.ndarray, steps: tuple[int, ...], stages: int
) -> list[np.ndarray]:
    """The state at the start of every arc and at ``tf`` (``m + 1`` vectors)."""
    xs = [np.asarray(problem.z0, dtype=float)]
    for k, n in enumerate(steps):
        flow = _arc_flow(problem.model, n, False, stages)
        xs.append(np.array(flow(xs[-1], d[k], controls[k])).reshape(-1))
    return xs


def _sto_gradient(
    problem: Problem, controls: Sequence[float], d: np.ndarray, steps: tuple[int, ...], stages: int
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """``g(z(tf))``, ``dg/dd`` (shape ``(ng, m)``) and the arc states, by one adjoint sweep per
    row of ``g``.

    Notes
    -----
    With ``x_{k+1} = F_k(x_k, d_k)`` the reverse sweep ``(a_k, dg_i/dd_k) = d(a_{k+1}^T
    F_k)/d(x_k, d_k)`` from ``a_m = dg_i/dz`` gives the exact gradient of the discrete flow.
    """
    g_G, _ = _terminal_derivatives(problem.model, float(problem.eps))
    xs = _arc_states(problem, controls, d, steps, stages)
    g, G = (np.array(v) for v in g_G(xs[-1]))
    g = g.reshape(-1)
    A = np.array([_adjoint_sweep(problem, controls, d, steps, stages, xs, row)[1] for row in G])
    return g, A.reshape(g.size, len(steps)), xs


def _adjoint_sweep(
    problem: Problem,
    controls: Sequence[float],
    d: np.ndarray,
    steps: tuple[int, ...],
    stages: int,
    xs: Sequence[np.ndarray],
    seed: np.ndarray,
) -> tuple[list[np.ndarray], np.ndarray]:
    """Reverse sweep of ``seed^T z(tf)`` over the arcs from the arc states ``xs``: the adjoints
    of ``x_0 .. x_m`` (``m + 1`` vectors) and the derivatives in the durations, ``(m,)``."""
    nx, m = int(problem.model.nx), len(steps)
    adjoints = [np.asarray(seed, dtype=float)]
    dd = np.zeros(m)
    for k in reversed(range(m)):
        arc = _arc_derivatives(problem.model, steps[k], stages)
        r = np.array(arc.adjoint(xs[k], d[k], controls[k], adjoints[0])).reshape(-1)
        adjoints.insert(0, r[:nx])
        dd[k] = r[nx]
    return adjoints, dd


def _sto_hessian(
    problem: Problem,
    controls: Sequence[float],
    d: np.ndarray,
    nu: np.ndarray,
    steps: tuple[int, ...],
    stages: int,
) -> np.ndarray:
    """Exact Hessian of ``L = sum d + nu^T g(z(tf))`` in the durations, shape ``(m, m)``.

    Notes
    -----
    One forward-over-reverse sweep per duration: the tangent ``x'_k`` of the arc states along
    ``e_j`` forward, then the adjoint ``a_k`` and its tangent ``a'_k`` backward from
    ``a_m = (dg/dz)^T nu`` and ``a'_m = d^2(nu^T g)/dz^2 x'_m``; column ``j`` collects the
    ``d``-components of the tangents of the arc adjoints.
    """
    g_G, g_W = _terminal_derivatives(problem.model, float(problem.eps))
    model, nx, m = problem.model, int(problem.model.nx), len(steps)
    arcs = [_arc_derivatives(model, n, stages) for n in steps]
    xs = _arc_states(problem, controls, d, steps, stages)
    G = np.array(g_G(xs[-1])[1])
    W = np.array(g_W(xs[-1], nu))
    adjoints, _ = _adjoint_sweep(problem, controls, d, steps, stages, xs, G.T @ nu)
    # adjoints[k] is the adjoint of x_k (k = 0..m); arc k is seeded with adjoints[k + 1].
    Hm = np.zeros((m, m))
    for j in range(m):
        # The arcs before arc j do not move with d_j: their tangents are zero, not computed.
        tangents = [np.zeros(nx)] * (j + 1)
        for k in range(j, m):
            dd = 1.0 if k == j else 0.0
            tangents.append(
                np.array(arcs[k].tangent(xs[k], d[k], controls[k], tangents[k], dd)).reshape(-1)
            )
        da = W @ tangents[m]
        for k in reversed(range(m)):
            dd = 1.0 if k == j else 0.0
            r = np.array(
                arcs[k].hvp(xs[k], d[k], controls[k], adjoints[k + 1], tangents[k], dd, da)
            ).reshape(-1)
            da, Hm[k, j] = r[:nx], r[nx]
    return 0.5 * (Hm + Hm.T)


@model_cache(maxsize=256)
def _sto_solver(
    model: Any, eps: float, steps: tuple[int, ...], stages: int, ipopt: tuple
) -> ca.Function:
    """IPOPT on ``min sum d s.t. g = 0`` with a limited-memory Hessian (cached per structure).

    The graph chains the cached arc flows, so building it costs milliseconds. The exact
    Hessian on this non-convex landscape lets IPOPT jump between basins; the quasi-Newton
    iteration stays near its start (the polish is exact Newton, see :func:`_kkt_newton`).
    """
    nx = int(model.nx)
    g_fun, _ = _terminal(model, eps)
    d = ca.MX.sym("d", len(steps))
    p = ca.MX.sym("p", nx + len(steps))  # z0, arc controls
    z = p[:nx]
    for k, n in enumerate(steps):
        z = _arc_flow(model, n, False, stages)(z, d[k], p[nx + k])
    nlp = {"x": d, "p": p, "f": ca.sum1(d), "g": g_fun(z)}
    opts = {"ipopt": dict(ipopt), "print_time": False, "show_eval_warnings": False}
    return ca.nlpsol("sto", "ipopt", nlp, opts)


def _ipopt_options(tol: float, max_iter: int) -> tuple:
    return (
        ("tol", tol),
        ("constr_viol_tol", tol),
        ("acceptable_tol", 1e3 * tol),
        ("max_iter", int(max_iter)),
        ("print_level", 0),
        ("sb", "yes"),
        ("hessian_approximation", "limited-memory"),
        # With at most a few tens of durations, a long memory is a nearly exact Hessian.
        ("limited_memory_max_history", 20),
        # Durations are all seconds of similar size: no automatic gradient scaling.
        ("nlp_scaling_method", "none"),
    )


#: IPOPT's return statuses of a solved problem.
_IPOPT_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _solve_in_box(
    problem: Problem,
    controls: Sequence[float],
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
        problem.model, float(problem.eps), steps, stages, _ipopt_options(tol, max_iter)
    )
    sol = solver(
        x0=centre, p=np.concatenate([problem.z0, controls]), lbx=lb, ubx=ub, lbg=0.0, ubg=0.0
    )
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


@dataclass(frozen=True)
class SwitchingTimeSolution:
    """Result of the switching-time optimisation of one bang-bang structure.

    Attributes
    ----------
    arc_controls : tuple of float
        Control on each arc (``+-beta``), after collapsed arcs were removed.
    durations : numpy.ndarray, shape (m,)
        Arc durations, s.
    tf : float
        ``sum(durations)``, s.
    switch_times : numpy.ndarray, shape (m-1,)
        Cumulative sums of the durations, s.
    nu : numpy.ndarray, shape (ng,)
        Multiplier of ``g(z(tf)) = 0`` (Lagrangian ``sum d + nu^T g``; equals the PMP ``nu``).
    z_tf : numpy.ndarray, shape (nx,)
        Final state.
    terminal_residual : float
        ``max |g(z(tf))|``.
    kkt_residual : float
        ``max |1 + (dg/dd)^T nu|`` (stationarity in the durations).
    steps : tuple of int
        Integration steps per arc.
    h_max : float
        Step-size bound used, s.
    iterations : int
        IPOPT plus Newton iterations.
    removed : int
        Number of arcs removed (collapsed or merged) on the way.
    hessian : numpy.ndarray, shape (m, m)
        Hessian of the Lagrangian in the durations (from the last Newton polish).
    status, success, message
        Outcome (``"converged"``, IPOPT's status when not polished, ``"polish_<why>"`` when
        the accurate Newton polish failed -- then ``success`` is false and the durations are
        the search grid's), acceptance and an account of the rounds.
    """

    arc_controls: tuple[float, ...]
    durations: np.ndarray
    tf: float
    switch_times: np.ndarray
    nu: np.ndarray
    z_tf: np.ndarray
    terminal_residual: float
    kkt_residual: float
    steps: tuple[int, ...]
    h_max: float
    iterations: int
    removed: int
    status: str
    success: bool
    message: str
    hessian: np.ndarray | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return to_plain({k: getattr(self, k) for k in self.__dataclass_fields__})


def _clean_structure(
    controls: Sequence[float], durations: Sequence[float], tiny: float
) -> tuple[list[float], list[float], int]:
    """Drop arcs shorter than ``tiny`` and merge neighbours with the same control."""
    out_u: list[float] = []
    out_d: list[float] = []
    removed = 0
    for u, d in zip(controls, durations, strict=True):
        if d <= tiny:
            removed += 1
            continue
        if out_u and out_u[-1] == u:
            out_d[-1] += d
            removed += 1
        else:
            out_u.append(float(u))
            out_d.append(float(d))
    return out_u, out_d, removed


def _first_crossing(
    problem: Problem,
    controls: Sequence[float],
    durations: Sequence[float],
    h_max: float,
    stages: int,
) -> tuple[list[float], list[float]] | None:
    """For a scalar terminal surface: the arcs up to an earlier crossing of ``g = 0``, or None.

    The minimum-time problem asks for the first arrival on the surface; an extremal of the
    switching-time problem that crosses it earlier is not a candidate (a shorter one exists).
    """
    g_fun, ng = _terminal(problem.model, problem.eps)
    if ng != 1:
        return None
    z = np.asarray(problem.z0, dtype=float)
    if float(g_fun(z)) >= 0.0:
        return None
    t_total = float(np.sum(durations))
    elapsed = 0.0
    for k, (u, d) in enumerate(zip(controls, durations, strict=True)):
        n = _steps_for([d], h_max)[0]
        nodes = np.array(_arc_flow(problem.model, n, False, stages, True)(z, d, u))
        gs = np.array(g_fun(nodes)).reshape(-1)
        hit = np.nonzero(gs >= 0.0)[0]
        if hit.size:
            j = int(hit[0])
            t_hit = elapsed + (j + 1) * d / n
            if t_hit < t_total - max(2.0 * h_max, 1e-6 * t_total):
                g_prev = float(g_fun(z)) if j == 0 else gs[j - 1]
                frac = g_prev / (g_prev - gs[j]) if gs[j] != g_prev else 1.0
                cut = (j + frac) * d / n
                return [*controls[:k], u], [*durations[:k], max(cut, 1e-6)]
            return None
        z = nodes[:, -1]
        elapsed += d
    return None


def _kkt_newton(
    problem: Problem,
    controls: Sequence[float],
    d0: np.ndarray,
    nu0: np.ndarray,
    steps: tuple[int, ...],
    stages: int,
    *,
    hess_steps: tuple[int, ...] | None = None,
    tol: float = 1e-12,
    max_iter: int = 12,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, float, float, str]:
    """Newton (chord) iteration on the KKT system of the switching-time problem.

    ``F = (1 + (dg/dd)^T nu, g) = 0`` with the matrix ``[[H, A^T], [A, 0]]``; the Hessian
    ``H`` is evaluated once (on ``hess_steps``, which may be coarser: near the solution a
    Hessian with a relative error e gives a contraction factor ~e, and e ~ 2e-4 on the default
    search grid), the gradient ``A`` and ``g`` at every iterate with the accurate ``steps``.

    Returns ``d, nu, H, iterations, max|g|, max|stationarity|, status``.
    """
    p_controls = [float(u) for u in controls]
    d, nu = np.asarray(d0, dtype=float).copy(), np.asarray(nu0, dtype=float).copy()
    m, ng = d.size, nu.size
    Hm = _sto_hessian(
        problem, p_controls, d, nu, steps if hess_steps is None else hess_steps, stages
    )

    def residual(d: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g, A, _ = _sto_gradient(problem, p_controls, d, steps, stages)
        return np.concatenate([1.0 + A.T @ nu, g]), A

    F, A = residual(d, nu)
    best = float(np.max(np.abs(F)))
    status = "max_iter"
    it = 0
    for it in range(1, max_iter + 1):
        if best <= tol:
            status, it = "converged", it - 1
            break
        K = np.block([[Hm, A.T], [A, np.zeros((ng, ng))]])
        try:
            delta = np.linalg.solve(K, -F)
        except np.linalg.LinAlgError:
            status = "singular"
            break
        d_new, nu_new = d + delta[:m], nu + delta[m:]
        if np.any(d_new <= 0.0):
            status = "left_bounds"
            break
        F_new, A_new = residual(d_new, nu_new)
        r_new = float(np.max(np.abs(F_new)))
        if not np.isfinite(r_new) or r_new >= best:
            status = "converged" if best <= 1e3 * tol else "stalled"
            break
        d, nu, F, A, best = d_new, nu_new, F_new, A_new, r_new
    else:
        if best <= tol:
            status = "converged"
    g_res = float(np.max(np.abs(F[m:])))
    st_res = float(np.max(np.abs(F[:m])))
    return d, nu, Hm, it, g_res, st_res, status


def solve_switching_times(
    problem: Problem,
    arc_controls: Sequence[float],
    durations: Sequence[float],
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
    nu: Sequence[float] | None = None,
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
        seen so far (at the start or after an unsolved round). Such walks were a third of
        the search time on the 23 cases of ``problems/``; a limit of 2 lost a case's best
        optimum on 1 of the first 37 points of ``sweeps/gap_map_400.toml``, 3 did not.
    nu : sequence of float, shape (ng,), optional
        Multiplier of a KKT point close to ``durations`` (an earlier search's, or a polished
        solution's): the search is skipped and only the Newton polish runs from there, with
        its chord Hessian on the ``h_search`` grid. The structure must be clean (alternating
        controls, positive durations); the status is ``"warm_start"`` when not polished.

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
    g_fun, ng = _terminal(problem.model, problem.eps)
    warm = nu is not None
    if warm:
        nu = np.asarray(nu, dtype=float).reshape(-1)
        if nu.size != ng or not np.all(np.isfinite(nu)):
            raise ValueError(f"nu must be finite with one entry per terminal constraint, got {nu}")
        if not all(d > 0.0 for d in ds) or _clean_structure(controls, ds, 0.0)[2]:
            raise ValueError(
                "a warm start needs positive durations and alternating controls, "
                f"got {controls} and {ds}"
            )
    nx = int(problem.model.nx)
    iterations = failures = 0
    removed = 0
    notes: list[str] = []
    if warm:
        status = "warm_start"
    else:
        controls, ds, r = _clean_structure(controls, ds, 0.0)
        removed += r
        status, nu = "not_solved", np.zeros(ng)
    steps, d_sol = _steps_for(ds, h_search), np.asarray(ds)
    reference = math.inf  # the constraint violation a failed round has to halve
    if controls and not warm:
        z_end = _arc_states(problem, controls, d_sol, steps, stages)[-1]
        reference = float(np.max(np.abs(np.array(g_fun(z_end)))))
        if not math.isfinite(reference):
            reference = math.inf
    stale = False  # the structure changed after the last solve (a collapse or a truncation)
    for _ in range(0 if warm else max_rounds):
        if not controls:
            break
        steps = _steps_for(ds, h_search)
        d_sol, nu, status, it, on_box, violation = _solve_in_box(
            problem, controls, np.asarray(ds), steps, stages, trust, search_tol, max_iter
        )
        stale = False
        iterations += it
        tf = float(np.sum(d_sol))
        if status not in _IPOPT_OK:
            # A NaN violation (IPOPT's invalid numbers) counts as no progress.
            failures += not (violation <= 0.5 * reference)
            if violation < reference:
                reference = violation
            if failures >= max_failures:
                notes.append(f"gave up: {failures} unsolved round(s) without halving max |g|")
                break
            if on_box and iterations < 3 * max_iter:
                ds = list(d_sol)  # infeasible inside the box: move the box towards feasibility
                continue
            break  # infeasible or out of iterations away from the box: no round would help
        if iterations >= 3 * max_iter:
            notes.append(f"iteration budget {3 * max_iter} spent")
            break
        new_u, new_d, r = _clean_structure(controls, d_sol, collapse_tol * max(tf, 1.0))
        if r:
            removed += r
            notes.append(f"{r} arc(s) collapsed or merged")
            controls, ds, stale = new_u, new_d, True
            continue
        cut = _first_crossing(problem, controls, d_sol, h_search, stages)
        if cut is not None:
            notes.append(f"crossed g = 0 early: truncated to {len(cut[0])} arc(s)")
            removed += len(controls) - len(cut[0])
            (controls, ds), stale = cut, True
            continue
        if on_box:
            ds = list(d_sol)  # the box held the solution back: move it
            continue
        break
    else:
        if not warm:
            notes.append(f"search stopped after {max_rounds} rounds")
    if stale and controls:
        # No round was left to solve the changed structure: report it, unsolved.
        status, d_sol, steps = "not_solved", np.asarray(ds), _steps_for(ds, h_search)
        nu = np.full(ng, math.nan)  # the last multiplier belongs to the old structure
    if not controls:
        return SwitchingTimeSolution(
            (), np.zeros(0), math.nan, np.zeros(0), np.zeros(0), np.full(nx, math.nan),
            math.inf, math.inf, (), h_max, iterations, removed, "empty", False,
            "every arc collapsed: no bang-bang structure left",
        )  # fmt: skip
    hess = None
    if polish and (status in _IPOPT_OK or status == "warm_start"):
        fine = _steps_for(d_sol, h_max)
        d_new, nu_new, hess, it, _, _, nstatus = _kkt_newton(
            problem, controls, d_sol, nu, fine, stages, hess_steps=steps, tol=tol
        )
        iterations += it
        notes.append(f"Newton polish {nstatus} in {it} iteration(s)")
        if nstatus != "converged":
            # The search grid's optimum can lie outside the chord iteration's reach (its tf
            # error reaches ~1e-4 s on long arcs): Newton again with the accurate Hessian from
            # the chord's last iterate, then, failing that, IPOPT on the accurate grid + Newton.
            d_new, nu_new, hess, it, _, _, nstatus = _kkt_newton(
                problem, controls, d_new, nu_new, fine, stages, tol=tol
            )
            iterations += it
            notes.append(f"Newton with the accurate Hessian {nstatus} in {it} iteration(s)")
        if nstatus != "converged":
            d_re, nu_re, re_status, it, *_ = _solve_in_box(
                problem, controls, d_sol, fine, stages, trust, search_tol, max_iter
            )
            iterations += it
            d_new, nu_new, hess, it, _, _, nstatus = _kkt_newton(
                problem, controls, d_re, nu_re, fine, stages, tol=tol
            )
            iterations += it
            notes.append(f"re-solved on the accurate grid ({re_status}): Newton {nstatus}")
        if nstatus == "converged":
            d_sol, nu, steps, status = d_new, nu_new, fine, "converged"
        else:
            status, hess = f"polish_{nstatus}", None
    g, A, xs = _sto_gradient(problem, controls, d_sol, steps, stages)
    z_tf = xs[-1]
    resid = float(np.max(np.abs(g)))
    kkt = float(np.max(np.abs(1.0 + A.T @ nu)))
    success = status == "converged" or status in _IPOPT_OK
    success = success and resid <= 1e-8 and kkt <= 1e-6 and bool(np.all(d_sol > 0.0))
    msg = (
        f"{status}: {len(controls)} arcs, tf = {np.sum(d_sol):.12g} s, |g| = {resid:.1e}, "
        f"|KKT| = {kkt:.1e}"
    )
    if notes:
        msg += "; " + "; ".join(notes)
    return SwitchingTimeSolution(
        arc_controls=tuple(controls),
        durations=d_sol,
        tf=float(np.sum(d_sol)),
        switch_times=np.cumsum(d_sol)[:-1],
        nu=nu,
        z_tf=z_tf,
        terminal_residual=resid,
        kkt_residual=kkt,
        steps=steps,
        h_max=h_max if status == "converged" else h_search,
        iterations=iterations,
        removed=removed,
        status=status,
        success=success,
        message=msg,
        hessian=hess,
    )


def model_nx(problem: Problem) -> int:
    return int(problem.model.nx)


# --------------------------------------------------------------------------- indirect shooting
@model_cache(maxsize=128)
def _shooting_function(
    model: Any, eps: float, steps: tuple[int, ...], stages: int
) -> tuple[ca.Function, ca.Function]:
    """``(w, p) -> F`` and ``(w, p) -> dF/dw`` of the indirect shooting residuals.

    ``w = (lam0, t_1..t_{m-1}, tf, nu)``, ``p = (z0, u_1..u_m)``.
    """
    nx = int(model.nx)
    m = len(steps)
    g_fun, ng = _terminal(model, eps)
    b = ca.DM(np.asarray(model.b, dtype=float))
    w = ca.MX.sym("w", nx + m + ng)
    p = ca.MX.sym("p", nx + m)
    lam0, times, nu = w[:nx], w[nx : nx + m], w[nx + m :]
    x = ca.vertcat(p[:nx], lam0)
    t_prev = 0
    res = []
    for k, n in enumerate(steps):
        x = _arc_flow(model, n, True, stages)(x, times[k] - t_prev, p[nx + k])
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
def _backward_costate(model: Any, eps: float, steps: tuple[int, ...], stages: int) -> ca.Function:
    """``(z_tf, nu, d, u) -> (lam(0), lam(tf))``: costate integrated back from transversality."""
    nx = int(model.nx)
    m = len(steps)
    g_fun, ng = _terminal(model, eps)
    zf = ca.MX.sym("zf", nx)
    nu = ca.MX.sym("nu", ng)
    d = ca.MX.sym("d", m)
    u = ca.MX.sym("u", m)
    lamf = ca.mtimes(ca.jacobian(g_fun(zf), zf).T, nu)
    x = ca.vertcat(zf, lamf)
    for k in reversed(range(m)):
        x = _arc_flow(model, steps[k], True, stages)(x, -d[k], u[k])
    return ca.Function("back", [zf, nu, d, u], [x[nx:], lamf])


@dataclass(frozen=True)
class IndirectSolution:
    """Solution of the indirect shooting problem (Newton on the PMP conditions).

    Attributes
    ----------
    lam0 : numpy.ndarray, shape (nx,)
        Initial costate.
    switch_times : numpy.ndarray, shape (m-1,)
        Switching times, s.
    tf : float
        Final time, s.
    nu : numpy.ndarray, shape (ng,)
        Multiplier of the terminal constraint, ``lam(tf) = (dg/dz)^T nu``.
    residual : float
        ``max |F|`` of the shooting residuals at the solution.
    residual_history : tuple of float
        ``max |F|`` per Newton iteration (first entry: the initial guess).
    iterations : int
        Newton iterations.
    jacobian_cond : float
        Condition number of the shooting Jacobian at the solution.
    status, success, message
    """

    arc_controls: tuple[float, ...]
    lam0: np.ndarray
    switch_times: np.ndarray
    tf: float
    nu: np.ndarray
    residual: float
    residual_history: tuple[float, ...]
    iterations: int
    jacobian_cond: float
    steps: tuple[int, ...]
    status: str
    success: bool
    message: str

    def to_dict(self) -> dict[str, Any]:
        return to_plain({k: getattr(self, k) for k in self.__dataclass_fields__})


def shoot_indirect(
    problem: Problem,
    arc_controls: Sequence[float],
    switch_times: Sequence[float],
    tf: float,
    lam0: Sequence[float],
    nu: Sequence[float],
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
    controls = tuple(math.copysign(float(problem.beta), float(u)) for u in arc_controls)
    m = len(controls)
    times = np.append(np.asarray(switch_times, dtype=float), float(tf))
    if times.size != m:
        raise ValueError(f"{m} arcs need {m - 1} switch times, got {times.size - 1}")
    nx = model_nx(problem)
    if steps is None:
        steps = _steps_for(np.diff(np.concatenate([[0.0], times])), h_max)
    fn_F, fn_J = _shooting_function(problem.model, float(problem.eps), tuple(steps), stages)
    p = np.concatenate([np.asarray(problem.z0, dtype=float), controls])
    w = np.concatenate([np.asarray(lam0, dtype=float), times, np.asarray(nu, dtype=float)])

    def evaluate_F(w: np.ndarray) -> np.ndarray:
        return np.array(fn_F(w, p)).reshape(-1)

    def evaluate_J(w: np.ndarray) -> np.ndarray:
        return np.array(fn_J(w, p))

    def valid(w: np.ndarray) -> bool:
        t = w[nx : nx + m]
        return bool(np.all(np.diff(np.concatenate([[0.0], t])) >= 0.0))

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
    resid = history[-1]
    success = status == "converged"
    if J is None:
        J = evaluate_J(w)
    try:
        cond = float(np.linalg.cond(J))
    except np.linalg.LinAlgError:
        cond = math.inf
    return IndirectSolution(
        arc_controls=controls,
        lam0=w[:nx].copy(),
        switch_times=w[nx : nx + m - 1].copy(),
        tf=float(w[nx + m - 1]),
        nu=w[nx + m :].copy(),
        residual=resid,
        residual_history=tuple(history),
        iterations=it,
        jacobian_cond=cond,
        steps=tuple(steps),
        status=status,
        success=success,
        message=f"Newton {status} in {it} iteration(s): max |F| {history[0]:.1e} -> {resid:.1e}"
        f", cond(J) = {cond:.1e}",
    )


def costate_from_multiplier(
    problem: Problem, sto: SwitchingTimeSolution, *, stages: int = STAGES
) -> tuple[np.ndarray, np.ndarray]:
    """``lam(0)`` and ``lam(tf)`` integrated back from ``lam(tf) = (dg/dz)^T nu`` (s-t solution)."""
    fn = _backward_costate(problem.model, float(problem.eps), sto.steps, stages)
    lam0, lamf = fn(sto.z_tf, sto.nu, sto.durations, np.asarray(sto.arc_controls))
    return np.array(lam0).reshape(-1), np.array(lamf).reshape(-1)


# ------------------------------------------------------------------------------ dense sampling
@dataclass(frozen=True)
class OptimalTrajectory:
    """Dense samples of an extremal: state, costate, control, Hamiltonian, switching function.

    Attributes
    ----------
    t : numpy.ndarray, shape (n,)
        Times, s; every arc is sampled at both of its ends (the switch times appear twice).
    z, lam : numpy.ndarray, shape (n, nx)
        State and costate (forward integration from ``z0``, ``lam0``).
    u : numpy.ndarray, shape (n,)
        Control of the arc a sample belongs to.
    H : numpy.ndarray, shape (n,)
        ``lam^T (f(z) + b u)``.
    s_a : numpy.ndarray, shape (n,)
        Switching function ``b^T lam``.
    arc_index : numpy.ndarray of int, shape (n,)
    arcs : tuple of (t0, t1, u)
    switch_times : numpy.ndarray
    tf : float
    """

    t: np.ndarray
    z: np.ndarray
    lam: np.ndarray
    u: np.ndarray
    H: np.ndarray
    s_a: np.ndarray
    arc_index: np.ndarray
    arcs: tuple[tuple[float, float, float], ...]
    switch_times: np.ndarray
    tf: float

    def to_dict(self) -> dict[str, Any]:
        return to_plain({k: getattr(self, k) for k in self.__dataclass_fields__})


def dense_trajectory(
    problem: Problem,
    arc_controls: Sequence[float],
    durations: Sequence[float],
    lam0: Sequence[float],
    *,
    h_max: float = H_FINE,
    stages: int = STAGES,
    refine_factor: int = 1,
) -> OptimalTrajectory:
    """Integrate state and costate forward over the arcs and sample every integration step.

    ``refine_factor`` multiplies the number of steps (denser samples, same accuracy order).
    """
    model = problem.model
    nx = int(model.nx)
    b = np.asarray(model.b, dtype=float)
    x = np.concatenate([np.asarray(problem.z0, dtype=float), np.asarray(lam0, dtype=float)])
    ts, xs, us, idx, arcs = [], [], [], [], []
    t0 = 0.0
    for k, (u, d) in enumerate(zip(arc_controls, durations, strict=True)):
        n = _steps_for([d], h_max)[0] * int(refine_factor)
        nodes = np.array(_arc_flow(model, n, True, stages, True)(x, d, u)).T
        ts.append(t0 + d * np.arange(n + 1) / n)
        xs.append(np.vstack([x, nodes]))
        us.append(np.full(n + 1, float(u)))
        idx.append(np.full(n + 1, k))
        arcs.append((t0, t0 + float(d), float(u)))
        x = nodes[-1]
        t0 += float(d)
    t = np.concatenate(ts)
    X = np.vstack(xs)
    u = np.concatenate(us)
    z, lam = X[:, :nx], X[:, nx:]
    fz = np.array(model.casadi["f"](z.T)).T
    H = np.einsum("ij,ij->i", lam, fz + np.outer(u, b))
    return OptimalTrajectory(
        t=t,
        z=z,
        lam=lam,
        u=u,
        H=H,
        s_a=lam @ b,
        arc_index=np.concatenate(idx),
        arcs=tuple(arcs),
        switch_times=np.cumsum(np.asarray(durations, dtype=float))[:-1],
        tf=float(t0),
    )


# ------------------------------------------------------------------------------ second order
def second_order_check(
    problem: Problem,
    sto: SwitchingTimeSolution,
    traj: OptimalTrajectory,
    *,
    stages: int = STAGES,
    h_hessian: float | None = None,
    eig_tol: float = 1e-9,
    hessian: np.ndarray | None = None,
) -> dict[str, Any]:
    """Sufficient second-order conditions of a bang-bang extremal.

    Parameters
    ----------
    problem : Problem
    sto : SwitchingTimeSolution
        The switching-time solution (durations and multiplier ``nu``).
    traj : OptimalTrajectory
        Dense state/costate of the extremal (checks of the switching function).
    h_hessian : float, optional
        Step bound of the grid of the Hessian (default: the solution's own steps, exact).
    eig_tol : float
        Eigenvalues of the reduced Hessian within ``eig_tol`` (relative to its largest
        magnitude) of zero make the verdict inconclusive.
    hessian : numpy.ndarray, shape (m, m), optional
        That Hessian of the Lagrangian (on the grid ``h_hessian`` selects), when already
        computed.

    Returns
    -------
    dict
        ``verdict`` (``"strict_local_minimum"``, ``"saddle"`` -- a direction of descent in the
        switching times --, ``"not_strict_bang_bang"``, ``"not_extremal"`` or
        ``"inconclusive"``), ``min_eigenvalue`` (``nan`` when the tangent space is ``{0}``),
        ``eigenvalues``, ``tangent_dim``, ``strict_bang_bang``, ``sign_ok`` (``u = -beta
        sign(lam4)`` at every interior sample), ``min_abs_s_a_interior`` (relative to
        ``max |lam4|``), ``lam4_dot_at_switches``, ``message``.

    Notes
    -----
    For a bang-bang control with finitely many switches the sufficient conditions of
    Agrachev, Stefani & Zezza (2002) / Osmolovskii & Maurer (2012) are: (i) strict bang-bang,
    ``lam4(t) != 0`` off the switching times and ``d lam4/dt (t_i) != 0`` with the sign that
    makes ``u = -beta sign(lam4)`` change as the control does; (ii) the Hessian of the
    Lagrangian ``L = sum d_k + nu^T g(z(tf))`` of the induced switching-time problem, reduced
    to the tangent space ``{delta d : (dg/dd) delta d = 0}``, positive definite. Both hold ->
    strict strong local minimum. The tangent space is ``{0}`` when there are as many
    terminal constraints as arcs (the double integrator's two arcs to ``z = 0``); (ii) is then
    empty and holds.
    """
    beta = float(problem.beta)
    controls = np.asarray(sto.arc_controls, dtype=float)
    m = controls.size
    nx = model_nx(problem)
    # The exact Hessian of the discrete problem that was solved (on the search grid it is off
    # by ~2e-4 relative; the verdict should not rest on that).
    h_steps = sto.steps if h_hessian is None else _steps_for(sto.durations, h_hessian)
    if hessian is None:
        Hm = _sto_hessian(problem, list(controls), sto.durations, sto.nu, h_steps, stages)
    else:
        Hm = np.asarray(hessian, dtype=float).reshape(m, m)
    A = _sto_gradient(problem, list(controls), sto.durations, sto.steps, stages)[1]
    # Tangent space of the terminal constraint: null space of dg/dd by SVD.
    _, sv, vt = np.linalg.svd(A)
    rank = int(np.sum(sv > 1e-10 * max(sv.max(initial=0.0), 1.0)))
    Z = vt[rank:].T
    reduced = Z.T @ Hm @ Z if Z.shape[1] else np.zeros((0, 0))
    eig = np.linalg.eigvalsh(0.5 * (reduced + reduced.T)) if reduced.size else np.zeros(0)
    scale = max(float(np.max(np.abs(np.linalg.eigvalsh(Hm)))) if Hm.size else 1.0, 1e-300)
    min_eig = float(eig.min()) if eig.size else math.nan

    # Strict bang-bang on the dense grid: interior samples of each arc, sign and size of lam4.
    s = traj.s_a
    s_max = float(np.max(np.abs(s))) if s.size else 1.0
    interior = np.ones(s.size, dtype=bool)
    starts = np.r_[0, np.nonzero(np.diff(traj.arc_index))[0] + 1]
    ends = np.r_[starts[1:] - 1, s.size - 1]
    interior[starts[1:]] = False  # the first sample of every arc after the first is a switch
    interior[ends[:-1]] = False  # the last sample of every arc before the last is a switch
    want = -np.sign(traj.u)
    sign_ok = bool(np.all(np.sign(s[interior]) == want[interior]))
    min_abs = float(np.min(np.abs(s[interior]))) / s_max if interior.any() else math.nan
    # d lam4/dt = -(df/dz^T lam)_4 = -(b^T J^T lam) at the switches.
    b = np.asarray(problem.model.b, dtype=float)
    sdots = []
    for i in starts[1:]:
        J = np.array(problem.model.casadi["jac_f"](traj.z[i]))
        sdots.append(float(-b @ J.T @ traj.lam[i]))
    sdots_arr = np.asarray(sdots)
    # After switch i the control is u_{i+1} = -beta sign(lam4): lam4 must grow towards -u/beta.
    after = controls[1:] / beta if m > 1 else np.zeros(0)
    sdot_ok = bool(np.all(-after * sdots_arr > 0.0)) if m > 1 else True
    strict = sign_ok and sdot_ok
    if not sign_ok:
        verdict = "not_extremal"
        msg = "u = -beta sign(lam4) fails on some interior sample: not a Pontryagin extremal"
    elif not sdot_ok:
        verdict = "not_strict_bang_bang"
        msg = "d lam4/dt vanishes or has the wrong sign at a switch"
    elif not eig.size:
        verdict = "strict_local_minimum"
        msg = (
            f"strict bang-bang; tangent space of the terminal constraint is {{0}} "
            f"({m} arcs, rank {rank}): the reduced Hessian condition holds trivially"
        )
    elif min_eig > eig_tol * scale:
        verdict = "strict_local_minimum"
        msg = f"strict bang-bang and reduced Hessian positive definite (min eig {min_eig:.3e})"
    elif min_eig < -eig_tol * scale:
        verdict = "saddle"
        msg = f"reduced Hessian has a negative eigenvalue {min_eig:.3e}: not a local minimum"
    else:
        verdict = "inconclusive"
        msg = f"reduced Hessian singular (min eig {min_eig:.3e}): second order inconclusive"
    return {
        "verdict": verdict,
        "min_eigenvalue": min_eig,
        "eigenvalues": eig.tolist(),
        "tangent_dim": int(Z.shape[1]),
        "strict_bang_bang": strict,
        "sign_ok": sign_ok,
        "min_abs_s_a_interior": min_abs,
        "lam4_dot_at_switches": sdots_arr.tolist(),
        "hessian_scale": scale,
        "nx": nx,
        "message": msg,
    }


# ------------------------------------------------------------------------ result and the chain
@dataclass(frozen=True, eq=False)
class OptimalResult:
    """The refined time-optimal bang-bang solution of one problem.

    Attributes
    ----------
    tf : float
        Optimal final time, s.
    arc_controls : tuple of float
        Control on each arc (``+-beta``).
    switch_times : numpy.ndarray, shape (m-1,)
        Switching times, s.
    lam0 : numpy.ndarray, shape (nx,)
        Initial costate (``H = -1`` normalisation).
    nu : numpy.ndarray, shape (ng,)
        Terminal multiplier, ``lam(tf) = (dg/dz)^T nu``.
    trajectory : OptimalTrajectory or None
        Dense state, costate, ``H`` and ``s_a`` along the solution.
    pmp : PMPReport or None
        :func:`acrobot_ocp.pmp.verify` of the solution (``None`` when not run).
    second_order : dict
        See :func:`second_order_check` (``verdict``, ``min_eigenvalue``, ``strict_bang_bang``).
    local_optima : tuple of dict
        Every distinct local optimum of the multi-start search: ``tf``, ``signature``,
        ``arc_controls``, ``switch_times``, ``durations``, ``nu`` (the multiplier on the search
        grid), ``sources`` (starts that reached it), ``best``.
    stage_times : dict
        Wall time per stage, s (``feedback``, ``direct``, ``structure``, ``search``,
        ``switching_time``, ``indirect``, ``second_order``, ``doubling``, ``pmp``). Where the
        checks fork (see :func:`refine`), ``indirect`` includes the wait for the second-order
        Hessian and ``doubling`` is its child's time, beside ``pmp``.
    status : str
        ``"optimal"`` (every check passed), ``"extremal"`` (PMP holds, second order not a
        strict minimum), ``"unverified"`` (a check failed), ``"fallback_feedback"`` (no
        refinement better than the feedback law) or ``"failed"``.
    success : bool
    message : str
    sto : SwitchingTimeSolution or None
        The switching-time solution of the chosen structure.
    indirect : IndirectSolution or None
    tf_switching_time, tf_indirect : float
        ``tf`` of the two solutions (they agree to integration accuracy).
    tf_doubling_change : float
        ``|tf(h/2) - tf(h)|`` of the switching-time solution with halved steps, s.
    tf_feedback, tf_direct : float
        Final times of the inputs (``nan`` when not given).
    structure : SwitchingStructure or None
        The structure detected on the direct solution.
    problem : Problem
    """

    tf: float
    arc_controls: tuple[float, ...]
    switch_times: np.ndarray
    lam0: np.ndarray
    nu: np.ndarray
    trajectory: OptimalTrajectory | None
    pmp: Any
    second_order: Mapping[str, Any]
    local_optima: tuple[Mapping[str, Any], ...]
    stage_times: Mapping[str, float]
    status: str
    success: bool
    message: str
    sto: SwitchingTimeSolution | None = None
    indirect: IndirectSolution | None = None
    tf_switching_time: float = math.nan
    tf_indirect: float = math.nan
    tf_doubling_change: float = math.nan
    tf_feedback: float = math.nan
    tf_direct: float = math.nan
    structure: Any = None
    problem: Problem | None = field(default=None, repr=False)

    @property
    def signature(self) -> str:
        return "".join("+" if u > 0 else "-" for u in self.arc_controls)

    @property
    def durations(self) -> np.ndarray:
        return np.diff(np.concatenate([[0.0], self.switch_times, [self.tf]]))

    @property
    def gap_percent(self) -> float:
        """``100 (tf_feedback - tf) / tf``."""
        return 100.0 * (self.tf_feedback - self.tf) / self.tf

    def to_dict(self, *, samples: bool = False) -> dict[str, Any]:
        """Plain data for JSON (dense samples only with ``samples=True``)."""
        out: dict[str, Any] = {
            "tf": self.tf,
            "arc_controls": list(self.arc_controls),
            "signature": self.signature,
            "switch_times": self.switch_times,
            "lam0": self.lam0,
            "nu": self.nu,
            "second_order": dict(self.second_order),
            "local_optima": [dict(o) for o in self.local_optima],
            "stage_times": dict(self.stage_times),
            "status": self.status,
            "success": self.success,
            "message": self.message,
            "tf_switching_time": self.tf_switching_time,
            "tf_indirect": self.tf_indirect,
            "tf_doubling_change": self.tf_doubling_change,
            "tf_feedback": self.tf_feedback,
            "tf_direct": self.tf_direct,
            "gap_percent": self.gap_percent,
            "sto": self.sto.to_dict() if self.sto is not None else None,
            "indirect": self.indirect.to_dict() if self.indirect is not None else None,
            "structure": self.structure.to_dict() if self.structure is not None else None,
        }
        if self.pmp is not None:
            out["pmp"] = self.pmp.to_dict(samples=samples)
        if samples and self.trajectory is not None:
            out["trajectory"] = self.trajectory.to_dict()
        return to_plain(out)

    def plot(self, fig: Any = None) -> Any:
        """States, control, switching function and Hamiltonian (:func:`plots.plot_optimal`)."""
        from .plots import plot_optimal

        return plot_optimal(self, fig=fig)


def _signature(controls: Sequence[float]) -> str:
    return "".join("+" if u > 0 else "-" for u in controls)


def _neighbours(
    controls: Sequence[float], durations: Sequence[float]
) -> list[tuple[str, list[float], list[float]]]:
    """Structures with one arc more or fewer than ``controls``, and two more (deterministic
    order).

    Two arcs fewer is not a move: dropping an interior arc of an optimum, its neighbours merged,
    removes two reversals of substantial arcs (the shortest was 0.59 to 1.11 times the mean
    arc) and leaves the trajectory far from the surface. On the 23 cases of ``problems/`` that
    move failed 28 of 32 solves; the 4 optima it found were 5 to 122 % slower than the best of
    their case, and none was explored further. It cost 22 % of the search time."""
    u = [float(c) for c in controls]
    d = [float(x) for x in durations]
    m = len(u)
    tf = sum(d)
    short = 0.05 * tf / max(m, 1)
    out: list[tuple[str, list[float], list[float]]] = []
    # +1: a short opposite arc at the end / at the start.
    out.append(("+1 end", [*u, -u[-1]], [*d[:-1], max(d[-1] - short, short), short]))
    out.append(("+1 start", [-u[0], *u], [short, max(d[0] - short, short), *d[1:]]))
    if m >= 2:
        # -1: drop the last / the first arc (its time goes to the neighbour).
        out.append(("-1 end", u[:-1], [*d[:-2], d[-2] + d[-1]]))
        out.append(("-1 start", u[1:], [d[0] + d[1], *d[2:]]))
    # +2: split the longest arc (u, -u, u) around its middle.
    k = int(np.argmax(d))
    third = d[k] / 3.0
    out.append(("+2 split", [*u[:k], u[k], -u[k], u[k], *u[k + 1 :]],
                [*d[:k], third, third, third, *d[k + 1 :]]))  # fmt: skip
    return out


def _repair(traj: OptimalTrajectory) -> tuple[list[float], list[float]] | None:
    """Insert an opposite arc where ``u = -beta sign(lam4)`` fails (a non-extremal optimum)."""
    bad = np.sign(traj.s_a) == np.sign(traj.u)
    bad &= np.abs(traj.s_a) > 1e-9 * max(float(np.max(np.abs(traj.s_a))), 1e-300)
    if not bad.any():
        return None
    i = int(np.nonzero(bad)[0][0])
    k = int(traj.arc_index[i])
    run = np.nonzero(bad & (traj.arc_index == k))[0]
    ta, tb = float(traj.t[run[0]]), float(traj.t[run[-1]])
    t0, t1, u = traj.arcs[k]
    tb = max(tb, ta + 1e-3 * (t1 - t0))
    controls = [a[2] for a in traj.arcs]
    durations = [a[1] - a[0] for a in traj.arcs]
    new_u = [*controls[:k], u, -u, u, *controls[k + 1 :]]
    new_d = [*durations[:k], max(ta - t0, 1e-6), tb - ta, max(t1 - tb, 1e-6), *durations[k + 1 :]]
    return new_u, new_d


# ------------------------------------------------------------------ parallel search (forked)
#: The problem and step bounds of the search, in a forked search worker only (set by its
#: initializer): the model's compiled CasADi functions cannot be pickled cheaply, and a fork
#: inherits them -- with every solver built so far -- for free.
_WORKER: dict[str, Any] = {}


def _search_worker_init(problem: Problem, h_max: float, h_search: float, parent: int) -> None:
    """Set up a forked search worker: its signals (see :func:`~acrobot_ocp._fork.become_worker`;
    on an interrupt the parent stops the workers, see :func:`refine`) and the search's problem."""
    become_worker(parent)
    _WORKER.update(problem=problem, h_max=h_max, h_search=h_search)


def _search_in_worker(job: tuple[list[float], list[float]]) -> SwitchingTimeSolution:
    """One start of the search, ``(arc controls, durations)``, in a forked worker."""
    controls, durations = job
    return solve_switching_times(
        _WORKER["problem"], controls, durations, h_max=_WORKER["h_max"],
        h_search=_WORKER["h_search"], polish=False,
    )  # fmt: skip


def default_processes() -> int:
    """Number of processes :func:`refine` uses when ``processes`` is not given.

    Returns
    -------
    int
        The usable CPUs where forking is safe (see :func:`~acrobot_ocp._fork.fork_is_safe`),
        else 1, and 1 in any multiprocessing child (a sweep's workers already use every core).
    """
    if multiprocessing.parent_process() is not None or not fork_is_safe():
        return 1
    usable = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    return len(usable) if usable else (os.cpu_count() or 1)


def _setting(problem: Problem, key: str, given: Any, default: Any) -> Any:
    if given is not None:
        return given
    return problem.section("optimal").get(key, default)


def refine(
    problem: Problem,
    direct: Any = None,
    *,
    feedback: Any = None,
    seed: int | None = None,
    n_starts: int | None = None,
    N_list: Sequence[int] | None = None,
    tol: float | None = None,
    max_arcs: int | None = None,
    h_max: float = H_FINE,
    h_search: float = H_COARSE,
    check_doubling: bool = True,
    verify_pmp: bool = True,
    neighbours: bool = True,
    max_rounds: int | None = None,
    explore_margin: float | None = None,
    field_samples: int | None = None,
    field_starts: int | None = None,
    processes: int | None = None,
) -> OptimalResult:
    """The true time-optimal solution: structure -> switching times -> indirect -> checks.

    Parameters
    ----------
    problem : Problem
        Its ``[optimal]`` table may set ``seed``, ``n_starts``, ``N_list``, ``tol``,
        ``max_arcs``, ``max_rounds``, ``explore_margin``, ``field_samples``,
        ``field_starts``; explicit arguments win.
    direct : OCPResult, optional
        A direct solution; its structure (:func:`~acrobot_ocp.structure.detect_structure`) is
        a start of the search and its ``tf`` an upper reference.
    feedback : Trajectory, optional
        The feedback law's trajectory (simulated when ``None`` and the model is an acrobot);
        its arcs are a start, and the result is never worse than it.
    seed : int
        Seed of the perturbed starts (default 0): the result is deterministic for a seed.
    n_starts : int
        Number of randomly perturbed starts around the best structure (default 2).
    N_list : sequence of int
        Extra direct solutions on these grids are solved (warm-started from the feedback) and
        their structures used as starts (default none: each costs a direct solve).
    tol : float
        Tolerance of the switching-time polish on the KKT residual (default 1e-12).
    max_arcs : int
        Structures with more arcs are not tried (default 40).
    h_max, h_search : float
        Step bounds of the accurate and of the search integrations, s.
    check_doubling : bool
        Re-solve with halved steps and report ``tf_doubling_change``.
    verify_pmp : bool
        Run :func:`acrobot_ocp.pmp.verify` on the result.
    neighbours : bool
        Try the structures with one arc more or fewer and with two more.
    max_rounds : int
        Rounds of the structure search after the starts: each explores the neighbours (and
        perturbations) of one local optimum; it stops when no optimum is left to explore.
        Default 0 when the field of extremals gave starts, else 3: on the 23 cases of
        ``problems/`` 3 rounds after the field's starts found the same optima at 2.6 times
        the refinement time (median, serial).
    explore_margin : float
        Which optima are explored: the best unexplored one with ``tf <= (1 + margin) tf_best``
        (default 0: only the best, a greedy descent). Before the field of extremals, a margin
        of 0.05 with 6 rounds found better optima on 3 of the 20 cases of
        ``problems/random20.toml`` (up to 3.8 % faster) at about four times the search cost.
    field_samples : int
        Extremals sampled from ``z0`` (default 2048; 0: none), see
        :func:`~acrobot_ocp.extremals.sample_extremals`: for a scalar terminal surface the
        optimum is the earliest first arrival on it over all initial costate directions, so
        the earliest sampled extremals start the search in the global basin. Their horizon is
        ``FIELD_HORIZON`` times the better of the feedback and direct ``tf``.
    field_starts : int
        The earliest distinct sampled extremals used as starts (default 4).
    processes : int, optional
        Forked processes that solve the starts of one search round at once, at most one per
        start of a round. Default: the usable CPUs where a fork is safe (Linux, no other
        thread such as a Jupyter kernel's, no OpenMP runtime), else 1, and 1 in any
        multiprocessing child (a sweep's workers). An explicit number forks wherever the
        fork start method exists. A start's solve depends only on its inputs (IPOPT builds
        its algorithm afresh per call) and the solutions are recorded in the starts' order,
        so the result is the same for any number. On 2 cores the whole refinement (field,
        search and checks) runs 1.37x faster than serially (median; 1.20x to 1.54x over the
        23 suite cases, the same ``tf`` on all 23): the stages fork one at a time and their
        two halves take unequal times. Should a worker die or the fork fail, the search goes
        on in this process.
        Where the search forks, so does the field of extremals (half of its directions in a
        forked child), and so do two checks: the second-order Hessian is computed in a
        forked child beside the indirect shooting, and the doubling check beside the PMP
        verification (the same computations, so the same numbers).

    Returns
    -------
    OptimalResult
        Failures are data: the best solution found is returned with a status saying why; it
        is never slower than the feedback law (``status = "fallback_feedback"`` then).
    """
    seed = int(_setting(problem, "seed", seed, 0))
    n_starts = int(_setting(problem, "n_starts", n_starts, 2))
    N_list = tuple(_setting(problem, "N_list", N_list, ()))
    tol = float(_setting(problem, "tol", tol, 1e-12))
    max_arcs = int(_setting(problem, "max_arcs", max_arcs, 40))
    rounds = _setting(problem, "max_rounds", max_rounds, None)
    if rounds is not None and (isinstance(rounds, bool) or not float(rounds).is_integer()):
        raise ValueError(f"max_rounds must be an integer, got {rounds!r}")
    max_rounds = None if rounds is None else int(rounds)
    explore_margin = float(_setting(problem, "explore_margin", explore_margin, 0.0))
    field_samples = _setting(problem, "field_samples", field_samples, 2048)
    field_starts = _setting(problem, "field_starts", field_starts, 4)
    for name, value in (("field_samples", field_samples), ("field_starts", field_starts)):
        if isinstance(value, bool) or not float(value).is_integer() or value < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    field_samples, field_starts = int(field_samples), int(field_starts)
    if processes is not None:
        if isinstance(processes, bool) or not float(processes).is_integer() or processes < 1:
            raise ValueError(f"processes must be a positive integer, got {processes!r}")
        processes = int(processes)
        if processes > 1 and "fork" not in multiprocessing.get_all_start_methods():
            raise ValueError(f"processes > 1 needs the fork start method, got {processes}")
    if n_starts < 0 or max_arcs < 1:
        raise ValueError(f"n_starts must be >= 0 and max_arcs >= 1, got {n_starts}, {max_arcs}")
    if (max_rounds or 0) < 0 or not (math.isfinite(explore_margin) and explore_margin >= 0.0):
        raise ValueError(
            f"max_rounds and explore_margin must be >= 0, got {max_rounds}, {explore_margin}"
        )
    from .structure import detect_structure, structure_from_trajectory

    times: dict[str, float] = {}
    notes: list[str] = []

    def timed(stage: str, start: float) -> None:
        times[stage] = times.get(stage, 0.0) + time.perf_counter() - start

    # ---- inputs: feedback and direct solutions, their structures
    t0 = time.perf_counter()
    if feedback is None and hasattr(problem.model, "params"):
        from .simulate import simulate

        feedback = simulate(problem)
        timed("feedback", t0)
    tf_fb = math.nan
    starts: list[tuple[str, list[float], list[float]]] = []
    fb_struct = None
    t0 = time.perf_counter()
    if feedback is not None:
        try:
            fb_struct = structure_from_trajectory(feedback, problem)
            # Only a trajectory that reached the surface bounds the optimum (tf is nan else);
            # its arcs are a start of the search either way.
            tf_given = float(getattr(feedback, "tf", fb_struct.tf))
            tf_fb = tf_given if math.isfinite(tf_given) else math.nan
            if fb_struct.n_arcs and fb_struct.tf > 0.0:
                starts.append(("feedback", list(fb_struct.arc_controls), list(fb_struct.durations)))
        except ValueError as exc:
            notes.append(f"feedback arcs unusable: {exc}")
    directs = [direct] if direct is not None else []
    timed("structure", t0)
    if N_list:
        from .ocp import solve_min_time

        t0 = time.perf_counter()
        for N in N_list:
            directs.append(solve_min_time(problem, guess=feedback, N=int(N)))
        timed("direct", t0)
    t0 = time.perf_counter()
    structure = None
    tf_direct = math.nan
    for k, res in enumerate(directs):
        try:
            st = detect_structure(res, beta=problem.beta)
        except ValueError as exc:
            notes.append(f"direct #{k}: {exc}")
            continue
        if k == 0:
            structure = st
            tf_direct = float(res.tf) if getattr(res, "success", True) else math.nan
        if st.status in ("singular_candidate", "chattering"):
            notes.append(f"direct N={len(res.u)}: {st.status}")
        starts.append((f"direct N={len(res.u)}", list(st.arc_controls), list(st.durations)))
    timed("structure", t0)

    # ---- the field of extremals: its earliest distinct extremals are starts too
    t0 = time.perf_counter()
    reference = min((t for t in (tf_fb, tf_direct) if math.isfinite(t)), default=math.nan)
    field_used: list[Any] = []
    if field_samples and field_starts and _terminal(problem.model, problem.eps)[1] == 1:
        if math.isfinite(reference):
            from .extremals import sample_extremals

            extremals = sample_extremals(
                problem, t_max=FIELD_HORIZON * reference, samples=field_samples, seed=seed,
                fork=(processes if processes is not None else default_processes()) > 1,
            )  # fmt: skip
            field_used = extremals.starts(field_starts)
            for j, (t_hit, u, d) in enumerate(field_used):
                starts.append((f"extremal #{j} (reaches g = 0 at {t_hit:.4f} s)", u, d))
            if not extremals.reached:
                notes.append(extremals.message)
        else:
            notes.append("no field of extremals: neither the feedback law nor the direct "
                         "solution gives a time to bound it")  # fmt: skip
        timed("field", t0)
    t0 = time.perf_counter()
    if not starts:
        # No guess at all (e.g. the double integrator alone): both one-switch structures.
        beta = float(problem.beta)
        starts = [
            ("default +-", [beta, -beta], [1.0, 1.0]),
            ("default -+", [-beta, beta], [1.0, 1.0]),
        ]
    timed("structure", t0)

    if max_rounds is None:
        max_rounds = 0 if field_used else 3
    # ---- search: switching-time optimisation from every start (accurate polish later)
    t0 = time.perf_counter()
    optima: dict[tuple[str, int], dict[str, Any]] = {}
    tried: set[tuple[str, tuple[float, ...]]] = set()

    pool: ProcessPoolExecutor | None = None

    def run_all(candidates: Sequence[tuple[str, list[float], list[float]]]) -> None:
        """Solve the untried ones of ``candidates`` (in ``pool`` if there is one) and record
        their optima in the candidates' order: the search is the same however it runs."""
        nonlocal pool
        jobs = []
        for label, controls, durations in candidates:
            if not controls or len(controls) > max_arcs or sum(durations) <= 0.0:
                continue
            key = (_signature(controls), tuple(np.round(durations, 3)))
            if key not in tried:
                tried.add(key)
                jobs.append((label, controls, durations))
        solutions = None
        if pool is not None and len(jobs) > 1:
            try:
                solutions = list(pool.map(_search_in_worker, [(j[1], j[2]) for j in jobs]))
            except (BrokenProcessPool, OSError) as exc:  # a worker died, or no fork possible
                notes.append(f"search workers lost ({exc}); the search went on in this process")
                pool.shutdown(cancel_futures=True)
                pool = None
        if solutions is None:
            solutions = [
                solve_switching_times(problem, u, d, h_max=h_max, h_search=h_search, polish=False)
                for _, u, d in jobs
            ]
        for (label, _, _), sol in zip(jobs, solutions, strict=True):
            if not sol.success or not np.isfinite(sol.tf):
                continue
            okey = (_signature(sol.arc_controls), round(sol.tf * 1e6))
            entry = optima.setdefault(
                okey,
                {
                    "tf": sol.tf,
                    "signature": okey[0],
                    "arc_controls": list(sol.arc_controls),
                    "switch_times": sol.switch_times.tolist(),
                    "durations": sol.durations.tolist(),
                    "nu": sol.nu.tolist(),
                    "sources": [],
                },
            )
            entry["sources"].append(label)

    def best_entry() -> dict[str, Any] | None:
        return min(optima.values(), key=lambda e: e["tf"]) if optima else None

    rng = np.random.default_rng(seed)
    explored: set[tuple[str, int]] = set()
    # Should no start reach an optimum, the starts themselves are explored, in their order.
    seeds = list(starts)
    # The starts of a round run in forked workers; they live for the search only. A fork
    # starts every worker at once: no more than a round has starts (5 moves + perturbations).
    widest = max(len(starts), (5 if neighbours else 0) + n_starts)
    workers = min(processes if processes is not None else default_processes(), widest)
    if workers > 1:
        pool = ProcessPoolExecutor(
            workers, mp_context=multiprocessing.get_context("fork"),
            initializer=_search_worker_init, initargs=(problem, h_max, h_search, os.getpid()),
        )  # fmt: skip
    try:
        run_all(starts)
        for _round in range(max_rounds):
            # Descent over structures: explore around the best unexplored optimum within the margin
            # of the best one (a near-best optimum is often one move away from a better basin).
            best = best_entry()
            if best is None:
                if not seeds:
                    break
                label, base_u, base_d = seeds.pop(0)
                name = f"the {label} start"
            else:
                ranked = sorted(optima.items(), key=lambda kv: kv[1]["tf"])
                todo = [
                    (key, e)
                    for key, e in ranked
                    if key not in explored and e["tf"] <= best["tf"] * (1.0 + explore_margin)
                ]
                if not todo:
                    break
                key, base = todo[0]
                explored.add(key)
                base_u, base_d = base["arc_controls"], base["durations"]
                name = f"{base['signature']} ({base['tf']:.4f} s)"
            moves = _neighbours(base_u, base_d) if neighbours else []
            batch = [(f"{lab} of {name}", u, d) for lab, u, d in moves]
            for j in range(n_starts):
                pert = np.asarray(base_d) * (1.0 + 0.2 * rng.standard_normal(len(base_d)))
                batch.append((f"perturbed #{j} of {name}", base_u, list(np.abs(pert))))
            run_all(batch)
    except BaseException:
        if pool is not None:  # an interrupt: stop the running solves instead of waiting
            terminate_workers(pool)
        raise
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
            pool = None
    timed("search", t0)

    # ---- accurate solution of the best structure, indirect polish, checks (repair on failure)
    # Where the search forked, so do the checks: the second-order Hessian (it needs no
    # costate) beside the indirect shooting, the doubling check beside the PMP verification,
    # each in a forked child (the same computations, so the same results).
    fork_checks = workers > 1

    def indirect(sto: SwitchingTimeSolution, lam0_guess: np.ndarray) -> IndirectSolution:
        ind = shoot_indirect(
            problem, sto.arc_controls, sto.switch_times, sto.tf, lam0_guess, sto.nu,
            h_max=h_max, steps=sto.steps,
        )  # fmt: skip
        if not ind.success and direct is not None and structure is not None:
            # Second initialisation: the direct solution's multiplier costates (same
            # structure only), with nu from its terminal multiplier.
            lam_d = np.asarray(getattr(direct, "lam_nodes", np.zeros((0, 0))), dtype=float)
            nu_d = np.asarray(getattr(direct, "nu", sto.nu), dtype=float).reshape(-1)
            if (
                structure.arc_controls == sto.arc_controls
                and lam_d.size
                and nu_d.size == sto.nu.size
            ):
                retry = shoot_indirect(
                    problem, sto.arc_controls, sto.switch_times, sto.tf, lam_d[0], nu_d,
                    h_max=h_max, steps=sto.steps,
                )  # fmt: skip
                notes.append(f"indirect from the switching-time costate failed ({ind.status}); "
                             f"from the direct costates: {retry.status}")  # fmt: skip
                if retry.success:
                    ind = retry
        return ind

    def hessian(sto: SwitchingTimeSolution) -> np.ndarray:
        """The second-order check's Hessian: its costliest part, and it needs no costate."""
        return _sto_hessian(
            problem, list(sto.arc_controls), sto.durations, sto.nu, sto.steps, STAGES
        )

    sto = ind = traj = None
    second: dict[str, Any] = {"verdict": "not_run", "min_eigenvalue": math.nan}
    for _attempt in range(3):
        best = best_entry()
        if best is None:
            break
        t0 = time.perf_counter()
        sto = solve_switching_times(
            problem, best["arc_controls"], best["durations"], h_max=h_max,
            h_search=h_search, tol=tol, nu=best["nu"],
        )  # fmt: skip
        timed("switching_time", t0)
        if not sto.success:
            notes.append(f"accurate switching-time solve failed: {sto.message}")
            break
        t0 = time.perf_counter()
        lam0_guess, _ = costate_from_multiplier(problem, sto)
        ind, sto_hessian = side_by_side(
            partial(indirect, sto, lam0_guess), partial(hessian, sto), fork=fork_checks
        )
        timed("indirect", t0)
        t0 = time.perf_counter()
        lam0 = ind.lam0 if ind.success else lam0_guess
        traj = dense_trajectory(problem, sto.arc_controls, sto.durations, lam0, h_max=h_max)
        second = second_order_check(problem, sto, traj, hessian=sto_hessian)
        timed("second_order", t0)
        if second["verdict"] != "not_extremal":
            break
        fix = _repair(traj)
        if fix is None:
            break
        t0 = time.perf_counter()
        before = len(optima)
        run_all([("repair", *fix)])
        timed("search", t0)
        notes.append("lam4 had the wrong sign inside an arc: an opposite arc was inserted")
        new_best = best_entry()
        if len(optima) == before or new_best is None or new_best["tf"] >= sto.tf - 1e-9:
            break

    for entry in optima.values():
        entry["best"] = best is not None and entry is best
    local = tuple(sorted(optima.values(), key=lambda e: e["tf"]))

    if sto is None or not sto.success:
        status, success = "failed", False
        tf, controls, switches = math.nan, (), np.zeros(0)
        lam0, nu = np.full(problem.model.nx, math.nan), np.zeros(0)
    else:
        tf, controls = (ind.tf if ind is not None and ind.success else sto.tf), sto.arc_controls
        switches = ind.switch_times if ind is not None and ind.success else sto.switch_times
        lam0 = (
            ind.lam0
            if ind is not None and ind.success
            else costate_from_multiplier(problem, sto)[0]
        )
        nu = ind.nu if ind is not None and ind.success else sto.nu
        ok_ind = ind is not None and ind.success
        if not ok_ind:
            status = "unverified"
            notes.append(f"indirect shooting: {ind.message if ind else 'not run'}")
        elif second["verdict"] == "strict_local_minimum":
            status = "optimal"
        else:
            status = "extremal"
        success = ok_ind

    # Never worse than the feedback law.
    if fb_struct is not None and math.isfinite(tf_fb) and not (tf <= tf_fb + 1e-9):
        notes.append(
            f"no refinement beat the feedback law (best {tf:.6g} s vs {tf_fb:.6g} s): "
            "returning the feedback arcs"
        )
        status, success = "fallback_feedback", False
        tf, controls, switches = tf_fb, fb_struct.arc_controls, fb_struct.switch_times
        lam0, nu, traj = np.full(problem.model.nx, math.nan), np.zeros(0), None

    # ---- doubling check beside the PMP verification
    def doubling() -> tuple[float, float]:
        """``|tf(h_max / 2) - tf|`` and its wall time: Newton from the accurate solution (the
        search grid's Hessian suffices for a chord step that small)."""
        t0 = time.perf_counter()
        fine2 = solve_switching_times(
            problem, sto.arc_controls, sto.durations, h_max=h_max / 2, h_search=h_search,
            tol=tol, nu=sto.nu,
        )  # fmt: skip
        return (abs(fine2.tf - sto.tf) if fine2.success else math.nan), time.perf_counter() - t0

    def pmp_check() -> Any:
        if not (verify_pmp and controls):
            return None
        t0 = time.perf_counter()
        from .pmp import verify

        view = OptimalResult(
            tf, tuple(controls), np.asarray(switches), lam0, nu, traj, None, second, local,
            times, status, success, "",
        )  # fmt: skip
        report = verify(problem, view, tol=1e-8)
        timed("pmp", t0)
        return report

    if check_doubling and sto is not None and sto.success:
        pmp, (tf_doubling, t_doubling) = side_by_side(
            pmp_check, doubling, fork=fork_checks and verify_pmp and bool(controls)
        )
        times["doubling"] = times.get("doubling", 0.0) + t_doubling
    else:
        pmp, tf_doubling = pmp_check(), math.nan

    msg = (
        f"{status}: tf = {tf:.12g} s, structure {_signature(controls)} "
        f"({len(controls)} arcs), second order {second.get('verdict')}, "
        f"{len(local)} local optim{'um' if len(local) == 1 else 'a'} found"
    )
    if notes:
        msg += "; " + "; ".join(notes)
    return OptimalResult(
        tf=float(tf),
        arc_controls=tuple(float(c) for c in controls),
        switch_times=np.asarray(switches, dtype=float),
        lam0=np.asarray(lam0, dtype=float),
        nu=np.asarray(nu, dtype=float),
        trajectory=traj,
        pmp=pmp,
        second_order=second,
        local_optima=local,
        stage_times=dict(times),
        status=status,
        success=success,
        message=msg,
        sto=sto,
        indirect=ind,
        tf_switching_time=sto.tf if sto is not None else math.nan,
        tf_indirect=ind.tf if ind is not None else math.nan,
        tf_doubling_change=tf_doubling,
        tf_feedback=tf_fb,
        tf_direct=tf_direct,
        structure=structure,
        problem=problem,
    )
