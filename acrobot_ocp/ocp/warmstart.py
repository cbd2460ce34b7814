"""Warm starts of the direct solve: node states, interval controls and a horizon.

A warm start comes from a feasible trajectory (by default the feedback trajectory of the
energy law, which also bounds ``tf``), from another direct solution (any grid), or from a
constant guess at ``z0``. It is resampled on the nodes ``k tf / N`` of the NLP's grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..problem import Problem
from .result import OCPResult

__all__ = ["Guess", "constant_guess", "feedback_guess", "guess_from", "state_scale"]


@dataclass(frozen=True)
class Guess:
    """A warm start on one grid."""

    tf: float
    z: np.ndarray  # (N+1, nx) at the nodes k tf / N
    u: np.ndarray  # (N,)


def _resample(t: np.ndarray, z: np.ndarray, times: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(times, t, z[:, i]) for i in range(z.shape[1])])


def _interval_means(arcs: Any, tf: float, N: int) -> np.ndarray:
    """Exact mean of the piecewise-constant feedback control over each interval."""
    edges = np.linspace(0.0, tf, N + 1)
    out = np.zeros(N)
    for arc in arcs:
        # Feedback arcs carry t0, t1, u; an optimal trajectory's are (t0, t1, u) tuples.
        t0, t1, u = (arc.t0, arc.t1, arc.u) if hasattr(arc, "t0") else arc
        lo = np.clip(edges[:-1], t0, t1)
        hi = np.clip(edges[1:], t0, t1)
        out += (hi - lo) * float(u)
    return out / (tf / N)


def _guess_from_trajectory(obj: Any, problem: Problem, N: int) -> Guess:
    """Warm start from a trajectory (duck-typed: ``t``, ``z``, ``u``, ``tf``, optional
    ``arcs``, ``sample`` and ``energy_phase``)."""
    if hasattr(obj, "energy_phase"):  # drop a coast / balance phase after the surface
        obj = obj.energy_phase()
    tf = float(obj.tf)
    if not (math.isfinite(tf) and tf > 0.0):
        raise ValueError(f"guess trajectory has no positive final time (tf = {tf!r})")
    nodes = np.linspace(0.0, tf, N + 1)
    if hasattr(obj, "sample"):
        z = np.asarray(obj.sample(nodes), dtype=float)
    else:
        z = _resample(np.asarray(obj.t), np.asarray(obj.z), nodes)
    arcs = getattr(obj, "arcs", None)
    if arcs:
        u = _interval_means(arcs, tf, N)
    else:
        # Mean over each interval of the sampled control, 16 points per interval.
        fine = np.linspace(0.0, tf, 16 * N + 1)
        uf = np.asarray(obj.u, dtype=float)[
            np.clip(np.searchsorted(obj.t, fine, side="right") - 1, 0, len(obj.t) - 1)
        ]
        u = 0.5 * (uf[:-1] + uf[1:]).reshape(N, 16).mean(axis=1)
    return Guess(tf, z, np.clip(u, -problem.beta, problem.beta))


def guess_from(obj: Any, problem: Problem, N: int) -> Guess:
    """Warm start at ``N`` intervals from a feedback Trajectory, an OCPResult or a Guess."""
    if isinstance(obj, Guess):
        tf, t_src, z_src = obj.tf, np.linspace(0.0, obj.tf, len(obj.z)), obj.z
        u_src = obj.u
        t_u = np.linspace(0.0, tf, len(u_src) + 1)
    elif isinstance(obj, OCPResult):
        tf, t_src, z_src, u_src, t_u = obj.tf, obj.t_nodes, obj.z_nodes, obj.u, obj.t_nodes
    else:
        return _guess_from_trajectory(obj, problem, N)
    nodes = np.linspace(0.0, tf, N + 1)
    z = _resample(t_src, z_src, nodes)
    # Piecewise-constant control of the source, averaged over the new intervals.
    fine = np.linspace(0.0, tf, 16 * N + 1)[:-1] + tf / (32 * N)
    idx = np.clip(np.searchsorted(t_u, fine, side="right") - 1, 0, len(u_src) - 1)
    u = np.asarray(u_src)[idx].reshape(N, 16).mean(axis=1)
    return Guess(tf, z, u)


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
