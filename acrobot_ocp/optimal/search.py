"""The multi-start search over bang-bang structures: an archive of optima, moves, workers.

Every start (arc controls and durations) is solved by the switching-time optimisation on the
search grid (:func:`~acrobot_ocp.optimal.switching.solve_switching_times` without the
accurate polish); each distinct local optimum is kept in an :class:`Archive` with the starts
that reached it. :func:`explore` then descends over structures: around the best unexplored
optimum (within a margin of the best) it tries the :func:`neighbours` (one arc more or
fewer, two more) and perturbed durations, for a number of rounds. The starts of a batch are
independent, so an executor (:mod:`~acrobot_ocp.parallel`) may solve them in forked workers;
they are recorded in the batch's order, so the archive is the same however they ran.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..interrupts import check_interrupted
from ..parallel import Executor, TaskMap
from ..problem import Problem
from .flow import H_COARSE, H_FINE
from .result import OptimalTrajectory, SwitchingTimeSolution, signature
from .switching import solve_switching_times

__all__ = [
    "NEEDLE",
    "Anchors",
    "Archive",
    "SearchSettings",
    "Start",
    "StartSolver",
    "explore",
    "neighbours",
    "repairs",
]

#: Times ``(k,)`` and states ``(k, nx)`` known near a start's trajectory (see
#: :func:`~acrobot_ocp.optimal.switching.solve_switching_times`).
Anchors = tuple[np.ndarray, np.ndarray]

#: A start of the search: ``(label, arc controls, arc durations)``, optionally with anchors.
Start = tuple[str, list[float], list[float]] | tuple[str, list[float], list[float], Anchors | None]


def _anchors(start: Start) -> Anchors | None:
    return start[3] if len(start) > 3 else None


@dataclass(frozen=True)
class SearchSettings:
    """What :func:`explore` does (see :func:`~acrobot_ocp.optimal.refine` for each)."""

    seed: int = 0
    n_starts: int = 2
    max_arcs: int = 40
    max_rounds: int = 3
    explore_margin: float = 0.0
    neighbours: bool = True
    h_max: float = H_FINE
    h_search: float = H_COARSE
    ms_horizon: float = math.inf

    def width(self, n_starts: int) -> int:
        """The largest batch of a search from ``n_starts`` starts: the starts, or a round's
        moves (5) and perturbations. A fork starts every worker at once: no more are useful."""
        return max(n_starts, (5 if self.neighbours else 0) + self.n_starts)


@dataclass(frozen=True)
class StartSolver:
    """The task of the search: one start ``(arc controls, durations)`` solved on the search
    grid. A forked worker inherits it (the problem's compiled functions included)."""

    problem: Problem
    h_max: float
    h_search: float
    ms_horizon: float = math.inf  # see solve_switching_times

    def __call__(self, job: tuple[Any, ...]) -> SwitchingTimeSolution:
        controls, durations, *rest = job  # (controls, durations[, anchors])
        return solve_switching_times(
            self.problem, controls, durations, h_max=self.h_max, h_search=self.h_search,
            polish=False, ms_horizon=self.ms_horizon, anchors=rest[0] if rest else None,
        )  # fmt: skip


@dataclass
class Archive:
    """The distinct local optima found so far and the starts already tried.

    ``optima`` maps ``(signature, round(tf * 1e6))`` to an entry with ``tf``, ``signature``,
    ``arc_controls``, ``switch_times``, ``durations``, ``nu`` (the search grid's multiplier)
    and ``sources`` (labels of the starts that reached it), in the order they were found.
    """

    max_arcs: int = 40
    optima: dict[tuple[str, int], dict[str, Any]] = field(default_factory=dict)
    tried: set[tuple[str, tuple[float, ...]]] = field(default_factory=set)
    explored: set[tuple[str, int]] = field(default_factory=set)
    nodes: dict[tuple[str, int], Anchors] = field(default_factory=dict)

    def nodes_of(self, entry: dict[str, Any]) -> Anchors | None:
        """The node states of a multiple-shooting optimum (the anchors of its moves)."""
        return self.nodes.get((entry["signature"], round(entry["tf"] * 1e6)))

    def untried(self, candidates: Sequence[Start]) -> list[Start]:
        """The candidates not tried yet (and worth trying), now marked as tried."""
        jobs = []
        for start in candidates:
            _, controls, durations = start[:3]
            if not controls or len(controls) > self.max_arcs or sum(durations) <= 0.0:
                continue
            key = (signature(controls), tuple(np.round(durations, 3)))
            if key not in self.tried:
                self.tried.add(key)
                jobs.append(start)
        return jobs

    def record(self, labels: Sequence[str], solutions: Sequence[SwitchingTimeSolution]) -> None:
        """Keep the successful solutions, one entry per distinct optimum."""
        for label, sol in zip(labels, solutions, strict=True):
            if not sol.success or not np.isfinite(sol.tf):
                continue
            okey = (signature(sol.arc_controls), round(sol.tf * 1e6))
            entry = self.optima.setdefault(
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
            if sol.nodes is not None:
                self.nodes.setdefault(okey, sol.nodes)

    def solve(
        self,
        candidates: Sequence[Start],
        run: TaskMap[tuple[Any, ...], SwitchingTimeSolution],
        on_last: Callable[[Archive], None] | None = None,
    ) -> None:
        """Solve the untried ones of ``candidates`` with ``run`` and record their optima.

        ``on_last(provisional)`` is called once the last of them are running in forked
        workers and a worker is idle (see :class:`~acrobot_ocp.parallel.TaskMap`):
        ``provisional`` is a copy of this archive with the solutions finished by then
        recorded, in order, as if the others had failed.
        """
        jobs = self.untried(candidates)

        def drained(done: dict[int, SwitchingTimeSolution]) -> None:
            assert on_last is not None
            provisional = copy.deepcopy(self)
            order = sorted(done)
            provisional.record([jobs[i][0] for i in order], [done[i] for i in order])
            on_last(provisional)

        solutions = run(
            [(j[1], j[2], _anchors(j)) for j in jobs], on_drain=None if on_last is None else drained
        )
        check_interrupted()  # forked workers' solves may have swallowed it
        self.record([j[0] for j in jobs], solutions)

    def best(self) -> dict[str, Any] | None:
        """The entry of the smallest ``tf`` (the first found among equals), or None."""
        return min(self.optima.values(), key=lambda e: e["tf"]) if self.optima else None

    def next_to_explore(self, margin: float) -> dict[str, Any] | None:
        """The best unexplored entry with ``tf <= (1 + margin) tf_best``, now marked explored."""
        best = self.best()
        if best is None:
            return None
        ranked = sorted(self.optima.items(), key=lambda kv: kv[1]["tf"])
        todo = [
            (key, e)
            for key, e in ranked
            if key not in self.explored and e["tf"] <= best["tf"] * (1.0 + margin)
        ]
        if not todo:
            return None
        key, entry = todo[0]
        self.explored.add(key)
        return entry

    def local_optima(self, best: dict[str, Any] | None) -> tuple[dict[str, Any], ...]:
        """Every entry, fastest first, with ``best`` flagged (the one the chain polished)."""
        for entry in self.optima.values():
            entry["best"] = best is not None and entry is best
        return tuple(sorted(self.optima.values(), key=lambda e: e["tf"]))


def explore(
    problem: Problem,
    starts: Sequence[Start],
    settings: SearchSettings,
    executor: Executor,
    on_last: Callable[[Archive], None] | None = None,
) -> tuple[Archive, list[str]]:
    """Solve every start, then descend over structures for ``settings.max_rounds`` rounds.

    Parameters
    ----------
    problem : Problem
    starts : sequence of (label, arc controls, arc durations)
        The starts, in order (see :func:`~acrobot_ocp.optimal.refine`).
    settings : SearchSettings
    executor : Executor
        Runs each batch of starts; forked workers live for the whole search.
    on_last : callable, optional
        ``on_last(provisional)`` while the last starts of the search's last round run (see
        :meth:`Archive.solve`): the time this process would only wait. The last round is
        the first batch without rounds (``max_rounds = 0``), else round ``max_rounds``.

    Returns
    -------
    Archive, list of str
        The optima found and notes (workers lost).

    Notes
    -----
    A round explores around the best unexplored optimum within the margin of the best one (a
    near-best optimum is often one move away from a better basin). Should no start reach an
    optimum, the starts themselves are explored, in their order.
    """
    archive = Archive(max_arcs=settings.max_arcs)
    rng = np.random.default_rng(settings.seed)
    seeds = list(starts)
    task = StartSolver(problem, settings.h_max, settings.h_search, settings.ms_horizon)
    with executor.pool(task, settings.width(len(starts))) as run:
        archive.solve(starts, run, on_last if settings.max_rounds == 0 else None)
        for _round in range(settings.max_rounds):
            if archive.best() is None:
                if not seeds:
                    break
                seed = seeds.pop(0)
                label, base_u, base_d = seed[:3]
                name, anchors = f"the {label} start", _anchors(seed)
            else:
                base = archive.next_to_explore(settings.explore_margin)
                if base is None:
                    break
                base_u, base_d = base["arc_controls"], base["durations"]
                name = f"{base['signature']} ({base['tf']:.4f} s)"
                anchors = archive.nodes_of(base)
            last = on_last if _round == settings.max_rounds - 1 else None
            archive.solve(_moves(name, base_u, base_d, settings, rng, anchors), run, last)
    notes = []
    if run.lost is not None:
        notes.append(f"search workers lost ({run.lost}); the search went on in this process")
    return archive, notes


def _moves(
    name: str,
    controls: list[float],
    durations: list[float],
    settings: SearchSettings,
    rng: np.random.Generator,
    anchors: Anchors | None = None,
) -> list[Start]:
    """The neighbours of a structure and ``n_starts`` perturbations of its durations, each
    with the structure's anchors (its trajectory stays near theirs)."""
    moves = neighbours(controls, durations) if settings.neighbours else []
    batch: list[Start] = [(f"{lab} of {name}", u, d, anchors) for lab, u, d in moves]
    for j in range(settings.n_starts):
        pert = np.asarray(durations) * (1.0 + 0.2 * rng.standard_normal(len(durations)))
        batch.append((f"perturbed #{j} of {name}", controls, list(np.abs(pert)), anchors))
    return batch


def neighbours(
    controls: Sequence[float], durations: Sequence[float]
) -> list[tuple[str, list[float], list[float]]]:
    """Structures with one arc more or fewer than ``controls``, and two more (deterministic
    order).

    Two arcs fewer is not a move: dropping an interior arc of an optimum, its neighbours merged,
    removes two reversals of substantial arcs (an optimum has no short interior arc) and
    leaves the trajectory far from the surface; such starts mostly fail, and the optima they
    reach are far slower than the best."""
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


#: The width of a needle, s: an opposite arc short enough that the start stays near the
#: target, so that the switching-time solve can grow it (see :func:`repairs`).
NEEDLE = 1e-3


def repairs(traj: OptimalTrajectory) -> list[tuple[str, list[float], list[float]]]:
    """Starts that insert opposite arcs where ``u = -beta sign(lam4)`` fails (a non-extremal
    optimum); empty when it holds.

    ``"repair"`` fills the first arc's wrong-signed samples with the opposite control;
    ``"needles"`` inserts an opposite arc of :data:`NEEDLE` s into every arc with a wrong-signed
    run, where ``|lam4|`` is largest on its longest run (a needle variation, the first-order
    descent direction of PMP). On Spong's acrobot at ``beta = 0.5`` (10.8 s, two wrong-signed
    runs) the filled run moved the final state so far that the solve ran to its iteration cap,
    and the needles converged to 10.441 s.
    """
    bad = np.sign(traj.s_a) == np.sign(traj.u)
    bad &= np.abs(traj.s_a) > 1e-9 * max(float(np.max(np.abs(traj.s_a))), 1e-300)
    if not bad.any():
        return []
    controls = [a[2] for a in traj.arcs]
    durations = [a[1] - a[0] for a in traj.arcs]
    idx = np.nonzero(bad)[0]
    k = int(traj.arc_index[idx[0]])
    inside = np.nonzero(bad & (traj.arc_index == k))[0]
    ta, tb = float(traj.t[inside[0]]), float(traj.t[inside[-1]])
    t0, t1, u = traj.arcs[k]
    tb = max(tb, ta + 1e-3 * (t1 - t0))
    filled = (
        [*controls[:k], u, -u, u, *controls[k + 1 :]],
        [*durations[:k], max(ta - t0, 1e-6), tb - ta, max(t1 - tb, 1e-6), *durations[k + 1 :]],
    )
    cuts = (np.diff(idx) > 1) | (np.diff(traj.arc_index[idx]) != 0)
    runs = np.split(idx, np.nonzero(cuts)[0] + 1)
    needle_u: list[float] = []
    needle_d: list[float] = []
    for k, (t0, t1, u) in enumerate(traj.arcs):
        own = [r for r in runs if traj.arc_index[r[0]] == k]
        width = min(NEEDLE, 0.1 * (t1 - t0))
        if not own or width <= 0.0:
            needle_u.append(u)
            needle_d.append(t1 - t0)
            continue
        run = max(own, key=len)
        tm = float(traj.t[run[np.argmax(np.abs(traj.s_a[run]))]])
        tm = min(max(tm, t0 + width), t1 - width)
        needle_u += [u, -u, u]
        needle_d += [tm - t0 - 0.5 * width, width, t1 - tm - 0.5 * width]
    return [("repair", *filled), ("needles", needle_u, needle_d)]
