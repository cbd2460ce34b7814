"""Direct multiple-shooting minimum-time solver: a known optimum first, then the acrobot."""

from __future__ import annotations

import numpy as np
import pytest

from acrobot_ocp.ocp import CVODES, RK4, OCPResult, count_switches, solve_min_time
from acrobot_ocp.problem import Problem
from acrobot_ocp.reference import DoubleIntegrator, double_integrator_optimum


# ----------------------------------------------------------------------- double integrator
@pytest.fixture(scope="module")
def di_result() -> OCPResult:
    # The plain direct solve: with the switch exactly on node 50 and every interval on a
    # bound, the discrete multipliers are not unique (a constant added to lam2 is absorbed by
    # the bound multipliers, since mean(u) = 0); the interior-point solve from the start picks
    # the central one, which is the continuous costate.
    problem = Problem(DoubleIntegrator(), np.array([1.0, 0.0]), beta=1.0)
    return solve_min_time(
        problem, None, N=100, method=RK4(substeps=1), tf_max=5.0, strategies=("direct",)
    )


def test_double_integrator_time_and_structure(di_result: OCPResult) -> None:
    r = di_result
    exact = double_integrator_optimum([1.0, 0.0], 1.0)
    assert r.success, r.message
    assert r.strategy == "direct"
    assert abs(r.tf - exact.tf) < 1e-6
    # The default chain (regularised homotopy first) reaches the same optimum.
    chain = solve_min_time(r.problem, None, N=100, method=RK4(substeps=1), tf_max=5.0)
    assert chain.success and chain.strategy == "regularised-homotopy"
    assert abs(chain.tf - exact.tf) < 1e-6
    assert np.allclose(chain.u, r.u, atol=1e-6)
    assert np.allclose(chain.lam_nodes[:, 0], 1.0, atol=1e-6)
    # u = -1 on [0, 1), +1 on [1, 2): the switch falls on node 50 of 100.
    assert np.allclose(r.u[:50], -1.0, atol=1e-6)
    assert np.allclose(r.u[50:], 1.0, atol=1e-6)
    assert count_switches(r.u, 1.0) == 1
    assert r.stats["max_defect"] < 1e-8
    assert np.max(np.abs(r.z_nodes[-1])) < 1e-8


def test_double_integrator_costate(di_result: OCPResult) -> None:
    """lam = (1, 1 - t) in the convention H = lam^T (f + b u) = -1, u = -beta sign(lam2)."""
    r = di_result
    exact = double_integrator_optimum([1.0, 0.0], 1.0)
    assert np.allclose(r.lam_nodes[0], exact.lam0, atol=1e-6)
    lam_exact = np.column_stack([np.full(r.N + 1, exact.lam0[0]), exact.lam0[1] - r.t_nodes])
    assert np.max(np.abs(r.lam_nodes - lam_exact)) < 1e-6
    # lam2 > 0 where u = -1, < 0 where u = +1 (u = -beta sign(lam2)); lam1 constant.
    assert np.all(r.lam_nodes[1:50, 1] > 0) and np.all(r.lam_nodes[51:, 1] < 0)
    # H = -1 at every node, transversality lam(tf) = nu (grad g = identity).
    assert np.max(np.abs(r.hamiltonian() + 1.0)) < 1e-6
    assert np.allclose(r.nu, r.lam_nodes[-1], atol=1e-12)
    assert np.allclose(r.nu, [1.0, -1.0], atol=1e-6)
    # Bound multipliers: lower bound active on the first arc (negative), upper on the second.
    assert np.all(r.mu_u[:49] < 0) and np.all(r.mu_u[51:] > 0)


def test_double_integrator_cvodes_and_other_start() -> None:
    z0 = np.array([-0.5, 1.0])
    exact = double_integrator_optimum(z0, 2.0)
    problem = Problem(DoubleIntegrator(), z0, beta=2.0)
    r = solve_min_time(problem, None, N=40, method=CVODES(), tf_max=4.0)
    assert r.success, r.message
    # The switch time is not on a node: the N = 40 grid is only within about one interval.
    assert exact.tf <= r.tf + 1e-9 and r.tf - exact.tf < 4.0 / 40
    r2 = solve_min_time(problem, None, N=40, method=RK4(substeps=2), tf_max=4.0)
    assert r2.success and abs(r2.tf - r.tf) < 1e-7


# ------------------------------------------------------------------- derivative assembly
def _reference_nlp(model, N: int, substeps: int, eps: float):
    """The NLP of ``ocp.transcription.build_nlp`` as one SX graph (layout as documented there)."""
    import casadi as ca

    from acrobot_ocp.ocp.transcription import _rk4_step

    nx = model.nx
    f, b = model.casadi["f"], ca.DM(model.b)
    s, zs, v = ca.SX.sym("s"), ca.SX.sym("zs", nx, N + 1), ca.SX.sym("v", N)
    z0, beta, e, T_ref = ca.SX.sym("z0", nx), ca.SX.sym("beta"), ca.SX.sym("eps"), ca.SX.sym("T")
    D, rho, c = ca.SX.sym("D", nx), ca.SX.sym("rho"), ca.SX.sym("c", N)
    Z = ca.diag(D) @ zs
    rows = [(Z[:, 0] - z0) / D]
    for k in range(N):
        h = T_ref * s * c[k]
        rows.append((_rk4_step(f, b, Z[:, k], beta * v[k], h, substeps) - Z[:, k + 1]) / D)
    g = ca.vertcat(*rows, model.terminal_function(eps)(Z[:, N]))
    w = ca.vertcat(s, ca.vec(zs), v)
    p = ca.vertcat(z0, beta, e, T_ref, D, rho, c)
    J = s + rho * ca.sumsqr(v) / N
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.shape[0])
    hess = ca.triu(ca.hessian(lam_f * J + ca.dot(lam_g, g), w)[0])
    return ca.Function("ref", [w, p, lam_f, lam_g], [g, ca.jacobian(g, w), hess])


@pytest.mark.parametrize("which", ["acrobot", "double_integrator"])
def test_assembled_derivatives_match_casadi_ad(which: str) -> None:
    """The per-interval Jacobian and Hessian blocks, mapped and assembled, equal CasADi's AD of
    the whole NLP (random point, random multipliers, a non-uniform grid; terminal with ng = 1
    and ng = 2)."""
    import casadi as ca

    from acrobot_ocp.dynamics import make_acrobot
    from acrobot_ocp.ocp.attempt import ipopt_options
    from acrobot_ocp.ocp.transcription import build_nlp

    # The substeps used elsewhere, so that the compiled blocks come from the disk cache.
    model, substeps = (make_acrobot(), 4) if which == "acrobot" else (DoubleIntegrator(), 2)
    N, eps = 7, 0.1
    built = build_nlp(model, N, RK4(substeps=substeps), ipopt_options(1e-10, 10, 10.0), None)
    ref = _reference_nlp(model, N, substeps, eps)
    rng = np.random.default_rng(4)
    nx = model.nx
    w = rng.normal(size=1 + nx * (N + 1) + N)
    w[0] = 0.9
    c = 0.5 + rng.random(N)
    c /= c.sum()
    p = np.concatenate([rng.normal(size=nx), [4.0, eps, 1.3], 1.0 + rng.random(nx), [0.3], c])
    lam_g = rng.normal(size=ref.size1_in(3))
    g_ref, jac_ref, hess_ref = (np.array(ca.densify(x)) for x in ref(w, p, 0.7, lam_g))
    g, jac = built.solver.get_function("nlp_jac_g")(w, p)
    hess = built.solver.get_function("nlp_hess_l")(w, p, 0.7, lam_g)
    assert np.allclose(np.array(g).ravel(), g_ref.ravel(), rtol=1e-12, atol=1e-12)
    scale = np.max(np.abs(jac_ref))
    assert np.max(np.abs(np.array(ca.densify(jac)) - jac_ref)) < 1e-12 * scale
    scale = np.max(np.abs(hess_ref))
    assert np.max(np.abs(np.array(ca.densify(hess)) - hess_ref)) < 1e-12 * scale
    # Upper triangle only, as IPOPT is handed it.
    assert np.all(np.tril(np.array(ca.densify(hess)), -1) == 0)


def test_compiled_and_virtual_machine_agree() -> None:
    """RK4(compiled=False) (CasADi's VM) gives the same solve as the compiled blocks."""
    problem = Problem(DoubleIntegrator(), np.array([1.0, 0.0]), beta=1.0)
    runs = [
        solve_min_time(problem, None, N=40, method=RK4(substeps=2, compiled=c), tf_max=5.0)
        for c in (True, False)
    ]
    assert all(r.success for r in runs)
    assert abs(runs[0].tf - runs[1].tf) < 1e-12
    assert np.allclose(runs[0].lam_nodes, runs[1].lam_nodes, atol=1e-9)


# ---------------------------------------------------------------------------------- acrobot
def _interior_nodes(r: OCPResult) -> np.ndarray:
    """Nodes away from switching: both neighbouring intervals (and theirs) on one bound."""
    beta = r.problem.beta
    on = np.abs(r.u) >= beta * (1 - 1e-6)
    sign = np.sign(r.u)
    good = np.zeros(r.N + 1, dtype=bool)
    for k in range(2, r.N - 1):
        window = slice(k - 2, k + 2)  # intervals k-2 .. k+1
        good[k] = bool(np.all(on[window]) and np.all(sign[window] == sign[k]))
    return good


@pytest.fixture(scope="module")
def table1(table1_chain):
    # The suite's cases in order: simulate(problem, balance=False) and
    # solve_min_time(problem, traj, N=100), shared with the other modules (tests/conftest.py).
    return [
        (table1_chain.problem(name), table1_chain.feedback(name), table1_chain.direct(name))
        for name in table1_chain.NAMES
    ]


def test_table1_converges_faster_than_feedback(table1) -> None:
    for problem, traj, r in table1:
        assert r.success, f"{problem.name}: {r.message}"
        assert r.tf <= traj.tf, problem.name
        assert r.stats["tf_max"] == traj.tf
        assert abs(problem.S(r.z_nodes[-1])) < 1e-8
        assert r.stats["max_defect"] < 1e-8
        assert np.allclose(r.z_nodes[0], problem.z0, atol=1e-12)
        assert np.all(np.abs(r.u) <= problem.beta * (1 + 1e-9))
        assert np.allclose(r.t_nodes, np.linspace(0, r.tf, r.N + 1))
        assert r.strategy in ("direct", "regularised-homotopy", "tf-continuation",
                              "grid-continuation")  # fmt: skip


def test_table1_bang_bang(table1) -> None:
    for problem, _, r in table1:
        assert r.bang_fraction >= 0.95, (problem.name, r.bang_fraction)
        assert r.switch_count >= 1


def test_table1_costates(table1) -> None:
    for problem, _, r in table1:
        grad = problem.model.grad_S(r.z_nodes[-1])
        lam = r.lam_nodes[-1]
        cosine = lam @ grad / (np.linalg.norm(lam) * np.linalg.norm(grad))
        # Parallel, and pointing against grad S: in the convention H = -1 the transversality
        # multiplier is nu = -1 / (u(tf) chi(z(tf))) < 0, since the energy rises onto the
        # surface (dS/dt = chi u > 0 at tf).
        assert abs(cosine) > 1 - 1e-6, (problem.name, cosine)
        assert r.nu[0] < 0
        nu_pmp = -1.0 / (r.u[-1] * problem.model.chi(r.z_nodes[-1]))
        # Equal up to the O(h) discretisation of the last interval.
        assert abs(r.nu[0] / nu_pmp - 1.0) < 0.1, (problem.name, r.nu[0], nu_pmp)
        # lam(tf) = nu grad S with the terminal multiplier.
        assert np.allclose(lam, r.nu[0] * grad, rtol=1e-9, atol=1e-9)
        # H = lam^T (f + b u): the tf-stationarity of the NLP makes its mean over the nodes
        # -1 (to the RK4 error of dF/dh). Per node it is NOT within 1e-2 of -1 at N = 100:
        # H is constant on each arc but jumps at each switch by du * lam4(t_s), because the
        # uniform grid snaps the switches to nodes where lam4 is O(h), not zero. The
        # switch-time optimisation downstream removes this.
        H = r.hamiltonian()
        assert abs(H.mean() + 1.0) < 1e-3, (problem.name, H.mean())
        good = _interior_nodes(r)
        assert good.sum() >= 0.6 * r.N
        assert np.max(np.abs(H[good] + 1.0)) < 0.25, (problem.name, H[good].min(), H[good].max())
        # The switching function lam4 (nearly) vanishes where the control switches.
        sw = np.flatnonzero(np.diff(np.sign(r.u)) != 0) + 1
        lam4_max = np.max(np.abs(r.lam_nodes[:, 3]))
        assert np.all(np.abs(r.lam_nodes[sw, 3]) < 0.05 * lam4_max), problem.name
        # u = -beta sign(lam4) on the saturated intervals (node k = left end of interval k).
        k = np.flatnonzero(good[:-1])
        assert np.all(np.sign(r.u[k]) == -np.sign(r.lam_nodes[k, 3])), problem.name


def test_result_dict_and_plot(table1) -> None:
    import json

    _, traj, r = table1[2]
    data = json.loads(json.dumps(r.to_dict()))
    assert data["tf"] == r.tf and data["strategy"] == r.strategy
    assert len(data["lam_nodes"]) == r.N + 1
    fig = r.plot(reference=traj)
    assert len(fig.axes) >= 5


# ------------------------------------------------------------------------------ bad problems
def test_nan_initial_state_is_rejected() -> None:
    from acrobot_ocp.dynamics import make_acrobot

    with pytest.raises(ValueError, match="non-finite"):
        Problem(make_acrobot(), np.array([np.pi, 0.0, np.nan, 0.0]), beta=4.0)


def test_horizon_too_short_is_a_clear_failure(table1) -> None:
    problem, traj, _ = table1[2]
    r = solve_min_time(problem, traj, N=100, tf_max=0.5 * traj.tf, max_iter=50)
    assert not r.success
    assert r.strategy == "best-iterate"
    assert "did not converge" in r.message
    assert r.tf <= 0.5 * traj.tf * (1 + 1e-12)
    assert r.iterations <= 50 * len(r.stats["attempts"])


def test_beta_too_small_is_a_clear_failure(table1) -> None:
    problem, traj, _ = table1[0]
    weak = problem.replace(beta=0.4)
    r = solve_min_time(weak, traj, N=100, max_iter=50)
    assert not r.success and r.strategy == "best-iterate"
    assert r.status != "Solve_Succeeded" or r.stats["max_defect"] > 1e-9


def test_invalid_arguments() -> None:
    problem = Problem(DoubleIntegrator(), np.array([1.0, 0.0]), beta=1.0)
    with pytest.raises(ValueError, match="tf_max"):
        solve_min_time(problem, None, N=20)
    with pytest.raises(ValueError, match="N must"):
        solve_min_time(problem, None, N=1, tf_max=3.0)
    with pytest.raises(ValueError, match="method"):
        solve_min_time(problem, None, N=20, tf_max=3.0, method="rk4")
    with pytest.raises(ValueError, match="strategies"):
        solve_min_time(problem, None, N=20, tf_max=3.0, strategies=("newton",))


@pytest.mark.heavy
def test_random20_all_converge() -> None:
    from acrobot_ocp.problem import load_suite
    from acrobot_ocp.simulate import simulate

    problems = load_suite("random20.toml")
    assert len(problems) == 20
    for problem in problems:
        traj = simulate(problem, balance=False)
        r = solve_min_time(problem, traj, N=100)
        assert r.success, f"{problem.name}: {r.message}"
        assert r.tf <= traj.tf
        assert abs(problem.S(r.z_nodes[-1])) < 1e-8 and r.stats["max_defect"] < 1e-8
        assert r.bang_fraction >= 0.95, (problem.name, r.bang_fraction)


@pytest.mark.heavy
def test_hard_random_starts_solved_by_the_homotopy() -> None:
    """Starts of the random20 distribution (another seed) on which IPOPT fails from the feedback
    start at rho = 0.1 and at rho = 1: the further first-stage weights (10, 30, 3) solve them
    within the homotopy."""
    import math

    from acrobot_ocp.dynamics import make_acrobot
    from acrobot_ocp.simulate import simulate

    rng = np.random.default_rng(12345)
    angles = np.array([math.pi, 0.0]) + rng.uniform(-0.5, 0.5, size=(40, 2))
    momenta = rng.uniform(-1.0, 1.0, size=(40, 2))
    model = make_acrobot()
    for i in (0, 13, 20, 27):
        problem = Problem(model, np.r_[angles[i], momenta[i]], beta=4.0, eps=0.1, delta=0.01)
        traj = simulate(problem, balance=False)
        r = solve_min_time(problem, traj, N=100)
        # Which strategy of the chain gets there first depends on the CPU's IPOPT path.
        assert r.success, (i, r.message)
        assert r.tf <= traj.tf and r.stats["max_defect"] < 1e-8
        assert abs(problem.S(r.z_nodes[-1])) < 1e-8 and r.bang_fraction >= 0.95, i


def test_strategy_registry_names_the_default_chain():
    """Every strategy of the default chain is a registered object carrying its own name."""
    from acrobot_ocp.ocp import DEFAULT_CHAIN, STRATEGIES

    assert set(DEFAULT_CHAIN) == set(STRATEGIES)
    assert all(STRATEGIES[name].name == name for name in STRATEGIES)


@pytest.mark.parametrize("refused", [1, 2, 3])
def test_the_homotopy_beside_its_first_stage_is_the_homotopy_in_turn(
    table1, monkeypatch, refused
) -> None:
    """The first-stage weights solved two at a time (the second of a pair in a forked
    child) give the attempts, and the solution, of trying the weights one after the other.
    The first ``refused`` weights are made to fail: with 1 the child's branch of the first
    pair is the one used, with 2 the next pair's weight solved here, with 3 its child's."""
    import dataclasses

    from acrobot_ocp.ocp.attempt import Session
    from acrobot_ocp.ocp.strategies import RHO_START

    run, adopt = Session.run, Session.adopt
    adopted: list[int] = []

    def run_refusing(self, n, g, rho, strategy, **kw):
        a = run(self, n, g, rho, strategy, **kw)
        cold = kw.get("prev") is None and kw.get("fix") is None
        if cold and rho in RHO_START[:refused] and g is self.g_N:
            a = self.attempts[-1] = dataclasses.replace(
                a, ipopt_ok=False, status="Refused_By_The_Test"
            )
        return a

    def adopt_counted(self, branch):
        adopted.append(len(branch[1]))
        return adopt(self, branch)

    monkeypatch.setattr(Session, "run", run_refusing)  # the forked child inherits it
    monkeypatch.setattr(Session, "adopt", adopt_counted)
    problem, traj, _ = table1[0]
    results = []
    for processes in (1, 2):
        adopted.clear()
        results.append(solve_min_time(problem, traj, N=100, processes=processes))
        assert len(adopted) == (refused + 1) // 2  # one branch adopted per refused pair
    serial, forked = results
    untimed = [
        [{k: v for k, v in a.items() if k != "time"} for a in r.stats["attempts"]]
        for r in (serial, forked)
    ]
    assert untimed[0] == untimed[1]
    assert [a["status"] for a in untimed[0][:refused]] == ["Refused_By_The_Test"] * refused
    assert serial.success == forked.success and serial.tf == forked.tf
    np.testing.assert_array_equal(serial.u, forked.u)
    assert serial.message == forked.message


# ------------------------------------------------------- the integrator sized by the warm start
#: A point of the weak map (sweeps/gap_map_weak.toml, index 1): a 12.6 s swing-up at beta = 1.5.
WEAK_Z0 = (3.3343360215549454, 0.1894902668016345, -0.31118648441428665, -0.9103236486191624)


def _grid_guess(problem: Problem, N: int = 100):
    from acrobot_ocp.ocp.warmstart import guess_from, state_scale
    from acrobot_ocp.simulate import simulate

    guess = guess_from(simulate(problem).energy_phase(), problem, N)
    return guess, state_scale(guess, problem)


def test_the_default_substeps_serve_table1(table1) -> None:
    """Table I's feedback starts are resolved by the default four RK4 steps (error 1e-6 to
    5e-5 of the state scale, below the 1e-3 of the default ``substep_tol``)."""
    from acrobot_ocp.ocp.transcription import accurate_substeps, rk4_error

    for problem, _, r in table1:
        guess, scale = _grid_guess(problem)
        assert rk4_error(problem.model, guess, 4, scale) <= 1e-4, problem.name
        assert accurate_substeps(problem.model, guess, scale, 4, 1e-3) == 4
        assert r.stats["method"] == repr(RK4(substeps=4))


def test_a_long_swing_up_gets_more_substeps() -> None:
    """Near the surface the weak map's swing-up moves fast: four steps err by about 1e-2 of the
    state scale; the chosen substeps are the fewest doublings that meet the tolerance, and
    each doubling divides the error by about 16 (RK4 is of order 4)."""
    from acrobot_ocp.dynamics import make_acrobot
    from acrobot_ocp.ocp.transcription import MAX_SUBSTEPS, accurate_substeps, rk4_error

    problem = Problem(make_acrobot(), np.array(WEAK_Z0), beta=1.5, eps=0.1)
    guess, scale = _grid_guess(problem)
    errors = [rk4_error(problem.model, guess, s, scale) for s in (4, 8, 16)]
    assert errors[0] > 1e-3
    assert 10.0 < errors[0] / errors[1] < 25.0 and 10.0 < errors[1] / errors[2] < 25.0
    for tol in (1e-3, 1e-4):
        chosen = accurate_substeps(problem.model, guess, scale, 4, tol)
        assert rk4_error(problem.model, guess, chosen, scale) <= tol
        assert rk4_error(problem.model, guess, chosen // 2, scale) > tol
    assert accurate_substeps(problem.model, guess, scale, 4, np.inf) == 4
    assert accurate_substeps(problem.model, guess, scale, 4, 1e-30) == MAX_SUBSTEPS
    assert accurate_substeps(problem.model, guess, scale, 5, 1e-30) == MAX_SUBSTEPS
    assert accurate_substeps(problem.model, guess, scale, 32, 1e-30) == 32  # never fewer


def test_the_direct_solve_sizes_only_its_default_integrator() -> None:
    """``solve_min_time`` sizes the RK4 of its options from the warm start, whatever form the
    warm start takes; an explicit method, no warm start or ``substep_tol = inf`` keep it."""
    from acrobot_ocp.dynamics import make_acrobot
    from acrobot_ocp.ocp.solve import _options, _sized_for
    from acrobot_ocp.ocp.warmstart import guess_from
    from acrobot_ocp.simulate import simulate

    problem = Problem(make_acrobot(), np.array(WEAK_Z0), beta=1.5, eps=0.1)
    opts, method = _options(problem, None)
    assert method == RK4(substeps=4)
    feedback = simulate(problem).energy_phase()
    on_grid = guess_from(feedback, problem, opts.N)
    for guess in (feedback, on_grid):
        assert _sized_for(method, problem, guess, opts).substeps == 8
    assert _sized_for(method, problem, None, opts) == method
    assert _sized_for(CVODES(), problem, feedback, opts) == CVODES()
    fixed = problem.replace(settings={"direct": {"substep_tol": float("inf")}})
    assert _sized_for(method, fixed, feedback, fixed.options("direct")) == method
    # A warm start with a non-finite state is left to IPOPT to fail on, not refused here.
    broken = type(on_grid)(on_grid.tf, np.where(np.arange(4) == 2, np.nan, on_grid.z), on_grid.u)
    assert _sized_for(method, problem, broken, opts) == method


def test_a_long_swing_up_gets_a_finer_grid_and_more_iterations() -> None:
    """A warm start of more than 10 bang arcs gets 10 intervals and 50 IPOPT iterations per
    arc (as the ``[direct]`` options say) and the smaller ceiling; Table I keeps its options,
    and ``intervals_per_arc = 0`` keeps ``N``. The arcs are counted from the switch times of a
    trajectory and from the sign changes of a grid's control alike."""
    from acrobot_ocp import load_problem
    from acrobot_ocp.dynamics import make_acrobot
    from acrobot_ocp.ocp.solve import LONG_CEILING, MANY_ARCS, _bang_arcs, _grid_for, _options
    from acrobot_ocp.ocp.warmstart import guess_from
    from acrobot_ocp.simulate import simulate

    assert LONG_CEILING < 1.0
    table1 = load_problem("table1_case1.toml")
    opts, _ = _options(table1, None)
    feedback = simulate(table1)
    assert _bang_arcs(feedback, table1, opts.N) == 7 <= MANY_ARCS
    assert _grid_for(table1, feedback, opts) == (opts, False)
    weak = Problem(make_acrobot(), np.array(WEAK_Z0), beta=1.0, eps=0.1)
    opts, _ = _options(weak, None)
    feedback = simulate(weak).energy_phase()
    arcs = len(feedback.switch_times) + 1
    assert arcs == 18
    assert _bang_arcs(guess_from(feedback, weak, 400), weak, 400) == arcs
    long, is_long = _grid_for(weak, feedback, opts)
    assert is_long and long.N == 10 * arcs and long.max_iter == 50 * arcs
    fixed = weak.replace(settings={"direct": {"intervals_per_arc": 0, "N": 120}})
    kept, is_long = _grid_for(weak, feedback, fixed.options("direct"))
    assert is_long and kept.N == 120 and kept.max_iter == 50 * arcs


@pytest.mark.heavy
def test_a_long_swing_up_converges_from_the_energy_law() -> None:
    """Weak-map point 0 (``beta = 1``, the energy law 18.8 s with 18 arcs): on 100 intervals
    no grid trajectory beats the energy law; on 180, with the smaller ceiling, the solve from
    the energy law converges, faster than it and above the optimum (18.7054345730 s)."""
    from acrobot_ocp.dynamics import make_acrobot
    from acrobot_ocp.simulate import simulate

    problem = Problem(make_acrobot(), np.array(WEAK_Z0), beta=1.0, eps=0.1)
    feedback = simulate(problem)
    r = solve_min_time(problem, guess=feedback)
    assert r.success, r.message
    assert r.N == 180
    assert 18.7054345730 < r.tf < feedback.tf
    assert r.stats["max_defect"] < 1e-8 and abs(problem.S(r.z_nodes[-1])) < 1e-8


# ------------------------------------------------------------------- grids on the switches
@pytest.mark.parametrize(
    ("knots", "N"),
    [((0.1, 0.35, 0.5, 0.9), 20), ((0.3,), 7), ((0.5, 0.5 + 1e-4, 0.8), 40), ((), 10)],
)
def test_a_knot_grid_has_a_node_on_every_knot(knots, N) -> None:
    """``N`` increasing intervals from 0 to 1, a node on every knot (one of two knots closer
    than a quarter of a uniform interval dropped), no interval much longer than uniform."""
    from acrobot_ocp.ocp.warmstart import knot_grid

    grid = knot_grid(np.array(knots), N)
    assert grid.shape == (N + 1,) and grid[0] == 0.0 and grid[-1] == 1.0
    assert np.all(np.diff(grid) > 0.0)
    kept = [k for i, k in enumerate(knots) if i == 0 or k - knots[i - 1] > 0.25 / N]
    assert all(np.min(np.abs(grid - k)) < 1e-15 for k in kept)
    assert np.max(np.diff(grid)) < 2.0 / N


def test_more_knots_than_intervals_give_a_uniform_grid() -> None:
    from acrobot_ocp.ocp.warmstart import knot_grid, uniform_grid

    assert np.array_equal(knot_grid(np.linspace(0.05, 0.95, 12), 10), uniform_grid(10))


def test_the_switches_of_a_grid_control_are_where_its_means_put_them() -> None:
    """A bang-bang control sampled on a grid, with switches inside intervals: the switch times
    recovered from the interval means are exact."""
    from acrobot_ocp.ocp.warmstart import Guess, switch_knots

    tf, N, beta = 2.0, 10, 3.0
    switches = (0.53, 1.2, 1.61)  # inside intervals 2 and 8, and on the node 1.2
    arcs = [(0.0, 0.53, beta), (0.53, 1.2, -beta), (1.2, 1.61, beta), (1.61, tf, -beta)]
    edges = np.linspace(0.0, tf, N + 1)
    u = np.zeros(N)
    for t0, t1, v in arcs:
        u += (np.clip(edges[1:], t0, t1) - np.clip(edges[:-1], t0, t1)) * v
    u /= np.diff(edges)
    guess = Guess(tf, np.zeros((N + 1, 2)), u)
    assert np.allclose(switch_knots(guess) * tf, switches, atol=1e-12)


def test_a_long_swing_up_warm_start_switches_on_its_nodes() -> None:
    """Weak-map point 0 (``beta = 1``, 18 arcs): on its grid the energy law's warm start is on a
    bound on every interval (a uniform grid holds 17 means between the bounds), and the
    grid is the one the direct solve reports its nodes on."""
    from acrobot_ocp.dynamics import make_acrobot
    from acrobot_ocp.ocp.warmstart import guess_from, knot_grid, switch_knots
    from acrobot_ocp.simulate import simulate

    problem = Problem(make_acrobot(), np.array(WEAK_Z0), beta=1.0, eps=0.1)
    feedback = simulate(problem).energy_phase()
    knots = switch_knots(feedback)
    assert knots.size == 17
    assert np.allclose(knots * feedback.tf, feedback.switch_times, atol=1e-12)
    grid = knot_grid(knots, 180)
    aligned = guess_from(feedback, problem, 180, grid)
    assert np.allclose(np.abs(aligned.u), 1.0, atol=1e-12)
    uniform = guess_from(feedback, problem, 180)
    assert np.count_nonzero(np.abs(uniform.u) < 1.0 - 1e-9) == 17
    assert np.allclose(aligned.nodes, grid * feedback.tf)


#: Weak-map point 44 (``beta = 2``): the energy law takes 9.22 s with 10 switches.
POINT44_Z0 = (3.512910995631861, 0.24793006762782804, -0.2917359830156987, 0.4504308752039421)


def test_a_long_swing_up_solves_on_the_switches_of_the_energy_law() -> None:
    """Weak-map point 44, from the energy law: on the grid with a node on each of its 10
    switches the direct solve converges, below the energy law's time, with its nodes on that
    grid; ``align_switches = False`` keeps the grid uniform."""
    from acrobot_ocp.dynamics import make_acrobot
    from acrobot_ocp.ocp.warmstart import knot_grid, switch_knots
    from acrobot_ocp.simulate import simulate

    problem = Problem(make_acrobot(), np.array(POINT44_Z0), beta=2.0, eps=0.1)
    feedback = simulate(problem).energy_phase()
    assert feedback.switch_times.size == 10
    r = solve_min_time(problem, guess=feedback)
    assert r.success, r.message
    assert r.N == 110 and r.tf < feedback.tf
    assert r.stats["max_defect"] < 1e-9 and abs(problem.S(r.z_nodes[-1])) < 1e-9
    grid = knot_grid(switch_knots(feedback), 110)
    assert np.allclose(r.t_nodes, r.tf * grid, rtol=0.0, atol=1e-12)
    assert np.max(np.diff(r.t_nodes)) > 1.05 * r.tf / 110  # not uniform
    plain = solve_min_time(problem, guess=feedback, align_switches=False, max_iter=1)
    assert np.allclose(np.diff(plain.t_nodes), plain.tf / 110)


def test_a_short_swing_up_is_uniform_unless_asked(table1) -> None:
    """Table I case 3 (one switch): uniform by default, a node on the energy law's switch
    with ``align_switches``; both converge to a time between the optimum (2.3948819011 s)
    and the energy law's."""
    from acrobot_ocp.ocp.warmstart import knot_grid, switch_knots

    problem, feedback, default = table1[2]
    aligned = solve_min_time(problem, guess=feedback, align_switches=True)
    assert default.success and aligned.success
    assert np.allclose(np.diff(default.t_nodes), default.tf / 100)
    grid = knot_grid(switch_knots(feedback), 100)
    assert np.allclose(aligned.t_nodes, aligned.tf * grid, rtol=0.0, atol=1e-12)
    switch = feedback.switch_times[0] / feedback.tf
    assert np.min(np.abs(aligned.t_nodes / aligned.tf - switch)) < 1e-14
    for r in (default, aligned):
        assert 2.3948819011 < r.tf < feedback.tf
