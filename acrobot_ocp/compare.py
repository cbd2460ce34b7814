"""The main job: feedback law vs direct solution vs true time optimum, per problem.

For each problem :func:`compare_case` runs the whole chain on the same model — the energy law
simulated with exact switches, its Pontryagin check, the direct multiple-shooting solution
warm-started from it, and the refined time-optimal solution with its own PMP and second-order
checks — and answers the research question in one row: how much slower than time-optimal is
the energy law, and does it satisfy the necessary conditions?
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from tabulate import tabulate

from .interrupts import check_interrupted
from .io import to_plain
from .ocp import OCPResult, solve_min_time
from .optimal import OptimalResult, refine
from .parallel import Executor, default_processes, executor_for
from .pmp import PMPReport, verify
from .problem import Problem
from .simulate import Trajectory, simulate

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

#: Keys of :meth:`CaseComparison.summary`, in order (the columns of a sweep's CSV table).
SUMMARY_COLUMNS: tuple[str, ...] = (
    "name",
    "z1",
    "z2",
    "z3",
    "z4",
    "beta",
    "eps",
    "tf_feedback",
    "switches_feedback",
    "tf_direct",
    "direct_success",
    "tf_optimal",
    "switches_optimal",
    "gap_percent",
    "pmp_feedback_satisfied",
    "pmp_feedback_residual",
    "pmp_optimal_residual",
    "second_order",
    "optimal_status",
    "status",
    "message",
)


def _fmt_times(times: Sequence[float] | np.ndarray, digits: int = 4) -> str:
    return "[" + ", ".join(f"{t:.{digits}f}" for t in times) + "]"


def _fmt_float(x: float, spec: str) -> str:
    return format(x, spec) if math.isfinite(x) else "-"


def _fmt_gap(gap: float, status: str) -> str:
    if math.isfinite(gap):
        return f"{gap:.3f}"
    return "-" if status == "optimal" else f"- ({status})"


def gap_census(statuses: Sequence[str | None], gaps: Sequence[float], unit: str = "points") -> str:
    """How many of the points have a gap, the others counted apart by optimal status.

    Parameters
    ----------
    statuses : sequence of str or None
        The optimal status of each point (``None``: no result, e.g. an error row).
    gaps : sequence of float
        Their ``gap_percent`` (NaN where there is none).
    unit : str
        What the points are, for the text.

    Returns
    -------
    str
        ``"gap: 14 of 16 points; 2 without a gap (fallback_direct 1, failed 1)"``; an
        ``"optimal"`` point without a gap (the feedback law found no time) is counted as
        ``"optimal, no feedback time"``.
    """
    tally: dict[str, int] = {}
    have = 0
    for status, gap in zip(statuses, gaps, strict=True):
        if isinstance(gap, (int, float)) and math.isfinite(gap):
            have += 1
            continue
        key = "no result" if status in (None, "") else str(status)
        key = "optimal, no feedback time" if key == "optimal" else key
        tally[key] = tally.get(key, 0) + 1
    text = f"gap: {have} of {len(gaps)} {unit}"
    if tally:
        counts = ", ".join(f"{k} {n}" for k, n in sorted(tally.items()))
        text += f"; {len(gaps) - have} without a gap ({counts})"
    return text


def _fmt_z0(z0: np.ndarray) -> str:
    def one(x: float) -> str:
        for k, name in ((1.0, "pi"), (-1.0, "-pi"), (0.5, "pi/2"), (-0.5, "-pi/2")):
            if abs(x - k * math.pi) < 1e-12:
                return name
        return f"{x:g}"

    return "(" + ", ".join(one(float(x)) for x in z0) + ")"


@dataclass(frozen=True, eq=False)
class CaseComparison:
    """Feedback, direct and optimal solutions of one problem, with their verdicts.

    Attributes
    ----------
    problem : Problem
    feedback : Trajectory
        The energy law's energy phase (ends on ``S = 0`` at ``feedback.tf``).
    feedback_pmp : PMPReport
        Pontryagin check of the energy law.
    direct : OCPResult
        Multiple-shooting solution warm-started from the feedback trajectory -- or, when that
        fails, from the optimal solution (``message`` says so).
    optimal : OptimalResult
        The refined time-optimal solution (best of the local optima found).
    stage_times : dict of str to float
        Wall time of each stage, s.
    status, message : str
        ``"ok"`` when every stage succeeded, otherwise which stage failed and why.
    """

    problem: Problem
    feedback: Trajectory | None
    feedback_pmp: PMPReport | None
    direct: OCPResult | None
    optimal: OptimalResult | None
    stage_times: dict[str, float] = field(default_factory=dict)
    status: str = "ok"
    message: str = ""

    @property
    def success(self) -> bool:
        return self.status == "ok"

    @property
    def optimal_status(self) -> str:
        """The optimal result's status (see :class:`~acrobot_ocp.optimal.OptimalResult`),
        ``"not_run"`` when the stage produced none."""
        return str(self.optimal.status) if self.optimal is not None else "not_run"

    @property
    def gap_percent(self) -> float:
        """``100 (tf_feedback - tf_optimal) / tf_optimal``, NaN when either is missing or the
        optimal status is not ``"optimal"`` (a verified strict local minimum): where the
        optimum was not found there is no gap to report."""
        tf_fb, tf_opt = _tf(self.feedback), _tf(self.optimal)
        if self.optimal_status != "optimal":
            return math.nan
        if not (math.isfinite(tf_fb) and math.isfinite(tf_opt)) or tf_opt == 0.0:
            return math.nan
        return 100.0 * (tf_fb - tf_opt) / tf_opt

    def summary(self) -> dict[str, Any]:
        """A flat record of scalars, keyed by :data:`SUMMARY_COLUMNS` (a row of a sweep's CSV);
        NaN (or ``"n/a"``) for a stage that produced no result."""
        p = self.problem
        fb, fb_pmp, direct, opt = self.feedback, self.feedback_pmp, self.direct, self.optimal
        so = (opt.second_order if opt is not None else None) or {}
        opt_pmp = opt.pmp if opt is not None else None
        return {
            "name": p.name,
            "z1": float(p.z0[0]),
            "z2": float(p.z0[1]),
            "z3": float(p.z0[2]),
            "z4": float(p.z0[3]),
            "beta": p.beta,
            "eps": p.eps,
            "tf_feedback": _tf(fb),
            "switches_feedback": len(fb.switch_times) if fb is not None else 0,
            "tf_direct": _tf(direct),
            "direct_success": bool(direct is not None and direct.success),
            "tf_optimal": _tf(opt),
            "switches_optimal": len(opt.switch_times) if opt is not None else 0,
            "gap_percent": float(self.gap_percent),
            "pmp_feedback_satisfied": bool(fb_pmp is not None and fb_pmp.satisfied),
            "pmp_feedback_residual": float(fb_pmp.max_residual) if fb_pmp is not None else math.nan,
            "pmp_optimal_residual": float(opt_pmp.max_residual)
            if opt_pmp is not None
            else math.nan,
            "second_order": str(so.get("verdict", "n/a")),
            "optimal_status": self.optimal_status,
            "status": self.status,
            "message": self.message,
        }

    def to_dict(self) -> dict[str, Any]:
        """The design's JSON schema: problem, feedback, direct, optimal, gap_percent; a stage
        without a result is ``null``, and so is a number that is not one (``gap_percent``
        without an optimum: strict JSON has no NaN)."""
        fb = self.feedback
        feedback = None
        if fb is not None:
            feedback = {
                "tf": float(fb.tf),
                "switch_times": np.asarray(fb.switch_times).tolist(),
                "reason": fb.reason,
                "pmp": pmp_dict(self.feedback_pmp),
            }
        return to_plain(
            {
                "problem": self.problem.to_dict(),
                "feedback": feedback,
                "direct": self.direct.to_dict() if self.direct is not None else None,
                "optimal": self.optimal.to_dict() if self.optimal is not None else None,
                "gap_percent": float(self.gap_percent),
                "stage_times": dict(self.stage_times),
                "status": self.status,
                "message": self.message,
            }
        )

    def plot(self, fig: Any = None) -> Any:
        """Feedback vs direct vs optimal: states, controls and switching functions."""
        from .plots import plot_comparison

        return plot_comparison(self, fig=fig)


def _tf(result: Any) -> float:
    """A stage's final time, NaN when it produced no result."""
    return float(result.tf) if result is not None else math.nan


def pmp_dict(report: PMPReport | None) -> dict[str, Any] | None:
    """A PMP report for the JSON. Its ``status`` says which checks could run, not whether
    they passed (that is ``satisfied``), so it is written as ``checks``: ``"complete"`` when
    all ran, else why some could not (``"no_switching"``, ``"not_bang_bang"``, ...)."""
    if report is None:
        return None
    out = report.to_dict(samples=False)
    status = out.pop("status", None)
    out["checks"] = "complete" if status == "ok" else status
    return out


@dataclass(frozen=True, eq=False)
class Comparison:
    """The comparison over a list of problems."""

    cases: tuple[CaseComparison, ...]

    @property
    def success(self) -> bool:
        return all(c.success for c in self.cases)

    def rows(self) -> list[list[Any]]:
        out = []
        for c in self.cases:
            s = c.summary()
            verdict = "yes" if s["pmp_feedback_satisfied"] else "no"
            fb_ok = c.feedback is not None and c.feedback.success
            out.append(
                [
                    c.problem.name,
                    _fmt_z0(c.problem.z0),
                    f"{s['tf_feedback']:.6f} ({s['switches_feedback']})" if fb_ok else "failed",
                    _fmt_float(s["tf_direct"], ".6f"),
                    _fmt_float(s["tf_optimal"], ".10f"),
                    _fmt_times(c.optimal.switch_times) if c.optimal is not None else "-",
                    _fmt_gap(s["gap_percent"], s["optimal_status"]),
                    f"{verdict} ({s['pmp_feedback_residual']:.2g})"
                    if c.feedback_pmp is not None
                    else "-",
                    _fmt_float(s["pmp_optimal_residual"], ".1e"),
                    s["second_order"],
                ]
            )
        return out

    HEADERS = (
        "case",
        "z0",
        "feedback tf (p)",
        "direct tf",
        "optimal tf",
        "optimal switch times",
        "gap %",
        "feedback PMP (violation)",
        "optimal PMP residual",
        "second order",
    )

    def table(self, tablefmt: str = "github") -> str:
        """One row per case (Markdown by default)."""
        return tabulate(self.rows(), headers=self.HEADERS, tablefmt=tablefmt, disable_numparse=True)

    def gap_summary(self) -> str:
        """How many cases have a gap, and why the others have none (see :func:`gap_census`)."""
        return gap_census(
            [c.optimal_status for c in self.cases], [c.gap_percent for c in self.cases], "cases"
        )

    def to_dict(self) -> dict[str, Any]:
        return {"cases": [c.to_dict() for c in self.cases], "success": self.success}

    def save_figures(self, directory: str | Path, fmt: str = "png") -> list[Path]:
        """One comparison figure per case, ``<case>_compare.<fmt>`` (png, pdf or svg); cases
        without a feedback or an optimal trajectory have no figure."""
        import matplotlib.pyplot as plt

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        paths = []
        for c in self.cases:
            if c.feedback is None or c.optimal is None or c.optimal.trajectory is None:
                continue
            fig = c.plot()
            path = directory / f"{c.problem.name}_compare.{fmt}"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            paths.append(path)
        return paths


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
    """Re-solve a failed direct NLP from the optimal solution, which starts IPOPT next to the
    grid's own optimum (the feedback start lies outside IPOPT's reach on 20 of the gap map's
    400 points). That optimum lies above the exact tf (switches fall inside intervals), hence
    the bound with slack. If that fails too, the retry runs once more on twice its grid.

    Notes
    -----
    On a long horizon a trajectory sampled on the grid (the optimal one, or the feedback
    law's) is not a grid trajectory: the interval that holds a switch carries the mean
    control, and RK4 errs by about as much. On weak-map point 44 (9.2 s, N = 110) that
    defect is 7e-4 of the state scale, the chaotic flow amplifies it to 1 over the horizon,
    and from the feedback start IPOPT reports local infeasibility even inside a box of 0.1
    around it. Twice the intervals cut the defect to 9e-5; on the weak map the finer retry
    solved two of five failed retries.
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
            partial(solve_min_time, problem, guess=optimal.trajectory, N=grid, tf_max=tf_max),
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
