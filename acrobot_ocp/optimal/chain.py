"""The optimal chain (:func:`refine`) as a sequence of named stages.

1. settings (:func:`read_settings`: the arguments over the ``[optimal]`` options);
2. collect the starts (:func:`~acrobot_ocp.optimal.starts.collect_starts`);
3. explore: the multi-start search into an archive of optima
   (:func:`~acrobot_ocp.optimal.search.explore`);
4. polish the best optimum (:func:`~acrobot_ocp.optimal.polish.polish_best`): accurate
   switching times, indirect shooting, dense samples and the second-order check, with a
   repair when ``lam4`` has the wrong sign inside an arc;
5. the answer and its status, never slower than the feedback law
   (:func:`~acrobot_ocp.optimal.answer.choose_answer`);
6. final checks: Pontryagin verification and the step-doubling check;
7. the :class:`~acrobot_ocp.optimal.result.OptimalResult`.
"""

from __future__ import annotations

import math
import multiprocessing
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np

from ..options import RefineOptions
from ..parallel import Executor, Serial, default_processes, executor_for
from ..pmp import PMPReport, verify
from ..problem import Problem
from .answer import Answer, Polished, choose_answer
from .flow import H_COARSE, H_FINE
from .multiple_shooting import ms_halved_step_change
from .polish import PolishMemo, entry_key, ms_horizon, polish_best
from .result import OptimalResult, signature
from .search import Archive, SearchSettings, explore
from .starts import Starts, collect_starts
from .switching import solve_switching_times
from .timing import Stopwatch, timed

__all__ = ["read_settings", "refine"]


def read_settings(problem: Problem, **given: Any) -> RefineOptions:
    """The settings of :func:`refine`: each argument given (not ``None``), else the problem's
    ``[optimal]`` table, else the default, validated; ``processes`` resolved.

    ``processes`` and the step bounds and switches are arguments only (see
    :class:`~acrobot_ocp.options.RefineOptions`). An invalid value is a one-line
    ``ValueError`` naming the argument (``"refine: n_starts must be an integer >= 0, got
    -1"``).
    """
    settings = problem.options("optimal").merged(source="refine", **given)
    processes = settings.processes
    if processes is None:
        return replace(settings, processes=default_processes())
    if processes > 1 and "fork" not in multiprocessing.get_all_start_methods():
        raise ValueError(f"refine: processes > 1 needs the fork start method, got {processes}")
    return settings


def refine(
    problem: Problem,
    direct: Any = None,
    *,
    feedback: Any = None,
    seed: int | None = None,
    n_starts: int | None = None,
    N_list: Sequence[int] | None = None,
    tol: float | None = None,
    max_arcs: int | None = None,
    h_max: float = H_FINE,
    h_search: float = H_COARSE,
    check_doubling: bool = True,
    verify_pmp: bool = True,
    neighbours: bool = True,
    max_rounds: int | None = None,
    explore_margin: float | None = None,
    field_samples: int | None = None,
    field_starts: int | None = None,
    processes: int | None = None,
) -> OptimalResult:
    """The true time-optimal solution: structure -> switching times -> indirect -> checks.

    Parameters
    ----------
    problem : Problem
        Its ``[optimal]`` table may set ``seed``, ``n_starts``, ``N_list``, ``tol``,
        ``max_arcs``, ``max_rounds``, ``explore_margin``, ``field_samples``,
        ``field_starts``; explicit arguments win.
    direct : OCPResult, optional
        A direct solution; its structure (:func:`~acrobot_ocp.structure.detect_structure`) is
        a start of the search and its ``tf`` an upper reference.
    feedback : Trajectory, optional
        The feedback law's trajectory (simulated when ``None`` and the model is an acrobot);
        its arcs are a start, and the result is never worse than it.
    seed : int
        Seed of the perturbed starts and of the field (default 0): the result is
        deterministic for a seed.
    n_starts : int
        Number of randomly perturbed starts around the explored structure (default 2).
    N_list : sequence of int
        Extra direct solutions on these grids are solved (warm-started from the feedback) and
        their structures used as starts (default none: each costs a direct solve).
    tol : float
        Tolerance of the switching-time polish on the KKT residual (default 1e-12).
    max_arcs : int
        Structures with more arcs are not tried (default 40).
    h_max, h_search : float
        Step bounds of the accurate and of the search integrations, s.
    check_doubling : bool
        Re-solve with halved steps and report ``tf_doubling_change``.
    verify_pmp : bool
        Run :func:`acrobot_ocp.pmp.verify` on the result.
    neighbours : bool
        Try the structures with one arc more or fewer and with two more.
    max_rounds : int
        Rounds of the structure search after the starts: each explores the neighbours (and
        perturbations) of one local optimum; it stops when no optimum is left to explore.
        Default 0 when the field of extremals gave starts (they start in the global basin),
        else 3.
    explore_margin : float
        Which optima are explored: the best unexplored one with ``tf <= (1 + margin) tf_best``
        (default 0: only the best, a greedy descent; a margin explores more at a higher cost).
    field_samples : int
        Extremals sampled from ``z0`` (default 2048; 0: none), see
        :func:`~acrobot_ocp.extremals.sample_extremals`: for a scalar terminal surface the
        optimum is the earliest first arrival on it over all initial costate directions, so
        the earliest sampled extremals start the search in the global basin. Their horizon is
        ``FIELD_HORIZON`` times the better of the feedback and direct ``tf``.
    field_starts : int
        The earliest distinct sampled extremals used as starts (default 4).
    processes : int, optional
        Forked processes that solve the starts of one search round at once, at most one per
        start of a round. Default: :func:`~acrobot_ocp.parallel.default_processes` (the usable
        CPUs where a fork is safe, else 1, and 1 in any multiprocessing child). An explicit
        number forks wherever the fork start method exists. A start's solve depends only on
        its inputs and the solutions are recorded in the starts' order, so the result is the
        same for any number; should a worker die or the fork fail, the search goes on in this
        process. Where the search forks, so does the field of extremals (half of its
        directions in a forked child), and so do two checks: the second-order Hessian beside
        the indirect shooting, the doubling check beside the PMP verification.

    Returns
    -------
    OptimalResult
        Failures are data: the best solution found is returned with a status saying why.
        When the refinement gives no successful answer faster than the feedback law, the
        result is the fastest feasible candidate of the run: the direct solution re-integrated
        and verified (``"fallback_direct"``), else the feedback arcs (``"fallback_feedback"``).

    Raises
    ------
    ValueError
        One line: ``z0`` already on the target (the minimum time is 0), or an invalid
        argument or ``[optimal]`` value, named.
    """
    problem.require_unreached("refine")
    settings = read_settings(
        problem, seed=seed, n_starts=n_starts, N_list=N_list, tol=tol, max_arcs=max_arcs,
        h_max=h_max, h_search=h_search, check_doubling=check_doubling, verify_pmp=verify_pmp,
        neighbours=neighbours, max_rounds=max_rounds, explore_margin=explore_margin,
        field_samples=field_samples, field_starts=field_starts, processes=processes,
    )  # fmt: skip
    workers = settings.processes
    assert workers is not None  # read_settings resolves the default
    clock = Stopwatch()
    starts = collect_starts(problem, direct, feedback, settings, executor_for(workers), clock)
    search = _search_settings(problem, settings, starts)
    # Where the search forks, so do the checks (the same computations, so the same results).
    checks = executor_for(min(workers, search.width(len(starts.starts))))
    archive, polished, notes = _search_and_polish(
        problem, direct, starts, settings, search, executor_for(workers), checks, clock
    )
    local = archive.local_optima(polished.best)
    answer = choose_answer(problem, polished, starts, notes, direct)
    pmp, tf_doubling = _final_checks(problem, answer, polished, local, settings, checks, clock)
    return _result(problem, answer, polished, starts, local, pmp, tf_doubling, clock, notes)


def _search_and_polish(
    problem: Problem,
    direct: Any,
    starts: Starts,
    settings: RefineOptions,
    search: SearchSettings,
    executor: Executor,
    checks: Executor,
    clock: Stopwatch,
) -> tuple[Archive, Polished, list[str]]:
    """The search, the polish of its best optimum (begun while its last start runs, see
    :class:`_EarlyPolish`) and the notes of both."""

    memo = PolishMemo()

    def polish(archive: Archive, timer: Stopwatch, log: list[str]) -> Polished:
        return polish_best(problem, direct, archive, starts, settings, checks, timer, log, memo)

    early = _EarlyPolish(polish)
    with clock("search"):
        archive, notes = explore(problem, starts.starts, search, executor, early)
    notes = starts.notes + notes
    return archive, early.take(archive, clock, notes) or polish(archive, clock, notes), notes


def _search_settings(problem: Problem, settings: RefineOptions, starts: Starts) -> SearchSettings:
    rounds = settings.max_rounds
    return SearchSettings(
        seed=settings.seed, n_starts=settings.n_starts, max_arcs=settings.max_arcs,
        max_rounds=(0 if starts.from_field else 3) if rounds is None else rounds,
        explore_margin=settings.explore_margin, neighbours=settings.neighbours,
        h_max=settings.h_max, h_search=settings.h_search, ms_horizon=ms_horizon(problem, starts),
    )  # fmt: skip


@dataclass
class _EarlyPolish:
    """The best optimum polished while the search's last starts still run (the ``on_last``
    of :func:`~acrobot_ocp.optimal.search.explore`), kept when the search ends with that
    same best: the polish depends on the best entry and its nodes only. Else (a start still
    running found a better optimum, or the polish repaired the structure) it is dropped and
    the final best polished after the search, as without it."""

    polish: Callable[[Archive, Stopwatch, list[str]], Polished]
    key: Any = None  # entry_key of the best entry polished and its nodes
    polished: Polished | None = None
    clock: Stopwatch = field(default_factory=Stopwatch)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def __call__(self, provisional: Archive) -> None:
        start = time.perf_counter()
        best = provisional.best()
        if best is None:
            return
        self.key = entry_key(best, provisional.nodes_of(best))
        tried = len(provisional.tried)
        try:
            polished = self.polish(provisional, self.clock, self.notes)
        except Exception:  # polished again after the search, and raised there if it must
            polished = None
        repaired = len(provisional.tried) != tried  # the archive changed under the polish
        self.polished = None if repaired else polished
        self.seconds = time.perf_counter() - start

    def take(self, archive: Archive, clock: Stopwatch, notes: list[str]) -> Polished | None:
        """The early polish if it polished ``archive``'s best (its times and notes then
        recorded as the polish's own), else ``None``."""
        best = archive.best()
        if self.polished is None or best is None:
            return None
        if entry_key(best, archive.nodes_of(best)) != self.key:
            return None
        clock.add("search", -self.seconds)  # it ran inside the search's wait
        for stage, seconds in self.clock.times.items():
            clock.add(stage, seconds)
        notes.extend(self.notes)
        self.polished.best = best  # the archive's own entry (flagged in the local optima)
        return self.polished


def _final_checks(
    problem: Problem,
    a: Answer,
    p: Polished,
    local: tuple[dict[str, Any], ...],
    settings: RefineOptions,
    checks: Executor,
    clock: Stopwatch,
) -> tuple[PMPReport | None, float]:
    """The PMP verification of the answer beside the doubling check of the switching-time
    solution, ``|tf(h_max / 2) - tf|``: Newton from the accurate solution (the search grid's
    Hessian suffices for a chord step that small), or for a multiple-shooting answer the
    multiple-shooting solve on the halved grid (:func:`ms_halved_step_change`)."""
    sto = p.sto

    def pmp_check() -> PMPReport | None:
        if not (settings.verify_pmp and a.controls):
            return None
        with clock("pmp"):
            # The indirect solution goes with it: when it is the answer and shot multiply,
            # its nodes let the check integrate segment by segment (pmp.segments).
            view = OptimalResult(
                a.tf, tuple(a.controls), np.asarray(a.switches), a.lam0, a.nu, a.traj, None,
                p.second, local, clock.times, a.status, a.success, "", indirect=p.ind,
            )  # fmt: skip
            return verify(problem, view, tol=1e-8)

    def doubling() -> float:
        assert sto is not None
        if sto.status == "converged_ms":
            # The single flow cannot resolve g over this horizon: halve the steps of the
            # multiple-shooting problem that gave the answer instead.
            return ms_halved_step_change(problem, sto)
        fine2 = solve_switching_times(
            problem, sto.arc_controls, sto.durations, h_max=settings.h_max / 2,
            h_search=settings.h_search, tol=settings.tol, nu=sto.nu,
        )  # fmt: skip
        return abs(fine2.tf - sto.tf) if fine2.success else math.nan

    converged = sto is not None and sto.status in ("converged", "converged_ms")
    if not (settings.check_doubling and converged):
        return pmp_check(), math.nan
    beside = checks if settings.verify_pmp and a.controls else Serial()
    both: tuple[PMPReport | None, tuple[float, float]] = beside.side_by_side(
        pmp_check, partial(timed, doubling)
    )
    pmp, (tf_doubling, seconds) = both
    clock.add("doubling", seconds)
    return pmp, tf_doubling


def _result(
    problem: Problem,
    a: Answer,
    p: Polished,
    starts: Starts,
    local: tuple[dict[str, Any], ...],
    pmp: PMPReport | None,
    tf_doubling: float,
    clock: Stopwatch,
    notes: list[str],
) -> OptimalResult:
    msg = (
        f"{a.status}: tf = {a.tf:.12g} s, structure {signature(a.controls)} "
        f"({len(a.controls)} arcs), second order {p.second.get('verdict')}, "
        f"{len(local)} local optim{'um' if len(local) == 1 else 'a'} found"
    )
    if notes:
        msg += "; " + "; ".join(notes)
    return OptimalResult(
        tf=float(a.tf),
        arc_controls=tuple(float(c) for c in a.controls),
        switch_times=np.asarray(a.switches, dtype=float),
        lam0=np.asarray(a.lam0, dtype=float),
        nu=np.asarray(a.nu, dtype=float),
        trajectory=a.traj,
        pmp=pmp,
        second_order=p.second,
        local_optima=local,
        stage_times=dict(clock.times),
        status=a.status,
        success=a.success,
        message=msg,
        sto=p.sto,
        indirect=p.ind,
        tf_switching_time=p.sto.tf if p.sto is not None else math.nan,
        tf_indirect=p.ind.tf if p.ind is not None else math.nan,
        tf_doubling_change=tf_doubling,
        tf_feedback=starts.tf_feedback,
        tf_direct=starts.tf_direct,
        structure=starts.structure,
        problem=problem,
    )
