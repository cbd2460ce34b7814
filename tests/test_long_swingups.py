"""Long swing-ups (issue 15): weak torque, many switches, solved by multiple shooting.

The rows of the issue's table on the paper's model (``eps = 0.1``): the energy law's and the
direct solution's times, and the best optimum known, which the chain must reach (or beat)
as a verified strict local minimum faster than the direct solution.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from acrobot_ocp import Problem, load_model, make_acrobot, refine, simulate, solve_min_time

pytestmark = pytest.mark.heavy

# (z0, beta, feedback tf, feedback switches, best optimum known, s)
ROWS = {
    "beta3": ((math.pi, 0.0, 0.5, 0.5), 3.0, 7.609438, 7, 6.148180816637),
    "beta2": ((math.pi, 0.0, 0.5, 0.5), 2.0, 10.382150, 11, 9.327983085521),
    "beta2_case2": ((math.pi, 0.0, 0.0, 1.0), 2.0, 8.937359, 8, 8.645235161033),
    # An unverified switching-time solution of 9.0048 s was seen here before, from a flow
    # whose g moved by 1e-5 when its step was halved; no verified optimum below this one.
    "beta1_case3": ((math.pi, math.pi, 1.0, 1.0), 1.0, 9.814651, 7, 9.308855547771),
}


@pytest.mark.parametrize("row", sorted(ROWS))
def test_issue_rows_end_optimal_below_the_direct_time(row):
    z0, beta, tf_feedback, switches, best_known = ROWS[row]
    problem = Problem(make_acrobot(load_model("banavar_mahindrakar")), np.array(z0), beta=beta)
    feedback = simulate(problem)
    assert feedback.tf == pytest.approx(tf_feedback, abs=1e-6)
    assert len(feedback.switch_times) == switches
    direct = solve_min_time(problem, guess=feedback)
    result = refine(problem, direct, feedback=feedback)
    assert result.status == "optimal", result.message
    assert result.second_order["verdict"] == "strict_local_minimum"
    assert result.pmp is not None and result.pmp.max_residual <= 1e-8, result.pmp.message
    assert result.tf < direct.tf < feedback.tf
    # The best optimum known, or a better one.
    assert result.tf <= best_known + 1e-9, result.message
    assert result.tf_doubling_change <= 1e-9


def test_a_weak_map_point_ends_ok():
    """Point 1 of the weak map (``beta = 1.5``, 12.6 s): with four RK4 steps per interval the
    direct solve failed from the feedback start and even from the optimum (the grid's flow
    was another one near the surface); with the substeps sized by the warm start the
    comparison ends ``ok``, with ``tf_optimal <= tf_direct <= tf_feedback``, and the optimum
    passes the PMP check at 1e-8 segment by segment (one flow from ``z0`` left 1.2e-7)."""
    from acrobot_ocp.compare import compare_case
    from acrobot_ocp.ocp import RK4

    z0 = (3.3343360215549454, 0.1894902668016345, -0.31118648441428665, -0.9103236486191624)
    problem = Problem(make_acrobot(load_model("banavar_mahindrakar")), np.array(z0), beta=1.5)
    case = compare_case(problem)
    assert case.status == "ok", case.message
    assert case.direct.success
    assert case.direct.stats["method"] in (repr(RK4(substeps=8)), repr(RK4(substeps=16)))
    assert case.optimal.status == "optimal", case.optimal.message
    assert case.optimal.tf <= case.direct.tf <= case.feedback.tf
    pmp = case.optimal.pmp
    assert pmp is not None and pmp.max_residual <= 1e-8, pmp.message if pmp else None
    assert case.optimal.tf <= 11.581975403916 + 1e-9  # the best optimum known, or a better one
