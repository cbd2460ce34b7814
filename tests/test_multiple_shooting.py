"""Multiple shooting of the switching-time problem (acrobot_ocp.optimal.multiple_shooting)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from acrobot_ocp import DoubleIntegrator, Problem, double_integrator_optimum, load_problem
from acrobot_ocp.ipopt import IPOPT_OK
from acrobot_ocp.optimal import solve_switching_times
from acrobot_ocp.optimal.flow import H_COARSE, STAGES, arc_states, steps_for
from acrobot_ocp.optimal.multiple_shooting import (
    SEGMENT,
    _chord_to_finer_grid,
    layout_for,
    ms_halved_step_change,
    node_states,
    node_times,
    solve_in_box_ms,
)
from acrobot_ocp.simulate import simulate
from acrobot_ocp.structure import structure_from_trajectory


def test_layout_bounds_segments_and_steps():
    durations = [0.2, 0.5, 0.51, 1.7, 3.0]
    layout = layout_for(durations, H_COARSE)
    for d, n, steps in zip(durations, layout.segments, layout.steps, strict=True):
        assert d / n <= SEGMENT + 1e-12
        assert n == 1 or d / (n - 1) > SEGMENT  # no more segments than needed
        assert d / n / steps <= H_COARSE + 1e-12
    assert layout.n_nodes == sum(layout.segments) - 1
    times = node_times(durations, layout)
    assert times.shape == (layout.n_nodes,)
    assert np.all(np.diff(times) > 0.0) and times[-1] < sum(durations)


def test_node_states_follow_the_flow_and_restart_at_anchors():
    problem = load_problem("table1_case1.toml")
    fb = structure_from_trajectory(simulate(problem))
    controls, d = list(fb.arc_controls), np.asarray(fb.durations)
    fine = H_COARSE / 4
    layout = layout_for(d, fine)
    nodes = node_states(problem, controls, d, layout, STAGES)
    # The last node of each arc is the next arc's start: the single flow's arc states (on
    # other steps: both accurate to ~1e-11 here).
    arcs = arc_states(problem, controls, d, steps_for(d, fine), STAGES)
    ends = np.cumsum(layout.segments)[:-1] - 1
    assert np.max(np.abs(nodes[ends] - np.array(arcs[1:-1]))) <= 1e-9
    # Anchors at the nodes of the same arcs reproduce them; with anchors at the first six
    # nodes, the last one perturbed, the flow restarts from it and moves the nodes after it.
    times = node_times(d, layout)
    assert node_states(problem, controls, d, layout, STAGES, (times, nodes)) == pytest.approx(
        nodes, abs=1e-12
    )
    moved = nodes.copy()
    moved[5] += 1e-3
    again = node_states(problem, controls, d, layout, STAGES, (times[:6], moved[:6]))
    assert np.array_equal(again[:5], nodes[:5])
    assert np.max(np.abs(again[5] - moved[5])) <= 1e-15
    assert np.max(np.abs(again[6] - nodes[6])) > 1e-6


@pytest.mark.parametrize("z0, beta", [((1.0, 0.0), 1.0), ((2.0, -1.0), 0.5)])
def test_double_integrator_by_multiple_shooting(z0, beta):
    """The minimum-time double integrator (T = 2 from (1, 0)) by multiple shooting."""
    problem = Problem(DoubleIntegrator(), np.array(z0, dtype=float), beta=beta)
    exact = double_integrator_optimum(z0, beta)
    sol = solve_switching_times(
        problem, list(exact.arc_controls), [0.7 * exact.tf, 0.5 * exact.tf], ms_horizon=0.0
    )
    assert sol.success and sol.status == "converged", sol.message
    assert sol.tf == pytest.approx(exact.tf, abs=1e-10)
    assert sol.switch_times == pytest.approx([exact.switch_time], abs=1e-10)


def test_multiple_and_single_shooting_agree_on_table1_case1():
    """Table I case 1 (5 switches) where single shooting works: the same optimum."""
    problem = load_problem("table1_case1.toml")
    fb = structure_from_trajectory(simulate(problem))
    single = solve_switching_times(problem, fb.arc_controls, fb.durations, ms_horizon=math.inf)
    multiple = solve_switching_times(problem, fb.arc_controls, fb.durations, ms_horizon=0.0)
    assert single.success and multiple.success, (single.message, multiple.message)
    assert multiple.arc_controls == single.arc_controls
    assert abs(multiple.tf - single.tf) <= 1e-9
    assert np.max(np.abs(multiple.switch_times - single.switch_times)) <= 1e-7
    assert multiple.terminal_residual <= 1e-8 and multiple.kkt_residual <= 1e-6


def test_halved_steps_of_a_multiple_shooting_answer_move_tf_as_single_shooting_says():
    """The step-halving check of a multiple-shooting answer (what refine runs for status
    converged_ms) on Table I case 1, where the single flow's own check is possible too. On a
    grid of 0.08 s steps the change (about 3.6e-5 s) stands well above both solves' errors,
    so the two checks must agree on it, not merely both be small."""
    problem = load_problem("table1_case1.toml")
    fb = structure_from_trajectory(simulate(problem))
    coarse = 0.08
    multiple = solve_switching_times(
        problem, fb.arc_controls, fb.durations, h_max=coarse, ms_horizon=0.0
    )
    assert multiple.success and multiple.nodes is not None, multiple.message
    assert multiple.h_max == coarse
    change = ms_halved_step_change(problem, multiple)
    halved = solve_switching_times(
        problem, multiple.arc_controls, multiple.durations, h_max=coarse / 2, nu=multiple.nu,
        ms_horizon=math.inf,
    )  # fmt: skip
    assert halved.success, halved.message
    single = abs(halved.tf - multiple.tf)
    assert change > 1e-6
    assert abs(change - single) <= 5e-3 * single


@pytest.mark.parametrize(("h", "expected_change"), [(0.05, -7.5e-7), (0.04, 2.0e-8)])
def test_chord_to_the_halved_grid_reaches_the_interior_point_re_solve(h, expected_change):
    """The step-halving check of a multiple-shooting answer steps by Newton's chord, with the
    answer grid's KKT matrix, to the halved grid's KKT point. On Table I case 1's structure
    solved by multiple shooting on a coarse grid, the signed change of tf (to 2 digits) is
    the one a tight IPOPT re-solve on the halved grid reaches, to 1e-12 s."""
    problem = load_problem("table1_case1.toml")
    fb = structure_from_trajectory(simulate(problem))
    single = solve_switching_times(
        problem, fb.arc_controls, fb.durations, h_max=h, ms_horizon=math.inf
    )
    controls, start = np.asarray(single.arc_controls), np.asarray(single.durations)
    d, _, status, _, _, violation, nodes = solve_in_box_ms(
        problem, controls, start, None, layout_for(start, h), STAGES, None, 1e-12, 80,
        from_solution=True,
    )  # fmt: skip
    assert status in IPOPT_OK and violation <= 1e-10
    halved = layout_for(d, h / 2)
    chord = _chord_to_finer_grid(
        problem, controls, d, nodes, (layout_for(d, h), halved), STAGES, 1e-10
    )
    assert chord is not None
    resolved, _, status, _, _, violation, _ = solve_in_box_ms(
        problem, controls, d, nodes, halved, STAGES, None, 1e-12, 80, from_solution=True
    )
    assert status in IPOPT_OK and violation <= 1e-10
    change, reference = chord.sum() - d.sum(), resolved.sum() - d.sum()
    assert reference == pytest.approx(expected_change, rel=0.05)
    assert abs(change - reference) <= 1e-12


@pytest.fixture(scope="module")
def case2_optimum(case2_switching_times):
    """Table I case 2's switching-time optimum (single shooting, 4.41 s) and its costate."""
    from acrobot_ocp.optimal import costate_from_multiplier

    problem, sto = case2_switching_times
    return problem, sto, costate_from_multiplier(problem, sto)[0]


def test_indirect_by_multiple_shooting_agrees_with_one_flow(case2_optimum):
    """Where one flow resolves the residuals, the multiple-shooting Newton (segments of at
    most 0.5 s, state and costate at each node) finds the same extremal: tf, switch times,
    lam(0) and nu."""
    from acrobot_ocp.optimal import shoot_indirect, shoot_indirect_ms

    problem, sto, lam0 = case2_optimum
    one = shoot_indirect(
        problem, sto.arc_controls, sto.switch_times, sto.tf, lam0, sto.nu, steps=sto.steps
    )
    ms = shoot_indirect_ms(problem, sto.arc_controls, sto.switch_times, sto.tf, sto.nu)
    assert one.success and ms.success, (one.message, ms.message)
    assert ms.residual <= 1e-9
    assert abs(ms.tf - one.tf) <= 1e-9
    assert np.max(np.abs(ms.switch_times - one.switch_times)) <= 1e-8
    assert np.allclose(ms.lam0, one.lam0, rtol=1e-6, atol=1e-8)
    assert np.allclose(ms.nu, one.nu, rtol=1e-6)
    assert "segments" in ms.message


def test_reduced_hessian_by_multiple_shooting_has_the_inertia_of_the_durations_one(
    case2_optimum,
):
    """The node states and continuity constraints eliminate to the switching-time problem,
    so both reduced Hessians are positive definite at the optimum and have the tangent
    dimension of ``g = 0`` (arcs minus one)."""
    from acrobot_ocp.optimal import dense_trajectory, second_order_check
    from acrobot_ocp.optimal.multiple_shooting import ms_reduced_hessian

    problem, sto, lam0 = case2_optimum
    layout = layout_for(sto.durations, sto.h_max)
    states = node_states(problem, sto.arc_controls, sto.durations, layout, STAGES)
    eig, scale, rank, dim = ms_reduced_hessian(
        problem, sto.arc_controls, sto.durations, states, layout
    )
    m = len(sto.arc_controls)
    assert dim == m - 1 and rank == layout.n_nodes * 4 + 1
    assert eig.size == m - 1 and eig.min() > 1e-9 * scale
    traj = dense_trajectory(problem, sto.arc_controls, sto.durations, lam0)
    single = second_order_check(problem, sto, traj)
    multiple = second_order_check(problem, sto, traj, ms_nodes=(layout, states))
    assert single["verdict"] == multiple["verdict"] == "strict_local_minimum"
    assert single["tangent_dim"] == multiple["tangent_dim"] == m - 1


def test_switching_times_from_the_energy_law_stay_on_the_target():
    """Weak-map point 2 (``beta = 2``, 8.5 s, 9 arcs): the energy law's arcs are on the
    target, and the solve from them must end on it and faster. With IPOPT's default ceiling
    on the constraint violation (``theta_max_fact = 1e4``) its first step went to ``|g| = 44``
    and no solve came back; the ceiling at 1 keeps the iterates near the target."""
    from acrobot_ocp import load_model, make_acrobot

    z0 = (3.3343360215549454, 0.1894902668016345, -0.31118648441428665, -0.9103236486191624)
    problem = Problem(make_acrobot(load_model("banavar_mahindrakar")), np.array(z0), beta=2.0)
    trajectory = simulate(problem)
    fb = structure_from_trajectory(trajectory, problem)
    assert fb.tf == pytest.approx(8.499030656, abs=1e-6) and len(fb.arc_controls) == 9
    anchors = (np.asarray(trajectory.t)[1:], np.asarray(trajectory.z)[1:])
    sto = solve_switching_times(
        problem, fb.arc_controls, fb.durations, ms_horizon=0.0, anchors=anchors
    )
    assert sto.success, sto.message
    assert sto.terminal_residual <= 1e-9
    assert sto.tf < fb.tf - 1e-3


def test_the_search_optimum_is_polished_from_where_it_stands():
    """The hanging rest to the catch set (Table I's model, beta = 4): the search grid's
    optimum has 10 arcs and 7.088 s, the last arc 27 ms. Re-solved on the accurate grid by
    multiple shooting from that solution, IPOPT's adaptive barrier first went to a violation
    of 0.74 and ran to its iteration cap, and the case ended ``failed``; started as a
    solution (a small monotone barrier) it converges where it stands."""
    from acrobot_ocp import load_suite

    problem = next(p for p in load_suite("balance.toml") if p.name == "balance_hanging_rest")
    problem = problem.replace(target="catch")
    durations = [
        0.1745778687, 0.5600631429, 0.6811864893, 0.9642629971, 1.1838773035, 1.4703846802,
        0.5052314097, 0.9860127546, 0.5349802546, 0.0273643518,
    ]  # fmt: skip
    controls = [(-4.0) * (-1.0) ** k for k in range(len(durations))]
    sto = solve_switching_times(problem, controls, durations, ms_horizon=0.0)
    assert sto.status == "converged_ms" and sto.success, sto.message
    assert sto.tf == pytest.approx(7.0879412547, abs=1e-9)
    assert sto.terminal_residual <= 1e-10
    assert len(sto.arc_controls) == 10 and np.all(sto.durations > 0.0)
