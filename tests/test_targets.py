"""Terminal targets: the minimum-time double integrator to the origin and to a disc (closed
forms), then the target key of problems and files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from acrobot_ocp import DoubleIntegrator, Problem, load_problem, solve_min_time
from acrobot_ocp.optimal import OptimalResult, refine
from acrobot_ocp.problem import PROBLEM_KEYS
from acrobot_ocp.terminal import TARGETS, Target, TargetAcrobot, base_model, terminal_jacobian

#: The direct solution's tf on N = 100 intervals, whose grid misses the switch by O(1/N).
DIRECT_TOL = 1e-3
#: The optimal chain's tf.
OPTIMAL_TOL = 1e-10


def _origin_time(x: float, v: float, beta: float) -> float:
    """Minimum time from ``(x, v)`` to the origin for ``x + v |v| / (2 beta) > 0``.

    The first arc ``u = -beta`` meets the switching curve ``x = v^2 / (2 beta)``, ``v < 0``,
    at ``v1 = -sqrt(beta x + v^2 / 2)`` (energy of the two parabolas); the switch comes at
    ``t1 = (v - v1) / beta`` and the second arc lasts ``-v1 / beta``, so
    ``T = (v + 2 sqrt(beta x + v^2 / 2)) / beta``.
    """
    assert x + v * abs(v) / (2.0 * beta) > 0.0
    return (v + 2.0 * math.sqrt(beta * x + v * v / 2.0)) / beta


def _direct_and_optimal(problem: Problem, exact: float) -> OptimalResult:
    """The direct and the refined solutions, both at the closed-form time ``exact``; the
    refined one is returned."""
    direct = solve_min_time(problem, tf_max=10.0)
    assert direct.success
    assert direct.tf == pytest.approx(exact, abs=DIRECT_TOL)
    result = refine(problem)
    assert result.status == "optimal"
    assert result.tf == pytest.approx(exact, abs=OPTIMAL_TOL)
    return result


def test_double_integrator_to_the_origin_closed_form():
    z0, beta = (1.0, 0.5), 1.0
    exact = _origin_time(*z0, beta)  # 0.5 + 2 sqrt(1.125) = 2.62132...
    problem = Problem(DoubleIntegrator(), np.array(z0), beta=beta, target="upright")
    assert problem.terminal_set == Target.point([0.0, 0.0])
    result = _direct_and_optimal(problem, exact)
    assert result.arc_controls == (-1.0, 1.0)
    assert result.switch_times == pytest.approx([(z0[1] + math.sqrt(1.125)) / beta], abs=1e-10)
    assert result.pmp is not None and result.pmp.max_residual <= 1e-8


def _disc_problem(v0: float, r: float, beta: float) -> Problem:
    """Start ``(-(v0^2 - r^2) / (2 beta), v0)``, target the disc ``x^2 + v^2 <= r^2``."""
    x0 = -(v0 * v0 - r * r) / (2.0 * beta)
    disc = Target.ellipsoid(np.eye(2), r * r, [0.0, 0.0], how="the disc of radius r")
    return Problem(DoubleIntegrator(), np.array([x0, v0]), beta=beta, target=disc)


@pytest.mark.parametrize("v0, r, beta", [(3.0, 1.0, 2.0), (2.5, 0.5, 1.0)])
def test_double_integrator_to_a_disc_closed_form(v0, r, beta):
    """Any admissible control keeps ``v(t) >= v0 - beta t``; the disc needs ``|v| <= r``, so
    ``T >= (v0 - r) / beta``. Full braking from ``x0 = -(v0^2 - r^2) / (2 beta)`` reaches
    ``(0, r)`` on the circle at exactly that time: ``T = (v0 - r) / beta``, one arc
    ``u = -beta``, ``lam(tf) = nu (0, 2 r)`` with ``nu = 1 / (2 r beta)`` from ``H = -1``."""
    exact = (v0 - r) / beta
    problem = _disc_problem(v0, r, beta)
    assert problem.S(problem.z0) < 0.0 and problem.terminal_set.scalar
    result = _direct_and_optimal(problem, exact)
    assert result.arc_controls == (-beta,)
    z_tf = result.trajectory.z[-1]
    assert z_tf == pytest.approx([0.0, r], abs=1e-9)
    # Transversality on the surface g = r^2 - |z|^2: lam(tf) = nu dg/dz = -2 nu z(tf).
    g, G = terminal_jacobian(problem.model, problem.eps, z_tf)
    assert abs(g[0]) <= 1e-9 and G[0] == pytest.approx([0.0, -2.0 * r], abs=1e-8)
    assert result.pmp is not None and result.pmp.max_residual <= 1e-8
    assert result.second_order["verdict"] == "strict_local_minimum"


def test_target_names_and_errors():
    assert TARGETS == ("energy", "upright", "catch")
    assert "target" in PROBLEM_KEYS
    problem = Problem(DoubleIntegrator(), np.array([1.0, 0.0]), beta=1.0)
    assert problem.target == "energy" and problem.terminal_set.kind == "energy"
    with pytest.raises(ValueError, match=r"^unknown target 'cat'; allowed: energy, upright"):
        problem.replace(target="cat")
    with pytest.raises(ValueError, match="needs an acrobot"):
        problem.replace(target="catch")
    with pytest.raises(ValueError, match="positive definite"):
        Target.ellipsoid(-np.eye(2), 1.0, [0.0, 0.0])


def test_acrobot_upright_target_from_a_file(tmp_path):
    path = tmp_path / "up.toml"
    path.write_text('z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\ntarget = "upright"\n')
    problem = load_problem(path)
    target = problem.terminal_set
    assert problem.target == "upright" and isinstance(problem.model, TargetAcrobot)
    # The centre is a whole number of turns of each angle, at rest.
    turns = np.array(target.center[:2]) / (2.0 * math.pi)
    assert turns == pytest.approx(np.round(turns), abs=1e-12)
    assert target.center[2:] == (0.0, 0.0) and "nearest" in target.how
    assert problem.S(np.array(target.center)) == pytest.approx(np.zeros(4), abs=1e-15)
    # The energy law still ends on the energy surface; the base model is the plain acrobot.
    assert problem.to_dict()["target"] == "upright"
    energy = problem.replace(target="energy")
    assert energy.model.cache_key == base_model(problem.model).cache_key
    bad = tmp_path / "bad.toml"
    bad.write_text('z0 = [0.1, 0.0, 0.0, 0.0]\nbeta = 4.0\ntarget = "balance"\n')
    with pytest.raises(ValueError, match="unknown target 'balance'"):
        load_problem(bad)
