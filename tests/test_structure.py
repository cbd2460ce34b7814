"""Switching-structure detection on synthetic direct solutions and on feedback trajectories."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from acrobot_ocp import DoubleIntegrator, Problem, double_integrator_optimum, load_problem
from acrobot_ocp.structure import detect_structure, structure_from_trajectory


def _di_direct(N: int, z0=(1.0, 0.0), beta: float = 1.0) -> SimpleNamespace:
    """An exact 'direct solution' of the double integrator on N intervals: interval means of
    the optimal control and the analytic costate at the nodes."""
    problem = Problem(DoubleIntegrator(), np.array(z0), beta=beta)
    opt = double_integrator_optimum(z0, beta)
    t = np.linspace(0.0, opt.tf, N + 1)
    u = np.empty(N)
    for k in range(N):
        a, b = t[k], t[k + 1]
        before = max(0.0, min(b, opt.switch_time) - a)
        u[k] = (before * opt.arc_controls[0] + (b - a - before) * opt.arc_controls[1]) / (b - a)
    lam = np.column_stack([np.full(N + 1, opt.lam0[0]), opt.lam0[1] - opt.lam0[0] * t])
    mu = np.sign(u) * 0.1
    return SimpleNamespace(t_nodes=t, u=u, lam_nodes=lam, mu_u=mu, tf=opt.tf, problem=problem)


@pytest.mark.parametrize("N", [10, 25, 101])
def test_double_integrator_structure_and_switch_time(N):
    res = _di_direct(N)
    st = detect_structure(res)
    assert st.status == "bang_bang"
    assert st.arc_controls == (-1.0, 1.0)
    assert st.signature == "-+"
    # The mean-preserving estimate is exact for an interval holding the switch.
    assert st.switch_times == pytest.approx([1.0], abs=1e-12)
    # The costate is exact too: its zero is at t = 1.
    assert st.switch_times_s_a == pytest.approx([1.0], abs=1e-12)
    assert st.sign_agreement == 1.0
    assert st.multiplier_agreement == 1.0
    assert st.durations == pytest.approx([1.0, 1.0], abs=1e-12)
    assert not st.chattering and not st.singular_windows


def test_singular_window_flagged():
    res = _di_direct(60)
    u = res.u.copy()
    u[20:40] = 0.1  # a sustained unsaturated window ...
    lam = res.lam_nodes.copy()
    lam[20:41, 1] = 1e-4  # ... where the switching function is tiny
    st = detect_structure(
        SimpleNamespace(t_nodes=res.t_nodes, u=u, lam_nodes=lam, problem=res.problem)
    )
    assert st.status == "singular_candidate"
    assert len(st.singular_windows) == 1
    t0, t1 = st.singular_windows[0]
    assert t0 == pytest.approx(res.t_nodes[20]) and t1 == pytest.approx(res.t_nodes[40])


def test_chattering_flagged():
    N = 40
    t = np.linspace(0.0, 2.0, N + 1)
    u = np.ones(N)
    u[10:20] = np.where(np.arange(10) % 2 == 0, -1.0, 1.0)  # one-interval arcs in a row
    lam = np.column_stack([np.zeros(N + 1), -np.ones(N + 1)])
    problem = Problem(DoubleIntegrator(), np.array([1.0, 0.0]), beta=1.0)
    st = detect_structure(SimpleNamespace(t_nodes=t, u=u, lam_nodes=lam, problem=problem))
    assert st.chattering
    assert st.status == "chattering"
    assert st.short_arcs >= 9


def test_inconsistent_costate_reported():
    res = _di_direct(20)
    st = detect_structure(
        SimpleNamespace(t_nodes=res.t_nodes, u=res.u, lam_nodes=-res.lam_nodes, problem=res.problem)
    )
    assert st.status == "inconsistent"
    assert st.sign_agreement == 0.0


def test_bad_input_is_a_value_error():
    res = _di_direct(10)
    with pytest.raises(ValueError, match="t_nodes"):
        detect_structure(
            SimpleNamespace(t_nodes=res.t_nodes[:-1], u=res.u, lam_nodes=res.lam_nodes)
        )


def test_to_dict_and_plot():
    st = detect_structure(_di_direct(10))
    d = st.to_dict()
    assert d["signature"] == "-+" and d["switch_times"] == pytest.approx([1.0])
    assert st.plot() is not None


def test_structure_from_feedback_trajectory():
    from acrobot_ocp.simulate import simulate

    problem = load_problem("table1_case3.toml")
    traj = simulate(problem)
    st = structure_from_trajectory(traj)
    assert st.source == "feedback"
    assert st.tf == pytest.approx(traj.tf, abs=1e-12)
    assert st.signature == "+-"
    assert st.switch_times == pytest.approx(np.asarray(traj.switch_times)[:1], abs=1e-12)
    assert np.all(np.abs(st.arc_controls) == problem.beta)
