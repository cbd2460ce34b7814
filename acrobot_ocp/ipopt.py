"""The IPOPT option sets of the package's nonlinear programs, in one place.

Two NLPs are solved with IPOPT: the direct multiple-shooting transcription
(:mod:`acrobot_ocp.ocp`, a cold start or a warm primal-dual start) and the switching-time
problem of one bang-bang structure (:mod:`acrobot_ocp.optimal.switching`). Both share the
quiet output and the tolerance pair; each adds what its problem needs. The option sets are
sorted tuples of ``(name, value)``: hashable, so compiled solvers can be cached by them.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "IPOPT_OK",
    "IpoptOptions",
    "ipopt_options",
    "multiple_shooting_ipopt_options",
    "switching_time_ipopt_options",
]

#: IPOPT's return statuses of a solved problem.
IPOPT_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

#: IPOPT options as a sorted tuple of ``(name, value)`` pairs.
IpoptOptions = tuple[tuple[str, Any], ...]


def _common(tol: float, max_iter: int) -> dict[str, Any]:
    """No output, ``tol`` on both the scaled optimality test and the constraint violation,
    and the filter's ceiling on the violation at 1.

    The ceiling is ``theta_max = theta_max_fact * max(1, theta_0)``. IPOPT's default factor,
    1e4, lets a step trade feasibility for a shorter horizon: from a start on the target (the
    energy law's arcs over 8.5 s) the first step of a switching-time solve went to
    ``|g| = 44`` and the solve never came back. With the factor 1 that step is refused.
    """
    return {
        "print_level": 0,
        "sb": "yes",
        "tol": tol,
        "constr_viol_tol": tol,
        "max_iter": max_iter,
        "theta_max_fact": 1.0,
    }


def ipopt_options(
    tol: float, max_iter: int, max_cpu: float, *, warm: bool = False, ceiling: float = 1.0
) -> IpoptOptions:
    """IPOPT options of the direct transcription: a cold start or a warm primal-dual start.

    Parameters
    ----------
    tol : float
        ``tol`` and ``constr_viol_tol``.
    max_iter : int
        Iteration cap of one call.
    max_cpu : float
        CPU-time cap of one call, s (not wall time: a call starved of a core, in a
        low-priority child or on a loaded machine, ends as it would on an idle one).
    warm : bool
        Continue from a converged primal-dual point of a neighbouring problem.
    ceiling : float
        IPOPT's ``theta_max_fact``, the filter's ceiling on the constraint violation (see
        :func:`_common`). A warm start of many arcs (a long swing-up, see
        :func:`acrobot_ocp.ocp.solve_min_time`) needs ``1e-2``: with 1 all ten attempts from
        the energy law's 18.8 s, 18-arc trajectory ran to their iteration cap. So does a
        warm start on a grid with a node on each of its switches: from weak-map point 5's
        optimum (9.0 s, 9 switches) that solve failed with 1 and converged with ``1e-2``. A
        short one on a uniform grid needs 1: with ``1e-2`` Table I case 1's solve from the
        energy law failed.
    """
    opts = _common(tol, max_iter)
    opts.update(
        max_cpu_time=max_cpu,
        # The result must lie inside |u| <= beta and tf <= tf_max, not in IPOPT's
        # relaxed bounds.
        honor_original_bounds="yes",
        # Start near the warm start and stay there: a small monotone barrier (the
        # adaptive rule and mu_init = 0.1 first push the iterate far into the interior,
        # where the long-horizon shooting blows up) and controls allowed to start on
        # their bounds.
        mu_strategy="monotone",
        mu_init=1e-4,
        bound_push=1e-6,
        bound_frac=1e-6,
        theta_max_fact=ceiling,
    )
    if warm:
        # Keep the previous point (multipliers included) and start with a barrier as small
        # as the previous end.
        opts.update(
            warm_start_init_point="yes",
            warm_start_bound_push=1e-9,
            warm_start_bound_frac=1e-9,
            warm_start_mult_bound_push=1e-9,
            warm_start_slack_bound_push=1e-9,
            warm_start_slack_bound_frac=1e-9,
            mu_init=1e-7,
        )
    return tuple(sorted(opts.items()))


def switching_time_ipopt_options(tol: float, max_iter: int) -> IpoptOptions:
    """IPOPT options of the switching-time problem: a limited-memory Hessian, no scaling.

    ``acceptable_tol`` is ``1e3 tol``: the exact Newton polish that follows finishes the job.
    """
    opts = _common(tol, int(max_iter))
    opts.update(
        acceptable_tol=1e3 * tol,
        hessian_approximation="limited-memory",
        # With at most a few tens of durations, a long memory is a nearly exact Hessian.
        limited_memory_max_history=20,
        # Durations are all seconds of similar size: no automatic gradient scaling.
        nlp_scaling_method="none",
    )
    return tuple(sorted(opts.items()))


def multiple_shooting_ipopt_options(
    tol: float, max_iter: int, *, from_solution: bool = False, mu_init: float = 1e-6
) -> IpoptOptions:
    """IPOPT options of the multiple-shooting switching-time problem: the exact Hessian (the
    node states make the problem sparse and each constraint mildly non-linear, where a
    quasi-Newton Hessian stalls) and the adaptive barrier.

    ``acceptable_tol`` is ``1e3 tol``, as for the single-shooting problem. ``from_solution``
    is for a start at a solution of a nearby problem (the search grid's optimum re-solved on
    the accurate grid): a small monotone barrier and no push off the bounds, so that the
    first steps stay at the start. From the search's optimum of the hanging rest to the catch
    set (7.088 s, 10 arcs) the adaptive barrier's first steps reached a violation of 0.74,
    and the solve ran to its iteration cap; this one converges. ``mu_init`` is that
    barrier's start: below ``tol`` for a start that is a solution to within the tolerance
    (the same problem on a grid of halved steps), where no bound is near and IPOPT need not
    walk the barrier down.
    """
    opts = _common(tol, int(max_iter))
    opts.update(acceptable_tol=1e3 * tol, mu_strategy="adaptive")
    if from_solution:
        opts.update(mu_strategy="monotone", mu_init=mu_init, bound_push=1e-8, bound_frac=1e-8)
    return tuple(sorted(opts.items()))
