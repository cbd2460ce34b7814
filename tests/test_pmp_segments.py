"""The PMP check of a multiple-shooting extremal, segment by segment from its nodes
(acrobot_ocp.pmp.segments)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from acrobot_ocp import Problem
from acrobot_ocp.dynamics import make_acrobot
from acrobot_ocp.optimal import shoot_indirect_ms
from acrobot_ocp.pmp import ControlArcs, ExtremalNodes, propagate_segments, verify

#: Weak-map point 0 (paper model, beta = 1, eps = 0.1): the optimum takes 18.7054345730 s
#: over 18 arcs; the switch times to 1e-8 s, from which Newton finds it again.
WEAK_Z0 = (3.3343360215549454, 0.1894902668016345, -0.31118648441428665, -0.9103236486191624)
WEAK_SWITCHES = (
    0.31927874, 0.84585685, 1.46277685, 2.12683166, 2.8119411, 3.54340488, 4.38372476,
    5.29007765, 6.22196741, 7.15002733, 8.15597483, 9.26176443, 10.28777081, 11.16959132,
    12.47408592, 16.5885563, 18.52514761,
)  # fmt: skip
WEAK_TF = 18.7054345730


def _candidate(problem: Problem, ind) -> ControlArcs:
    """The arcs and the nodes of a multiple-shooting indirect solution."""
    times = [0.0, *ind.switch_times, ind.tf]
    arcs = tuple(zip(times[:-1], times[1:], ind.arc_controls, strict=True))
    nx = int(problem.model.nx)
    x = ind.node_states
    nodes = ExtremalNodes(ind.node_times, x[:, :nx], x[:, nx:])
    return ControlArcs(problem.z0, arcs, "optimal", nodes=nodes)


@pytest.fixture(scope="module")
def case2(case2_switching_times):
    """Table I case 2's extremal by multiple-shooting Newton (4.41 s, 10 segments)."""
    problem, sto = case2_switching_times
    ind = shoot_indirect_ms(problem, sto.arc_controls, sto.switch_times, sto.tf, sto.nu)
    assert ind.success, ind.message
    return problem, ind


def test_the_nodes_are_the_extremal_at_the_segment_starts(case2):
    """The solution's nodes: ``(z0, lam(0))`` at t = 0, then one per segment start of at
    most 0.5 s, every switch among them."""
    problem, ind = case2
    assert ind.node_times[0] == 0.0 and np.all(np.diff(ind.node_times) > 0.0)
    assert np.max(np.diff([*ind.node_times, ind.tf])) <= 0.5 + 1e-12
    assert np.allclose(ind.node_states[0], [*problem.z0, *ind.lam0], rtol=0.0, atol=0.0)
    for t in ind.switch_times:
        assert np.min(np.abs(ind.node_times - t)) <= 1e-12


def test_segments_and_one_flow_agree_where_one_flow_resolves(case2):
    """On a 4.4 s horizon both checks pass at 1e-8 and find the same costate: the segments'
    ``lam(tf)`` (the candidate's own) and the one flow's (transversality with ``H = -1``)."""
    problem, ind = case2
    candidate = _candidate(problem, ind)
    by_segments = verify(problem, candidate, tol=1e-8)
    one_flow = verify(problem, dataclasses.replace(candidate, nodes=None), tol=1e-8)
    assert by_segments.satisfied and one_flow.satisfied, (by_segments.message, one_flow.message)
    assert "segments integrated from the candidate's own nodes" in by_segments.message
    assert by_segments.residuals["continuity"] <= 1e-10
    assert by_segments.residuals["transversality"] <= 1e-10
    assert "continuity" not in one_flow.residuals
    scale = float(np.linalg.norm(one_flow.lam_tf))
    assert np.linalg.norm(by_segments.lam_tf - one_flow.lam_tf) <= 1e-9 * scale
    assert np.allclose(by_segments.nu, one_flow.nu, rtol=1e-9)
    assert by_segments.H_range == pytest.approx((-1.0, -1.0), abs=1e-9)
    np.testing.assert_allclose(by_segments.lam4_at_switches, 0.0, atol=1e-10)
    np.testing.assert_allclose(by_segments.orthogonality, one_flow.orthogonality, atol=1e-8)
    assert by_segments.sign_agreement == pytest.approx(1.0, abs=1e-10)


@pytest.mark.parametrize(("row", "part"), [(5, "z"), (5, "lam"), (0, "z")])
def test_a_broken_node_fails_the_continuity_check(case2, row, part):
    """A node moved by 1e-6 (a state, a costate, or the first state away from ``z0``) is a
    continuity defect of at least that size, and the check fails at 1e-8."""
    problem, ind = case2
    candidate = _candidate(problem, ind)
    nodes = candidate.nodes
    assert nodes is not None
    moved = {"z": nodes.z.copy(), "lam": nodes.lam.copy()}
    moved[part][row, 2] += 1e-6
    broken = dataclasses.replace(candidate, nodes=dataclasses.replace(nodes, **moved))
    report = verify(problem, broken, tol=1e-8)
    assert not report.satisfied
    # The incoming segment misses the node by 1e-6 (relative to its scale); the outgoing one
    # carries the shift to the next node, amplified by the flow.
    scale = max(1.0, float(np.max(np.abs(moved[part] if part == "lam" else moved["z"][row]))))
    assert report.residuals["continuity"] >= 0.99e-6 / scale


def test_nodes_that_do_not_fit_the_arcs_are_refused(case2):
    """Every arc must start at a node: a switch that is no node is an input error."""
    problem, ind = case2
    candidate = _candidate(problem, ind)
    nodes = candidate.nodes
    assert nodes is not None
    first_switch = int(np.argmin(np.abs(nodes.t - ind.switch_times[0])))
    keep = np.arange(nodes.t.size) != first_switch
    missing = ExtremalNodes(nodes.t[keep], nodes.z[keep], nodes.lam[keep])
    with pytest.raises(ValueError, match="arc #1's start"):
        propagate_segments(problem, dataclasses.replace(candidate, nodes=missing))
    with pytest.raises(ValueError, match="shape"):
        short = ExtremalNodes(nodes.t, nodes.z, nodes.lam[:-1])
        propagate_segments(problem, dataclasses.replace(candidate, nodes=short))


def test_a_long_swing_up_passes_only_segment_by_segment():
    """Weak-map point 0 (18.7 s, 17 switches): one flow from ``z0`` arrives 1e-7 off the
    surface and its costate, brought back from there, breaks ``H = -1`` by thousands; the
    same extremal checked over its 47 segments passes every condition at 1e-8."""
    problem = Problem(make_acrobot(), np.array(WEAK_Z0), beta=1.0, eps=0.1)
    controls = [(-1.0) ** (k + 1) for k in range(len(WEAK_SWITCHES) + 1)]
    ind = shoot_indirect_ms(problem, controls, WEAK_SWITCHES, WEAK_TF, [-0.0828546])
    assert ind.success and ind.residual <= 1e-9, ind.message
    assert ind.tf == pytest.approx(WEAK_TF, abs=1e-9)
    candidate = _candidate(problem, ind)
    by_segments = verify(problem, candidate, tol=1e-8)
    assert by_segments.satisfied, by_segments.message
    assert by_segments.max_residual <= 1e-8 and by_segments.n_switches == 17
    one_flow = verify(problem, dataclasses.replace(candidate, nodes=None), tol=1e-8)
    assert not one_flow.satisfied and one_flow.residuals["H"] > 1.0
