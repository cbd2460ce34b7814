"""The estimated region of attraction of the saturated LQR, and the catch target built on it."""

from __future__ import annotations

import numpy as np
import pytest

from acrobot_ocp import make_acrobot
from acrobot_ocp.balance import lqr_design, wrap_angles
from acrobot_ocp.roa import BALANCED, catch_level, closed_loop, time_to_balance, v_dot


@pytest.fixture(scope="module")
def model():
    return make_acrobot()


@pytest.mark.parametrize("beta", [4.0, 1.0])
def test_v_decreases_on_fresh_samples_of_the_set(model, beta):
    est = catch_level(model, beta)
    lqr = lqr_design(model)
    assert est.P == pytest.approx(lqr.P) and est.rho > 0.0
    assert est.rho < est.first_violation and "estimate" in est.how
    # Fresh samples (another seed), uniform in V <= rho: dV/dt < 0 at each.
    rng = np.random.default_rng(12345)
    d = rng.normal(size=(20_000, 4))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    w = (
        np.sqrt(est.rho)
        * (rng.uniform(size=(20_000, 1)) ** 0.25 * d)
        @ np.linalg.cholesky(np.linalg.inv(est.P)).T
    )
    assert np.all(np.einsum("ni,ij,nj->n", w, est.P, w) <= est.rho * (1 + 1e-12))
    assert np.all(v_dot(model, lqr, beta, w) < 0.0)


def test_closed_loop_from_inside_converges(model):
    beta = 4.0
    est = catch_level(model, beta)
    lqr = lqr_design(model)
    rng = np.random.default_rng(7)
    d = rng.normal(size=(12, 4))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # Inside, on 0.999 of the boundary level, and shifted by whole turns of the angles.
    w = np.sqrt(0.999 * est.rho) * d @ np.linalg.cholesky(np.linalg.inv(est.P)).T
    z = w + np.array([2 * np.pi, -2 * np.pi, 0.0, 0.0])
    _, traj = closed_loop(model, lqr, beta, z, 20.0)
    assert np.all(np.linalg.norm(wrap_angles(traj[-1]), axis=1) <= BALANCED)
    ws = wrap_angles(traj.reshape(-1, 4))
    v = np.einsum("ni,ij,nj->n", ws, est.P, ws)
    assert np.all(v <= est.rho)  # the set is invariant along the samples
    t_bal = time_to_balance(model, lqr, beta, z[0])
    assert t_bal is not None and 0.0 < t_bal < 20.0


def test_estimate_is_cached_per_model_and_beta(model):
    a = catch_level(model, 4.0)
    assert catch_level(make_acrobot(), 4.0) is a
    assert catch_level(model, 1.0) is not a


def test_time_to_balance_is_none_when_not_balanced(model):
    lqr = lqr_design(model)
    # Hanging down: the saturated LQR does not balance it in 2 s.
    assert time_to_balance(model, lqr, 4.0, np.array([np.pi, 0.0, 0.0, 0.0]), 2.0) is None
    assert time_to_balance(model, lqr, 4.0, np.zeros(4)) == 0.0
