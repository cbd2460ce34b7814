"""The main job: feedback law vs direct solution vs true time optimum, per problem.

For each problem :func:`compare_case` runs the whole chain on the same model — the energy law
simulated with exact switches, its Pontryagin check, the direct multiple-shooting solution
warm-started from it, and the refined time-optimal solution with its own PMP and second-order
checks — and answers the research question in one row: how much slower than time-optimal is
the energy law, and does it satisfy the necessary conditions?
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tabulate import tabulate

from .ocp import OCPResult, solve_min_time
from .optimal import OptimalResult, refine
from .pmp import PMPReport, verify
from .problem import Problem
from .simulate import Trajectory, simulate

__all__ = ["SUMMARY_COLUMNS", "CaseComparison", "Comparison", "compare_case", "run"]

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
    "status",
    "message",
)


def _fmt_times(times: Sequence[float], digits: int = 4) -> str:
    return "[" + ", ".join(f"{t:.{digits}f}" for t in times) + "]"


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
    feedback: Trajectory
    feedback_pmp: PMPReport
    direct: OCPResult
    optimal: OptimalResult
    stage_times: dict[str, float] = field(default_factory=dict)
    status: str = "ok"
    message: str = ""

    @property
    def success(self) -> bool:
        return self.status == "ok"

    @property
    def gap_percent(self) -> float:
        """``100 (tf_feedback - tf_optimal) / tf_optimal``."""
        return 100.0 * (self.feedback.tf - self.optimal.tf) / self.optimal.tf

    def summary(self) -> dict[str, Any]:
        """A flat record of scalars, keyed by :data:`SUMMARY_COLUMNS` (a row of a sweep's CSV)."""
        p = self.problem
        so = self.optimal.second_order or {}
        opt_pmp = self.optimal.pmp
        return {
            "name": p.name,
            "z1": float(p.z0[0]),
            "z2": float(p.z0[1]),
            "z3": float(p.z0[2]),
            "z4": float(p.z0[3]),
            "beta": p.beta,
            "eps": p.eps,
            "tf_feedback": float(self.feedback.tf),
            "switches_feedback": len(self.feedback.switch_times),
            "tf_direct": float(self.direct.tf),
            "direct_success": bool(self.direct.success),
            "tf_optimal": float(self.optimal.tf),
            "switches_optimal": len(self.optimal.switch_times),
            "gap_percent": float(self.gap_percent),
            "pmp_feedback_satisfied": bool(self.feedback_pmp.satisfied),
            "pmp_feedback_residual": float(self.feedback_pmp.max_residual),
            "pmp_optimal_residual": float(opt_pmp.max_residual)
            if opt_pmp is not None
            else math.nan,
            "second_order": str(so.get("verdict", "n/a")),
            "status": self.status,
            "message": self.message,
        }

    def to_dict(self) -> dict[str, Any]:
        """The design's JSON schema: problem, feedback, direct, optimal, gap_percent."""
        return {
            "problem": self.problem.to_dict(),
            "feedback": {
                "tf": float(self.feedback.tf),
                "switch_times": np.asarray(self.feedback.switch_times).tolist(),
                "reason": self.feedback.reason,
                "pmp": self.feedback_pmp.to_dict(samples=False),
            },
            "direct": self.direct.to_dict(),
            "optimal": self.optimal.to_dict(),
            "gap_percent": float(self.gap_percent),
            "stage_times": dict(self.stage_times),
            "status": self.status,
            "message": self.message,
        }

    def plot(self, fig: Any = None) -> Any:
        """Feedback vs optimal: states, controls and switching functions."""
        from .plots import plot_comparison

        return plot_comparison(self, fig=fig)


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
            so = c.optimal.second_order or {}
            verdict = "yes" if s["pmp_feedback_satisfied"] else "no"
            out.append(
                [
                    c.problem.name,
                    _fmt_z0(c.problem.z0),
                    f"{s['tf_feedback']:.6f} ({s['switches_feedback']})",
                    f"{s['tf_direct']:.6f}",
                    f"{s['tf_optimal']:.10f}",
                    _fmt_times(c.optimal.switch_times),
                    f"{s['gap_percent']:.3f}",
                    f"{verdict} ({s['pmp_feedback_residual']:.2g})",
                    f"{s['pmp_optimal_residual']:.1e}",
                    f"{so.get('verdict', 'n/a')}",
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

    def to_dict(self) -> dict[str, Any]:
        return {"cases": [c.to_dict() for c in self.cases], "success": self.success}

    def save_figures(self, directory: str | Path) -> list[Path]:
        """One comparison figure per case, ``<case>_compare.png``."""
        import matplotlib.pyplot as plt

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        paths = []
        for c in self.cases:
            fig = c.plot()
            path = directory / f"{c.problem.name}_compare.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            paths.append(path)
        return paths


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
        Solver failures are recorded in ``status``/``message`` (and in each stage's result),
        never raised.
    """
    if N is None:
        N = int(problem.section("direct").get("N", 100))
    times: dict[str, float] = {}

    def timed(stage: str, fn: Callable[[], Any]) -> Any:
        start = time.perf_counter()
        out = fn()
        times[stage] = time.perf_counter() - start
        return out

    feedback = timed("feedback", lambda: simulate(problem).energy_phase())
    feedback_pmp = timed("feedback_pmp", lambda: verify(problem, feedback))
    direct = timed("direct", lambda: solve_min_time(problem, guess=feedback, N=N))
    optimal = timed("optimal", lambda: refine(problem, direct, feedback=feedback, seed=seed))
    problems, notes = [], []
    if not direct.success and optimal.success and optimal.trajectory is not None:
        # The feedback start can lie outside IPOPT's reach (20 of the gap map's 400 points);
        # the optimal solution starts IPOPT next to the grid's own optimum. That optimum lies
        # above the exact tf (switches fall inside intervals), hence the bound with slack.
        failed = direct.message
        tf_max = max(float(feedback.tf), 1.1 * float(optimal.tf))
        start = time.perf_counter()
        try:
            retry = solve_min_time(problem, guess=optimal.trajectory, N=N, tf_max=tf_max)
        except (ValueError, RuntimeError) as exc:  # keep the work done: report, don't raise
            retry = None
            notes.append(f"direct retry from the optimal solution raised: {exc}")
        times["direct"] += time.perf_counter() - start
        if retry is not None and retry.success:
            direct = retry
            notes.append(f"direct: solved from the optimal solution (from the feedback: {failed})")
            if direct.tf > feedback.tf:
                notes.append(
                    f"the grid's optimum ({direct.tf:.6g} s) is slower than the feedback law"
                )
        elif retry is not None:
            notes.append(f"direct retry from the optimal solution failed too: {retry.message}")
    if not feedback.success:
        problems.append(f"feedback: {feedback.message}")
    if not direct.success:
        problems.append(f"direct: {direct.message}")
    if not optimal.success:
        problems.append(f"optimal: {optimal.message}")
    return CaseComparison(
        problem=problem,
        feedback=feedback,
        feedback_pmp=feedback_pmp,
        direct=direct,
        optimal=optimal,
        stage_times=times,
        status="ok" if not problems else "partial",
        message="; ".join(problems + notes),
    )


def run(
    problems: Iterable[Problem],
    *,
    N: int | None = None,
    seed: int = 0,
    on_case: Callable[[CaseComparison], None] | None = None,
) -> Comparison:
    """:func:`compare_case` on every problem; ``on_case`` is called as each one finishes."""
    cases = []
    for problem in problems:
        case = compare_case(problem, N=N, seed=seed)
        if on_case is not None:
            on_case(case)
        cases.append(case)
    return Comparison(tuple(cases))
