"""Every input of the Pontryagin check reduced to one form: :class:`ControlArcs`.

A feedback :class:`~acrobot_ocp.trajectory.Trajectory`, a direct
:class:`~acrobot_ocp.ocp.OCPResult`, a refined optimal solution or a plain list
``[(t0, t1, u), ...]`` all become an initial state and a sequence of contiguous
constant-control arcs ending at ``tf``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..problem import Problem

__all__ = ["ControlArcs", "ExtremalNodes", "as_arcs"]


@dataclass(frozen=True, eq=False)
class ExtremalNodes:
    """A candidate extremal at the start of each of its shooting segments.

    Parameters
    ----------
    t : numpy.ndarray, shape (k,)
        Segment starts, s, increasing from the first arc's start; every arc boundary is one.
    z, lam : numpy.ndarray, shape (k, nx)
        State and costate at those times (a multiple-shooting solution's nodes).
    """

    t: np.ndarray
    z: np.ndarray
    lam: np.ndarray


@dataclass(frozen=True, eq=False)
class ControlArcs:
    """A piecewise-constant control as a sequence of arcs, the common input of :func:`verify`.

    Parameters
    ----------
    z0 : numpy.ndarray, shape (nx,)
        State at the start of the first arc.
    arcs : tuple of (float, float, float)
        ``(t0, t1, u)`` per arc, contiguous (``t1`` of one arc is ``t0`` of the next), ending
        at ``tf``; times in s, ``u`` in N m (or the model's input unit).
    source : str
        What the arcs came from: ``"feedback"``, ``"direct"``, ``"optimal"`` or ``"arcs"``.
    t_nodes, lam_nodes : numpy.ndarray or None
        For a direct solution: its node times ``(N+1,)`` and multiplier costates ``(N+1, nx)``,
        compared with the state-transition-matrix costate by :func:`verify`.
    note : str
        What the source said about itself when it is not a finished solution (a simulation
        that stopped before the surface, a solver that failed); repeated in the report.
    nodes : ExtremalNodes or None
        The state and costate of a candidate extremal at its segment starts (a
        multiple-shooting indirect solution): :func:`verify` then integrates every segment
        from its own node instead of one flow over the horizon.
    """

    z0: np.ndarray
    arcs: tuple[tuple[float, float, float], ...]
    source: str = "arcs"
    t_nodes: np.ndarray | None = field(default=None, repr=False)
    lam_nodes: np.ndarray | None = field(default=None, repr=False)
    note: str = ""
    nodes: ExtremalNodes | None = field(default=None, repr=False)

    @property
    def t0(self) -> float:
        return self.arcs[0][0] if self.arcs else 0.0

    @property
    def tf(self) -> float:
        return self.arcs[-1][1] if self.arcs else 0.0

    @property
    def controls(self) -> np.ndarray:
        return np.array([a[2] for a in self.arcs], dtype=float)


def _clean_arcs(
    raw: Sequence[Sequence[float]], *, merge_tol: float, what: str
) -> tuple[tuple[float, float, float], ...]:
    """Validate contiguity, drop empty arcs, merge neighbours whose controls agree."""
    arcs: list[tuple[float, float, float]] = []
    for k, item in enumerate(raw):
        try:
            t0, t1, u = (float(v) for v in item)
        except (TypeError, ValueError):
            raise ValueError(f"{what}: arc #{k} must be (t0, t1, u), got {item!r}") from None
        if not (math.isfinite(t0) and math.isfinite(t1) and math.isfinite(u)):
            raise ValueError(f"{what}: arc #{k} has non-finite values {(t0, t1, u)}")
        if t1 < t0:
            raise ValueError(f"{what}: arc #{k} ends before it starts: t0 = {t0}, t1 = {t1}")
        if arcs and abs(t0 - arcs[-1][1]) > 1e-9 * max(1.0, abs(t0)):
            raise ValueError(
                f"{what}: arcs must be contiguous, arc #{k} starts at {t0} "
                f"but the previous one ends at {arcs[-1][1]}"
            )
        if arcs:
            t0 = arcs[-1][1]  # snap the boundary exactly
        if t1 == t0:
            continue
        if arcs and abs(u - arcs[-1][2]) <= merge_tol:
            p0, p1, pu = arcs[-1]
            # Duration-weighted mean keeps the integral of u (the impulse) of the merged arcs.
            arcs[-1] = (p0, t1, (pu * (p1 - p0) + u * (t1 - t0)) / (t1 - p0))
        else:
            arcs.append((t0, t1, u))
    return tuple(arcs)


def _from_direct(obj: Any, z0: np.ndarray, tol: float) -> ControlArcs:
    """Arcs of a direct solution: its intervals, equal neighbours merged."""
    t_nodes = np.asarray(obj.t_nodes, dtype=float).reshape(-1)
    u = np.asarray(obj.u, dtype=float).reshape(-1)
    if t_nodes.size != u.size + 1:
        raise ValueError(
            f"OCPResult: t_nodes has {t_nodes.size} entries, expected len(u) + 1 = {u.size + 1}"
        )
    raw = [(t_nodes[k], t_nodes[k + 1], u[k]) for k in range(u.size)]
    z_nodes = getattr(obj, "z_nodes", None)
    if z_nodes is not None and np.size(z_nodes):
        z0 = np.asarray(z_nodes, dtype=float)[0]
    lam = getattr(obj, "lam_nodes", None)
    lam = None if lam is None else np.asarray(lam, dtype=float)
    note = "" if getattr(obj, "success", True) else "the direct solve did not succeed"
    return ControlArcs(
        z0, _clean_arcs(raw, merge_tol=tol, what="OCPResult"), "direct", t_nodes, lam, note
    )


def _from_optimal(obj: Any, z0: np.ndarray, tol: float) -> ControlArcs:
    """Arcs of an optimal solution: its arc controls between its switching times."""
    controls = [float(c) for c in obj.arc_controls]
    times = [0.0, *(float(t) for t in obj.switch_times), float(obj.tf)]
    if len(times) != len(controls) + 1:
        raise ValueError(
            f"OptimalResult: {len(controls)} arc controls need {len(controls) - 1} "
            f"switch times, got {len(times) - 2}"
        )
    raw = [(times[k], times[k + 1], controls[k]) for k in range(len(controls))]
    arcs = _clean_arcs(raw, merge_tol=tol, what="OptimalResult")
    return ControlArcs(z0, arcs, "optimal", nodes=_extremal_nodes(obj, times, len(arcs)))


def _extremal_nodes(obj: Any, times: list[float], n_arcs: int) -> ExtremalNodes | None:
    """The nodes of the result's multiple-shooting indirect solution, when that solution is
    the answer: converged, with the answer's arcs and times."""
    ind = getattr(obj, "indirect", None)
    t = np.asarray(getattr(ind, "node_times", np.zeros(0)), dtype=float)
    x = np.asarray(getattr(ind, "node_states", np.zeros((0, 0))), dtype=float)
    if ind is None or not ind.success or t.size == 0 or n_arcs != len(times) - 1:
        return None
    own = [0.0, *(float(v) for v in ind.switch_times), float(ind.tf)]
    if len(own) != len(times) or not np.allclose(own, times, rtol=0.0, atol=1e-12):
        return None
    nx = x.shape[1] // 2
    return ExtremalNodes(t, x[:, :nx], x[:, nx:])


def _from_trajectory(obj: Any, problem: Problem, z0: np.ndarray, tol: float) -> ControlArcs:
    """Arcs of a feedback trajectory's energy phase: it ends at ``tf`` (``S = 0``);
    coasting and LQR balance come after."""
    tf = float(obj.tf) if obj.tf is not None else math.inf
    tf = tf if math.isfinite(tf) else math.inf
    raw = []
    for arc in obj.arcs:
        if getattr(arc, "phase", "energy") != "energy" or arc.u is None:
            break
        t0, t1, u = float(arc.t0), float(arc.t1), float(arc.u)
        if t0 >= tf:
            break
        raw.append((t0, min(t1, tf), u))
    z = getattr(obj, "z", None)
    if z is not None and np.size(z):
        z0 = np.asarray(z, dtype=float).reshape(-1, problem.model.nx)[0]
    reason = str(getattr(obj, "reason", "reached_surface"))
    note = "" if reason in ("reached_surface", "caught") else f"trajectory stopped: {reason}"
    return ControlArcs(
        z0, _clean_arcs(raw, merge_tol=tol, what="Trajectory"), "feedback", note=note
    )


def as_arcs(
    problem: Problem, trajectory_or_result: object, *, merge_tol: float | None = None
) -> ControlArcs:
    """Reduce a trajectory or a solver result to :class:`ControlArcs`.

    Parameters
    ----------
    problem : Problem
        Supplies ``z0`` for inputs that do not carry it and ``beta`` for the merge tolerance.
    trajectory_or_result : object
        One of: :class:`ControlArcs`; a feedback ``Trajectory`` (its arcs up to ``tf``, the end
        of the energy phase); an ``OCPResult`` (``t_nodes``, ``u``; intervals with equal
        consecutive controls merged); an ``OptimalResult`` (``arc_controls``,
        ``switch_times``, ``tf``); or a sequence of ``(t0, t1, u)`` triples.
    merge_tol : float, optional
        Neighbouring arcs whose controls differ by at most this much are merged; default
        ``1e-9 beta`` (a direct solution sits on its bounds only to the NLP tolerance).

    Raises
    ------
    ValueError
        The input is of no known kind, or its arcs are not contiguous / not finite.
    """
    obj = trajectory_or_result
    tol = 1e-9 * problem.beta if merge_tol is None else float(merge_tol)
    z0 = np.asarray(problem.z0, dtype=float)
    if isinstance(obj, ControlArcs):
        return obj
    if hasattr(obj, "t_nodes") and hasattr(obj, "lam_nodes") and hasattr(obj, "u"):
        return _from_direct(obj, z0, tol)
    if hasattr(obj, "arc_controls") and hasattr(obj, "switch_times") and hasattr(obj, "tf"):
        return _from_optimal(obj, z0, tol)
    if hasattr(obj, "arcs") and hasattr(obj, "tf"):
        return _from_trajectory(obj, problem, z0, tol)
    if isinstance(obj, Sequence) and not isinstance(obj, (str, bytes)):
        return ControlArcs(z0, _clean_arcs(obj, merge_tol=tol, what="arcs"), "arcs")
    raise ValueError(
        "verify needs a Trajectory, an OCPResult, an OptimalResult, ControlArcs or a list of "
        f"(t0, t1, u) arcs, got {type(obj).__name__}"
    )
