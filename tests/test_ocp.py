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
    problem = Problem(DoubleIntegrator(), np.array([1.0, 0.0]), beta=1.0)
    return solve_min_time(problem, None, N=100, method=RK4(substeps=1), tf_max=5.0)


def test_double_integrator_time_and_structure(di_result: OCPResult) -> None:
    r = di_result
    exact = double_integrator_optimum([1.0, 0.0], 1.0)
    assert r.success, r.message
    assert r.strategy == "direct"
    assert abs(r.tf - exact.tf) < 1e-6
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
