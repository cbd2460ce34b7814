"""The flow of a bang-bang arc: fixed-step extrapolated midpoint steps, compiled and chained.

Every flow, gradient, Hessian-vector product and shooting Jacobian of the optimal chain is a
chain of calls of one compiled step (:func:`compiled_step`) and of its derivatives, which
take the model's parameters as an input (one library for every model): an arc of
duration ``d`` and control ``u`` is ``n`` equal steps (:func:`arc_flow`), with ``n`` from a few
bucketed values so that few graphs are built (:func:`steps_for`). :func:`arc_derivatives` adds
the exact discrete derivatives of one arc in its start state and duration, and
:func:`arc_states` / :func:`adjoint_sweep` chain them over a structure.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..caching import model_cache
from ..dynamics import ControlAffineModel, ParametricModel, parametric_model
from ..integrators import compile_step, costate_rhs, extrapolated_midpoint
from ..options import H_COARSE, H_FINE
from ..problem import Problem
from ..terminal import terminal_derivatives

__all__ = [
    "H_COARSE",
    "H_FINE",
    "STAGES",
    "ArcDerivatives",
    "Floats",
    "adjoint_sweep",
    "arc_derivatives",
    "arc_flow",
    "arc_states",
    "compiled_step",
    "steps_for",
    "sto_gradient",
    "sto_hessian",
]

#: Arc durations, controls or multipliers: a sequence or an array of floats.
Floats = Sequence[float] | np.ndarray

#: Default number of stages of the extrapolation (order 2 * stages).
STAGES = 6


def _step_sx(model: ParametricModel, costate: bool, stages: int) -> ca.Function:
    """SX step ``(x, h, u, p) -> x(h)`` of the state (or the state and costate) equations, with
    the model's parameter vector ``p`` an input (one compiled library for every model)."""
    nx = model.nx
    b = ca.DM(model.b)
    f, jac = model.functions["f"], model.functions["jac_f"]
    dim = 2 * nx if costate else nx
    x = ca.SX.sym("x", dim)
    h = ca.SX.sym("h")
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", model.p.size)

    def rhs(y: Any) -> Any:
        zdot = f(y[:nx], p) + b * u
        if not costate:
            return zdot
        return ca.vertcat(zdot, costate_rhs(lambda z: jac(z, p), y[:nx], y[nx:]))

    return ca.Function("step", [x, h, u, p], [extrapolated_midpoint(rhs, x, h, stages)])


def _constant_last_input(fn: ca.Function, seeds: list[int], adjoints: list[int]) -> ca.Function:
    """``fn`` with the derivative seeds ``seeds`` (input indices) set to zero and the adjoint
    outputs ``adjoints`` (output indices) dropped to zero: the derivatives of a step in its
    parameter vector, which the solvers never ask for, cost nothing in the compiled code."""
    args = fn.sx_in()
    call = [ca.SX.zeros(a.sparsity()) if i in seeds else a for i, a in enumerate(args)]
    outs = fn.call(call)
    outs = [ca.SX.zeros(o.sparsity()) if i in adjoints else o for i, o in enumerate(outs)]
    return ca.Function(fn.name(), args, outs, fn.name_in(), fn.name_out())


def _step_derivatives(sx: ca.Function, second: bool) -> list[ca.Function]:
    """First derivatives of the step (and forward over adjoint when ``second``), under the
    names CasADi's External looks up in the step's library; none in ``p`` (the last input)."""
    n_in, n_out = sx.n_in(), sx.n_out()
    # Layouts: forward = (inputs, outputs, input seeds) -> output seeds; reverse = (inputs,
    # outputs, output seeds) -> input adjoints.
    fwd = _constant_last_input(sx.forward(1), [2 * n_in + n_out - 1], [])
    adj = _constant_last_input(sx.reverse(1), [], [n_in - 1])
    out = [fwd, adj]
    if second:
        n_adj_in = adj.n_in()
        out.append(_constant_last_input(adj.forward(1), [n_adj_in + adj.n_out() + n_in - 1], []))
    return out


@model_cache(maxsize=8)
def _parametric_step(model: ParametricModel, costate: bool, stages: int) -> ca.Function:
    """The compiled step ``(x, h, u, p) -> x(h)``, shared by every model of the same code."""
    sx = _step_sx(model, costate, stages)
    return compile_step(
        [sx, *_step_derivatives(sx, not costate)],
        tag=f"gbs{stages}_{'costate' if costate else 'state'}",
    )


@model_cache(maxsize=64)
def compiled_step(model: ControlAffineModel, costate: bool, stages: int) -> ca.Function:
    """The step ``(x, h, u) -> x(h)`` compiled to C with the derivatives the chain uses.

    First derivatives always, and for the state also forward-over-adjoint (the Hessian of the
    switching-time problem); compiled, they run several times faster than CasADi's virtual
    machine. The compiled code takes the model's parameters as an input (see
    :func:`~acrobot_ocp.dynamics.parametric_model`), so a new model compiles nothing; this
    function binds them to ``model``'s numbers.
    """
    view = parametric_model(model)
    step = _parametric_step(view, costate, stages)
    x, h, u = (ca.MX.sym(n, step.size1_in(i)) for i, n in enumerate(("x", "h", "u")))
    return ca.Function("step", [x, h, u], [step(x, h, u, ca.DM(view.p))])


@model_cache(maxsize=512)
def arc_flow(
    model: ControlAffineModel, n: int, costate: bool, stages: int, nodes: bool = False
) -> ca.Function:
    """``(x0, d, u) -> x(d)`` by ``n`` equal steps (``nodes``: all ``n`` step ends, ``dim x n``)."""
    view = parametric_model(model)
    step = _parametric_step(view, costate, stages)
    dim = step.size1_in(0)
    x0 = ca.MX.sym("x0", dim)
    d = ca.MX.sym("d")
    u = ca.MX.sym("u")
    hs, us = ca.repmat(d / n, 1, n), ca.repmat(u, 1, n)
    ps = ca.repmat(ca.DM(view.p), 1, n)  # the model's numbers, constant in the graph
    out = step.mapaccum(n)(x0, hs, us, ps) if nodes else step.fold(n)(x0, hs, us, ps)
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


def steps_for(durations: Floats, h_max: float) -> tuple[int, ...]:
    """Steps per arc so that no step is longer than ``h_max`` (bucketed)."""
    return tuple(_bucket(max(float(d), 0.0) / h_max) for d in durations)


@dataclass(frozen=True)
class ArcDerivatives:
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
def arc_derivatives(model: ControlAffineModel, n: int, stages: int) -> ArcDerivatives:
    """The :class:`ArcDerivatives` of an arc of ``n`` steps of the state equation."""
    flow = arc_flow(model, n, False, stages)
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
    return ArcDerivatives(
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


def arc_states(
    problem: Problem, controls: Sequence[float], d: np.ndarray, steps: tuple[int, ...], stages: int
) -> list[np.ndarray]:
    """The state at the start of every arc and at ``tf`` (``m + 1`` vectors)."""
    xs = [np.asarray(problem.z0, dtype=float)]
    for k, n in enumerate(steps):
        flow = arc_flow(problem.model, n, False, stages)
        xs.append(np.array(flow(xs[-1], d[k], controls[k])).reshape(-1))
    return xs


def adjoint_sweep(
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
        arc = arc_derivatives(problem.model, steps[k], stages)
        r = np.array(arc.adjoint(xs[k], d[k], controls[k], adjoints[0])).reshape(-1)
        adjoints.insert(0, r[:nx])
        dd[k] = r[nx]
    return adjoints, dd


def sto_gradient(
    problem: Problem, controls: Sequence[float], d: np.ndarray, steps: tuple[int, ...], stages: int
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """``g(z(tf))``, ``dg/dd`` (shape ``(ng, m)``) and the arc states, by one adjoint sweep per
    row of ``g``.

    Notes
    -----
    With ``x_{k+1} = F_k(x_k, d_k)`` the reverse sweep ``(a_k, dg_i/dd_k) = d(a_{k+1}^T
    F_k)/d(x_k, d_k)`` from ``a_m = dg_i/dz`` gives the exact gradient of the discrete flow.
    """
    g_G, _ = terminal_derivatives(problem.model, float(problem.eps))
    xs = arc_states(problem, controls, d, steps, stages)
    g, G = (np.array(v) for v in g_G(xs[-1]))
    g = g.reshape(-1)
    A = np.array([adjoint_sweep(problem, controls, d, steps, stages, xs, row)[1] for row in G])
    return g, A.reshape(g.size, len(steps)), xs


def sto_hessian(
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
    g_G, g_W = terminal_derivatives(problem.model, float(problem.eps))
    model, nx, m = problem.model, int(problem.model.nx), len(steps)
    arcs = [arc_derivatives(model, n, stages) for n in steps]
    xs = arc_states(problem, controls, d, steps, stages)
    G = np.array(g_G(xs[-1])[1])
    W = np.array(g_W(xs[-1], nu))
    adjoints, _ = adjoint_sweep(problem, controls, d, steps, stages, xs, G.T @ nu)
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
