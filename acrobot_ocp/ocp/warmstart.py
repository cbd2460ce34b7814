"""Warm starts of the direct solve: node states, interval controls and a horizon.

A warm start comes from a feasible trajectory (by default the feedback trajectory of the
energy law, which also bounds ``tf``), from another direct solution (any grid), or from a
constant guess at ``z0``. It is resampled on the nodes of the NLP's grid: uniform, or with a
node on every switch of the source (:func:`knot_grid`, :func:`switch_knots`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..problem import Problem
from .result import OCPResult

__all__ = [
    "Guess",
    "constant_guess",
    "feedback_guess",
    "guess_from",
    "knot_grid",
    "state_scale",
    "switch_knots",
    "uniform_grid",
]


@dataclass(frozen=True)
class Guess:
    """A warm start on one grid.

    Attributes
    ----------
    tf : float
        Horizon, s.
    z : numpy.ndarray, shape (N+1, nx)
        States at the nodes ``tf grid``.
    u : numpy.ndarray, shape (N,)
        Control on each interval, N m.
    grid : numpy.ndarray or None, shape (N+1,)
        Node times as fractions of ``tf``, from 0 to 1, increasing; ``None``: uniform.
    """

    tf: float
    z: np.ndarray
    u: np.ndarray
    grid: np.ndarray | None = None

    @property
    def fractions(self) -> np.ndarray:
        """The interval lengths as fractions of ``tf``, shape (N,), summing to 1."""
        return np.diff(self.tau)

    @property
    def tau(self) -> np.ndarray:
        """The grid, uniform when :attr:`grid` is ``None``, shape (N+1,)."""
        return uniform_grid(len(self.u)) if self.grid is None else np.asarray(self.grid)

    @property
    def nodes(self) -> np.ndarray:
        """Node times, s, shape (N+1,)."""
        return float(self.tf) * self.tau


def uniform_grid(N: int) -> np.ndarray:
    """``k / N`` for ``k = 0 .. N``."""
    return np.linspace(0.0, 1.0, N + 1)


#: A knot closer than this many uniform intervals to the previous one or to an end is dropped.
_KNOT_GAP = 0.25


def knot_grid(knots: np.ndarray, N: int) -> np.ndarray:
    """A grid of ``N`` intervals with a node on every knot (fractions of ``tf`` in (0, 1)).

    The segments between the knots get intervals in proportion to their lengths (at least
    one each, largest remainders first), equal within a segment. Knots closer than
    ``_KNOT_GAP / N`` to another or to an end are dropped, and with more segments than
    intervals the grid is uniform.
    """
    kept: list[float] = [0.0]
    for k in np.sort(np.asarray(knots, dtype=float).ravel()):
        if kept[-1] + _KNOT_GAP / N < k < 1.0 - _KNOT_GAP / N:
            kept.append(float(k))
    ends = np.array([*kept, 1.0])
    lengths = np.diff(ends)
    if lengths.size > N:
        return uniform_grid(N)
    share = lengths * (N - lengths.size)  # one each, the rest in proportion
    counts = 1 + np.floor(share).astype(int)
    rest = N - int(counts.sum())
    counts[np.argsort(-(share - np.floor(share)), kind="stable")[:rest]] += 1
    pieces = [
        np.linspace(a, b, n + 1)[:-1] for a, b, n in zip(ends[:-1], ends[1:], counts, strict=True)
    ]
    return np.append(np.concatenate(pieces), 1.0)


def switch_knots(obj: Any) -> np.ndarray:
    """The times where the control of a warm-start source jumps, as fractions of its ``tf``.

    A feedback or optimal trajectory gives the ends of its arcs (the energy law's switches,
    and the end of its kick from rest), else its ``switch_times``; a grid solution (an
    :class:`~.result.OCPResult` or a :class:`Guess`) the sign changes of its control, a
    switch inside an interval placed where the interval's mean control puts it (exact for
    one switch between opposite bounds).
    """
    if isinstance(obj, (Guess, OCPResult)):
        tf = float(obj.tf)
        nodes = obj.nodes if isinstance(obj, Guess) else np.asarray(obj.t_nodes, dtype=float)
        return _grid_switches(np.asarray(obj.u, dtype=float), nodes) / tf
    if hasattr(obj, "energy_phase"):
        obj = obj.energy_phase()
    tf = float(obj.tf)
    arcs = getattr(obj, "arcs", None)
    if arcs:
        starts = [_arc(a) for a in arcs]
        jumps = [t for (_, _, before), (t, _, u) in itertools.pairwise(starts) if u != before]
        times = np.array(jumps, dtype=float)
    else:
        times = np.asarray(getattr(obj, "switch_times", np.zeros(0)), dtype=float).ravel()
    return times[(times > 0.0) & (times < tf)] / tf


def _grid_switches(u: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Switch times of a piecewise-constant control: between two intervals of opposite sign,
    or inside the intervals that lie between the bounds (``u_k`` the mean of the two bangs)."""
    scale = float(np.max(np.abs(u))) if u.size else 0.0
    if scale == 0.0:
        return np.zeros(0)
    bang = np.abs(u) >= (1.0 - 1e-6) * scale
    idx = np.flatnonzero(bang)
    out: list[float] = []
    for a, b in itertools.pairwise(idx):
        if np.sign(u[a]) == np.sign(u[b]):
            continue
        if b == a + 1:
            out.append(float(nodes[b]))
        else:  # the bang of u[a] lasts into the intervals between, then that of u[b]
            inner = np.diff(nodes)[a + 1 : b]
            share = float(np.sum(inner * (u[a + 1 : b] - u[b]) / (u[a] - u[b])))
            out.append(float(nodes[a + 1]) + share)
    return np.asarray(out)


def _resample(t: np.ndarray, z: np.ndarray, times: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(times, t, z[:, i]) for i in range(z.shape[1])])


def _arc(arc: Any) -> tuple[float, float, float]:
    """``(t0, t1, u)`` of an arc: a feedback arc carries them as attributes, an optimal
    trajectory's arc is that tuple."""
    return (arc.t0, arc.t1, arc.u) if hasattr(arc, "t0") else tuple(arc)


def _interval_means(arcs: Any, edges: np.ndarray) -> np.ndarray:
    """Exact mean of a piecewise-constant control over each interval between ``edges``."""
    out = np.zeros(edges.size - 1)
    for arc in arcs:
        t0, t1, u = _arc(arc)
        lo = np.clip(edges[:-1], t0, t1)
        hi = np.clip(edges[1:], t0, t1)
        out += (hi - lo) * float(u)
    return out / np.diff(edges)


def _guess_from_trajectory(
    obj: Any, problem: Problem, tau: np.ndarray, grid: np.ndarray | None
) -> Guess:
    """Warm start from a trajectory (duck-typed: ``t``, ``z``, ``u``, ``tf``, optional
    ``arcs``, ``sample`` and ``energy_phase``) on the grid ``tau``."""
    if hasattr(obj, "energy_phase"):  # drop a coast / balance phase after the surface
        obj = obj.energy_phase()
    tf = float(obj.tf)
    if not (math.isfinite(tf) and tf > 0.0):
        raise ValueError(f"guess trajectory has no positive final time (tf = {tf!r})")
    nodes = tf * tau
    if hasattr(obj, "sample"):
        z = np.asarray(obj.sample(nodes), dtype=float)
    else:
        z = _resample(np.asarray(obj.t), np.asarray(obj.z), nodes)
    arcs = getattr(obj, "arcs", None)
    if arcs:
        u = _interval_means(arcs, nodes)
    else:
        # Trapezoidal mean over each interval of the sampled control, 16 panels per interval.
        frac = np.linspace(0.0, 1.0, 17)
        fine = nodes[:-1, None] + np.diff(nodes)[:, None] * frac
        t = np.asarray(obj.t)
        uf = np.asarray(obj.u, dtype=float)[
            np.clip(np.searchsorted(t, fine, side="right") - 1, 0, len(t) - 1)
        ]
        u = 0.5 * (uf[:, :-1] + uf[:, 1:]).mean(axis=1)
    return Guess(tf, z, np.clip(u, -problem.beta, problem.beta), None if grid is None else tau)


def _sampled_means(t_u: np.ndarray, u_src: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Mean over each interval between ``nodes`` of a control held from ``t_u[i]`` on, from
    16 points per interval."""
    N = nodes.size - 1
    frac = (np.arange(16) + 0.5) / 16
    fine = (nodes[:-1, None] + np.diff(nodes)[:, None] * frac).ravel()
    idx = np.clip(np.searchsorted(t_u, fine, side="right") - 1, 0, len(u_src) - 1)
    return u_src[idx].reshape(N, 16).mean(axis=1)


def guess_from(obj: Any, problem: Problem, N: int, grid: np.ndarray | None = None) -> Guess:
    """Warm start at ``N`` intervals from a feedback Trajectory, an OCPResult or a Guess.

    ``grid`` (shape (N+1,), fractions of the source's ``tf``) places the nodes; ``None``:
    uniform.
    """
    tau = uniform_grid(N) if grid is None else np.asarray(grid, dtype=float)
    if tau.shape != (N + 1,):
        raise ValueError(f"grid must have N + 1 = {N + 1} nodes, got shape {tau.shape}")
    if isinstance(obj, Guess):
        tf, t_src, z_src, u_src = obj.tf, obj.nodes, obj.z, obj.u
    elif isinstance(obj, OCPResult):
        tf, t_src, z_src, u_src = obj.tf, obj.t_nodes, obj.z_nodes, obj.u
    else:
        return _guess_from_trajectory(obj, problem, tau, grid)
    nodes = float(tf) * tau
    z = _resample(np.asarray(t_src), np.asarray(z_src), nodes)
    u = _sampled_means(np.asarray(t_src), np.asarray(u_src, dtype=float), nodes)
    return Guess(float(tf), z, u, None if grid is None else tau)


def constant_guess(problem: Problem, N: int, tf: float) -> Guess:
    """``z = z0`` at every node, ``u = 0``, horizon ``tf``."""
    return Guess(tf, np.tile(problem.z0, (N + 1, 1)), np.zeros(N))


def state_scale(guess: Guess, problem: Problem) -> np.ndarray:
    """Per-component state scale: the largest magnitude of the warm start, at least 1."""
    mag = np.max(np.abs(np.vstack([guess.z, problem.z0])), axis=0)
    return np.maximum(mag, 1.0)


def feedback_guess(problem: Problem) -> Any:
    """The feedback trajectory of the energy law (acrobot only), or None for other models."""
    from ..dynamics import Acrobot

    if not isinstance(problem.model, Acrobot):
        return None
    from ..simulation import simulate  # the feedback simulator; imported late (optional)

    return simulate(problem, balance=False)
