"""The numeric acrobot: passivity, energy conservation, Jacobians, equilibria, input checks."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from acrobot_ocp.dynamics import Acrobot, as_state, make_acrobot
from acrobot_ocp.params import load_model

PRESETS = ["banavar_mahindrakar", "spong1995", "gymnasium_book"]
FD_TOL = 1e-6  # relative, the bound for Jacobians against central differences


def _states(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-np.pi, np.pi, (n, 2)), rng.uniform(-5.0, 5.0, (n, 2))])


@pytest.fixture(scope="module")
def acro() -> Acrobot:
    return make_acrobot()


@pytest.fixture(scope="module")
def damped() -> Acrobot:
    return make_acrobot(replace(load_model(), b1=0.3, b2=0.15, name="damped"))


# ----------------------------------------------------------------------------- presets, shapes
@pytest.mark.parametrize("name", PRESETS)
def test_presets_give_finite_models(name):
    a = make_acrobot(name)
    z = _states(50, seed=1)
    assert a.name == name
    for values in (a.f(z), a.jac_f(z), a.energy(z), a.chi(z), a.grad_S(z), a.hess_S(z)):
        assert np.all(np.isfinite(values))
    assert np.all(np.isfinite(a.lam_f_zz(z, np.ones(4))))
    assert a.E_uu == pytest.approx((a.params.c4 + a.params.c5) * a.params.g, rel=1e-15)


def test_single_state_and_batch_shapes(acro):
    z = _states(7)
    lam = np.arange(1.0, 29.0).reshape(7, 4)
    assert acro.f(z).shape == (7, 4) and acro.f(z[0]).shape == (4,)
    assert acro.jac_f(z).shape == (7, 4, 4) and acro.jac_f(z[0]).shape == (4, 4)
    assert acro.energy(z).shape == (7,) and isinstance(acro.energy(z[0]), float)
    assert acro.chi(z).shape == (7,) and isinstance(acro.chi(z[0]), float)
    assert acro.grad_S(z).shape == (7, 4) and acro.hess_S(z).shape == (7, 4, 4)
    assert acro.lam_f_zz(z, lam).shape == (7, 4, 4)
    assert acro.lam_f_zz(z[0], lam[0]).shape == (4, 4)
    # A batch agrees with state-by-state calls (two different back ends underneath).
    for k in range(7):
        np.testing.assert_allclose(acro.f(z)[k], acro.f(z[k]), rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(acro.jac_f(z)[k], acro.jac_f(z[k]), rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(
            acro.lam_f_zz(z, lam)[k], acro.lam_f_zz(z[k], lam[k]), rtol=1e-13, atol=1e-12
        )
    # One costate for the whole batch is broadcast.
    np.testing.assert_allclose(acro.lam_f_zz(z, lam[0])[3], acro.lam_f_zz(z[3], lam[0]))


def test_control_enters_through_b(acro):
    z = _states(5)
    u = np.linspace(-4.0, 4.0, 5)
    np.testing.assert_array_equal(acro.b, [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(acro.f(z, u) - acro.f(z), np.outer(u, acro.b), atol=1e-14)
    np.testing.assert_allclose(acro.f(z[0], 2.5) - acro.f(z[0]), 2.5 * acro.b, atol=1e-14)
    np.testing.assert_array_equal(acro.jac_f(z, u), acro.jac_f(z))
    # The returned arrays are fresh: adding u must not leak into later calls.
    np.testing.assert_array_equal(acro.f(z[0], 0.0), acro.f(z[0]))


def test_energy_related_functions(acro):
    z = _states(20)
    np.testing.assert_allclose(acro.Ehat(z), acro.energy(z) - acro.E_uu, rtol=1e-15)
    np.testing.assert_allclose(acro.S(z, 0.1), acro.Ehat(z) + 0.1, rtol=1e-15)
    np.testing.assert_allclose(acro.chi(z), acro.f(z)[:, 1], rtol=1e-13)
    np.testing.assert_allclose(acro.grad_S(z)[:, 3], acro.chi(z), rtol=1e-13)
    fn = acro.terminal_function(0.1)
    np.testing.assert_allclose(np.array(fn(z.T)).ravel(), acro.S(z, 0.1), rtol=1e-13)


def test_make_acrobot_caches_per_parameter_set(acro):
    assert make_acrobot() is acro
    assert make_acrobot("banavar_mahindrakar") is acro
    assert make_acrobot(load_model()) is acro
    assert make_acrobot("spong1995") is not acro
    assert isinstance(acro.casadi["f"], ca.Function)
    assert acro.compiled is None


# ------------------------------------------------------------------------------------ passivity
def test_passivity_numerically(acro):
    z = _states(100, seed=2)
    u = np.random.default_rng(3).uniform(-4.0, 4.0, 100)
    dEdt = np.einsum("ni,ni->n", acro.grad_S(z), acro.f(z, u))
    np.testing.assert_allclose(dEdt, acro.chi(z) * u, rtol=1e-10, atol=1e-10)


def test_passivity_with_damping_numerically(damped):
    z = _states(100, seed=4)
    u = np.random.default_rng(5).uniform(-4.0, 4.0, 100)
    qdot = damped.f(z)[:, :2]
    dEdt = np.einsum("ni,ni->n", damped.grad_S(z), damped.f(z, u))
    want = damped.chi(z) * u - 0.3 * qdot[:, 0] ** 2 - 0.15 * qdot[:, 1] ** 2
    np.testing.assert_allclose(dEdt, want, rtol=1e-10, atol=1e-10)
    assert np.all(np.einsum("ni,ni->n", damped.grad_S(z), damped.f(z)) <= 1e-12)


@pytest.mark.parametrize(
    ("name", "z0"),
    [
        ("banavar_mahindrakar", [np.pi, 0.0, 0.5, 0.5]),  # Table I, case 1: near E_dd
        ("banavar_mahindrakar", [2.0, -1.0, 3.0, -2.0]),  # high energy, chaotic
        ("spong1995", [0.3, 0.2, 0.0, 0.0]),  # released near the top
        ("gymnasium_book", [np.pi - 0.5, 1.0, 1.0, 0.0]),
    ],
)
def test_energy_conserved_without_torque(name, z0):
    a = make_acrobot(name)
    sol = solve_ivp(lambda t, z: a.f(z), (0.0, 10.0), z0, method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success
    E = a.energy(sol.y.T)
    E0 = a.energy(np.asarray(z0))
    drift = np.max(np.abs(E - E0)) / abs(E0)
    assert drift <= 1e-9, f"relative energy drift {drift:.3g} over 10 s"
    # The motion is not trivial (the test would pass on a state at rest).
    assert np.ptp(sol.y[0]) > 0.1


def test_damping_dissipates_energy(damped):
    sol = solve_ivp(
        lambda t, z: damped.f(z),
        (0.0, 5.0),
        [2.0, -1.0, 3.0, -2.0],
        method="DOP853",
        rtol=1e-10,
        atol=1e-10,
    )
    E = damped.energy(sol.y.T)
    assert np.all(np.diff(E) <= 1e-9)
    assert E[-1] < E[0] - 1.0


# ------------------------------------------------------------------------------------ Jacobians
def _central(fun, z: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """Central differences of a batch function: (n, *out, 4) with the derivative last."""
    cols = []
    for i in range(4):
        dz = np.zeros(4)
        dz[i] = h
        cols.append((fun(z + dz) - fun(z - dz)) / (2 * h))
    return np.stack(cols, axis=-1)


def _rel_err(exact: np.ndarray, approx: np.ndarray) -> float:
    """Per-state max error relative to the state's largest entry (at least 1)."""
    n = exact.shape[0]
    err = np.abs(exact - approx).reshape(n, -1).max(axis=1)
    scale = np.maximum(1.0, np.abs(exact).reshape(n, -1).max(axis=1))
    return float(np.max(err / scale))


@pytest.mark.parametrize("name", ["banavar_mahindrakar", "damped"])
def test_jacobians_match_central_differences(acro, damped, name):
    a = acro if name == "banavar_mahindrakar" else damped
    z = _states(100, seed=6)
    lam = np.random.default_rng(7).normal(size=(100, 4))
    checks = {
        "jac_f": (a.jac_f(z), _central(a.f, z)),
        "grad_S": (a.grad_S(z), _central(a.energy, z)),
        "hess_S": (a.hess_S(z), _central(a.grad_S, z)),
        # d^2(lam^T f)/dz^2 = d/dz of the column (df/dz)^T lam.
        "lam_f_zz": (
            a.lam_f_zz(z, lam),
            _central(lambda x: np.einsum("nij,ni->nj", a.jac_f(x), lam), z),
        ),
    }
    for what, (exact, fd) in checks.items():
        assert exact.shape == fd.shape, what
        err = _rel_err(exact, fd)
        assert err <= FD_TOL, f"{what}: relative error {err:.3g} against central differences"


# ----------------------------------------------------------------------------------- equilibria
@pytest.mark.parametrize("name", PRESETS)
def test_equilibria(name):
    a = make_acrobot(name)
    p = a.params
    eq = a.equilibria()
    assert set(eq) == {"dd", "du", "ud", "uu"}
    for key, z in eq.items():
        np.testing.assert_allclose(a.f(z), 0.0, atol=1e-12, err_msg=key)
    want = {
        "E_dd": (-p.c4 - p.c5) * p.g,
        "E_du": (-p.c4 + p.c5) * p.g,
        "E_ud": (p.c4 - p.c5) * p.g,
        "E_uu": (p.c4 + p.c5) * p.g,
    }
    got = a.equilibrium_energies()
    assert list(got) == list(want)
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-14, abs=1e-14), key
    assert a.Ehat(eq["uu"]) == pytest.approx(0.0, abs=1e-13)
    # The upright equilibrium is where the energy is highest among the four.
    assert max(got, key=got.get) == "E_uu"


def test_paper_equilibrium_energies(acro):
    # c4 = 2.5, c5 = 2, g = 9.81.
    got = acro.equilibrium_energies()
    assert got == pytest.approx(
        {"E_dd": -44.145, "E_du": -4.905, "E_ud": 4.905, "E_uu": 44.145}, rel=1e-14
    )


# -------------------------------------------------------------------------------- input checks
@pytest.mark.parametrize(
    "bad", [np.zeros(3), np.zeros(5), np.zeros((2, 3)), np.zeros((2, 2, 4)), 1.0, []]
)
def test_wrong_shape_is_rejected(acro, bad):
    with pytest.raises(ValueError, match=r"state z must have shape \(4,\) or \(n, 4\)"):
        acro.f(bad)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_state_is_rejected(acro, value):
    z = np.array([0.1, 0.2, value, 0.4])
    for method in (acro.f, acro.jac_f, acro.energy, acro.chi, acro.grad_S, acro.hess_S):
        with pytest.raises(ValueError, match=r"state z contains non-finite values"):
            method(z)
    with pytest.raises(ValueError, match="non-finite"):
        acro.f(np.vstack([np.zeros(4), z]))


def test_non_numeric_state_and_bad_costate(acro):
    with pytest.raises(ValueError, match="state z must be numeric"):
        acro.f(["a", "b", "c", "d"])
    with pytest.raises(ValueError, match=r"costate lam must have shape"):
        acro.lam_f_zz(np.zeros(4), np.zeros(3))
    with pytest.raises(ValueError, match=r"costate lam must have shape \(4,\) for one state"):
        acro.lam_f_zz(np.zeros(4), np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"costate lam contains non-finite"):
        acro.lam_f_zz(np.zeros((2, 4)), [np.nan, 0, 0, 0])


def test_as_state():
    out = as_state([1, 2, 3, 4])
    assert out.dtype == float and out.shape == (4,)
    assert as_state(np.zeros((3, 2)), nx=2, what="x").shape == (3, 2)
    with pytest.raises(ValueError, match=r"^x must have shape \(2,\)"):
        as_state(np.zeros(4), nx=2, what="x")


def test_model_caches_are_keyed_by_parameters_and_clear_in_one_call():
    """Two models built from equal parameters share their cached solvers; ``clear_caches``
    empties every cache, after which the same call builds a fresh object."""
    from acrobot_ocp import cache_info, clear_caches
    from acrobot_ocp.dynamics import Acrobot
    from acrobot_ocp.feedback import _grad_s_function

    first = make_acrobot("banavar_mahindrakar")
    twin = Acrobot(params=first.params, functions=first.functions)
    assert twin is not first and twin.cache_key == first.cache_key
    f = _grad_s_function(first)
    assert _grad_s_function(twin) is f
    info = cache_info()
    assert info["acrobot_ocp.feedback._grad_s_function"]["entries"] >= 1
    clear_caches()
    assert all(v["entries"] == 0 for v in cache_info().values())
    assert _grad_s_function(first) is not f
