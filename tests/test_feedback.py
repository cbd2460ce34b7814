"""Energy laws, the set B, the switching function and the LQR balance design."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from acrobot_ocp.dynamics import make_acrobot
from acrobot_ocp.feedback import (
    GlobalEnergyLaw,
    LQRBalance,
    ReducedEnergyLaw,
    lqr_design,
    on_B,
    switching_function,
    switching_rate,
    wrap_angles,
)

BETA = 4.0


@pytest.fixture(scope="module")
def model():
    return make_acrobot()


def test_wrap_angles_range_and_momenta_untouched():
    z = np.array([[np.pi, -np.pi, 0.3, -0.4], [3 * np.pi, 7.0, 1.0, 2.0], [-0.1, 0.2, 0.0, 0.0]])
    w = wrap_angles(z)
    assert np.all(w[:, :2] > -np.pi) and np.all(w[:, :2] <= np.pi)
    assert w[0, 0] == pytest.approx(np.pi) and w[0, 1] == pytest.approx(np.pi)
    assert w[1, 0] == pytest.approx(np.pi, abs=1e-12)
    assert w[1, 1] == pytest.approx(7.0 - 2 * np.pi, abs=1e-12)
    np.testing.assert_array_equal(w[:, 2:], z[:, 2:])
    np.testing.assert_allclose(w[2], z[2])


@pytest.mark.parametrize(
    "z",
    [
        (np.pi, 0.0, 0.0, 0.0),
        (np.pi, np.pi, 0.0, 0.0),
        (0.0, np.pi, 0.0, 0.0),
        (-np.pi, -np.pi, 0.0, 0.0),  # angles mod 2 pi
        (3 * np.pi, 2 * np.pi, 0.0, 0.0),
        (np.pi + 5e-7, -5e-7, 5e-7, -5e-7),  # within the default tolerance 1e-6
    ],
)
def test_on_B_members(z):
    assert on_B(np.array(z)) is True


@pytest.mark.parametrize(
    "z",
    [
        (0.0, 0.0, 0.0, 0.0),  # upright is not in B
        (np.pi, 0.0, 0.0, 1e-3),  # moving
        (np.pi + 1e-3, 0.0, 0.0, 0.0),  # displaced
        (np.pi / 2, 0.0, 0.0, 0.0),
    ],
)
def test_on_B_non_members(z):
    assert on_B(np.array(z)) is False


def test_on_B_batch_and_tolerance():
    zs = np.array([[np.pi, 0, 0, 0], [np.pi + 1e-4, 0, 0, 0], [0, 0, 0, 0]])
    np.testing.assert_array_equal(on_B(zs), [True, False, False])
    np.testing.assert_array_equal(on_B(zs, tol=1e-3), [True, True, False])
    with pytest.raises(ValueError, match="tolerance"):
        on_B(zs, tol=0.0)


def test_switching_function_is_Ehat_times_chi(model):
    rng = np.random.default_rng(1)
    zs = rng.normal(size=(20, 4))
    np.testing.assert_allclose(
        switching_function(model, zs), model.Ehat(zs) * model.chi(zs), rtol=1e-14
    )


def test_switching_rate_matches_finite_differences(model):
    rng = np.random.default_rng(2)
    for _ in range(5):
        z = rng.normal(size=4)
        for u in (-BETA, 0.0, BETA):
            h = 1e-6
            zdot = model.f(z, u)
            fd = (
                switching_function(model, z + h * zdot) - switching_function(model, z - h * zdot)
            ) / (2 * h)
            assert switching_rate(model, z, u) == pytest.approx(fd, rel=1e-6, abs=1e-8)


def test_no_sliding_below_upright_energy(model):
    """At chi = 0 with Ehat < 0 the control enters ds/dt with the negative factor Ehat (D^-1)_22.

    So u = +beta (the law's choice for s < 0) pushes s further negative at rate at least that
    of u = -beta: the two controls can never both point back at s = 0.
    """
    rng = np.random.default_rng(3)
    for _ in range(10):
        z = np.concatenate([rng.uniform(-np.pi, np.pi, 2), rng.normal(size=1), [0.0]])
        # choose p2 so that chi = 0: chi = Dinv21 p1 + Dinv22 p2
        c1 = model.chi(np.array([*z[:3], 1.0])) - model.chi(np.array([*z[:3], 0.0]))
        z[3] = -model.chi(np.array([*z[:3], 0.0])) / c1
        assert abs(model.chi(z)) < 1e-12
        if model.Ehat(z) >= 0.0:
            continue
        gain = (switching_rate(model, z, BETA) - switching_rate(model, z, -BETA)) / (2 * BETA)
        assert gain < 0.0
        # sliding would need rate(+beta) > 0 and rate(-beta) < 0 at once
        assert not (switching_rate(model, z, BETA) > 0 and switching_rate(model, z, -BETA) < 0)


def test_laws_pointwise(model):
    z = np.array([np.pi, 0.0, 0.5, 0.5])
    s = switching_function(model, z)
    expected = -BETA * np.sign(s)
    assert ReducedEnergyLaw()(model, z, BETA) == expected
    assert GlobalEnergyLaw()(model, z, BETA, 0.01) == expected
    rest = model.equilibria()["dd"]
    assert ReducedEnergyLaw()(model, rest, BETA) == 0.0  # sign(0) = 0: stays put
    assert GlobalEnergyLaw()(model, rest, BETA, 0.01) == 0.01  # the kick
    assert GlobalEnergyLaw().name == "global" and ReducedEnergyLaw().name == "reduced"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"on_B_tol": 0.0}, "on_B_tol"), ({"kick_duration": -1.0}, "kick_duration")],
)
def test_global_law_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GlobalEnergyLaw(**kwargs)


def test_lqr_riccati_and_stability(model):
    d = lqr_design(model, (10.0, 10.0, 1.0, 1.0), 1.0)
    A, B, Q, R, P = d.A, d.B, d.Q, d.R, d.P
    residual = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + Q
    assert np.max(np.abs(residual)) < 1e-8 * np.max(np.abs(P))
    np.testing.assert_allclose(P, P.T, atol=0)
    assert np.min(np.linalg.eigvalsh(P)) > 0.0
    np.testing.assert_allclose(np.linalg.eigvals(A - B @ d.K[None, :]), d.eigenvalues)
    assert np.max(d.eigenvalues.real) < -1.0  # closed loop stable with margin
    assert np.max(np.linalg.eigvals(A).real) > 0.0  # the upright is unstable in open loop
    # The linearisation is the model's Jacobian at upright and B is b.
    np.testing.assert_allclose(A, model.jac_f(np.zeros(4)))
    np.testing.assert_array_equal(B[:, 0], model.b)
    # scipy's own check of the same CARE
    P2 = scipy.linalg.solve_continuous_are(A, B, Q, R)
    np.testing.assert_allclose(P, P2, rtol=1e-10)


def test_lqr_control_saturated_and_catch_region(model):
    d = LQRBalance().design(model)
    x = np.array([0.01, -0.01, 0.0, 0.0])
    u_lin = -d.K @ x
    assert d.control(x, BETA) == pytest.approx(np.clip(u_lin, -BETA, BETA))
    assert abs(d.control(100 * x, BETA)) == BETA
    # wrapping: 2 pi away is the same state
    assert d.cost_to_go(x + np.array([2 * np.pi, -2 * np.pi, 0, 0])) == pytest.approx(
        d.cost_to_go(x), rel=1e-9
    )
    c_lin = d.linear_level(BETA)
    # on the boundary of the linear ellipsoid max |K x| = beta
    w, V = np.linalg.eigh(d.P)
    Pinv_half = V @ np.diag(w**-0.5) @ V.T
    direction = Pinv_half @ (Pinv_half @ d.K)
    xb = direction * np.sqrt(c_lin) / np.sqrt(direction @ d.P @ direction)
    assert d.cost_to_go(xb) == pytest.approx(c_lin, rel=1e-9)
    assert abs(d.K @ xb) == pytest.approx(BETA, rel=1e-9)
    assert d.inside(0.5 * xb, BETA) and not d.inside(np.array([1.0, 0, 0, 0]), BETA)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"R": 0.0}, "R must"),
        ({"R": float("nan")}, "R must"),
        ({"Q": (1.0, -1.0, 1.0, 1.0)}, "positive semidefinite"),
        ({"Q": (1.0, 1.0)}, "4 entries"),
        ({"catch_level": -1.0}, "catch_level"),
        ({"hold_time": float("inf")}, "hold_time"),
    ],
)
def test_lqr_balance_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LQRBalance(**kwargs)
