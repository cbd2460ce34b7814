"""The starts of the optimal search, gathered from the other stages of the pipeline.

This is the one place where the optimal chain reaches the other solvers: the feedback law's
trajectory (simulated when not given) and its arcs, the structures of direct solutions
(solved here on extra grids when asked), the earliest distinct extremals of a sampled field
and, without any of them, the two one-switch structures. The search itself
(:mod:`~acrobot_ocp.optimal.search`) takes the starts as data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..extremals import sample_field
from ..ocp import solve_min_time
from ..parallel import Executor
from ..problem import Problem
from ..simulation import simulate
from ..structure import SwitchingStructure, detect_structure, structure_from_trajectory
from ..terminal import terminal_constraint
from .search import Start
from .timing import Stopwatch

if TYPE_CHECKING:
    from ..options import RefineOptions

__all__ = ["FIELD_HORIZON", "Starts", "collect_starts"]

#: Horizon of the field of extremals, in units of the better known ``tf`` (feedback, direct).
FIELD_HORIZON = 1.05


@dataclass
class Starts:
    """The starts of the search and what they came from.

    Attributes
    ----------
    starts : list of (label, arc controls, arc durations)
        In order: feedback, direct solutions, extremals (or the two default structures).
    feedback : SwitchingStructure or None
        The feedback law's arcs (the result is never slower than they are).
    tf_feedback, tf_direct : float
        Their final times (``nan`` when unknown or not reached).
    structure : SwitchingStructure or None
        The structure of the given direct solution.
    from_field : bool
        Whether the field of extremals gave starts.
    notes : list of str
        What was unusable, and why.
    """

    starts: list[Start] = field(default_factory=list)
    feedback: SwitchingStructure | None = None
    tf_feedback: float = math.nan
    structure: SwitchingStructure | None = None
    tf_direct: float = math.nan
    from_field: bool = False
    notes: list[str] = field(default_factory=list)


def collect_starts(
    problem: Problem,
    direct: Any,
    feedback: Any,
    settings: RefineOptions,
    executor: Executor,
    clock: Stopwatch,
) -> Starts:
    """Gather the starts (see :func:`~acrobot_ocp.optimal.refine` for ``direct``, ``feedback``
    and the settings); the field of extremals runs on ``executor``."""
    out = Starts()
    if feedback is None and hasattr(problem.model, "params"):
        with clock("feedback"):
            feedback = simulate(problem)
    with clock("structure"):
        if feedback is not None:
            _feedback_start(problem, feedback, out)
        directs = [direct] if direct is not None else []
    if settings.N_list:
        with clock("direct"):
            for N in settings.N_list:
                directs.append(solve_min_time(problem, guess=feedback, N=int(N)))
    with clock("structure"):
        _direct_starts(problem, directs, out)
    if (
        settings.field_samples
        and settings.field_starts
        and terminal_constraint(problem.model, problem.eps)[1] == 1
    ):
        with clock("field"):
            _field_starts(problem, settings, executor, out)
    with clock("structure"):
        if not out.starts:
            # No guess at all (e.g. the double integrator alone): both one-switch structures.
            beta = float(problem.beta)
            out.starts = [
                ("default +-", [beta, -beta], [1.0, 1.0]),
                ("default -+", [-beta, beta], [1.0, 1.0]),
            ]
    return out


def _samples(result: Any, t: str, z: str) -> tuple[np.ndarray, np.ndarray] | None:
    """A result's time samples and states (the anchors of its start), if it has them."""
    times, states = getattr(result, t, None), getattr(result, z, None)
    if times is None or states is None:
        return None
    times, states = np.asarray(times, dtype=float), np.asarray(states, dtype=float)
    ok = states.ndim == 2 and times.shape == (states.shape[0],) and np.all(np.isfinite(states))
    return (times, states) if ok else None


def _feedback_start(problem: Problem, feedback: Any, out: Starts) -> None:
    try:
        out.feedback = fb = structure_from_trajectory(feedback, problem)
        # Only a trajectory that reached this problem's target bounds the optimum (tf is nan
        # else): the energy law ends on S = 0, which a point or catch target is not; its arcs
        # are a start of the search either way.
        tf_given = float(getattr(feedback, "tf", fb.tf))
        reached = math.isfinite(tf_given) and _ends_on_target(problem, feedback)
        out.tf_feedback = tf_given if reached else math.nan
        if fb.n_arcs and fb.tf > 0.0:
            anchors = _samples(feedback, "t", "z")
            out.starts.append(("feedback", list(fb.arc_controls), list(fb.durations), anchors))
    except ValueError as exc:
        out.notes.append(f"feedback arcs unusable: {exc}")


#: Largest ``max |g|`` at a trajectory's end for it to count as arrived on the target (the
#: energy law's end is located on ``S = 0`` by root finding, to about 1e-12).
ON_TARGET = 1e-6


def _ends_on_target(problem: Problem, trajectory: Any) -> bool:
    """Whether ``trajectory`` ends on ``problem``'s terminal set (``max |g| <=`` ON_TARGET) at
    its ``tf``: a simulation that went on (coast, balance) is cut to its energy phase."""
    if hasattr(trajectory, "energy_phase"):
        trajectory = trajectory.energy_phase()
    z = np.asarray(getattr(trajectory, "z", np.zeros((0, 0))), dtype=float)
    if z.ndim != 2 or z.shape[0] == 0 or not np.all(np.isfinite(z[-1])):
        return False
    return float(np.max(np.abs(np.atleast_1d(problem.S(z[-1]))))) <= ON_TARGET


def _direct_starts(problem: Problem, directs: list[Any], out: Starts) -> None:
    for k, res in enumerate(directs):
        try:
            st = detect_structure(res, beta=problem.beta)
        except ValueError as exc:
            out.notes.append(f"direct #{k}: {exc}")
            continue
        if k == 0:
            out.structure = st
            out.tf_direct = float(res.tf) if getattr(res, "success", True) else math.nan
        if st.status in ("singular_candidate", "chattering"):
            out.notes.append(f"direct N={len(res.u)}: {st.status}")
        label, anchors = f"direct N={len(res.u)}", _samples(res, "t_nodes", "z_nodes")
        out.starts.append((label, list(st.arc_controls), list(st.durations), anchors))


def _field_starts(
    problem: Problem, settings: RefineOptions, executor: Executor, out: Starts
) -> None:
    """The earliest distinct extremals of a field sampled up to ``FIELD_HORIZON`` times the
    better known final time."""
    known = (t for t in (out.tf_feedback, out.tf_direct) if math.isfinite(t))
    reference = min(known, default=math.nan)
    if not math.isfinite(reference):
        out.notes.append(
            "no field of extremals: neither the feedback law nor the direct "
            "solution gives a time to bound it"
        )
        return
    extremals = sample_field(
        problem, t_max=FIELD_HORIZON * reference, samples=settings.field_samples,
        seed=settings.seed, executor=executor,
    )  # fmt: skip
    used = extremals.starts(settings.field_starts)
    for j, (t_hit, u, d) in enumerate(used):
        out.starts.append((f"extremal #{j} (reaches g = 0 at {t_hit:.4f} s)", u, d))
    if not extremals.reached:
        out.notes.append(extremals.message)
    out.from_field = bool(used)
