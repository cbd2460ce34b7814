"""The whole manoeuvre, swing-up to balanced upright: the energy law against the time optimum.

:func:`compare_balance` answers, for one problem, how fast the acrobot is *balanced*:

* the **feedback** manoeuvre: the energy law to ``S = 0``, the coast with ``u = 0`` and the
  saturated LQR; its ``catch_time`` is the first entry into the catch set
  ``{V(w) = w^T P w < rho}`` (``None`` when not caught within ``max_time``);
* the **time-optimal** swing-up to each balance target (``"catch"``: the boundary
  ``V = rho``; ``"upright"``: the point), by :func:`~acrobot_ocp.ocp.solve_min_time` and
  :func:`~acrobot_ocp.optimal.refine` on the problem with that target;
* for each, the **time to balance**: the manoeuvre's time plus the saturated LQR's time from
  its end state until ``|w| <= 1e-3`` (:func:`acrobot_ocp.roa.time_to_balance`), which
  shows that the LQR really catches it.

``rho`` is the estimate of :func:`acrobot_ocp.roa.catch_level`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .balance import LQRBalance, lqr_design
from .dynamics import Acrobot
from .problem import Problem
from .roa import CatchEstimate, catch_level, time_to_balance
from .terminal import Target, check_target_name

__all__ = ["BalanceComparison", "FeedbackManoeuvre", "OptimalManoeuvre", "compare_balance"]

#: Weights and level of the coarse ellipsoid about the target point that the direct solver
#: reaches first: its solution warm-starts the solve to the target itself, which the
#: energy law's trajectory (ending on ``S = 0``, far from upright) does not do well.
COARSE_WEIGHTS = (1.0, 1.0, 0.1, 0.1)
COARSE_LEVEL = 3.0
#: The direct solver's bound on ``tf``: this many times the energy law's time to ``S = 0``,
#: and at least ``TF_MAX_FLOOR`` s (a start near the surface reaches it at once).
TF_MAX_FACTOR = 3.0
TF_MAX_FLOOR = 10.0
#: IPOPT iterations per attempt of the direct solves to a balance target: from the energy
#: law's guess the transfer to a point takes longer to converge than to the energy surface.
DIRECT_MAX_ITER = 1000


def _acrobot(problem: Problem) -> Acrobot:
    """The problem's acrobot (the LQR design needs one)."""
    if not isinstance(problem.model, Acrobot):
        raise ValueError(f"compare_balance needs an acrobot, got {type(problem.model).__name__}")
    return problem.model


def _f(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


@dataclass(frozen=True, eq=False)
class FeedbackManoeuvre:
    """The energy law, the coast and the saturated LQR.

    Attributes
    ----------
    trajectory : Trajectory
        The simulation (``reason`` ``"caught"``, ``"max_time"``, ...).
    energy_tf : float
        Time of the energy law to ``S = 0``, s (``nan`` if not reached).
    catch_time : float or None
        First entry into ``{V < rho}``, s; ``None`` when not caught within ``max_time``.
    time_to_balance : float or None
        ``catch_time`` plus the LQR's time to ``|w| <= 1e-3``, s.
    max_time : float
        The simulated time limit, s.
    """

    trajectory: Any
    energy_tf: float
    catch_time: float | None
    time_to_balance: float | None
    max_time: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "energy_tf": _f(self.energy_tf),
            "catch_time": _f(self.catch_time),
            "time_to_balance": _f(self.time_to_balance),
            "max_time": self.max_time,
            "reason": self.trajectory.reason,
        }


@dataclass(frozen=True, eq=False)
class OptimalManoeuvre:
    """The time-optimal swing-up to one target, then the saturated LQR.

    Attributes
    ----------
    problem : Problem
        The problem with this target (its :attr:`~Problem.terminal_set` states the centre).
    direct, optimal : OCPResult, OptimalResult or None
        The direct and the refined solutions (``None`` where a stage did not run).
    end_state : numpy.ndarray or None
        ``z(tf)`` of the refined solution (of the direct one if the refinement failed).
    tf : float
        Its final time, s.
    time_to_balance : float or None
        ``tf`` plus the LQR's time to ``|w| <= 1e-3``, s; ``None`` if the LQR does not get
        there within ``t_balance``.
    run_time : float
        Wall time of the solves, s.
    """

    problem: Problem
    direct: Any
    optimal: Any
    end_state: np.ndarray | None
    tf: float
    time_to_balance: float | None
    run_time: float

    @property
    def status(self) -> str:
        """``"optimal"`` when the refinement proved an optimum and the LQR balances after it."""
        if self.optimal is None:
            return "failed"
        if self.optimal.status == "optimal" and self.time_to_balance is None:
            return "not_balanced"
        return str(self.optimal.status)

    def to_dict(self) -> dict[str, Any]:
        opt = self.optimal
        pmp = getattr(opt, "pmp", None)
        return {
            "target": self.problem.terminal_set.kind,
            "target_set": self.problem.terminal_set.to_dict(),
            "tf": _f(self.tf),
            "time_to_balance": _f(self.time_to_balance),
            "status": self.status,
            "message": getattr(opt, "message", "not refined"),
            "direct_tf": _f(getattr(self.direct, "tf", math.nan)),
            "switch_times": [] if opt is None else np.asarray(opt.switch_times).tolist(),
            "pmp_max_residual": None if pmp is None else _f(pmp.max_residual),
            "second_order": None if opt is None else opt.second_order.get("verdict"),
            "end_state": None if self.end_state is None else self.end_state.tolist(),
            "run_time": self.run_time,
        }


@dataclass(frozen=True, eq=False)
class BalanceComparison:
    """The feedback manoeuvre against the time-optimal swing-ups to the balance targets.

    Attributes
    ----------
    problem : Problem
        The problem as given (its ``target`` names the primary target).
    estimate : CatchEstimate
        ``rho`` and how it was estimated.
    feedback : FeedbackManoeuvre
    optimal : dict of str to OptimalManoeuvre
        Keyed by target, the primary one first.
    status, message : str
        ``"optimal"`` when every optimal manoeuvre is; else the first other status, and why.
    """

    problem: Problem
    estimate: CatchEstimate
    feedback: FeedbackManoeuvre
    optimal: dict[str, OptimalManoeuvre] = field(default_factory=dict)
    status: str = "optimal"
    message: str = ""

    @property
    def target(self) -> str:
        """The primary target: the problem's, or ``"catch"`` for an energy problem."""
        return next(iter(self.optimal), "catch")

    def to_dict(self) -> dict[str, Any]:
        """JSON fields: ``target``, ``rho``/``rho_method``/``rho_how``, ``feedback``
        (``catch_time`` null when not caught, ``time_to_balance``), ``optimal`` (the primary
        target: ``tf``, ``time_to_balance``, ...), ``optimal_by_target``, status, message."""
        main = self.optimal.get(self.target)
        return {
            "problem": self.problem.to_dict(),
            "target": self.target,
            "rho": self.estimate.rho,
            "rho_method": "estimate",
            "rho_how": self.estimate.how,
            "feedback": self.feedback.to_dict(),
            "optimal": None if main is None else main.to_dict(),
            "optimal_by_target": {k: v.to_dict() for k, v in self.optimal.items()},
            "status": self.status,
            "message": self.message,
        }

    def plot(self, fig: Any = None) -> Any:
        """The three trajectories (see :func:`acrobot_ocp.plots.balance.plot_balance`)."""
        from .plots.balance import plot_balance

        return plot_balance(self, fig=fig)

    def animate(self, path: Any, target: str | None = None, **options: Any) -> Any:
        """GIF of the optimal swing-up to ``target`` (default the primary one), see
        :func:`acrobot_ocp.plots.balance.animate_manoeuvre`."""
        from .plots.balance import animate_manoeuvre

        return animate_manoeuvre(self.optimal[target or self.target], path, **options)


def feedback_manoeuvre(
    problem: Problem, estimate: CatchEstimate, max_time: float = 300.0, t_balance: float = 30.0
) -> FeedbackManoeuvre:
    """Simulate the energy law, the coast and the LQR with the catch level ``rho``.

    The supervisor's catch test also asks ``|K w| < beta``; it holds on all of
    ``{V < rho}`` whenever ``rho`` is below :meth:`~acrobot_ocp.balance.LQRDesign.linear_level`.
    """
    from .simulation import simulate  # late: the simulator imports the problem module

    opts = problem.options("feedback")
    energy = problem.replace(target="energy")
    lqr = LQRBalance(Q=opts.Q, R=opts.R, catch_level=estimate.rho, hold_time=0.0)
    traj = simulate(energy, balance=lqr, max_time=max_time)
    catch = next((e for e in traj.events if e.kind == "catch"), None)
    t_catch = None if catch is None else float(catch.t)
    total = None
    if catch is not None:
        design = lqr_design(_acrobot(problem), opts.Q, opts.R)
        rest = time_to_balance(_acrobot(problem), design, problem.beta, catch.z, t_balance)
        total = None if rest is None else t_catch + rest  # type: ignore[operator]
    return FeedbackManoeuvre(traj, float(traj.tf), t_catch, total, max_time)


def direct_to_target(problem: Problem, guess: Any, warm: Any = None, *, staged: bool = True) -> Any:
    """The direct solution to ``problem``'s balance target, warm-started in stages.

    From ``warm`` (a direct solution to a nearby target) when it succeeded; else (``staged``)
    the catch set goes through the upright point (its centre, inside it) and the upright point
    through the coarse ellipsoid :data:`COARSE_LEVEL` about it, which starts from ``guess``
    (the energy law's trajectory). When the solve from a nearby target's solution fails,
    it runs again from ``guess``. Every solve keeps
    ``tf <= max(TF_MAX_FACTOR * guess.tf, TF_MAX_FLOOR)``.
    """
    from .ocp import solve_min_time

    tf_max = max(TF_MAX_FACTOR * float(guess.tf), TF_MAX_FLOOR)
    if (warm is None or not warm.success) and staged:
        centre = problem.terminal_set.center
        if problem.terminal_set.kind == "catch":
            point = Target.point(centre, how="the catch set's centre")
            nearby, further = problem.replace(target=point), True
        else:
            ellipsoid = Target.ellipsoid(np.diag(COARSE_WEIGHTS), COARSE_LEVEL, centre, "coarse")
            nearby, further = problem.replace(target=ellipsoid), False
        # A start inside the nearby set goes to the target from the guess directly.
        warm = None if nearby.already_reached else direct_to_target(nearby, guess, staged=further)
    start_from = warm if warm is not None and warm.success else guess
    direct = solve_min_time(problem, guess=start_from, tf_max=tf_max, max_iter=DIRECT_MAX_ITER)
    if direct.success or start_from is guess:
        return direct
    # A nearby target's solution can lead IPOPT astray: Table I case 1's coarse ellipsoid is
    # reached at 4.71 s, and from it every strategy to the upright point (7.96 s) fails,
    # while from the energy law's trajectory the homotopy converges.
    retry = solve_min_time(problem, guess=guess, tf_max=tf_max, max_iter=DIRECT_MAX_ITER)
    if not retry.success:
        return direct
    return dataclasses.replace(
        retry,
        message=f"{retry.message}; from the energy law's trajectory (from the nearby "
        f"target's solution: {direct.status})",
    )


def optimal_manoeuvre(
    problem: Problem,
    guess: Any,
    t_balance: float = 30.0,
    warm: Any = None,
    **refine_options: Any,
) -> OptimalManoeuvre:
    """The direct and refined swing-up to ``problem``'s target, then the LQR's time.

    The direct solution comes from :func:`direct_to_target` (``guess``, ``warm``).
    :func:`~acrobot_ocp.optimal.refine` gets the energy law's arcs as a start but not its
    time as a bound (it ends on ``S = 0``, not on the target), and ``refine_options``
    (default ``field_samples=0``, see :func:`compare_balance`).
    """
    from .optimal import refine

    start = time.perf_counter()
    direct = direct_to_target(problem, guess, warm)
    feedback = dataclasses.replace(guess, tf=math.nan)
    refine_options.setdefault("field_samples", 0)
    optimal = refine(
        problem, direct if direct.success else None, feedback=feedback, **refine_options
    )
    if optimal.trajectory is not None:
        end, tf = np.asarray(optimal.trajectory.z[-1], dtype=float), float(optimal.tf)
    elif direct.success:
        end, tf = np.asarray(direct.z_nodes[-1], dtype=float), float(direct.tf)
    else:
        end, tf = None, math.nan
    opts = problem.options("feedback")
    design = lqr_design(_acrobot(problem), opts.Q, opts.R)
    rest = (
        None
        if end is None
        else time_to_balance(_acrobot(problem), design, problem.beta, end, t_balance)
    )
    total = None if rest is None else tf + rest
    return OptimalManoeuvre(problem, direct, optimal, end, tf, total, time.perf_counter() - start)


def compare_balance(
    problem: Problem,
    targets: Sequence[str] | None = None,
    *,
    max_time: float = 300.0,
    t_balance: float = 30.0,
    **refine_options: Any,
) -> BalanceComparison:
    """Feedback manoeuvre against the time-optimal swing-ups to balance, for one problem.

    Parameters
    ----------
    problem : Problem
        An acrobot problem; its ``target`` is the primary target (``"energy"``: both balance
        targets, ``"catch"`` first).
    targets : sequence of str, optional
        The targets solved to (default: the primary one and the other balance target).
    max_time : float
        Time limit of the feedback manoeuvre, s.
    t_balance : float
        Time the LQR has to reach ``|w| <= 1e-3`` from an end state, s.
    **refine_options
        Passed to :func:`~acrobot_ocp.optimal.refine` (default ``field_samples=0``: the field
        of extremals is bounded by the energy law's time, which bounds nothing here).

    Returns
    -------
    BalanceComparison
    """
    from .simulation import simulate

    primary = problem.target if isinstance(problem.target, str) else problem.terminal_set.kind
    names = list(targets) if targets is not None else _default_targets(primary)
    for name in names:
        check_target_name(name)
    opts = problem.options("feedback")
    estimate = catch_level(_acrobot(problem), problem.beta, opts.Q, opts.R)
    feedback = feedback_manoeuvre(problem, estimate, max_time, t_balance)
    guess = simulate(problem.replace(target="energy"), balance=False)
    # The upright point lies inside the catch set: its direct solution warm-starts the
    # catch, whose ellipsoid is thin (the LQR's gains are large).
    order = sorted(names, key=lambda n: n != "upright")
    solved: dict[str, OptimalManoeuvre] = {}
    for name in order:
        warm = solved["upright"].direct if "upright" in solved else None
        solved[name] = optimal_manoeuvre(
            problem.replace(target=name), guess, t_balance, warm, **refine_options
        )
    optimal = {name: solved[name] for name in names}
    bad = [(k, v) for k, v in optimal.items() if v.status != "optimal"]
    status = bad[0][1].status if bad else "optimal"
    message = "; ".join(f"{k}: {v.status} ({v.to_dict()['message']})" for k, v in bad)
    return BalanceComparison(problem, estimate, feedback, optimal, status, message or "optimal")


def _default_targets(primary: str) -> list[str]:
    if primary == "energy":
        return ["catch", "upright"]
    return [primary, *(t for t in ("catch", "upright") if t != primary)]
