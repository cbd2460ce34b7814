"""The polish of the best optimum (stage 4 of :func:`~acrobot_ocp.optimal.refine`).

Accurate switching times, indirect shooting, dense samples and the second-order check of the
archive's best entry; where ``lam4`` has the wrong sign inside an arc, opposite arcs are
inserted and the new best polished. A :class:`PolishMemo` keeps the work by what it depends
on, so that the early polish (run while the search's last starts run) and the final one never
compute the same attempt twice.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np

from ..options import RefineOptions
from ..parallel import Executor
from ..problem import Problem
from .answer import Polished
from .flow import STAGES, sto_hessian
from .indirect import costate_from_multiplier, shoot_indirect, shoot_indirect_ms
from .multiple_shooting import MS_HORIZON, Layout, layout_for, ms_reduced_hessian, node_states
from .result import IndirectSolution, SwitchingTimeSolution
from .search import Archive, StartSolver, repairs
from .second_order import dense_trajectory, second_order_check
from .starts import Starts
from .switching import solve_switching_times
from .timing import Stopwatch

__all__ = ["PolishMemo", "entry_key", "ms_horizon", "polish_best"]


def ms_horizon(problem: Problem, starts: Starts) -> float:
    """The horizon above which a switching-time solve shoots multiply: ``0`` (always) for a
    long swing-up, one whose feedback and direct final times both exceed ``MS_HORIZON``, and
    for a balance target (the upright point or the catch set), else ``inf`` (never).

    A flow into the upright equilibrium is unstable at any horizon: on Table I case 2 to the
    catch set (5.6 s) a shift of one switch moves the final state by 600 to 5500 times as
    much. Deciding per problem, not per start, keeps every start of one problem on the same
    method.
    """
    if problem.terminal_set.kind != "energy":
        return 0.0
    known = [t for t in (starts.tf_feedback, starts.tf_direct) if math.isfinite(t)]
    return 0.0 if known and min(known) > MS_HORIZON else math.inf


#: What the polish reads of an archive entry.
_ENTRY_DATA = ("tf", "signature", "arc_controls", "switch_times", "durations", "nu")


def entry_key(entry: dict[str, Any], nodes: Any) -> tuple[Any, ...]:
    """What a polish of the archive entry ``entry`` depends on, with its ``nodes`` (or their
    absence), as a hashable key exact to the bit: two polishes with equal keys compute the
    same."""
    return (*(_frozen(entry[k]) for k in _ENTRY_DATA), _frozen(nodes))


def polish_best(
    problem: Problem,
    direct: Any,
    archive: Archive,
    starts: Starts,
    settings: RefineOptions,
    checks: Executor,
    clock: Stopwatch,
    notes: list[str],
    memo: PolishMemo,
) -> Polished:
    """Accurate switching times, indirect shooting (beside the second-order Hessian), dense
    samples and the second-order check of the best optimum; where ``lam4`` has the wrong sign
    inside an arc, an opposite arc is inserted and the new best polished (3 attempts); the
    repair's starts are solved on the processes of ``checks``."""
    out = Polished()
    for _attempt in range(3):
        best = archive.best()
        if best is None:
            out.best = None
            break
        nodes = archive.nodes_of(best)
        work = partial(_polish_entry, problem, direct, best, nodes, starts, settings, checks)
        out = replace(out, best=best, **memo.attempt(best, nodes, work, clock, notes))
        if out.sto is None or not out.sto.success:
            break
        if out.second["verdict"] != "not_extremal":
            break
        assert out.traj is not None
        fixes = repairs(out.traj)
        if not fixes:
            break
        with clock("search"):
            before = len(archive.optima)
            task = StartSolver(
                problem, settings.h_max, settings.h_search, ms_horizon(problem, starts)
            )
            # The repair starts are independent solves, as a search round's (the same
            # results in the same order for any number of workers).
            with checks.pool(task, len(fixes)) as run:
                archive.solve(fixes, memo.remembered(run))
        notes.append("lam4 had the wrong sign inside an arc: opposite arcs were inserted")
        new_best = archive.best()
        if len(archive.optima) == before or new_best is None or new_best["tf"] >= out.sto.tf - 1e-9:
            break
    return out


def _polish_entry(
    problem: Problem,
    direct: Any,
    best: dict[str, Any],
    nodes: Any,
    starts: Starts,
    settings: RefineOptions,
    checks: Executor,
    clock: Stopwatch,
    notes: list[str],
) -> dict[str, Any]:
    """One attempt of :func:`polish_best` on the archive entry ``best``: the fields of
    :class:`~acrobot_ocp.optimal.answer.Polished` it sets (``sto`` alone when the accurate
    switching-time solve fails)."""
    with clock("switching_time"):
        sto = solve_switching_times(
            problem, best["arc_controls"], best["durations"], h_max=settings.h_max,
            h_search=settings.h_search, tol=settings.tol, nu=best["nu"],
            ms_horizon=ms_horizon(problem, starts), anchors=nodes, executor=checks,
        )  # fmt: skip
    if not sto.success:
        notes.append(f"accurate switching-time solve failed: {sto.message}")
        return {"sto": sto}
    ms_nodes = _ms_nodes(problem, sto, starts)
    with clock("indirect"):
        lam0_guess, _ = costate_from_multiplier(problem, sto)
        shoot = partial(_shoot, problem, sto, lam0_guess, direct, starts, settings, notes)
        hessian, ms_reduced = None, None
        if ms_nodes is None:
            ind, hessian = checks.side_by_side(shoot, partial(_hessian, problem, sto))
        else:  # the reduced Hessian comes from the multiple-shooting problem instead
            ind, ms_reduced = checks.side_by_side(
                shoot,
                partial(ms_reduced_hessian, problem, sto.arc_controls, sto.durations,
                        ms_nodes[1], ms_nodes[0], STAGES),
            )  # fmt: skip
    with clock("second_order"):
        lam0 = ind.lam0 if ind.success else lam0_guess
        traj = dense_trajectory(
            problem, sto.arc_controls, sto.durations, lam0, h_max=settings.h_max
        )
        second = second_order_check(
            problem, sto, traj, hessian=hessian, ms_nodes=ms_nodes, ms_reduced=ms_reduced
        )
    return {"sto": sto, "ind": ind, "traj": traj, "second": second}


@dataclass
class PolishMemo:
    """The polish's work by what it depends on: an attempt by the archive entry it polished
    and that entry's nodes, a repair start by its job.

    An early polish whose repair changed the archive under it is dropped (see
    ``chain._EarlyPolish``), and the final polish then meets the same entries and repair
    starts again: on Spong's acrobot at ``beta = 0.5`` from low energy (22.3 s, 27 arcs) that
    repetition took 59 s of the refinement's 141 s. This serves it the results computed the
    first time, so the answer is the one the repetition would have computed.
    """

    attempts: dict[Any, tuple[dict[str, Any], dict[str, float], list[str]]] = field(
        default_factory=dict
    )
    solutions: dict[Any, SwitchingTimeSolution] = field(default_factory=dict)

    def attempt(
        self,
        best: dict[str, Any],
        nodes: Any,
        work: Callable[[Stopwatch, list[str]], dict[str, Any]],
        clock: Stopwatch,
        notes: list[str],
    ) -> dict[str, Any]:
        """``work(clock, notes)``, or what it gave for this entry before. A repeated attempt
        ran inside the search's wait (the early polish): its stage times move from there."""
        key = entry_key(best, nodes)
        repeated = key in self.attempts
        if not repeated:
            watch, log = Stopwatch(), list[str]()
            self.attempts[key] = (work(watch, log), dict(watch.times), log)
        fields, times, log = self.attempts[key]
        for stage, seconds in times.items():
            clock.add(stage, seconds)
            if repeated:
                clock.add("search", -seconds)
        notes.extend(log)
        return dict(fields)

    def remembered(self, run: Any) -> _Remembered:
        return _Remembered(run, self.solutions)


@dataclass
class _Remembered:
    """A task map that solves each job once per refinement (:class:`PolishMemo`)."""

    run: Any
    solutions: dict[Any, SwitchingTimeSolution]

    @property
    def lost(self) -> str | None:
        return self.run.lost

    def __call__(self, jobs: Sequence[Any], on_drain: Any = None) -> list[SwitchingTimeSolution]:
        keys = [_frozen(job) for job in jobs]
        todo = [(k, job) for k, job in zip(keys, jobs, strict=True) if k not in self.solutions]
        for key, solution in zip(
            (k for k, _ in todo), self.run([job for _, job in todo]), strict=True
        ):
            self.solutions[key] = solution
        return [self.solutions[k] for k in keys]


def _frozen(value: Any) -> Any:
    """A hashable image of nested lists, tuples and arrays, exact to the bit."""
    if isinstance(value, np.ndarray):
        return (value.shape, value.dtype.str, value.tobytes())
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return value


def _shoot(
    problem: Problem,
    sto: SwitchingTimeSolution,
    lam0_guess: np.ndarray,
    direct: Any,
    starts: Starts,
    settings: RefineOptions,
    notes: list[str],
) -> IndirectSolution:
    """Indirect shooting: by multiple shooting from the switching-time solution's nodes where
    the problem shoots multiply (:func:`ms_horizon`), else, or should that fail, by one flow
    from the switching-time costate, then from the direct solution's.

    A multiple-shooting extremal carries its nodes, from which the PMP check integrates
    segment by segment: one flow converges on Spong's weak swing-up to the catch set (2.6 s),
    but it does not resolve ``H = -1`` there better than 2.5e-7."""
    if sto.tf > ms_horizon(problem, starts):
        ms = shoot_indirect_ms(
            problem, sto.arc_controls, sto.switch_times, sto.tf, sto.nu, nodes=sto.nodes,
            h_max=settings.h_max,
        )  # fmt: skip
        if ms.success:
            return ms
        notes.append(f"{ms.message}; one flow instead")
    ind = shoot_indirect(
        problem, sto.arc_controls, sto.switch_times, sto.tf, lam0_guess, sto.nu,
        h_max=settings.h_max, steps=sto.steps,
    )  # fmt: skip
    structure = starts.structure
    if not ind.success and direct is not None and structure is not None:
        # Second initialisation: the direct solution's multiplier costates (same structure
        # only), with nu from its terminal multiplier.
        lam_d = np.asarray(getattr(direct, "lam_nodes", np.zeros((0, 0))), dtype=float)
        nu_d = np.asarray(getattr(direct, "nu", sto.nu), dtype=float).reshape(-1)
        if structure.arc_controls == sto.arc_controls and lam_d.size and nu_d.size == sto.nu.size:
            retry = shoot_indirect(
                problem, sto.arc_controls, sto.switch_times, sto.tf, lam_d[0], nu_d,
                h_max=settings.h_max, steps=sto.steps,
            )  # fmt: skip
            notes.append(f"indirect from the switching-time costate failed ({ind.status}); "
                         f"from the direct costates: {retry.status}")  # fmt: skip
            if retry.success:
                ind = retry
    return ind


def _ms_nodes(
    problem: Problem, sto: SwitchingTimeSolution, starts: Starts
) -> tuple[Layout, np.ndarray] | None:
    """Where the solve shot multiply (:func:`ms_horizon`), the accurate grid's segments and
    the optimum's node states on them: its second-order check is by multiple shooting.

    The states are a multiple-shooting answer's own nodes; after a single-flow polish they
    are its flow from ``z0``, which then resolves ``g`` (anchors of a start would leave
    defects, and the multipliers fitted to them would be wrong)."""
    if not sto.tf > ms_horizon(problem, starts):
        return None
    layout = layout_for(sto.durations, sto.h_max)
    nodes = sto.nodes if sto.status == "converged_ms" else None
    return layout, node_states(problem, sto.arc_controls, sto.durations, layout, STAGES, nodes)


def _hessian(problem: Problem, sto: SwitchingTimeSolution) -> np.ndarray:
    """The second-order check's Hessian: its costliest part, and it needs no costate."""
    return sto_hessian(problem, list(sto.arc_controls), sto.durations, sto.nu, sto.steps, STAGES)
