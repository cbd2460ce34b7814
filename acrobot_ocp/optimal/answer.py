"""The answer of the optimal chain and its status: the polished optimum, else the fastest
feasible candidate the run holds.

:func:`choose_answer` takes the indirect solution where it converged (``"optimal"`` or
``"extremal"`` by the second-order verdict), else the switching-time one (``"unverified"``).
When that is no successful answer faster than the feedback law, the result is the fastest
feasible candidate: the unverified switching-time solution, the direct solution re-integrated
and verified (:func:`fallback_direct`, ``"fallback_direct"``) or the feedback arcs
(``"fallback_feedback"``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..external import ExternalControl
from ..problem import Problem
from ..referee import verify_control
from ..terminal import terminal_constraint
from .indirect import costate_from_multiplier
from .result import IndirectSolution, OptimalTrajectory, SwitchingTimeSolution
from .starts import Starts

__all__ = ["DIRECT_MARGIN", "Answer", "Polished", "choose_answer", "fallback_direct"]


@dataclass
class Polished:
    """The best optimum polished: the last attempt's solutions and checks."""

    sto: SwitchingTimeSolution | None = None
    ind: IndirectSolution | None = None
    traj: OptimalTrajectory | None = None
    second: dict[str, Any] = field(
        default_factory=lambda: {"verdict": "not_run", "min_eigenvalue": math.nan}
    )
    best: dict[str, Any] | None = None  # the archive's entry polished last


@dataclass
class Answer:
    """The solution returned and its status."""

    tf: float
    controls: tuple[float, ...]
    switches: np.ndarray
    lam0: np.ndarray
    nu: np.ndarray
    traj: OptimalTrajectory | None
    status: str
    success: bool


def choose_answer(
    problem: Problem, p: Polished, starts: Starts, notes: list[str], direct: Any = None
) -> Answer:
    """The indirect solution where it converged (else the switching-time one) and its status;
    should the refinement not give a successful answer faster than the feedback law, the
    fastest feasible candidate the run holds instead (:func:`fallback_direct`)."""
    nx = int(problem.model.nx)
    sto, ind = p.sto, p.ind
    if sto is None or not sto.success:
        out = Answer(math.nan, (), np.zeros(0), np.full(nx, math.nan), np.zeros(0), p.traj,
                      "failed", False)  # fmt: skip
    elif ind is not None and ind.success:
        verdict = p.second["verdict"]
        status = "optimal" if verdict == "strict_local_minimum" else "extremal"
        out = Answer(ind.tf, sto.arc_controls, ind.switch_times, ind.lam0, ind.nu, p.traj,
                      status, True)  # fmt: skip
    else:
        lam0 = costate_from_multiplier(problem, sto)[0]
        out = Answer(sto.tf, sto.arc_controls, sto.switch_times, lam0, sto.nu, p.traj,
                      "unverified", False)  # fmt: skip
        notes.append(f"indirect shooting: {ind.message if ind else 'not run'}")
    tf_fb = starts.tf_feedback
    if out.success and not (math.isfinite(tf_fb) and out.tf > tf_fb + 1e-9):
        return out
    if out.status == "failed":
        why = "no switching-time solution"
    elif out.success:
        why = f"its best, {out.tf:.10g} s, is slower than the feedback law's {tf_fb:.10g} s"
    else:
        why = f"indirect shooting did not converge (switching-time tf = {out.tf:.10g} s)"
    # Candidates (tf, preference on a tie, answer, what it is): only feasible ones.
    candidates: list[tuple[float, int, Answer, str]] = []
    if out.status == "unverified" and not out.tf > tf_fb + 1e-9:
        candidates.append((out.tf, 0, out, "the unverified switching-time solution"))
    fb = starts.feedback
    if fb is not None and math.isfinite(tf_fb):
        out_fb = Answer(tf_fb, fb.arc_controls, fb.switch_times, np.full(nx, math.nan),
                         np.zeros(0), None, "fallback_feedback", False)  # fmt: skip
        candidates.append((tf_fb, 2, out_fb, "the feedback arcs"))
    verified, note = fallback_direct(problem, direct)
    if verified is not None:
        candidates.append((verified.tf, 1, verified, "the direct solution re-integrated"))
        if fb is not None and math.isfinite(tf_fb) and verified.tf >= tf_fb:
            note = f"the direct solution re-integrated arrives later, at {verified.tf:.10g} s"
    if not candidates:
        notes.append(f"refinement failed: {why}; {note}")
        return out
    tf, _, chosen, what = min(candidates, key=lambda c: (c[0], c[1]))
    if chosen is not out:
        notes.append(f"refinement failed: {why}; returning {what}: tf = {tf:.10g} s ({note})")
    return chosen


#: Relative horizon beyond the direct solution's own ``tf`` over which its control (the last
#: interval's value held) is re-integrated: the accurate arrival on the surface lies after the
#: grid's ``tf`` by the grid's integration error.
DIRECT_MARGIN = 0.02


def fallback_direct(problem: Problem, direct: Any) -> tuple[Answer | None, str]:
    """The direct solution as an answer (``"fallback_direct"``), its control re-integrated
    accurately by :func:`~acrobot_ocp.referee.verify_control` and its ``tf`` the verified
    first arrival on the target; ``None`` and why when it does not reach the target.

    Interval controls within ``1e-6 beta`` of a bound are set on it (a solver meets its bounds
    to its tolerance) and equal neighbours merged; the control verified is the one returned.
    For a scalar surface the last value is held ``DIRECT_MARGIN tf`` beyond the grid's
    ``tf``; a vector target must be met at the grid's ``tf``.
    """
    if direct is None:
        return None, "no direct solution to fall back on"
    nx, beta = int(problem.model.nx), float(problem.beta)
    try:
        t = np.asarray(direct.t_nodes, dtype=float).reshape(-1)
        u = np.clip(np.asarray(direct.u, dtype=float).reshape(-1), -beta, beta)
        tf_d = float(direct.tf)
        u[np.abs(u - beta) <= 1e-6 * beta] = beta
        u[np.abs(u + beta) <= 1e-6 * beta] = -beta
        keep = np.concatenate([[True], u[1:] != u[:-1]])  # the first interval of each arc
        bounds, values = t[:-1][keep], u[keep]
        scalar = terminal_constraint(problem.model, problem.eps)[1] == 1
        horizon = tf_d * (1.0 + DIRECT_MARGIN) if scalar else tf_d
        control = ExternalControl(
            "arcs", np.append(bounds, horizon), values, source="the direct solution"
        )
    except (AttributeError, TypeError, ValueError) as exc:
        return None, f"the direct solution is unusable ({' '.join(str(exc).split())})"
    check = verify_control(problem, control)
    if not check.verified:
        return None, f"the direct solution re-integrated: {check.status}"
    tf = float(check.tf_verified)
    used = bounds < tf
    controls = tuple(float(v) for v in values[used])
    answer = Answer(tf, controls, bounds[used][1:], np.full(nx, math.nan), np.zeros(0), None,
                     "fallback_direct", False)  # fmt: skip
    solver = getattr(direct, "status", "")
    return answer, f"the direct grid's tf: {tf_d:.10g} s" + (f", {solver}" if solver else "")
