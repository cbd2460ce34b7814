"""What a comparison of feedback law, direct solution and time optimum holds and shows.

:class:`CaseComparison` is one problem's answer (its row of a table and of a sweep's CSV,
its JSON and its figure); :class:`Comparison` is a suite's. :func:`gap_census` counts the
points that have a gap. The pipeline that computes them is :mod:`acrobot_ocp.compare`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tabulate import tabulate

from .io import to_plain
from .ocp import OCPResult
from .optimal import OptimalResult
from .pmp import PMPReport
from .problem import Problem
from .simulate import Trajectory

__all__ = [
    "SUMMARY_COLUMNS",
    "CaseComparison",
    "Comparison",
    "gap_census",
    "pmp_dict",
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
