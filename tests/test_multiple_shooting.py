"""Multiple shooting of the switching-time problem (acrobot_ocp.optimal.multiple_shooting)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from acrobot_ocp import DoubleIntegrator, Problem, double_integrator_optimum, load_problem
from acrobot_ocp.optimal import solve_switching_times
from acrobot_ocp.optimal.flow import H_COARSE, STAGES, arc_states, steps_for
from acrobot_ocp.optimal.multiple_shooting import (
    SEGMENT,
    layout_for,
    ms_halved_step_change,
    node_states,
    node_times,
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
