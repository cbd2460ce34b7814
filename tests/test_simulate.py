"""Event-exact hybrid simulation: switches, surface, Lyapunov decrease, kick, coast, LQR."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from acrobot_ocp.feedback import (
    GlobalEnergyLaw,
    LQRBalance,
    ReducedEnergyLaw,
    lqr_design,
    switching_function,
)
from acrobot_ocp.problem import load_problem
from acrobot_ocp.simulate import Arc, Trajectory, simulate

CASES = ("table1_case1.toml", "table1_case2.toml", "table1_case3.toml")


@pytest.fixture(scope="module")
def table1():
    return {name: simulate(load_problem(name)) for name in CASES}


@pytest.fixture(scope="module")
def problem():
    return load_problem("table1_case1.toml")


def random_starts(problem, n=50, seed=2026):
    """``n`` states below the target energy (S < 0), angles uniform, momenta N(0, 1)."""
    rng = np.random.default_rng(seed)
    model = problem.model
    out = []
    while len(out) < n:
        z = np.concatenate([rng.uniform(-np.pi, np.pi, 2), rng.normal(0.0, 1.0, 2)])
        if model.S(z, problem.eps) < 0.0:
            out.append(z)
    return out


# ------------------------------------------------------------------------ the energy phase
@pytest.mark.parametrize("name", CASES)
def test_table1_reaches_surface_exactly(table1, name):
    tr = table1[name]
    assert tr.reason == "reached_surface" and tr.success and tr.status == 0
    assert isinstance(tr, Trajectory) and all(isinstance(a, Arc) for a in tr.arcs)
    assert abs(tr.S_tf()) < 1e-10
    # the last sample is z(tf)
    assert tr.t[-1] == tr.tf
    assert abs(tr.problem.model.S(tr.z[-1], tr.problem.eps)) < 1e-10
    # the surface was not crossed before: S < 0 at every earlier sample
    S = tr.problem.model.S(tr.z[:-1], tr.problem.eps)
    assert np.all(S < 0.0)
    assert tr.phase_times == {"energy": 0.0, "coast": None, "balance": None}
    assert tr.events[-1].kind == "surface" and tr.events[-1].t == tr.tf


@pytest.mark.parametrize("name", CASES)
def test_switches_are_zeros_and_sign_constant_between(table1, name):
    tr = table1[name]
    model = tr.problem.model
    assert tr.n_switches >= 1
    z_sw = tr.sample(tr.switch_times)
    s_sw = switching_function(model, z_sw)
    assert np.max(np.abs(s_sw)) < 1e-9
    # every event time is a sample, and the switch states recorded in the events match
    switch_events = [e for e in tr.events if e.kind == "switch"]
    np.testing.assert_array_equal([e.t for e in switch_events], tr.switch_times)
    assert set(tr.switch_times) <= set(tr.t)
    np.testing.assert_allclose(np.array([e.z for e in switch_events]), z_sw, atol=1e-12)
    # control constant with sign -sign(s) between consecutive switches, alternating across
    edges = np.concatenate([[0.0], tr.switch_times, [tr.tf]])
    signs = []
    for a, b in itertools.pairwise(edges):
        inside = (tr.t >= a) & (tr.t < b)
        u = tr.u[inside]
        assert np.all(np.abs(u) == tr.problem.beta)
        assert np.all(u == u[0])
        signs.append(np.sign(u[0]))
        # u = -beta sign(s) strictly inside the arc
        tm = np.linspace(a, b, 23)[1:-1]
        s = switching_function(model, tr.sample(tm))
        assert np.all(-np.sign(s) == np.sign(u[0]))
    assert all(x == -y for x, y in itertools.pairwise(signs))
    # the right-continuous control: at a switch the sample carries the new arc's control
    for k, ts in enumerate(tr.switch_times):
        assert tr.u[tr.t == ts][0] == signs[k + 1] * tr.problem.beta


def lyapunov_increase(tr):
    model = tr.problem.model
    ts = np.linspace(0.0, tr.tf, 3001)
    V2 = model.Ehat(tr.sample(ts)) ** 2 / 2
    V2_samples = tr.energy() ** 2 / 2
    return max(np.max(np.diff(V2)), np.max(np.diff(V2_samples)))


@pytest.mark.parametrize("name", CASES)
def test_V2_non_increasing_table1(table1, name):
    assert lyapunov_increase(table1[name]) <= 1e-9


def test_V2_non_increasing_random_starts(problem):
    """50 random states below the surface (fixed seed): all reach it with V2 non-increasing."""
    for z0 in random_starts(problem):
        tr = simulate(problem.replace(z0=z0, name="random"))
        assert tr.reason == "reached_surface", (z0, tr.message)
        assert abs(tr.S_tf()) < 1e-10
        assert lyapunov_increase(tr) <= 1e-9
        if tr.n_switches:
            s = switching_function(tr.problem.model, tr.sample(tr.switch_times))
            assert np.max(np.abs(s)) < 1e-9


def test_switch_times_independent_of_tolerance():
    for name in CASES:
        p = load_problem(name)
        loose = simulate(p, rtol=1e-10, atol=1e-10)
        tight = simulate(p, rtol=1e-12, atol=1e-12)
        assert loose.n_switches == tight.n_switches
        assert np.max(np.abs(loose.switch_times - tight.switch_times)) < 1e-8
        assert abs(loose.tf - tight.tf) < 1e-8


def test_numpy_rhs_gives_the_same_trajectory(problem):
    a = simulate(problem)
    b = simulate(problem, rhs="numpy")
    assert a.n_switches == b.n_switches
    np.testing.assert_allclose(a.switch_times, b.switch_times, atol=1e-10)
    assert abs(a.tf - b.tf) < 1e-10


# -------------------------------------------------------------------- the set B and the kick
@pytest.mark.parametrize("key", ["dd", "du", "ud"])
def test_global_law_leaves_B_and_reaches_surface(problem, key):
    z0 = problem.model.equilibria()[key]
    tr = simulate(problem.replace(z0=z0, name=key))
    assert tr.reason == "reached_surface", tr.message
    assert tr.events[0].kind == "kick" and tr.events[0].t == 0.0
    kick = tr.arcs[0]
    assert kick.kind == "kick" and kick.u == problem.delta
    assert kick.t1 == pytest.approx(GlobalEnergyLaw().kick_duration)
    assert abs(tr.S_tf()) < 1e-10
    assert lyapunov_increase(tr) <= 1e-9
    # the kick is not a switch, and only one kick happens
    assert sum(e.kind == "kick" for e in tr.events) == 1
    assert np.all(tr.switch_times > kick.t1)


@pytest.mark.parametrize("key", ["dd", "du", "ud"])
def test_reduced_law_stays_on_B(problem, key):
    """At rest on B, chi = 0 makes s = 0, sign(0) = 0 gives u = 0: an equilibrium. The kick
    of the global law exists to leave it."""
    z0 = problem.model.equilibria()[key]
    tr = simulate(problem.replace(z0=z0), law=ReducedEnergyLaw())
    assert tr.reason == "equilibrium" and not tr.success
    assert math.isnan(tr.tf)
    assert np.all(tr.z == z0) and np.all(tr.u == 0.0)
    assert tr.n_switches == 0
    # string form of the law option
    assert simulate(problem.replace(z0=z0), law="reduced").reason == "equilibrium"


def test_reduced_law_equals_global_law_off_B(problem):
    a = simulate(problem, law="global")
    b = simulate(problem, law=ReducedEnergyLaw())
    np.testing.assert_array_equal(a.switch_times, b.switch_times)
    assert a.law == "global" and b.law == "reduced"


def test_start_at_rest_off_B(problem):
    """At rest away from B, s = 0 at t = 0: the first arc follows the drift of s."""
    tr = simulate(problem.replace(z0=np.array([2.5, 0.3, 0.0, 0.0])))
    assert tr.reason == "reached_surface"
    assert lyapunov_increase(tr) <= 1e-9
    assert not any(e.kind == "kick" for e in tr.events)


# ---------------------------------------------------------------- limits, failure as data
def test_max_switches_and_max_time(problem):
    tr = simulate(problem, max_switches=2)
    assert tr.reason == "max_switches" and tr.status != 0 and not tr.success
    assert tr.n_switches == 2 and math.isnan(tr.tf)
    tr = simulate(problem, max_time=1.0)
    assert tr.reason == "max_time" and tr.t_end == pytest.approx(1.0)
    assert math.isnan(tr.tf)


def test_start_above_surface(problem):
    z0 = np.array([0.05, -0.05, 0.0, 0.0])  # near upright: Ehat > -eps
    assert problem.model.S(z0, problem.eps) > 0
    tr = simulate(problem.replace(z0=z0))
    assert tr.reason == "above_surface" and tr.tf == 0.0 and tr.n_switches == 0


def test_settings_table_is_used(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(
        'z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\n[feedback]\nmax_switches = 3\nrtol = 1e-10\n'
    )
    tr = simulate(load_problem(path))
    assert tr.reason == "max_switches" and tr.n_switches == 3
    assert tr.options["rtol"] == 1e-10
    # keyword arguments override the file
    assert simulate(load_problem(path), max_switches=100).reason == "reached_surface"


# ------------------------------------------------------------------------ coast and balance
def test_balance_settings_from_file(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(
        'z0 = ["pi", 0.0, 0.0, 1.0]\nbeta = 4.0\n[feedback]\nbalance = true\n'
        "hold_time = 1.5\ncatch_level = 10.0\nQ = [10.0, 10.0, 1.0, 1.0]\nR = 1\n"
        "kick_duration = 0.2\n"
    )
    tr = simulate(load_problem(path))
    assert tr.reason == "caught"
    assert tr.t_end == pytest.approx(tr.phase_times["balance"] + 1.5, abs=1e-12)
    assert tr.lqr is not None and tr.lqr.catch_level == 10.0
    assert simulate(load_problem(path), balance=False).reason == "reached_surface"
    tr = simulate(load_problem(path).replace(z0=np.array([np.pi, 0.0, 0.0, 0.0])), balance=False)
    assert tr.arcs[0].kind == "kick" and tr.arcs[0].t1 == pytest.approx(0.2)


def test_coast_conserves_energy_and_case2_is_caught():
    p = load_problem("table1_case2.toml")
    tr = simulate(p, balance=True)
    assert tr.reason == "caught" and tr.success, tr.message
    t_catch = tr.phase_times["balance"]
    assert tr.phase_times["coast"] == tr.tf and t_catch > tr.tf
    assert [e.kind for e in tr.events if e.kind in ("surface", "catch")] == ["surface", "catch"]
    coast = [a for a in tr.arcs if a.phase == "coast"]
    assert coast and all(a.u == 0.0 for a in coast)
    ts = np.linspace(coast[0].t0, coast[-1].t1, 2001)
    E = p.model.energy(tr.sample(ts))
    E0 = p.model.energy(tr.sample([tr.tf])[0])
    assert np.max(np.abs(E - E0)) / abs(E0) < 1e-9
    # the catch is on the boundary of the catch region, the balance drives to upright
    d = tr.lqr
    z_catch = tr.sample([t_catch])[0]
    assert d.cost_to_go(z_catch) <= d.catch_level * (1 + 1e-9)
    assert d.cost_to_go(tr.z[-1]) < 1e-6
    assert np.max(np.abs(tr.u)) <= p.beta
    bal = tr.t >= t_catch
    assert np.max(np.abs(tr.control(np.linspace(t_catch, tr.t_end, 500)))) <= p.beta
    np.testing.assert_allclose(tr.u[bal], d.control(tr.z[bal], p.beta), atol=1e-12)
    # the energy phase alone is what the OCP comparison sees
    e = tr.energy_phase()
    assert e.reason == "reached_surface" and e.t[-1] == tr.tf
    assert all(a.phase == "energy" for a in e.arcs)
    np.testing.assert_array_equal(e.switch_times, tr.switch_times)
    assert e.u[-1] == e.arcs[-1].u


def test_long_coast_conserves_energy(problem):
    tr = simulate(problem, balance=True, max_time=40.0)
    coast = [a for a in tr.arcs if a.phase == "coast"]
    assert tr.reason == "max_time" and coast
    ts = np.linspace(coast[0].t0, coast[-1].t1, 4001)
    E = problem.model.energy(tr.sample(ts))
    E0 = problem.model.E_uu - problem.eps
    assert np.max(np.abs(E - E0)) / abs(E0) < 1e-9


def test_lqr_from_inside_catch_region_converges(problem):
    """Starts inside x^T P x < 0.5 (within the ellipsoid where the linear loop is unsaturated,
    level ~0.89): the LQR takes over at t = 0 and brings the acrobot upright, |u| <= beta."""
    opts = LQRBalance()
    d = lqr_design(problem.model, opts.Q, opts.R, catch_level=opts.catch_level)
    assert np.all(d.eigenvalues.real < 0)
    L = np.linalg.cholesky(d.P)
    rng = np.random.default_rng(7)
    for _ in range(5):
        v = rng.normal(size=4)
        x = np.sqrt(0.5) * np.linalg.solve(L.T, v / np.linalg.norm(v))
        tr = simulate(problem.replace(z0=x), balance=opts, max_time=10.0)
        assert tr.reason == "caught", tr.message
        assert tr.phase_times["balance"] == 0.0
        assert d.cost_to_go(tr.z[-1]) < 1e-6 * d.cost_to_go(x)
        assert np.max(np.abs(tr.u)) <= problem.beta
        assert np.max(np.abs(tr.control(np.linspace(0, tr.t_end, 400)))) <= problem.beta


# ------------------------------------------------------------------------- interface, io
def test_sample_and_dict(table1):
    tr = table1["table1_case1.toml"]
    np.testing.assert_allclose(tr.sample(tr.t), tr.z, atol=1e-12)
    with pytest.raises(ValueError, match="times must lie"):
        tr.sample([tr.tf + 1.0])
    d = tr.to_dict()
    text = json.dumps(d)
    back = json.loads(text)
    assert back["tf"] == tr.tf and back["switch_times"] == tr.switch_times.tolist()
    assert back["reason"] == "reached_surface" and len(back["t"]) == tr.t.size
    assert tr.arcs[0].sol(0.0).shape == (4,) and tr.arcs[0].sol([0.0, 0.1]).shape == (4, 2)
    # frozen
    with pytest.raises(AttributeError):
        tr.tf = 1.0  # type: ignore[misc]


def test_plot_returns_figure(table1):
    fig = table1["table1_case2.toml"].plot()
    assert len(fig.axes) == 6


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("body", "match"),
    [
        ('z0 = ["pi", 0, 0.5, 0.5]\nbeta = 0.0\n', "beta"),
        ('z0 = ["pi", 0, 0.5, 0.5]\nbeta = -4.0\n', "beta"),
        ('z0 = ["pi", 0, 0.5, 0.5]\nbeta = 4.0\neps = 0.0\n', "eps"),
        ('z0 = ["pi", 0, 0.5, 0.5]\nbeta = 4.0\neps = 100.0\n', "energy range"),
        ('z0 = ["pi", "nan", 0.5, 0.5]\nbeta = 4.0\n', "z0"),
        ('z0 = ["pi", 0, 0.5, inf]\nbeta = 4.0\n', "non-finite"),
        ('z0 = ["pi", 0, 0.5, 0.5]\nbeta = 4.0\nbetta = 1.0\n', "unknown key"),
        ('z0 = ["pi", 0, 0.5, 0.5]\nbeta = 4.0\n[feedback]\nrtoll = 1e-9\n', "unknown key"),
    ],
)
def test_bad_problem_files(tmp_path, body, match):
    path = tmp_path / "bad.toml"
    path.write_text(body)
    with pytest.raises(ValueError, match=match):
        simulate(load_problem(path))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rtol": -1.0}, "rtol"),
        ({"atol": 0.0}, "atol"),
        ({"max_time": float("inf")}, "max_time"),
        ({"max_switches": -1}, "max_switches"),
        ({"law": "fancy"}, "unknown energy law"),
        ({"rhs": "fortran"}, "rhs"),
        ({"balance": "yes"}, "balance"),
    ],
)
def test_bad_options(problem, kwargs, match):
    with pytest.raises(ValueError, match=match):
        simulate(problem, **kwargs)


def test_bad_settings_value(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text('z0 = ["pi", 0, 0.5, 0.5]\nbeta = 4.0\n[feedback]\nrtol = "tight"\n')
    with pytest.raises(ValueError, match="rtol"):
        simulate(load_problem(path))


# ------------------------------------------------------------- guards (safety nets)
def test_missed_double_zero_inside_one_step_is_found():
    """A double zero of s between two step ends is found from the negative minimum."""
    from types import SimpleNamespace

    from acrobot_ocp.simulation import _missed_switch

    def sol(t):
        return np.array([(np.asarray(t) - 1.0) ** 2 - 0.01, 0.0, 0.0, 0.0])

    res = SimpleNamespace(
        t=np.array([0.0, 2.0]), t_events=[np.array([]), np.array([]), np.array([1.0])], sol=sol
    )
    t = _missed_switch(res, lambda y: float(y[0]), 1.0, 0.0)
    assert t == pytest.approx(0.9, abs=1e-14)
    # a positive minimum is no crossing
    res.sol = lambda t: np.array([(np.asarray(t) - 1.0) ** 2 + 0.01, 0.0, 0.0, 0.0])
    assert _missed_switch(res, lambda y: float(y[0]), 1.0, 0.0) is None


def test_sliding_is_reported(problem, monkeypatch):
    """Sliding cannot happen below the upright energy (see test_feedback); if the new control
    pushed s back at a switch, the simulator stops with reason "sliding" instead of looping."""
    import acrobot_ocp.simulation as sim  # the module whose energy phase reads switching_rate

    real = sim.switching_rate
    tr_ok = simulate(problem)
    monkeypatch.setattr(sim, "switching_rate", lambda model, z, u: float(u))
    tr = simulate(problem)
    assert tr.reason == "sliding" and not tr.success
    assert tr.events[-1].kind == "sliding"
    assert tr.t_end == pytest.approx(tr_ok.switch_times[0], abs=1e-9)
    monkeypatch.setattr(sim, "switching_rate", real)


def test_the_simulator_module_and_the_old_import_path_agree():
    """``acrobot_ocp.simulation`` is the module; the package's ``simulate`` and the old path
    ``acrobot_ocp.simulate`` name the same function and result types."""
    import acrobot_ocp
    import acrobot_ocp.simulation as simulation
    import acrobot_ocp.trajectory as trajectory
    from acrobot_ocp.simulate import Arc as OldArc
    from acrobot_ocp.simulate import Trajectory as OldTrajectory
    from acrobot_ocp.simulate import simulate as old_simulate

    assert simulation.simulate is old_simulate is acrobot_ocp.simulate
    assert OldTrajectory is trajectory.Trajectory and OldArc is trajectory.Arc
