"""The re-simulation of a control: accurate integration piece by piece, the first arrival.

A control's corners are the boundaries of the integration (DOP853 at tight tolerances,
restarted at every time of the control), so no step straddles one; the first crossing of a
scalar terminal function ``g`` is found by the integrator's events and polished by ``brentq``
on states integrated from the start of the step that holds it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from ..external import ExternalControl

if TYPE_CHECKING:
    from .. import ControlAffineModel, Problem

__all__ = ["Run", "drift", "pieces", "polish", "resimulate"]


@dataclass(frozen=True)
class Run:
    """The re-simulation: samples, the state at the horizon, the first arrival."""

    t: np.ndarray
    z: np.ndarray
    z_T: np.ndarray
    t_reach: float
    t_event: float
    success: bool
    message: str
    nfev: int


def drift(model: ControlAffineModel) -> Callable[[np.ndarray], np.ndarray]:
    """``f(z)`` for the right-hand side: the generated scalar function where the model has one."""
    generated = getattr(getattr(model, "functions", None), "math", None)
    if generated is not None and "f" in generated:
        return generated["f"]
    return lambda z: np.asarray(model.f(z, 0.0), dtype=float)


def pieces(
    control: ExternalControl, T: float, ext: float
) -> list[tuple[float, float, float, float]]:
    """Segments ``(a, b, c0, c1)`` with ``u(t) = c0 + c1 (t - a)`` on ``[a, b]``, up to ``T +
    ext``; beyond ``t[-1]`` the last value holds."""
    t = control.t
    edges = np.concatenate([[0.0], t[(t > 0.0) & (t < T)], [T]])
    if ext > 0.0:
        edges = np.append(edges, T + ext)
    out = []
    for a, b in itertools.pairwise(edges):
        mid = 0.5 * (a + b)
        if control.piecewise_constant or mid >= t[-1]:
            out.append((a, b, float(control.value(mid)[0]), 0.0))
            continue
        k = int(np.clip(np.searchsorted(t, mid, side="right") - 1, 0, t.size - 2))
        slope = (control.u[k + 1] - control.u[k]) / (t[k + 1] - t[k])
        out.append((a, b, float(control.u[k] + slope * (a - t[k])), float(slope)))
    return out


def resimulate(
    problem: Problem, control: ExternalControl, T: float, time_tol: float, rtol: float, atol: float
) -> Run:
    """Integrate piece by piece; locate the first crossing of a scalar ``g`` from its sign at z0."""
    model = problem.model
    f = drift(model)
    b = np.asarray(model.b, dtype=float)
    g_fn = problem.terminal_function()
    scalar = g_fn.size1_out(0) * g_fn.size2_out(0) == 1
    z = np.asarray(problem.z0, dtype=float).copy()
    sign0 = float(np.sign(float(g_fn(z)))) if scalar else 0.0
    searching = scalar and sign0 != 0.0
    t_reach = t_event = 0.0 if scalar and sign0 == 0.0 else math.nan
    ts, zs, nfev, z_T = [np.zeros(1)], [z[None, :]], 0, None

    def g(y: np.ndarray) -> float:
        return float(g_fn(y))

    event = (lambda _t, y: g(y)) if searching else None
    if event is not None:
        event.direction = -sign0  # type: ignore[attr-defined]
    for a, bnd, c0, c1 in pieces(control, T, time_tol if scalar else 0.0):

        def rhs(t: float, y: np.ndarray, a: float = a, c0: float = c0, c1: float = c1) -> Any:
            return f(y) + b * (c0 + c1 * (t - a))

        sol = solve_ivp(
            rhs,
            (a, bnd),
            z,
            method="DOP853",
            rtol=rtol,
            atol=atol,
            events=event if searching else None,
        )
        nfev += sol.nfev
        if sol.status < 0 or not np.all(np.isfinite(sol.y)):
            t_stop = float(sol.t[-1])
            return Run(
                np.concatenate(ts),
                np.vstack(zs),
                z,
                math.nan,
                math.nan,
                False,
                f"integration failed at t = {t_stop:.6g} s: {sol.message}",
                nfev,
            )
        if searching and sol.t_events[0].size:
            t_event = float(sol.t_events[0][0])
            t_reach = polish(rhs, g, sol.t, sol.y, t_event, rtol, atol)
            searching = False
        ts.append(sol.t[1:])
        zs.append(sol.y[:, 1:].T)
        z = sol.y[:, -1].copy()
        if bnd == T:
            z_T = z.copy()
    assert z_T is not None  # the horizon T is always an edge of the pieces
    return Run(np.concatenate(ts), np.vstack(zs), z_T, t_reach, t_event, True, "", nfev)


def polish(
    rhs: Callable[..., Any],
    g: Callable[[np.ndarray], float],
    t_steps: np.ndarray,
    y_steps: np.ndarray,
    t_event: float,
    rtol: float,
    atol: float,
) -> float:
    """The crossing time by ``brentq`` on ``g`` of states integrated from the step's start (not
    on the interpolant); solve_ivp's estimate when the step does not bracket it."""
    i = int(np.clip(np.searchsorted(t_steps, t_event, side="right"), 1, t_steps.size - 1))
    ta, tb, za = float(t_steps[i - 1]), float(t_steps[i]), y_steps[:, i - 1]

    def h(t: float) -> float:
        if t == ta:
            return g(za)
        sol = solve_ivp(rhs, (ta, t), za, method="DOP853", rtol=rtol, atol=atol)
        return g(sol.y[:, -1])

    ha, hb = h(ta), h(tb)
    if not ha * hb < 0.0:
        return t_event
    return float(brentq(h, ta, tb, xtol=1e-15, rtol=4.0 * np.finfo(float).eps, maxiter=200))
