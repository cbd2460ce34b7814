"""Event-exact integration of one hybrid simulation: the accumulator of its arcs and samples,
and the polish of event times on the dense output.

Between events the dynamics are smooth and are integrated by
:func:`scipy.integrate.solve_ivp` (DOP853, dense output); every event is a root of an event
function located on the dense output (solve_ivp's event detection, then a
:func:`scipy.optimize.brentq` polish), never a time-stepping approximation. The phases of the
simulation (:mod:`acrobot_ocp.simulation`, :mod:`acrobot_ocp.balance`) share this machinery.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from .dynamics import Acrobot
from .problem import Problem
from .trajectory import Arc, Event

__all__ = ["Run", "refine_root"]


@dataclass
class Run:
    """Mutable accumulator of one simulation (local to one call of :func:`simulate`)."""

    model: Acrobot
    problem: Problem
    rhs_name: str
    rtol: float
    atol: float
    max_step: float
    max_time: float
    arcs: list[Arc] = field(default_factory=list)
    ts: list[np.ndarray] = field(default_factory=list)
    zs: list[np.ndarray] = field(default_factory=list)
    us: list[np.ndarray] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    switches: list[float] = field(default_factory=list)
    # (t, z, u) of the latest point reached: the closing sample of the trajectory.
    last: tuple[float, np.ndarray, float] = (0.0, np.zeros(4), 0.0)

    def drift(self) -> Callable[[np.ndarray], np.ndarray]:
        """The drift ``f(z)`` of the chosen right-hand side back end."""
        fns = self.model.functions
        if self.rhs_name == "numpy":
            f_np = fns.numpy["f"]
            return lambda z: f_np(z.reshape(1, 4))[0]
        return fns.math["f"]

    def integrate(
        self,
        t0: float,
        z0: np.ndarray,
        t_end: float,
        rhs: Callable[[float, np.ndarray], np.ndarray],
        events: Sequence[Callable[[float, np.ndarray], float]],
    ) -> Any:
        """DOP853 with dense output from ``(t0, z0)`` to ``t_end``, stopping at the events."""
        return solve_ivp(
            rhs,
            (t0, t_end),
            z0,
            method="DOP853",
            dense_output=True,
            events=list(events),
            rtol=self.rtol,
            atol=self.atol,
            max_step=self.max_step,
        )

    def add_arc(
        self,
        res: Any,
        t1: float,
        u: float | None,
        phase: str,
        kind: str,
        u_of_z: Callable[[np.ndarray], float] | None = None,
    ) -> Arc:
        """Record the arc of ``res`` up to ``t1`` with its samples and controls."""
        # The integrator's own step values (the dense output is less accurate between them),
        # plus the end point from the dense output when the arc ends inside a step.
        mask = np.asarray(res.t) <= t1
        t = np.asarray(res.t, dtype=float)[mask]
        z = np.asarray(res.y, dtype=float)[:, mask].T
        sol = res.sol
        if t.size == 0 or t[-1] < t1:
            t = np.append(t, t1)
            z = np.vstack([z, np.asarray(sol(t1), dtype=float)[None, :]])
        arc = Arc(float(t[0]), float(t1), u, phase, sol, kind)
        # Samples [t0, t1): the end point belongs to the next arc (right-continuous control).
        self.arcs.append(arc)
        self.ts.append(t[:-1])
        self.zs.append(z[:-1])
        if u is not None:
            self.us.append(np.full(t.size - 1, float(u)))
        else:
            assert u_of_z is not None
            self.us.append(np.array([u_of_z(zi) for zi in z[:-1]]))
        self.last = (t[-1], z[-1], u if u is not None else (u_of_z(z[-1]) if u_of_z else 0.0))
        return arc

    def finish(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Samples ``(t, z, u)`` of the whole simulation, closed by the latest point."""
        tlast, zlast, ulast = self.last
        t = np.concatenate([*self.ts, [tlast]])
        z = np.concatenate([*self.zs, zlast[None, :]])
        u = np.concatenate([*self.us, [ulast]])
        return t, z, u


def refine_root(g: Callable[[float], float], t_prev: float, t_ev: float) -> float:
    """Polish an event time so that ``g`` (on the dense output) vanishes there.

    solve_ivp already brackets the root on the dense output; this makes the root exact to
    ``brentq``'s tolerance also when its value at ``t_ev`` is a few ulps off zero.
    """
    g_ev = g(t_ev)
    if g_ev == 0.0:
        return t_ev
    width = max(1e-14, 1e-14 * abs(t_ev))
    lo, hi = t_ev, t_ev
    for _ in range(40):
        lo = max(t_prev, t_ev - width)
        hi = t_ev + width
        g_lo, g_hi = g(lo), g(hi)
        if g_lo == 0.0:
            return lo
        if g_hi == 0.0:
            return hi
        if g_lo * g_ev < 0.0:
            return brentq(g, lo, t_ev, xtol=1e-16, rtol=4 * np.finfo(float).eps, maxiter=200)
        if g_hi * g_ev < 0.0:
            return brentq(g, t_ev, hi, xtol=1e-16, rtol=4 * np.finfo(float).eps, maxiter=200)
        width *= 4.0
    return t_ev
