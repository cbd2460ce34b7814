"""The field of extremals: first arrivals on the energy surface over sampled costate directions."""

from __future__ import annotations

import itertools
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from acrobot_ocp import DoubleIntegrator, Problem, load_problem, plot_extremal_field
from acrobot_ocp.extremals import costate_directions, sample_extremals
from acrobot_ocp.optimal import refine

#: The Table I optima of this toolkit (tests/test_compare.py, the README's quick start).
TABLE1_TF = {
    "table1_case1": 4.7631901830,
    "table1_case2": 4.4107167842,
    "table1_case3": 2.3948819011,
}


def _first_arrival(problem: Problem, controls, durations) -> float:
    """First time the bang-bang control ``controls`` on ``durations`` (the last arc extended
    by 0.5 s) reaches ``S = 0``, integrated accurately and independently of the field's RK4."""
    model, eps = problem.model, float(problem.eps)
    z, t = np.asarray(problem.z0, dtype=float), 0.0
    surface = lambda _t, y: float(model.S(y, eps))  # noqa: E731
    surface.terminal = True
    for k, (u, d) in enumerate(zip(controls, durations, strict=True)):
        span = d + (0.5 if k == len(controls) - 1 else 0.0)
        sol = solve_ivp(
            lambda _t, y, u=u: model.f(y, u), (0.0, span), z, method="DOP853",
            rtol=1e-11, atol=1e-12, events=surface,
        )  # fmt: skip
        if sol.t_events[0].size:
            return t + float(sol.t_events[0][0])
        z, t = sol.y[:, -1], t + d
    return math.inf


@pytest.mark.parametrize("name", sorted(TABLE1_TF))
def test_no_sampled_extremal_arrives_before_the_optimum(name):
    """Every bang-bang control is admissible, so none reaches the surface before the optimum
    ``tf*``. Re-integrated accurately, the 8 earliest of 1024 extremals (6 reach the surface
    by 1.05 tf* on case 2) arrive no earlier than Table I's optima, the earliest within 2 %
    of them (measured: 0.19 %, 1.5 %, 0.001 % above). Their sampled hits (RK4, h = 0.02 s,
    switches interpolated) are off the accurate arrivals by at most 0.005, 0.019, 0.006 s."""
    problem = load_problem(f"{name}.toml")
    tf = TABLE1_TF[name]
    field = sample_extremals(problem, t_max=1.05 * tf, samples=1024)
    assert field.status == "sampled" and field.reached >= 4, field.message
    earliest = np.argsort(field.t_hit)[: min(8, field.reached)]
    arrivals = []
    for i in earliest:
        t_hit = float(field.t_hit[i])
        d = np.diff([0.0, *field.switch_times[i], t_hit])
        controls = [float(field.u0[i]) * (-1.0) ** k for k in range(d.size)]
        arrival = _first_arrival(problem, controls, d)
        assert abs(arrival - t_hit) < 0.04, (name, arrival, t_hit)
        arrivals.append(arrival)
    assert min(arrivals) >= tf - 1e-8, (name, arrivals)
    assert min(arrivals) <= 1.02 * tf, (name, arrivals)


def test_starts_are_distinct_bang_bang_arcs_earliest_first():
    problem = load_problem("table1_case1.toml")
    field = sample_extremals(problem, t_max=5.0, samples=512)
    starts = field.starts(4)
    assert 1 <= len(starts) <= 4
    beta = float(problem.beta)
    hits = [t for t, _, _ in starts]
    assert hits == sorted(hits) and hits[0] == pytest.approx(float(np.min(field.t_hit)))
    for t, controls, durations in starts:
        assert sum(durations) == pytest.approx(t, abs=1e-12)
        assert all(d > 0.0 for d in durations)
        assert all(abs(u) == beta for u in controls)
        assert all(a == -b for a, b in itertools.pairwise(controls))
    for (_, ua, da), (_, ub, db) in itertools.combinations(starts, 2):
        same_shape = ua[0] == ub[0] and len(da) == len(db)
        assert not same_shape or np.max(np.abs(np.subtract(da, db))) >= 0.05


def test_the_field_is_deterministic_for_a_seed():
    problem = load_problem("table1_case3.toml")
    a = sample_extremals(problem, t_max=2.6, samples=256, seed=1)
    b = sample_extremals(problem, t_max=2.6, samples=256, seed=1)
    c = sample_extremals(problem, t_max=2.6, samples=256, seed=2)
    assert np.array_equal(a.t_hit, b.t_hit) and np.array_equal(a.lam0, b.lam0)
    assert not np.array_equal(a.lam0, c.lam0)
    assert np.allclose(np.linalg.norm(a.lam0, axis=1), 1.0)
    assert a.lam0.shape == (256, 4) and a.t_hit.shape == (256,)
    json.dumps(a.to_dict())


def test_the_directions_are_read_back_from_the_disk_cache_bit_for_bit(tmp_path, monkeypatch):
    """A process that finds the directions in its disk cache reads them, exactly as the
    Sobol draw gives them, without importing scipy.stats."""
    from scipy.stats import norm, qmc

    drawn = norm.ppf(np.clip(qmc.Sobol(3, scramble=True, seed=7).random(32), 1e-12, 1 - 1e-12))
    drawn /= np.linalg.norm(drawn, axis=1, keepdims=True)
    script = (
        "import sys; from acrobot_ocp.extremals import costate_directions as c; "
        "d = c(3, 32, 7); print(int('scipy.stats' in sys.modules), d.tobytes().hex())"
    )
    env = {**os.environ, "ACROBOT_OCP_CACHE": str(tmp_path), "ACROBOT_OCP_PREBUILT": ""}
    runs = [
        subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                       text=True, check=True).stdout.split()
        for _ in range(2)
    ]  # fmt: skip
    assert [r[0] for r in runs] == ["1", "0"]  # drawn and stored, then read
    assert len(list(tmp_path.glob("field_directions_*"))) == 1
    for _, values in runs:
        assert bytes.fromhex(values) == drawn.tobytes()
    monkeypatch.setenv("ACROBOT_OCP_CACHE", str(tmp_path))  # not the user's cache
    assert np.array_equal(costate_directions(3, 32, 7), drawn)
    assert not costate_directions(3, 32, 7).flags.writeable


def test_a_forked_field_is_the_serial_one():
    """Half of the directions integrated in a forked child: the same numbers to the bit."""
    problem = load_problem("table1_case1.toml")
    serial = sample_extremals(problem, t_max=5.0, samples=512)
    forked = sample_extremals(problem, t_max=5.0, samples=512, fork=True)
    assert np.array_equal(serial.t_hit, forked.t_hit) and serial.reached >= 4
    assert all(map(np.array_equal, serial.switch_times, forked.switch_times))


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_the_field_saves_and_loads_exactly(tmp_path, suffix):
    from acrobot_ocp import load, save

    field = sample_extremals(load_problem("table1_case3.toml"), t_max=2.6, samples=64)
    back = load(save(field, tmp_path / f"field{suffix}"))
    assert type(back) is type(field) and back.status == field.status == "sampled"
    assert np.array_equal(back.t_hit, field.t_hit) and np.array_equal(back.lam0, field.lam0)
    assert all(map(np.array_equal, back.switch_times, field.switch_times))
    assert back.starts(4) == field.starts(4)


def test_none_reached_is_a_status():
    problem = load_problem("table1_case1.toml")
    field = sample_extremals(problem, t_max=0.5, samples=64)
    assert field.status == "none_reached" and field.reached == 0
    assert field.starts(4) == []
    assert "none of 64" in field.message


def test_invalid_input():
    problem = load_problem("table1_case3.toml")
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="samples"):
            sample_extremals(problem, t_max=2.0, samples=bad)
    with pytest.raises(ValueError, match="t_max"):
        sample_extremals(problem, t_max=math.nan)
    with pytest.raises(ValueError, match="h must be positive"):
        sample_extremals(problem, t_max=2.0, h=-0.01)
    target = Problem(DoubleIntegrator(), np.array([1.0, 0.0]), beta=1.0)
    with pytest.raises(ValueError, match="scalar terminal surface"):
        sample_extremals(target, t_max=3.0)
    with pytest.raises(ValueError, match="field_samples"):
        refine(problem, field_samples=-1)


def test_plot_extremal_field():
    import matplotlib.pyplot as plt

    field = sample_extremals(load_problem("table1_case3.toml"), t_max=2.6, samples=128)
    fig = field.plot()
    assert fig.axes and fig.axes[0].get_ylabel() == "first hitting time, s"
    _, ax = plt.subplots()
    assert plot_extremal_field(field, ax=ax) is ax.figure


def test_the_field_starts_in_the_basin_of_the_optimum():
    """random20_04: the earliest extremals of the field start in the basin of 4.3582825 s,
    which the chain verifies. With IPOPT's default filter ceiling the descent over structures
    from the feedback and direct starts alone ended at 4.5158429 s, 3.5 % slower; with the
    ceiling at 1 (``acrobot_ocp.ipopt``) it reaches the same optimum, never a better one."""
    from acrobot_ocp import load_problems
    from acrobot_ocp.ocp import solve_min_time
    from acrobot_ocp.simulate import simulate

    problem = next(p for p in load_problems(["random20.toml"]) if p.name == "random20_04")
    fb = simulate(problem)
    direct = solve_min_time(problem, guess=fb, N=100)
    checks = {"check_doubling": False, "processes": 1}
    with_field = refine(problem, direct, feedback=fb, **checks)
    assert with_field.status == "optimal", with_field.message
    assert with_field.tf == pytest.approx(4.3582825478, abs=1e-8)
    assert with_field.pmp.max_residual <= 1e-8
    assert with_field.second_order["verdict"] == "strict_local_minimum"
    best = next(e for e in with_field.local_optima if e.get("best"))
    assert any(src.startswith("extremal #") for src in best["sources"]), best["sources"]
    without = refine(problem, direct, feedback=fb, field_samples=0, verify_pmp=False, **checks)
    assert without.success, without.message
    assert without.tf >= with_field.tf - 1e-9
