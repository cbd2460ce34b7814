"""The main job: feedback law vs direct solution vs true time optimum, per problem.

For each problem :func:`compare_case` runs the whole chain on the same model — the energy law
simulated with exact switches, its Pontryagin check, the direct multiple-shooting solution
warm-started from it, and the refined time-optimal solution with its own PMP and second-order
checks — and answers the research question in one row: how much slower than time-optimal is
the energy law, and does it satisfy the necessary conditions?
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

from .comparison import SUMMARY_COLUMNS, CaseComparison, Comparison, gap_census, pmp_dict
from .interrupts import check_interrupted
from .ocp import OCPResult, solve_min_time
from .optimal import refine
from .parallel import Executor, default_processes, executor_for
from .pmp import verify
from .problem import Problem
from .simulate import simulate

__all__ = [
    "CONSTANT_START_TF_MAX",
    "GRID_SLACK",
    "SUMMARY_COLUMNS",
    "CaseComparison",
    "Comparison",
    "compare_case",
    "compare_cases",
    "gap_census",
    "pmp_dict",
    "run",
]


#: Upper bound on ``tf``, s, of the direct solve from a constant start, used when the feedback
#: law fails and so gives no feasible time: a generous default; a problem's ``[direct]
#: tf_max`` wins.
CONSTANT_START_TF_MAX = 20.0
#: Relative margin by which a direct solution must beat the optimum before the optimal
#: chain runs again from it: more than the grid's own error in ``tf`` (its RK4 flow and the
#: switches inside intervals; Table I case 3's grid optimum lies 4e-5 above the exact one).
GRID_SLACK = 1e-3


def _attempt(stage: str, fn: Callable[[], Any]) -> tuple[Any, str | None, float]:
    """``fn()``, its failure's text (``None`` when it returned) and its wall time, s."""
    start = time.perf_counter()
    try:
        return fn(), None, time.perf_counter() - start
    except Exception as exc:  # recorded as data: the other stages and cases go on
        return None, f"{stage} raised {type(exc).__name__}: {exc}", time.perf_counter() - start


class _Stages:
    """Runs the stages of one case, timing each and recording its failure instead of raising.

    ``KeyboardInterrupt`` is not an ``Exception``: it passes through, so an interrupt stops
    the whole run.
    """

    def __init__(self) -> None:
        self.times: dict[str, float] = {}
        self.failures: list[str] = []

    def run(self, stage: str, fn: Callable[[], Any]) -> Any:
        out, failure, seconds = _attempt(stage, fn)
        self.times[stage] = self.times.get(stage, 0.0) + seconds
        if failure is not None:
            self.failures.append(failure)
        check_interrupted()  # a solver inside the stage may have swallowed Ctrl-C
        return out

    def side_by_side(
        self,
        executor: Executor,
        here: tuple[str, Callable[[], Any]],
        there: tuple[str, Callable[[], Any]],
    ) -> tuple[Any, Any]:
        """Two independent stages at once, ``there`` in a forked child (see
        :meth:`~acrobot_ocp.parallel.Serial.side_by_side`): the results, times and failures
        are those of ``run(*there)`` then ``run(*here)``."""
        there_stage = there[0]
        before = len(self.failures)
        self.times.setdefault(there_stage, 0.0)  # listed first, as if run first
        # The child's failure comes back as data and is recorded here, in stage order.
        both: tuple[Any, tuple[Any, str | None, float]] = executor.side_by_side(
            lambda: self.run(*here), partial(_attempt, *there)
        )
        here_out, (there_out, failure, seconds) = both
        self.times[there_stage] += seconds
        if failure is not None:
            self.failures.insert(before, failure)
        check_interrupted()  # the check, run here when no child could, may have swallowed it
        return here_out, there_out


def _direct_without_feedback(problem: Problem, N: int) -> OCPResult:
    """The direct problem from a constant start, for a case the feedback law cannot finish:
    the problem is well posed without it, only the warm start and the bound on tf are lost."""
    settings = {k: dict(v) for k, v in problem.settings.items()}
    direct = settings.setdefault("direct", {})
    tf_max = float(direct.get("tf_max", CONSTANT_START_TF_MAX))
    direct["warm_start"] = "constant"
    return solve_min_time(problem.replace(settings=settings), None, N=N, tf_max=tf_max)


def _retry_direct(
    problem: Problem, stages: _Stages, feedback: Any, direct: Any, optimal: Any, N: int
) -> tuple[Any, list[str]]:
    """Re-solve a failed direct NLP from the optimal solution, on a grid with a node on each
    of its switches: the warm start is then a grid trajectory up to RK4's error, next to the
    grid's own optimum. That optimum lies above the exact tf, hence the bound with slack. If
    the retry fails too, it runs once more on twice its grid.

    Notes
    -----
    On a uniform grid a trajectory sampled on the grid (the optimal one, or the feedback
    law's) is not a grid trajectory: the interval that holds a switch carries the mean
    control. On weak-map point 44 (9.2 s, N = 110) the grid flow from ``z0`` under those
    controls ends 0.7 of the state scale from the warm start, and from it IPOPT reports
    local infeasibility even inside a box of 0.1 around it; on the grid with a node on each
    switch the drift is 4e-3.
    """
    failed = direct.message if direct is not None else "no direct solution"
    tf_max = 1.1 * float(optimal.tf)
    if feedback is not None and feedback.success:
        tf_max = max(float(feedback.tf), tf_max)
    n_failures = len(stages.failures)
    grid, retry, tried = N, None, []
    for _ in range(2):
        retry = stages.run(
            "direct",
            partial(
                solve_min_time,
                problem,
                guess=optimal.trajectory,
                N=grid,
                tf_max=tf_max,
                align_switches=True,
            ),
        )
        if retry is None or retry.success:
            break
        tried.append(f"N={retry.N}: {retry.message}")
        grid = 2 * retry.N
    notes = [f.replace("direct raised", "direct retry from the optimal solution raised")
             for f in stages.failures[n_failures:]]  # fmt: skip
    del stages.failures[n_failures:]
    if retry is not None and retry.success:
        notes.append(f"direct: solved from the optimal solution (from the feedback: {failed})")
        if feedback is not None and feedback.success and retry.tf > feedback.tf:
            notes.append(f"the grid's optimum ({retry.tf:.6g} s) is slower than the feedback law")
        return retry, notes
    if tried:
        notes.append(f"direct retry from the optimal solution failed too: {'; '.join(tried)}")
    return direct, notes


def _refine_again(
    problem: Problem,
    stages: _Stages,
    feedback: Any,
    direct: Any,
    optimal: Any,
    seed: int,
    notes: list[str],
) -> Any:
    """The optimal chain once more, from a retried direct solution faster than its optimum.

    A grid trajectory is an admissible control, so a direct solution below the optimum's
    time (by more than the grid's integration error) shows that optimum to be a worse local
    one; its structure is then the better start. The new optimum is kept when it is faster
    (``notes`` says so); when it is not, the case is not ``ok`` (a failure of ``stages``).
    """
    if direct is None or not direct.success or direct.tf >= optimal.tf * (1.0 - GRID_SLACK):
        return optimal
    fb = feedback if feedback is not None and feedback.success else None
    again = stages.run("optimal", lambda: refine(problem, direct, feedback=fb, seed=seed))
    if again is not None and again.success and again.tf < optimal.tf:
        notes.append(
            f"optimal: refined again from the retried direct solution ({direct.tf:.6g} s), "
            f"which beat the first optimum ({optimal.tf:.10g} s)"
        )
        return again
    stages.failures.append(
        f"optimal: the retried direct solution ({direct.tf:.6g} s) beats the optimum found "
        f"({optimal.tf:.10g} s), and the chain from it found no faster one"
    )
    return optimal


def compare_case(problem: Problem, *, N: int | None = None, seed: int = 0) -> CaseComparison:
    """Run feedback → PMP check → direct → optimal on one problem.

    Parameters
    ----------
    problem : Problem
    N : int, optional
        Intervals of the direct method (default: the problem's ``[direct] N`` or 100).
    seed : int
        Seed of the multi-start search of the optimal module (deterministic for a seed).

    Returns
    -------
    CaseComparison
        Solver failures, and exceptions raised by a stage, are recorded in
        ``status``/``message`` (and in each stage's result), never raised. A stage that
        raised leaves ``None`` in its field. When the feedback law does not reach the
        surface, the direct and optimal problems, which are well posed without it, are still
        attempted: the direct one from a constant start (see :data:`CONSTANT_START_TF_MAX`).
        A direct solve that fails from the feedback start is retried from the optimal
        solution; a retried solution faster than the optimum starts the optimal chain again
        (see :data:`GRID_SLACK`).
    """
    return _last_stages(_first_stages(problem, N), problem, seed)


@dataclass
class _FirstStages:
    """What the optimal chain of a case starts from: the feedback law, its PMP check and the
    direct solution, with their times and failures."""

    N: int
    stages: _Stages
    feedback: Any
    feedback_pmp: Any
    direct: Any


def _first_stages(problem: Problem, N: int | None) -> _FirstStages:
    """The feedback law, then its PMP check beside the direct solve (see :func:`compare_case`)."""
    if N is None:
        N = int(problem.section("direct").get("N", 100))
    stages = _Stages()
    feedback = stages.run("feedback", lambda: simulate(problem).energy_phase())
    fb_ok = feedback is not None and feedback.success
    if fb_ok:
        solve_direct = partial(solve_min_time, problem, guess=feedback, N=N)
    else:
        solve_direct = partial(_direct_without_feedback, problem, N)
    feedback_pmp = None
    if feedback is None:
        direct = stages.run("direct", solve_direct)
    else:
        # The energy law's Pontryagin check and the direct solve only share the feedback
        # trajectory: the check runs beside the solve (a single-threaded IPOPT).
        direct, feedback_pmp = stages.side_by_side(
            executor_for(default_processes()),
            ("direct", solve_direct),
            ("feedback_pmp", partial(verify, problem, feedback)),
        )
    return _FirstStages(N, stages, feedback, feedback_pmp, direct)


def _last_stages(first: _FirstStages, problem: Problem, seed: int) -> CaseComparison:
    """The optimal chain from the first stages of ``problem``, the direct retry, and the
    comparison (of this very ``problem``: the first stages may come pickled from a child)."""
    N, stages, feedback, direct = first.N, first.stages, first.feedback, first.direct
    fb_ok = feedback is not None and feedback.success
    optimal = stages.run(
        "optimal",
        lambda: refine(problem, direct, feedback=feedback if fb_ok else None, seed=seed),
    )
    notes: list[str] = []
    direct_ok = direct is not None and direct.success
    if not direct_ok and optimal is not None and optimal.success and optimal.trajectory is not None:
        direct, notes = _retry_direct(problem, stages, feedback, direct, optimal, N)
        optimal = _refine_again(problem, stages, feedback, direct, optimal, seed, notes)
    problems = list(stages.failures)
    for stage, result in (("feedback", feedback), ("direct", direct), ("optimal", optimal)):
        if result is not None and not result.success:
            problems.append(f"{stage}: {result.message}")
    return CaseComparison(
        problem=problem,
        feedback=feedback,
        feedback_pmp=first.feedback_pmp,
        direct=direct,
        optimal=optimal,
        stage_times=stages.times,
        status="ok" if not problems else "partial",
        message="; ".join(problems + notes),
    )


def compare_cases(
    problems: Sequence[Problem], *, N: int | None = None, seed: int = 0
) -> Iterator[CaseComparison]:
    """:func:`compare_case` on every problem, in order, each comparison yielded as it ends.

    Parameters
    ----------
    problems : sequence of Problem
    N, seed
        As for :func:`compare_case`.

    Yields
    ------
    CaseComparison
        The comparisons of :func:`compare_case` on each problem in turn, the same numbers.

    Notes
    -----
    While the optimal chain of one problem runs, and while the caller handles its
    comparison, the stages of the next problem that come before its own optimal chain (the
    feedback law, its PMP check, the direct solve) run in a forked child at the lowest
    priority (where :func:`~acrobot_ocp.parallel.default_processes` allows more than one):
    on the time a core of the optimal chain leaves idle. Their ``stage_times`` are then the
    child's wall times, longer than their CPU times. An interrupt, or closing the iterator,
    stops the child.
    """
    problems = list(problems)
    if not problems:
        return
    executor = executor_for(default_processes())
    first = _first_stages(problems[0], N)
    for problem, upcoming in itertools.pairwise(problems):
        with executor.beside(partial(_first_stages, upcoming, N), idle_only=True) as later:
            yield _last_stages(first, problem, seed)
            first = later.result()
    yield _last_stages(first, problems[-1], seed)


def run(
    problems: Iterable[Problem],
    *,
    N: int | None = None,
    seed: int = 0,
    on_case: Callable[[CaseComparison], None] | None = None,
) -> Comparison:
    """:func:`compare_cases` on every problem; ``on_case`` is called as each one finishes.

    An interrupt recorded by :func:`acrobot_ocp.interrupts.catch_interrupts` stops the run
    between two cases, even if a solver swallowed it.
    """
    cases = []
    check_interrupted()
    for case in compare_cases(list(problems), N=N, seed=seed):
        check_interrupted()
        if on_case is not None:
            on_case(case)
        cases.append(case)
    return Comparison(tuple(cases))
