"""The whole manoeuvre: the feedback catch, the catch target, the comparison's JSON fields."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from acrobot_ocp import load_problem
from acrobot_ocp.manoeuvre import (
    BalanceComparison,
    OptimalManoeuvre,
    compare_balance,
    feedback_manoeuvre,
)
from acrobot_ocp.roa import catch_level
from acrobot_ocp.terminal import TargetAcrobot


@pytest.fixture(scope="module")
def case1():
    return load_problem("table1_case1.toml").replace(target="catch")


def test_catch_target_is_the_estimated_set(case1):
    target = case1.terminal_set
    est = catch_level(case1.model, case1.beta)
    assert isinstance(case1.model, TargetAcrobot) and target.kind == "catch"
    assert target.rho == est.rho and np.array(target.P) == pytest.approx(est.P)
    centre = np.array(target.center)
    # g = rho - V >= 0 inside: the centre is inside, z0 (hanging) far outside.
    assert case1.S(centre) == pytest.approx(est.rho)
    assert case1.S(case1.z0) < 0.0 and not case1.already_reached
    assert "estimate" in target.how and "nearest" in target.how


def test_feedback_not_caught_within_a_short_time(case1):
    est = catch_level(case1.model, case1.beta)
    fb = feedback_manoeuvre(case1, est, max_time=20.0)
    assert math.isfinite(fb.energy_tf) and fb.energy_tf < 20.0
    assert fb.catch_time is None and fb.time_to_balance is None
    assert fb.to_dict()["catch_time"] is None  # null in JSON
    comparison = BalanceComparison(
        case1, est, fb, {"catch": OptimalManoeuvre(case1, None, None, None, math.nan, None, 0.0)},
        status="failed", message="not solved",
    )  # fmt: skip
    out = json.loads(json.dumps(comparison.to_dict()))
    assert out["target"] == "catch" and out["rho_method"] == "estimate"
    assert out["rho"] == est.rho and out["rho_how"] == est.how
    assert out["feedback"]["catch_time"] is None
    assert out["optimal"]["tf"] is None and out["optimal"]["time_to_balance"] is None
    assert comparison.plot() is not None
    from acrobot_ocp.cli.balance import balance_row, with_target

    row = balance_row(comparison)
    assert row.split()[:2] == [case1.name, "catch"] and "not caught" in row
    assert row.rstrip().endswith("failed")
    assert [p.target for p in with_target([case1], "upright")] == ["upright"]


@pytest.mark.heavy
def test_compare_balance_table1_case2_upright():
    problem = load_problem("table1_case2.toml").replace(target="upright")
    comparison = compare_balance(problem, targets=("upright",), max_time=50.0, processes=1)
    upright = comparison.optimal["upright"]
    assert upright.direct.success
    # The direct solution ends on the upright point; from there the LQR has nothing to do.
    assert upright.end_state is not None
    assert np.linalg.norm(upright.end_state - np.array(problem.terminal_set.center)) <= 1e-6
    assert upright.time_to_balance == pytest.approx(upright.tf, abs=1e-12)
    out = json.loads(json.dumps(comparison.to_dict()))
    assert out["target"] == "upright" and out["optimal"]["tf"] == pytest.approx(upright.tf)
    assert out["status"] == comparison.status


def _balance_case(name: str):
    from acrobot_ocp import load_suite

    return next(p for p in load_suite("balance.toml") if p.name == name)


@pytest.mark.heavy
@pytest.mark.parametrize(
    "name, target",
    [
        ("balance_spong_weak", "upright"),
        ("balance_spong_weak", "catch"),
        ("balance_gymnasium_weak", "catch"),
    ],
)
def test_weak_torque_presets_end_optimal(name, target, tmp_path):
    """Spong's acrobot with beta = 6 N m to the upright point and to the catch set, the
    Gymnasium acrobot with beta = 4 N m to the catch set: a strict local minimum, its PMP
    check segment by segment from the multiple-shooting extremal's nodes (one flow left
    2.5e-7 on Spong's catch), and the saturated LQR balances from its end state."""
    from acrobot_ocp import simulate
    from acrobot_ocp.manoeuvre import optimal_manoeuvre

    problem = _balance_case(name).replace(target=target)
    guess = simulate(problem.replace(target="energy"), balance=False)
    man = optimal_manoeuvre(problem, guess, processes=1)
    assert man.status == "optimal", man.to_dict()["message"]
    assert man.optimal.pmp.max_residual <= 1e-8, man.optimal.pmp.message
    assert man.optimal.pmp.residuals["continuity"] <= 1e-9
    assert man.optimal.second_order["verdict"] == "strict_local_minimum"
    assert man.time_to_balance is not None and man.time_to_balance >= man.tf
    g = problem.S(man.end_state)
    assert np.max(np.abs(g)) <= 1e-8  # on the target: the point, or the boundary V = rho
    from acrobot_ocp.plots.balance import animate_manoeuvre

    gif = animate_manoeuvre(man, tmp_path / "optimal.gif", fps=4, t_max=1.0, dpi=30)
    assert gif.stat().st_size > 0


@pytest.mark.heavy
def test_table1_case1_to_both_balance_targets_ends_optimal():
    """Table I case 1 to the upright point and to the catch set. The coarse ellipsoid about the
    point is reached at 4.71 s, and from that solution every direct strategy to the point
    fails (the case ended ``failed`` on both targets); from the energy law's trajectory the
    direct solve converges, and the catch set starts from its solution. Both optima are
    strict local minima that pass the PMP check, faster than their direct solutions, the
    point's the best known; the catch set, which holds the point, is reached earlier, and
    the LQR balances from both."""
    problem = _balance_case("balance_table1_case1")
    comparison = compare_balance(
        problem.replace(target="catch"), targets=("upright", "catch"), max_time=20.0,
        processes=1,
    )  # fmt: skip
    assert comparison.status == "optimal", comparison.message
    for man in comparison.optimal.values():
        assert man.direct.success, man.direct.message
        assert man.optimal.second_order["verdict"] == "strict_local_minimum"
        assert man.tf < man.direct.tf
        # On the target to 1e-8 at the solution's nodes; the dense trajectory, one flow from
        # z0 over an unstable 7.9 s, ends 2.6e-6 from the point, where the LQR takes over.
        assert man.optimal.sto.terminal_residual <= 1e-8
        assert man.optimal.pmp.max_residual <= 1e-8, man.optimal.pmp.message
        assert man.time_to_balance is not None and man.time_to_balance >= man.tf
    upright, catch = comparison.optimal["upright"], comparison.optimal["catch"]
    assert upright.tf == pytest.approx(7.9174486973, abs=1e-9)
    assert catch.tf < upright.tf


@pytest.mark.heavy
def test_table1_case3_upright_is_polished_by_multiple_shooting():
    """Table I case 3 to the upright point (4 arcs, about 4.01 s). The final state moves up to
    2.6e4 times as fast as the durations, so the single flow's round-off leaves |g| near 6e-9,
    above the Newton polish's 1e-9 on this machine (the case ended ``failed``); multiple
    shooting on the accurate grid then polishes it. A strict local minimum below the direct
    time, on the point, unchanged by halving the step, and the LQR holds it."""
    from acrobot_ocp import simulate
    from acrobot_ocp.manoeuvre import optimal_manoeuvre

    problem = _balance_case("balance_table1_case3").replace(target="upright")
    guess = simulate(problem.replace(target="energy"), balance=False)
    man = optimal_manoeuvre(problem, guess, processes=1)
    opt = man.optimal
    assert man.status == "optimal", man.to_dict()["message"]
    assert opt.sto is not None and opt.sto.status in ("converged", "converged_ms")
    assert opt.second_order["verdict"] == "strict_local_minimum"
    assert opt.tf < man.direct.tf
    assert opt.tf_doubling_change <= 1e-9
    assert np.max(np.abs(problem.S(man.end_state))) <= 1e-8
    assert man.time_to_balance is not None and man.time_to_balance >= man.tf


@pytest.mark.heavy
def test_table1_case2_to_the_catch_set_ends_optimal():
    """Table I case 2 to the catch set (a disc 1.2e-3 thick across the angles): a shift of one
    switch moves the final state 600 to 5500 times as much, and the single-shooting switching
    times found no solution (``failed``). Shot multiply, the chain ends at a strict local
    minimum below the direct time, with the multiple-shooting indirect residual below 1e-9,
    on the boundary ``V = rho``, and the LQR balances from there. The PMP check integrates
    the extremal segment by segment from its nodes and passes at 1e-8 (one flow gave 0.04)."""
    from acrobot_ocp import simulate
    from acrobot_ocp.manoeuvre import optimal_manoeuvre

    problem = _balance_case("balance_table1_case2").replace(target="catch")
    guess = simulate(problem.replace(target="energy"), balance=False)
    man = optimal_manoeuvre(problem, guess, processes=1)
    opt = man.optimal
    assert man.status == "optimal", man.to_dict()["message"]
    assert opt.second_order["verdict"] == "strict_local_minimum"
    assert opt.indirect is not None and opt.indirect.residual <= 1e-9
    assert opt.pmp is not None and opt.pmp.satisfied and opt.pmp.max_residual <= 1e-8, (
        opt.pmp.message if opt.pmp else None
    )
    assert opt.pmp.residuals["continuity"] <= 1e-9
    assert opt.tf < man.direct.tf
    assert opt.tf <= 5.3200717394 + 1e-9
    assert abs(float(np.atleast_1d(problem.S(man.end_state))[0])) <= 1e-8
    assert man.time_to_balance is not None and man.time_to_balance > man.tf
