"""Pontryagin checks (acrobot_ocp.pmp): known optimum, construction identities, STM, degenerate.

The double integrator's minimum-time solution is known in closed form (T = 2, switch at 1 from
(1, 0) with beta = 1): the checks must pass there to 1e-8 and fail on a wrong switching time.
On the acrobot the identities of the construction (lam4(tf) = -1/u(tf), H(tf) = -1, lam(tf)
parallel to grad S, Remark 3) hold to 1e-10, and the state-transition matrix agrees with
independent costate integrations and with finite differences of the state flow.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib.figure import Figure
from scipy.integrate import solve_ivp

from acrobot_ocp.dynamics import make_acrobot
from acrobot_ocp.plots import plot_hamiltonian, plot_switching
from acrobot_ocp.pmp import ControlArcs, PMPReport, as_arcs, propagate, verify
from acrobot_ocp.problem import Problem, load_problem, load_problems
from acrobot_ocp.reference import DoubleIntegrator, double_integrator_optimum

TIGHT = {"method": "DOP853", "rtol": 1e-12, "atol": 1e-12}


# ------------------------------------------------------------------------------------ helpers
def di_problem(z0=(1.0, 0.0), beta=1.0) -> Problem:
    return Problem(DoubleIntegrator(), np.array(z0, dtype=float), beta=beta)


def di_optimal_arcs(z0, beta):
    opt = double_integrator_optimum(z0, beta)
    times = [0.0] + ([opt.switch_time] if opt.switch_time is not None else []) + [opt.tf]
    return opt, [(times[k], times[k + 1], opt.arc_controls[k]) for k in range(len(times) - 1)]


def flow_to(model, z0, arcs):
    """State at the end of the arcs (independent of pmp's own integration)."""
    z = np.array(z0, dtype=float)
    for t0, t1, u in arcs:
        sol = solve_ivp(lambda _t, y, u=u: model.f(y, u), (t0, t1), z, **TIGHT)
        z = sol.y[:, -1]
    return z


@pytest.fixture(scope="module")
def acrobot_case():
    """A bang-bang acrobot control of three arcs, with eps chosen so that it ends on S = 0.

    Built by hand (not by the feedback law) so that the construction identities are tested
    independently of the simulator.
    """
    model = make_acrobot()
    z0 = np.array([np.pi, 0.0, 0.5, 0.5])
    arcs = [(0.0, 0.6, 4.0), (0.6, 1.5, -4.0), (1.5, 2.3, 4.0)]
    z_tf = flow_to(model, z0, arcs)
    eps = -float(model.Ehat(z_tf))
    assert 0.0 < eps < 2 * model.E_uu  # a valid surface below the upright energy
    problem = Problem(model, z0, beta=4.0, eps=eps, name="hand_arcs")
    return problem, arcs, z_tf


# ----------------------------------------------------------------------- the double integrator
@pytest.mark.parametrize(("z0", "beta"), [((1.0, 0.0), 1.0), ((-0.5, 1.2), 2.0), ((0.3, 0.9), 1.0)])
def test_double_integrator_optimum_passes_to_1e8(z0, beta):
    opt, arcs = di_optimal_arcs(z0, beta)
    report = verify(di_problem(z0, beta), arcs, tol=1e-8)
    assert report.status == "ok", report.message
    assert report.satisfied, report.message
    assert report.max_residual <= 1e-8
    assert report.n_switches == 1
    assert abs(report.H_tf + 1.0) < 1e-12
    assert max(abs(report.H_range[0] + 1.0), abs(report.H_range[1] + 1.0)) < 1e-10
    # The costate is the textbook one: lam(0) of the closed form, normalised by H = -1.
    np.testing.assert_allclose(report.lam[0], opt.lam0, rtol=0, atol=1e-10)
    assert np.all(report.switch_time_gaps < 1e-10)
    assert report.sign_agreement > 1.0 - 1e-10
    np.testing.assert_allclose(report.orthogonality, 0.0, atol=1e-10)


def test_double_integrator_textbook_case_numbers():
    report = verify(di_problem(), [(0.0, 1.0, -1.0), (1.0, 2.0, 1.0)], tol=1e-8)
    # lam2(t) = 1 - t, lam1 = 1: lam(tf) = (1, -1), the zero of s_a at t = 1.
    np.testing.assert_allclose(report.lam_tf, [1.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(report.s_a_zeros, [1.0], atol=1e-12)
    assert report.tf == 2.0
    assert "fitted" in report.message  # m = nx: lam(tf) is fitted, and the report says so


def test_double_integrator_wrong_switching_time_fails():
    # Switch at 1.05 instead of 1 (and the symmetric end 2.1): misses the origin.
    report = verify(di_problem(), [(0.0, 1.05, -1.0), (1.05, 2.1, 1.0)], tol=1e-8)
    assert not report.satisfied
    # x(2.1) = 1 - 1.05^2 / 2 - 1.05^2 + 1.05^2 / 2 = 1 - 1.05^2, v(2.1) = 0.
    assert report.terminal_residual == pytest.approx(1.05**2 - 1.0, rel=1e-10)
    assert "terminal" in report.message


def test_double_integrator_extra_switch_reaching_the_origin_fails():
    # +1 for 0.3 s, then the optimal two-arc path from there: feasible (ends at z = 0) but not
    # extremal, so H and lam4 at the switches fail while the terminal residual passes.
    a = 0.3
    z1 = (1.0 + a * a / 2.0, a)
    opt = double_integrator_optimum(z1, 1.0)
    arcs = [(0.0, a, 1.0), (a, a + opt.switch_time, -1.0), (a + opt.switch_time, a + opt.tf, 1.0)]
    report = verify(di_problem(), arcs, tol=1e-8)
    assert report.residuals["terminal"] < 1e-12
    assert not report.satisfied
    assert report.residuals["H"] > 0.1
    assert report.residuals["switching"] > 0.01
    assert report.sign_agreement < 0.99


# ---------------------------------------------------------------------- acrobot construction
def test_acrobot_transversality_by_construction(acrobot_case):
    problem, arcs, z_tf = acrobot_case
    model = problem.model
    report = verify(problem, arcs)
    assert report.status == "ok", report.message
    u_tf = arcs[-1][2]
    assert report.u_tf == u_tf
    assert abs(report.lam_tf[3] - (-1.0 / u_tf)) < 1e-10
    assert abs(report.H_tf + 1.0) < 1e-10
    grad = model.grad_S(z_tf)
    cos = report.lam_tf @ grad / (np.linalg.norm(report.lam_tf) * np.linalg.norm(grad))
    assert abs(abs(cos) - 1.0) < 1e-10
    # nu = -1/(u(tf) chi(z(tf))) and lam(tf) = nu grad S, alpha = grad S / chi.
    chi = float(model.chi(z_tf))
    assert report.nu[0] == pytest.approx(-1.0 / (u_tf * chi), rel=1e-10)
    np.testing.assert_allclose(report.lam_tf, report.nu[0] * grad, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(report.alpha, grad / chi, rtol=1e-10, atol=1e-12)
    assert report.alpha[3] == pytest.approx(1.0, abs=1e-14)
    # Remark 3 (no damping): <f(z(tf)), lam(tf)> = 0.
    assert abs(float(model.f(z_tf) @ report.lam_tf)) < 1e-10
    assert abs(report.remark3) < 1e-10
    assert report.terminal_residual < 1e-9


def test_acrobot_hamiltonian_piecewise_constant_with_jumps(acrobot_case):
    problem, arcs, _ = acrobot_case
    report = verify(problem, arcs)
    np.testing.assert_allclose(report.switch_times, [0.6, 1.5], atol=0)
    # Each arc is sampled with both ends, so the boundaries are the repeated sample times.
    cuts = np.flatnonzero(np.diff(report.t) == 0.0) + 1
    per_arc = np.split(report.H, cuts)
    assert len(per_arc) == len(arcs)
    # H is constant on every arc (autonomous dynamics, constant u), to the accuracy of the
    # dense interpolants in the samples and better at the arc ends (H_range) ...
    for inside in per_arc:
        assert np.ptp(inside) < 1e-8 * max(1.0, float(np.max(np.abs(inside))))
    assert report.H_range[0] == pytest.approx(float(np.min(report.H)), abs=1e-8)
    assert report.H_range[1] == pytest.approx(float(np.max(report.H)), abs=1e-8)
    # ... and jumps at each switch by lam4(t_si) (u+ - u-).
    for k in range(len(report.switch_times)):
        left, right = per_arc[k][-1], per_arc[k + 1][0]
        lam4 = report.lam4_at_switches[k] * report.lam4_max
        assert right - left == pytest.approx(lam4 * (arcs[k + 1][2] - arcs[k][2]), abs=1e-8)
    # The Theorem-4 product is <alpha, Phi(t_si, tf)^T b> = lam4(t_si) / lam4(tf).
    flow = propagate(problem, arcs)
    for k, ts in enumerate(report.switch_times):
        v = flow.Phi(ts).T @ problem.model.b
        inner = float(report.alpha @ v)
        assert inner == pytest.approx(
            report.lam4_at_switches[k] * report.lam4_max / report.lam_tf[3], rel=1e-9
        )
        cos = inner / (np.linalg.norm(report.alpha) * np.linalg.norm(v))
        assert report.orthogonality[k] == pytest.approx(cos, rel=1e-12)


def test_stm_identity_and_costate_columns(acrobot_case):
    problem, arcs, z_tf = acrobot_case
    model = problem.model
    flow = propagate(problem, arcs)
    tf = arcs[-1][1]
    np.testing.assert_array_equal(flow.Phi(tf), np.eye(4))
    np.testing.assert_allclose(flow.z(tf), z_tf, atol=1e-10)

    # Independent: integrate (z, lam) backwards together from (z(tf), e_j) across the arcs.
    t_check = 0.25  # on the first arc, so two switches lie in between
    for j in range(4):
        y = np.concatenate([z_tf, np.eye(4)[j]])
        for t0, t1, u in reversed(arcs):
            t_end = max(t0, t_check)

            def rhs(_t, y, u=u):
                z, lam = y[:4], y[4:]
                return np.concatenate([model.f(z, u), -model.jac_f(z).T @ lam])

            y = solve_ivp(rhs, (t1, t_end), y, **TIGHT).y[:, -1]
            if t_end == t_check:
                break
        col = flow.Phi(t_check)[:, j]
        scale = float(np.max(np.abs(col)))
        np.testing.assert_allclose(y[4:], col, rtol=0, atol=1e-6 * max(1.0, scale))


@pytest.mark.parametrize("case", ["hand", "table1_case1"])
def test_backward_state_and_forward_dense_output_give_the_same_costate(
    case, acrobot_case, monkeypatch
):
    # The costate runs along a state integrated backwards beside it; with no drift allowed
    # every segment is redone along the forward dense output instead. Both are DOP853 at
    # 1e-12. Empty times give an empty (rows, 0) array, as an OdeSolution does.
    import acrobot_ocp.pmp.flow as pmp_flow  # the module that reads BACKWARD_DRIFT

    if case == "hand":
        problem, arcs, _ = acrobot_case
    else:
        problem = load_problem(f"{case}.toml")
        arcs = as_arcs(problem, pytest.importorskip("acrobot_ocp.simulate").simulate(problem))
    fast = propagate(problem, arcs)
    backward = slice(4, None)  # Phi's rows of the joint (z, Phi) output
    assert all(rows == backward for stm in fast.stm for rows in stm.rows)  # no drift
    monkeypatch.setattr(pmp_flow, "BACKWARD_DRIFT", -1.0)
    slow = propagate(problem, arcs)
    assert not any(rows == backward for stm in slow.stm for rows in stm.rows)
    scale = float(np.max(np.abs(slow.phi_nodes)))
    np.testing.assert_allclose(fast.phi_nodes, slow.phi_nodes, rtol=0, atol=1e-9 * scale)
    t_mid = 0.5 * (fast.boundaries[1] + fast.boundaries[2])
    assert fast.stm[0](np.zeros(0)).shape == (16, 0) and fast.state[0](np.zeros(0)).shape == (4, 0)
    np.testing.assert_allclose(fast.Phi(t_mid), slow.Phi(t_mid), rtol=0, atol=1e-8 * scale)


def test_costate_over_a_two_second_arc_as_accurate_as_a_tighter_integration(monkeypatch):
    # random20_14's optimum (its fourth arc lasts 2.0 s): with the backward state restarted
    # on short segments, Phi is as accurate as along the forward dense output.
    import acrobot_ocp.pmp.flow as pmp_flow  # the module that reads BACKWARD_DRIFT

    problem = next(p for p in load_problems(["random20.toml"]) if p.name == "random20_14")
    times = [0.0, 0.386980651, 1.068718751, 1.884472371, 3.890447057, 4.277948792]
    arcs = [(times[k], times[k + 1], -4.0 * (-1.0) ** k) for k in range(5)]
    flow = propagate(problem, arcs)
    assert [len(stm.parts) for stm in flow.stm] == [1, 2, 2, 5, 1]
    monkeypatch.setattr(pmp_flow, "BACKWARD_DRIFT", -1.0)  # along the forward dense output
    reference = propagate(problem, arcs, rtol=1e-13, atol=1e-13).phi_nodes
    scale = float(np.max(np.abs(reference)))
    np.testing.assert_allclose(flow.phi_nodes, reference, rtol=0, atol=4e-11 * scale)


def test_stm_against_finite_differences_of_the_flow(acrobot_case):
    # Phi(t, tf) = (d z(tf) / d z(t))^T: row i of Phi is the sensitivity of z(tf) to z_i(t).
    problem, arcs, _ = acrobot_case
    model = problem.model
    flow = propagate(problem, arcs)
    t_check = 0.9  # on the second arc, one switch lies in between
    z_t = flow.z(t_check)
    rest = [(max(t0, t_check), t1, u) for t0, t1, u in arcs if t1 > t_check]
    phi = flow.Phi(t_check)
    h = 1e-5
    for i in range(4):
        dz = np.zeros(4)
        dz[i] = h
        fd = (flow_to(model, z_t + dz, rest) - flow_to(model, z_t - dz, rest)) / (2 * h)
        scale = max(1.0, float(np.max(np.abs(phi))))
        np.testing.assert_allclose(fd, phi[i], rtol=0, atol=1e-6 * scale)


def test_wrong_switch_on_the_acrobot_is_seen(acrobot_case):
    # A hand-made control is no extremal: lam4 does not vanish at its switches.
    problem, arcs, _ = acrobot_case
    report = verify(problem, arcs)
    assert not report.satisfied
    assert report.residuals["switching"] > 1e-3
    assert report.residuals["H"] > 1e-3


def _case3_tf(problem, ts):
    """First time on S = 0 after u = +4 on [0, ts] and u = -4 afterwards (exact events)."""
    model = problem.model
    z = solve_ivp(lambda _t, y: model.f(y, 4.0), (0.0, ts), problem.z0, **TIGHT).y[:, -1]

    def surface(_t, y):
        return model.Ehat(y) + problem.eps

    surface.terminal = True
    surface.direction = 1
    sol = solve_ivp(lambda _t, y: model.f(y, -4.0), (ts, ts + 3.0), z, events=surface, **TIGHT)
    return float(sol.t_events[0][0])


def test_acrobot_one_switch_extremal_passes_and_a_shifted_switch_fails():
    # Table I case 3: the best single switch (+4 then -4), found by minimising tf over the
    # switching time -- with no costate -- is an extremal: the checks pass on it.
    from scipy.optimize import minimize_scalar

    problem = load_problem("table1_case3.toml")
    best = minimize_scalar(
        lambda ts: _case3_tf(problem, ts),
        bounds=(1.15, 1.35),
        method="bounded",
        options={"xatol": 1e-10},
    )
    ts, tf = float(best.x), float(best.fun)
    assert tf < 2.40  # faster than the energy law (2.4084 s)
    report = verify(problem, [(0.0, ts, 4.0), (ts, tf, -4.0)], tol=1e-5)
    assert report.satisfied, report.message
    assert report.max_residual < 1e-7  # ts from the minimiser, to its xatol
    assert abs(report.lam4_at_switches[0]) < 1e-8
    assert report.switch_time_gaps[0] < 1e-6
    assert report.sign_agreement > 1.0 - 1e-6
    # The same structure with the switch 2 ms late (and its own tf on S = 0) fails.
    late = ts + 2e-3
    wrong = verify(problem, [(0.0, late, 4.0), (late, _case3_tf(problem, late), -4.0)], tol=1e-5)
    assert wrong.terminal_residual < 1e-8
    assert not wrong.satisfied
    assert abs(wrong.lam4_at_switches[0]) > 1e-3
    # The zero of lam4 moves a little with the trajectory, so the gap is near, not at, 2 ms.
    assert 1e-3 < wrong.switch_time_gaps[0] < 3e-3


# ------------------------------------------------------------------------------ degenerate
def test_no_switching_is_vacuous_not_an_error():
    # From the switching curve the optimum is one arc: all checks still pass.
    z0 = (-0.5, 1.0)  # x = -v |v| / 2: on the switching curve for beta = 1
    opt, arcs = di_optimal_arcs(z0, 1.0)
    assert opt.switch_time is None
    report = verify(di_problem(z0), arcs, tol=1e-8)
    assert report.status == "no_switching"
    assert "no switching: Theorem 4 is vacuous" in report.message
    assert report.n_switches == 0
    assert report.lam4_at_switches.size == 0 and report.orthogonality.size == 0
    assert report.satisfied
    # A non-optimal single arc on the acrobot: vacuous Theorem 4 too, reported, not raised.
    model = make_acrobot()
    z0a = np.array([np.pi, 0.0, 0.5, 0.5])
    z_tf = flow_to(model, z0a, [(0.0, 0.7, 4.0)])
    prob = Problem(model, z0a, beta=4.0, eps=-float(model.Ehat(z_tf)))
    rep = verify(prob, [(0.0, 0.7, 4.0)])
    assert rep.status == "no_switching"
    assert "Theorem 4 is vacuous" in rep.message


@pytest.mark.parametrize("arcs", [[], [(0.0, 0.0, 4.0)], [(1.0, 1.0, -4.0), (1.0, 1.0, 4.0)]])
def test_too_short(arcs):
    problem = load_problem("table1_case1.toml")
    report = verify(problem, arcs)
    assert report.status == "too_short"
    assert "too short" in report.message
    assert not report.satisfied
    json.dumps(report.to_dict(), allow_nan=False)
    assert isinstance(report.plot(), Figure)  # an empty figure, no warning


def test_not_bang_bang(acrobot_case):
    problem, arcs, _ = acrobot_case
    soft = [arcs[0], (arcs[1][0], arcs[1][1], -2.0), arcs[2]]
    z_tf = flow_to(problem.model, problem.z0, soft)
    prob = problem.replace(eps=-float(problem.model.Ehat(z_tf)))
    report = verify(prob, soft)
    assert report.status == "not_bang_bang"
    assert "not bang-bang" in report.message
    assert not report.satisfied
    assert report.sign_agreement <= 1.0 - (0.9 / 2.3) + 1e-9  # the soft arc never agrees


def test_u_tf_zero_and_chi_zero_give_undefined_costate():
    model = make_acrobot()
    z0 = np.array([np.pi, 0.0, 0.5, 0.5])
    problem = Problem(model, z0, beta=4.0, eps=0.1)
    report = verify(problem, [(0.0, 0.5, 4.0), (0.5, 1.0, 0.0)])
    assert report.status == "undefined_costate"
    assert "u(tf) = 0" in report.message
    assert np.all(np.isnan(report.lam_tf))
    json.dumps(report.to_dict(), allow_nan=False)

    # End exactly where chi = qdot2 = 0 along u = +4: nu = -1/(u chi) is undefined.
    def chi_end(t):
        return float(model.chi(flow_to(model, z0, [(0.0, t, 4.0)])))

    grid = np.linspace(0.05, 3.0, 60)
    vals = [chi_end(t) for t in grid]
    k = next(i for i in range(len(grid) - 1) if vals[i] * vals[i + 1] < 0)
    from scipy.optimize import brentq

    t_zero = brentq(chi_end, grid[k], grid[k + 1], xtol=1e-15)
    report = verify(problem, [(0.0, t_zero, 4.0)])
    assert report.status == "undefined_costate"
    assert "chi(z(tf))" in report.message


def test_invalid_input_raises_one_line():
    problem = di_problem()
    with pytest.raises(ValueError, match="contiguous"):
        verify(problem, [(0.0, 1.0, -1.0), (1.5, 2.0, 1.0)])
    with pytest.raises(ValueError, match="non-finite"):
        verify(problem, [(0.0, float("nan"), -1.0)])
    with pytest.raises(ValueError, match="verify needs"):
        verify(problem, 3.0)
    with pytest.raises(ValueError, match="tol"):
        verify(problem, [(0.0, 1.0, -1.0)], tol=0.0)


# ------------------------------------------------------------------------ input reduction
def test_as_arcs_merges_equal_controls_and_optimal_result_duck_type():
    problem = di_problem()
    arcs = as_arcs(problem, [(0.0, 0.5, -1.0), (0.5, 1.0, -1.0), (1.0, 2.0, 1.0)])
    assert isinstance(arcs, ControlArcs)
    assert arcs.arcs == ((0.0, 1.0, -1.0), (1.0, 2.0, 1.0))

    class Optimal:  # the shape of an OptimalResult
        arc_controls = (-1.0, 1.0)
        switch_times = np.array([1.0])
        tf = 2.0

    arcs = as_arcs(problem, Optimal())
    assert arcs.source == "optimal" and arcs.arcs == ((0.0, 1.0, -1.0), (1.0, 2.0, 1.0))
    assert verify(problem, Optimal(), tol=1e-8).satisfied


def test_as_arcs_ocp_result_duck_type_and_costate_comparison():
    problem = di_problem()

    class Direct:  # the shape of an OCPResult: N = 4 intervals, exact multiplier costates
        t_nodes = np.linspace(0.0, 2.0, 5)
        u = np.array([-1.0, -1.0, 1.0, 1.0])
        z_nodes = np.array([[1.0, 0.0]] * 5)
        lam_nodes = np.column_stack([np.ones(5), 1.0 - np.linspace(0.0, 2.0, 5)])

    report = verify(problem, Direct(), tol=1e-8)
    assert report.source == "direct"
    assert report.satisfied
    assert report.costate_rel_diff is not None and report.costate_rel_diff < 1e-12
    bad = Direct()
    bad.lam_nodes = Direct.lam_nodes * 1.1
    assert verify(problem, bad).costate_rel_diff == pytest.approx(0.1, rel=1e-9)


# ------------------------------------------------------------------------- report and plots
def test_report_to_dict_and_plots(acrobot_case):
    problem, arcs, _ = acrobot_case
    report = verify(problem, arcs)
    assert isinstance(report, PMPReport)
    d = report.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert "lam_tf" in d and "samples" in d and len(d["samples"]["t"]) == report.t.size
    assert "samples" not in report.to_dict(samples=False)
    assert json.loads(text)["n_switches"] == 2
    assert report.t.shape == report.H.shape == report.s_a.shape == report.s.shape
    assert report.lam.shape == (report.t.size, 4)
    fig = report.plot()
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    import matplotlib.pyplot as plt

    _, ax = plt.subplots()
    assert plot_switching(report, ax=ax) is ax.figure
    assert isinstance(plot_hamiltonian(report), Figure)
    di = verify(di_problem(), [(0.0, 1.0, -1.0), (1.0, 2.0, 1.0)])
    assert di.s.size == 0  # no energy: only s_a is drawn
    assert isinstance(plot_switching(di, fig=plt.figure()), Figure)


# --------------------------------------------------------------- the feedback trajectories
@pytest.fixture(scope="module")
def table1_trajectories():
    simulate = pytest.importorskip("acrobot_ocp.simulate").simulate
    out = []
    for case in (1, 2, 3):
        problem = load_problem(f"table1_case{case}.toml")
        out.append((problem, simulate(problem)))
    return out


def test_table1_reports_are_deterministic_and_consistent(table1_trajectories):
    for problem, trajectory in table1_trajectories:
        first = verify(problem, trajectory)
        second = verify(problem, trajectory)
        assert first.to_dict() == second.to_dict()
        assert first.source == "feedback"
        assert first.n_switches == len(trajectory.switch_times)
        np.testing.assert_allclose(first.switch_times, trajectory.switch_times, atol=1e-12)
        assert first.tf == pytest.approx(trajectory.tf, abs=1e-12)
        # The re-integrated state ends on the surface; the construction identities hold.
        assert first.terminal_residual < 1e-8
        assert abs(first.H_tf + 1.0) < 1e-10
        assert abs(first.lam_tf[3] + 1.0 / first.u_tf) < 1e-10
        assert abs(first.remark3) < 1e-10
        # The feedback switches are zeros of s = Ehat chi.
        for ts in first.switch_times:
            assert np.min(np.abs(first.s_zeros - ts)) < 1e-8


def test_trajectory_with_empty_energy_phase_is_too_short():
    simulate = pytest.importorskip("acrobot_ocp.simulate").simulate
    problem = load_problem("table1_case1.toml").replace(z0=np.array([0.01, 0.0, 0.0, 0.0]))
    report = verify(problem, simulate(problem))
    assert report.status == "too_short"


# ------------------------------------------------------------ direct solutions (ocp.py)
def _direct_reports(problem, Ns, **kwargs):
    solve_min_time = pytest.importorskip("acrobot_ocp.ocp").solve_min_time
    out = []
    for N in Ns:
        result = solve_min_time(problem, N=N, **kwargs)
        assert result.success, result.message
        out.append((result, verify(problem, result)))
    return out


def test_direct_costates_converge_to_the_stm_costate_double_integrator():
    # From (0.25, 1) the switch sits at t_s / tf = 0.683..., never on a grid node, so the
    # direct solution is a non-extremal that converges as N grows -- and so do its costates.
    z0 = (0.25, 1.0)
    opt = double_integrator_optimum(z0, 1.0)
    runs = _direct_reports(di_problem(z0), (50, 100, 200), tf_max=10.0)
    raw = [r.costate_rel_diff for _, r in runs]
    scaled = [r.costate_rel_diff_scaled for _, r in runs]
    tf_err = [res.tf - opt.tf for res, _ in runs]
    assert all(r.source == "direct" for _, r in runs)
    assert raw[0] > raw[1] > raw[2] and raw[2] < 5e-3
    assert scaled[0] > scaled[1] > scaled[2] and scaled[2] < 1e-5
    assert all(e >= -1e-9 for e in tf_err) and tf_err[0] > tf_err[1] > tf_err[2]
    # Verdict: the direct solution is close to, but not, an extremal.
    assert runs[-1][1].max_residual < 0.05 and not runs[-1][1].satisfied


@pytest.mark.heavy
def test_direct_costates_converge_on_table1_case3(table1_chain):
    pytest.importorskip("acrobot_ocp.ocp")
    problem = table1_chain.problem("table1_case3")
    # solve_min_time(problem, guess=simulate(problem), N=N), shared with the modules that
    # solve the same case on the same grids (tests/conftest.py).
    runs = []
    for N in (50, 100, 200):
        result = table1_chain.direct("table1_case3", N)
        assert result.success, result.message
        runs.append((result, verify(problem, result)))
    scaled = [r.costate_rel_diff_scaled for _, r in runs]
    assert scaled[0] > scaled[1] > scaled[2] and scaled[2] < 1e-5
    for _, r in runs:
        # The unscaled difference is the normalisation: H(tf) = -1 here, mean H = -1 in the
        # NLP; on the direct solution H is not constant (its switch sits on a grid node).
        assert r.costate_rel_diff == pytest.approx(abs(r.costate_scale - 1.0), rel=0.1)
        assert r.n_switches == 1


def test_trajectory_that_never_reaches_the_surface_says_so():
    simulate = pytest.importorskip("acrobot_ocp.simulate").simulate
    problem = load_problem("table1_case1.toml")
    trajectory = simulate(problem, max_time=2.0)  # the surface is reached at 5.57 s
    report = verify(problem, trajectory)
    assert not report.satisfied
    assert report.terminal_residual > 1.0
    assert "does not end on the target" in report.message
    assert trajectory.reason in report.message
