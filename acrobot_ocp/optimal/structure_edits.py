"""The edits a switching-time round makes to a bang-bang structure.

:func:`clean_structure` removes collapsed arcs and merges equal neighbours;
:func:`first_crossing` cuts a structure at an earlier arrival on a scalar terminal surface
(the minimum-time problem asks for the first one).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..problem import Problem
from ..terminal import terminal_constraint
from .flow import Floats, arc_flow, steps_for

__all__ = ["clean_structure", "first_crossing"]


def clean_structure(
    controls: Floats, durations: Floats, tiny: float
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


def first_crossing(
    problem: Problem,
    controls: Floats,
    durations: Floats,
    h_max: float,
    stages: int,
    arc_starts: Sequence[np.ndarray] | None = None,
) -> tuple[list[float], list[float]] | None:
    """For a scalar terminal surface: the arcs up to an earlier crossing of ``g = 0``, or None.

    The minimum-time problem asks for the first arrival on the surface; an extremal of the
    switching-time problem that crosses it earlier is not a candidate (a shorter one exists).
    ``arc_starts``: the state at the start of every arc (a multiple-shooting solution's),
    from which each arc is integrated instead of chaining the arcs from ``z0``; over a long
    horizon the chained flow of a coarse grid drifts from the solution and would cross
    where the solution does not.
    """
    g_fun, ng = terminal_constraint(problem.model, problem.eps)
    if ng != 1:
        return None
    z = np.asarray(problem.z0, dtype=float)
    if float(g_fun(z)) >= 0.0:
        return None
    t_total = float(np.sum(durations))
    elapsed = 0.0
    for k, (u, d) in enumerate(zip(controls, durations, strict=True)):
        if arc_starts is not None:
            z = np.asarray(arc_starts[k], dtype=float)
        n = steps_for([d], h_max)[0]
        nodes = np.array(arc_flow(problem.model, n, False, stages, True)(z, d, u))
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
