"""State and costate of a candidate extremal, segment by segment from its own nodes
(:func:`propagate_segments` -> :class:`SegmentFlow`).

One flow of the state from ``z0`` and one of the costate back from ``tf``
(:func:`~acrobot_ocp.pmp.flow.propagate`) amplify the integrator's round-off like
``exp(L tf)``: on an 18 s swing-up of the chaotic acrobot the state arrives 1e-7 off the
target and the costate brought back from it is thousands of times the extremal's. A
multiple-shooting solution carries its state and costate at the start of every segment of at
most half a second. Integrating each segment from its own node keeps every flow short; what
the candidate owes is then its continuity defects, checked beside the other conditions.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from ..problem import Problem
from .arcs import ControlArcs, ExtremalNodes
from .flow import _Fn, _ode_functions, _Segments

__all__ = ["SegmentFlow", "propagate_segments"]


@dataclass(frozen=True, eq=False)
class SegmentFlow:
    """State and costate along :class:`ControlArcs` from the nodes of a candidate extremal.

    Attributes
    ----------
    state, costate : tuple of callables, one per arc
        Dense output on the arc: ``state[i](t)`` has shape ``(nx,)`` or ``(nx, n)``.
    z_ends, lam_ends : numpy.ndarray, shape (m, 2, nx)
        State and costate at the start (the node) and the end (integrated) of every arc.
    impulse : numpy.ndarray, shape (m + 1, nx)
        ``Phi(t_j, tf)^T b = dz(tf)/dz(t_j) b`` at every arc boundary ``t_j``: the final
        state's response to a unit impulse in the input at ``t_j``.
    defect_z, defect_lam : float
        Largest continuity defect at a node, relative to ``max(1, |z|)`` and to
        ``max(1, max_j |lam_j|)`` (infinity norms).
    segments : int
        Number of segments integrated.
    success, message
        False with a message when an integration failed.
    """

    arcs: ControlArcs
    state: tuple[_Fn, ...] = field(repr=False)
    costate: tuple[_Fn, ...] = field(repr=False)
    z_ends: np.ndarray = field(repr=False)
    lam_ends: np.ndarray = field(repr=False)
    impulse: np.ndarray = field(repr=False)
    defect_z: float = math.nan
    defect_lam: float = math.nan
    segments: int = 0
    success: bool = True
    message: str = ""


def _arc_starts(arcs: ControlArcs, nodes: ExtremalNodes) -> list[np.ndarray]:
    """The node indices of every arc, the arc's start first; a ValueError when the nodes
    do not fit the arcs."""
    t = np.asarray(nodes.t, dtype=float)
    k, nx = t.size, np.asarray(arcs.z0).size
    if np.shape(nodes.z) != (k, nx) or np.shape(nodes.lam) != (k, nx):
        raise ValueError(
            f"extremal nodes: {k} times need states and costates of shape ({k}, {nx}), got "
            f"{np.shape(nodes.z)} and {np.shape(nodes.lam)}"
        )
    if not all(np.all(np.isfinite(v)) for v in (t, nodes.z, nodes.lam)):
        raise ValueError("extremal nodes: times, states and costates must be finite")
    if k == 0 or np.any(np.diff(t) <= 0.0):
        raise ValueError("extremal nodes: the times must be increasing, and there must be some")
    out = []
    for i, (t0, t1, _u) in enumerate(arcs.arcs):
        near = 1e-9 * max(1.0, abs(t0))
        inside = np.flatnonzero((t >= t0 - near) & (t < t1 - near))
        if inside.size == 0 or abs(t[inside[0]] - t0) > near:
            raise ValueError(f"extremal nodes: arc #{i}'s start, t = {t0:.12g} s, is no node")
        out.append(inside)
    if sum(s.size for s in out) != k:
        raise ValueError("extremal nodes: some node lies outside the arcs")
    return out


def propagate_segments(
    problem: Problem, arcs: ControlArcs, *, rtol: float = 1e-12, atol: float = 1e-12
) -> SegmentFlow:
    """Integrate the state, the costate and the state-transition matrix over every segment
    of ``arcs.nodes`` from its node (DOP853, dense).

    Parameters
    ----------
    problem : Problem
    arcs : ControlArcs
        With ``nodes`` (:class:`~acrobot_ocp.pmp.arcs.ExtremalNodes`): every arc boundary a
        node, the first node at ``z0``.
    rtol, atol : float
        Tolerances of :func:`scipy.integrate.solve_ivp`.

    Returns
    -------
    SegmentFlow
        ``success`` is False (with a message) if an integration failed.

    Raises
    ------
    ValueError
        The arcs carry no nodes, or their nodes do not fit the arcs.

    Notes
    -----
    On a segment ``[t_j, t_{j+1}]`` of an arc with control ``u``:
    ``zdot = f(z) + b u``, ``lamdot = -(df/dz)^T lam``, ``Psidot = (df/dz) Psi`` from
    ``(z_j, lam_j, I)``. The continuity defects are the differences between a segment's
    end and the next node; ``dz(tf)/dz(t_j) = Psi_{K-1} ... Psi_j``.
    """
    nodes = arcs.nodes
    if nodes is None:
        raise ValueError("propagate_segments needs arcs with extremal nodes")
    per_arc = _arc_starts(arcs, nodes)
    model = problem.model
    nx = int(model.nx)
    b = np.asarray(model.b, dtype=float)
    f, jac_f = _ode_functions(model)
    t_nodes = np.asarray(nodes.t, dtype=float)
    m = len(arcs.arcs)
    states: list[_Fn] = []
    costates: list[_Fn] = []
    psis: list[np.ndarray] = []
    arc_first: list[int] = []
    z_ends, lam_ends = np.zeros((m, 2, nx)), np.zeros((m, 2, nx))
    z0 = np.asarray(arcs.z0, dtype=float)
    defect_z = float(np.max(np.abs(nodes.z[0] - z0)) / max(1.0, np.max(np.abs(z0))))
    defect_lam = 0.0
    lam_scale = max(1.0, float(np.max(np.abs(nodes.lam))))
    eye = np.eye(nx).reshape(-1)
    for i, ((t0, t1, u), idx) in enumerate(zip(arcs.arcs, per_arc, strict=True)):
        bu = b * u

        def rhs(_t: float, y: np.ndarray, bu: np.ndarray = bu) -> np.ndarray:
            z, lam, psi = y[:nx], y[nx : 2 * nx], y[2 * nx :].reshape(nx, nx)
            A = jac_f(z)
            return np.concatenate((f(z) + bu, -(A.T @ lam), (A @ psi).reshape(-1)))

        cuts = np.append(t_nodes[idx], t1)
        cuts[0] = t0
        parts = []
        arc_first.append(len(psis))
        z_ends[i, 0], lam_ends[i, 0] = nodes.z[idx[0]], nodes.lam[idx[0]]
        for j, (a, c) in enumerate(itertools.pairwise(cuts)):
            y0 = np.concatenate((nodes.z[idx[j]], nodes.lam[idx[j]], eye))
            sol = solve_ivp(rhs, (a, c), y0, method="DOP853", rtol=rtol, atol=atol,
                            dense_output=True)  # fmt: skip
            end = sol.y[:, -1]
            if sol.status != 0 or not np.all(np.isfinite(end)):
                msg = f"integration failed on the segment [{a:.6g}, {c:.6g}] s: {sol.message}"
                return SegmentFlow(arcs, (), (), z_ends, lam_ends, np.zeros((m + 1, nx)),
                                   segments=len(psis), success=False, message=msg)  # fmt: skip
            parts.append(sol.sol)
            psis.append(end[2 * nx :].reshape(nx, nx))
            following = idx[j] + 1
            if following < t_nodes.size:
                z_next, lam_next = nodes.z[following], nodes.lam[following]
                gap = np.max(np.abs(end[:nx] - z_next)) / max(1.0, np.max(np.abs(z_next)))
                defect_z = max(defect_z, float(gap))
                miss = float(np.max(np.abs(end[nx : 2 * nx] - lam_next))) / lam_scale
                defect_lam = max(defect_lam, miss)
            z_ends[i, 1], lam_ends[i, 1] = end[:nx], end[nx : 2 * nx]
        starts = cuts[:-1]
        states.append(_Segments(starts, tuple(parts), (slice(0, nx),) * len(parts)))
        costates.append(_Segments(starts, tuple(parts), (slice(nx, 2 * nx),) * len(parts)))
    impulse = np.zeros((m + 1, nx))
    impulse[m] = b
    response = np.eye(nx)  # dz(tf)/dz(t) at the start of the segment last passed
    first_of = {s: i for i, s in enumerate(arc_first)}
    for s in range(len(psis) - 1, -1, -1):
        response = response @ psis[s]
        if s in first_of:
            impulse[first_of[s]] = response @ b
    return SegmentFlow(
        arcs, tuple(states), tuple(costates), z_ends, lam_ends, impulse, defect_z, defect_lam,
        len(psis),
    )  # fmt: skip
