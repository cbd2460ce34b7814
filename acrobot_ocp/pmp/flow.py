"""State and costate flow along constant-control arcs (:func:`propagate` -> :class:`ArcFlow`).

The state runs forward on each arc with tight tolerances; the state-transition matrix of the
costate equation, ``Phi(t, tf)``, runs backward from ``Phi(tf, tf) = I``, so that every
costate is ``lam(t) = Phi(t, tf) lam(tf)`` once transversality fixes ``lam(tf)``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from ..dynamics import ControlAffineModel
from ..problem import Problem
from .arcs import ControlArcs, as_arcs

__all__ = ["BACKWARD_DRIFT", "SEGMENT", "ArcFlow", "propagate"]


@dataclass(frozen=True, eq=False)
class ArcFlow:
    """State and state-transition matrix along :class:`ControlArcs`, with dense output.

    Notes
    -----
    On arc ``i`` the state solves ``zdot = f(z) + b u_i`` forward from ``z0``; the matrix
    ``Phi(t, tf)`` solves ``d/dt Phi(t, tf) = -(df/dz)^T(z(t)) Phi(t, tf)`` backwards from
    ``Phi(tf, tf) = I``, arc by arc (``b u`` is constant, so the arcs join continuously), so
    that every costate is ``lam(t) = Phi(t, tf) lam(tf)``. Equivalently
    ``Phi(t, tf) = (d z(tf) / d z(t))^T``. Each arc is integrated in segments of at most
    ``SEGMENT`` s, and the state that ``df/dz`` is evaluated at runs backwards beside ``Phi``
    from the forward state at each segment's end, rather than coming from the forward dense
    output (which costs an interpolation per stage). Restarting it on short segments keeps
    it as accurate as the forward dense output; over a long arc the backward state would
    drift. A segment whose backward state drifts more than ``BACKWARD_DRIFT`` from the
    forward one is redone along the forward dense output.

    ``z_nodes`` and ``phi_nodes`` hold the values at the arc boundaries as the integrator ends
    there; they are more accurate than the dense interpolants between steps (DOP853's dense
    output is less accurate than its steps), so the checks use them wherever they can.
    """

    arcs: ControlArcs
    state: tuple[Callable[[Any], np.ndarray], ...] = field(repr=False)
    stm: tuple[Callable[[Any], np.ndarray], ...] = field(repr=False)
    z_nodes: np.ndarray = field(repr=False)
    phi_nodes: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0)), repr=False)
    nx: int = 4
    success: bool = True
    message: str = ""

    @property
    def boundaries(self) -> np.ndarray:
        return np.array([self.arcs.t0] + [a[1] for a in self.arcs.arcs])

    def arc_index(self, t: float) -> int:
        """Index of the arc holding ``t`` (the earlier one at a boundary)."""
        k = int(np.searchsorted(self.boundaries, t, side="left")) - 1
        return min(max(k, 0), len(self.arcs.arcs) - 1)

    def z(self, t: float) -> np.ndarray:
        """State at time ``t``, shape ``(nx,)``."""
        return np.asarray(self.state[self.arc_index(t)](t)).reshape(self.nx)

    def Phi(self, t: float) -> np.ndarray:
        """State-transition matrix ``Phi(t, tf)`` of the costate equation, ``(nx, nx)``."""
        return np.asarray(self.stm[self.arc_index(t)](t)).reshape(self.nx, self.nx)


SEGMENT = 0.5
"""Longest stretch, s, over which the state runs backwards beside ``Phi`` before it restarts
from the forward state (:class:`ArcFlow`)."""
BACKWARD_DRIFT = 1e-9
"""Largest relative gap between the backward and the forward state at a segment's start for
which the costate runs along the backward state (:class:`ArcFlow`)."""


def _ode_functions(
    model: ControlAffineModel,
) -> tuple[Callable[[Any], np.ndarray], Callable[[Any], np.ndarray]]:
    """``f(z)`` and ``df/dz(z)`` for an integrator's right-hand side: the model's generated
    scalar functions where it has them, which skip the input validation of ``model.f`` (a
    third of the cost of a call; the integrations check their own output)."""
    generated = getattr(getattr(model, "functions", None), "math", None)
    if generated is not None:
        return generated["f"], generated["jac_f"]
    return (
        lambda z: np.asarray(model.f(z, 0.0), dtype=float),
        lambda z: np.asarray(model.jac_f(z), dtype=float),
    )


@dataclass(frozen=True)
class _Segments:
    """Dense output of one arc integrated in segments: a time goes to the interpolant of its
    segment, of whose output only that segment's ``rows`` are kept (shape ``(rows,)`` or
    ``(rows, n)``)."""

    starts: np.ndarray
    parts: tuple[Callable[[Any], np.ndarray], ...]
    rows: tuple[slice, ...]

    def __call__(self, t: Any) -> np.ndarray:
        t_arr = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.starts, t_arr, side="right") - 1, 0, len(self.parts) - 1)
        if t_arr.ndim == 0:
            return np.asarray(self.parts[int(k)](t_arr))[self.rows[int(k)]]
        if t_arr.size == 0:  # (rows, 0), as an OdeSolution gives
            return np.asarray(self.parts[0](self.starts[:1]))[self.rows[0]][:, :0]
        out = None
        for j in np.unique(k):
            mask = k == j
            col = np.asarray(self.parts[j](t_arr[mask]))[self.rows[j]]
            if out is None:
                out = np.empty((col.shape[0], t_arr.size))
            out[:, mask] = col
        assert out is not None  # t_arr is not empty
        return out


_Fn = Callable[[Any], np.ndarray]


def _forward(
    arcs: ControlArcs, f: _Fn, b: np.ndarray, cuts: list[np.ndarray], rtol: float, atol: float
) -> tuple[list[_Segments], list[list[np.ndarray]], list[np.ndarray], str]:
    """The state on every arc, in segments: dense outputs, the state at every cut, the state
    at the arc boundaries, and an error message (empty on success)."""
    z = np.asarray(arcs.z0, dtype=float).copy()
    states: list[_Segments] = []
    ends: list[list[np.ndarray]] = []  # the forward state at every cut of every arc
    z_nodes = [z.copy()]
    for (t0, t1, u), cut in zip(arcs.arcs, cuts, strict=True):
        bu = b * u

        def rhs(_t: float, y: np.ndarray, bu: np.ndarray = bu) -> np.ndarray:
            return f(y) + bu

        parts, at = [], [z.copy()]
        for a, c in itertools.pairwise(cut):
            sol = solve_ivp(
                rhs, (a, c), z, method="DOP853", rtol=rtol, atol=atol, dense_output=True
            )
            if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
                msg = f"state integration failed on arc [{t0:.6g}, {t1:.6g}]: {sol.message}"
                return states, ends, z_nodes, msg
            parts.append(sol.sol)
            z = sol.y[:, -1].copy()
            at.append(z.copy())
        states.append(_Segments(cut[:-1], tuple(parts), (slice(None),) * len(parts)))
        ends.append(at)
        z_nodes.append(z.copy())
    return states, ends, z_nodes, ""


def _backward_arc(
    arc: tuple[float, float, float],
    state: _Segments,
    cut: np.ndarray,
    at: list[np.ndarray],
    phi: np.ndarray,
    fns: tuple[_Fn, _Fn, np.ndarray],
    tols: tuple[float, float],
) -> tuple[_Segments | None, np.ndarray, str]:
    """``Phi`` backwards over one arc from its value ``phi`` at the arc's end: the dense
    output, ``Phi`` at the arc's start, and an error message (empty on success)."""
    f, jac_f, b = fns
    rtol, atol = tols
    nx = b.size
    t0, t1, u = arc
    bu = b * u

    # The state runs backwards beside Phi from each segment's end: its steps cost less
    # than evaluating the forward dense output at every stage (see ArcFlow).
    def rhs_back(_t: float, y: np.ndarray, bu: np.ndarray = bu) -> np.ndarray:
        zz = y[:nx]
        dphi = -(jac_f(zz).T @ y[nx:].reshape(nx, nx)).reshape(-1)
        return np.concatenate((f(zz) + bu, dphi))

    parts: list[_Fn] = []
    kept: list[slice] = []
    for j in range(len(cut) - 2, -1, -1):
        zsol = state.parts[j]

        def rhs_phi(t: float, y: np.ndarray, zsol: Callable = zsol) -> np.ndarray:
            return -(jac_f(zsol(t)).T @ y.reshape(nx, nx)).reshape(-1)

        sol = solve_ivp(
            rhs_back, (cut[j + 1], cut[j]), np.concatenate((at[j + 1], phi)),
            method="DOP853", rtol=rtol, atol=atol, dense_output=True,
        )  # fmt: skip
        drift = np.max(np.abs(sol.y[:nx, -1] - at[j])) / max(1.0, np.max(np.abs(at[j])))
        if sol.status == 0 and drift <= BACKWARD_DRIFT:
            part, phi_end, rows = sol.sol, sol.y[nx:, -1], slice(nx, None)
        else:
            sol = solve_ivp(
                rhs_phi, (cut[j + 1], cut[j]), phi, method="DOP853", rtol=rtol, atol=atol,
                dense_output=True,
            )  # fmt: skip
            part, phi_end, rows = sol.sol, sol.y[:, -1], slice(None)
        if sol.status != 0 or not np.all(np.isfinite(phi_end)):
            msg = f"costate (STM) integration failed on arc [{t0:.6g}, {t1:.6g}]: {sol.message}"
            return None, phi, msg
        parts.insert(0, part)
        kept.insert(0, rows)
        phi = phi_end.copy()
    return _Segments(cut[:-1], tuple(parts), tuple(kept)), phi, ""


def propagate(
    problem: Problem,
    trajectory_or_result: object,
    *,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> ArcFlow:
    """Integrate the state forward and ``Phi(t, tf)`` backward along the arcs (DOP853, dense).

    Parameters
    ----------
    problem : Problem
        Model and initial state.
    trajectory_or_result : object
        Anything :func:`~acrobot_ocp.pmp.as_arcs` accepts.
    rtol, atol : float
        Tolerances of :func:`scipy.integrate.solve_ivp` (method ``DOP853``).

    Returns
    -------
    ArcFlow
        ``success`` is False (with a message) if an integration failed; never raises for that.
    """
    arcs = as_arcs(problem, trajectory_or_result)
    model = problem.model
    nx = int(model.nx)
    b = np.asarray(model.b, dtype=float)
    f, jac_f = _ode_functions(model)
    # Each arc in segments of at most SEGMENT s; the forward state at their ends is where the
    # backward state restarts, so it never drifts over a long arc.
    cuts = [
        np.linspace(t0, t1, max(1, math.ceil((t1 - t0) / SEGMENT)) + 1) for t0, t1, _ in arcs.arcs
    ]
    states, ends, z_nodes, msg = _forward(arcs, f, b, cuts, rtol, atol)
    if msg:
        return ArcFlow(
            arcs, tuple(states), (), np.array(z_nodes), nx=nx, success=False, message=msg
        )
    stms: list[_Fn] = [None] * len(states)  # type: ignore[list-item]
    phi = np.eye(nx).reshape(-1)
    phi_nodes = np.zeros((len(states) + 1, nx, nx))
    phi_nodes[-1] = np.eye(nx)
    for i in range(len(states) - 1, -1, -1):
        stm, phi, msg = _backward_arc(
            arcs.arcs[i], states[i], cuts[i], ends[i], phi, (f, jac_f, b), (rtol, atol)
        )
        if stm is None:
            return ArcFlow(
                arcs, tuple(states), (), np.array(z_nodes), nx=nx, success=False, message=msg
            )
        stms[i] = stm
        phi_nodes[i] = phi.reshape(nx, nx)
    return ArcFlow(arcs, tuple(states), tuple(stms), np.array(z_nodes), phi_nodes, nx)
