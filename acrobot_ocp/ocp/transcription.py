"""Multiple-shooting transcription of the minimum-time problem into an IPOPT NLP.

The horizon is scaled (``tf = T_ref s``), the control is piecewise constant on ``N``
intervals of lengths ``c_k tf``, and one interval is integrated by RK4 (:class:`RK4`) or
CVODES (:class:`CVODES`). The NLP is built once per (model, N, method, options) and cached;
``z0``, ``beta``, ``eps``, the scalings and the grid ``c`` are NLP parameters, so one built
solver serves every problem of a suite and every grid of ``N`` intervals.

With RK4 the exact derivatives are assembled from blocks of one interval (the step, its
Jacobian, the Hessian of ``mu^T step``: small SX functions that take the model's parameter
vector as an input, compiled to C once per machine and cached on disk, evaluated over the
intervals with ``map``) rather than by differentiating the whole expanded NLP, which is
much slower to build and to evaluate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..caching import model_cache
from ..dynamics import ControlAffineModel, ParametricModel, parametric_model
from ..integrators import rk4
from .warmstart import Guess

__all__ = [
    "CVODES",
    "MAX_SUBSTEPS",
    "RK4",
    "Method",
    "accurate_substeps",
    "build_nlp",
    "rk4_error",
    "terminal_in_eps",
]


# ------------------------------------------------------------------------------------ methods
@dataclass(frozen=True)
class RK4:
    """Classic Runge-Kutta of order 4 with ``substeps`` equal steps per control interval.

    The step, its Jacobian and the Hessian of ``mu^T step`` are small SX functions of one
    interval, evaluated over all intervals with ``map``; the exact Hessian of the NLP is
    assembled from them. With ``compiled`` (default) they are compiled to C once per
    ``substeps`` for every model, the parameters being an input (cached on disk, see
    :func:`acrobot_ocp.codegen.compile_functions`; CasADi's virtual machine when no C
    compiler is available).
    """

    substeps: int = 4
    compiled: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.substeps, int) or self.substeps < 1:
            raise ValueError(f"RK4 substeps must be a positive integer, got {self.substeps!r}")


@dataclass(frozen=True)
class CVODES:
    """SUNDIALS CVODES (BDF, adaptive) per control interval, through ``casadi.integrator``.

    The NLP is an MX graph around the integrator; second derivatives come from CVODES'
    forward-over-adjoint sensitivities when ``exact_hessian`` (slow) or from L-BFGS otherwise.
    """

    abstol: float = 1e-12
    reltol: float = 1e-12
    exact_hessian: bool = False


Method = RK4 | CVODES

#: Most RK4 steps per control interval that :func:`accurate_substeps` chooses: each count
#: compiles its interval functions once per machine, 54 s for 8 steps and 208 s for 16 here.
MAX_SUBSTEPS = 16


def rk4_error(model: ControlAffineModel, guess: Guess, substeps: int, scale: np.ndarray) -> float:
    """Largest error of ``substeps`` RK4 steps over one interval of a warm start, relative to
    the state scale (dimensionless).

    Parameters
    ----------
    model : ControlAffineModel
    guess : Guess
        Node states ``(N + 1, nx)``, interval controls ``(N,)``, ``tf`` (s) and its grid.
    substeps : int
    scale : numpy.ndarray
        The state scale ``D``, shape ``(nx,)``.

    Returns
    -------
    float
        ``max_k max_i |F_s(z_k, u_k) - F_2s(z_k, u_k)|_i / D_i``, with ``F_s`` the ``s``-step
        RK4 map over interval ``k`` of the grid: the error of ``F_s`` within 1/16 (RK4 is of
        order 4).
    """
    z = np.asarray(guess.z[:-1], dtype=float)
    u = np.asarray(guess.u, dtype=float)
    h = np.diff(guess.nodes)[:, None]

    def rhs(y: np.ndarray) -> np.ndarray:
        return np.asarray(model.f(y, u), dtype=float)

    coarse, fine = rk4(rhs, z, h, substeps), rk4(rhs, z, h, 2 * substeps)
    return float(np.max(np.abs(coarse - fine) / np.asarray(scale, dtype=float)))


def accurate_substeps(
    model: ControlAffineModel, guess: Guess, scale: np.ndarray, least: int, tol: float
) -> int:
    """RK4 substeps per interval for a warm start: ``least``, doubled until the error of
    :func:`rk4_error` along the warm start is at most ``tol``, and at most
    :data:`MAX_SUBSTEPS` (or ``least`` if that is more).

    Notes
    -----
    On a long swing-up the motion near the energy surface is fast: along the weak map's
    12.6 s feedback trajectory four steps of 0.03 s err by 1e-2 of the state scale, and the
    NLP's grid trajectory is then that of another flow (IPOPT fails even from the exact
    optimum). The error is that of one interval, ``tf / N``: a coarser grid needs more steps.
    A warm start the error cannot be evaluated on (it leaves the model's domain) keeps
    ``least``.
    """
    substeps = least
    while substeps < MAX_SUBSTEPS:
        try:
            with np.errstate(all="ignore"):
                error = rk4_error(model, guess, substeps, scale)
        except (ValueError, FloatingPointError):  # the model refuses a non-finite state
            break
        if not (math.isfinite(error) and error > tol):
            break
        substeps = min(2 * substeps, MAX_SUBSTEPS)
    return substeps


# ---------------------------------------------------------------------------- NLP construction
@dataclass(frozen=True)
class _Built:
    """A built NLP solver and the layout of its variables, constraints and parameters."""

    solver: ca.Function
    nx: int
    ng: int
    N: int
    defects: ca.Function  # (w, p) -> (nx, N) physical continuity defects
    grad_v: ca.Function  # (w, p, lam_g) -> (N,) d(J + lam_g^T g)/dv, the reduced gradient
    # Layout of w = [s, zs_0 .. zs_N, v_0 .. v_{N-1}]: s = tf / T_ref, z = D zs, u = beta v.
    # Layout of g = [(z_0 - z0) / D, (F(z_k, u_k) - z_{k+1}) / D for k < N, g(z_N)].
    # Layout of p = [z0 (nx), beta, eps, T_ref, D (nx), rho, c (N)], c_k = h_k / tf.


def _rk4_step(f: Callable[[Any], Any], b: ca.DM, z: Any, u: Any, h: Any, substeps: int) -> Any:
    """``substeps`` classic RK4 steps of ``zdot = f(z) + b u`` over the time ``h``."""
    return rk4(lambda y: f(y) + b * u, z, h, substeps)


def _terminal_in_eps(model: ControlAffineModel) -> tuple[ca.Function, ca.Function] | None:
    """``g(z; eps) = g0(z) + eps g1(z)`` when the model's terminal function is affine in eps.

    ``terminal_function`` bakes ``eps`` in as a number; both models of the package are affine
    in it (``S = Ehat + eps``; the origin does not depend on it), which lets ``eps`` be an NLP
    parameter. Checked numerically; ``None`` if not affine (``eps`` then keys the cache).
    """
    g0 = model.terminal_function(0.0)
    g1 = model.terminal_function(1.0)
    g2 = model.terminal_function(0.37)
    rng = np.random.default_rng(0)
    for _ in range(3):
        z = rng.normal(size=model.nx)
        a, b1, c = (np.array(fn(z)).ravel() for fn in (g0, g1, g2))
        if not np.allclose(c, a + 0.37 * (b1 - a), rtol=1e-12, atol=1e-12):
            return None
    zs = ca.SX.sym("z", model.nx)
    slope = ca.Function("g1", [zs], [g1(zs) - g0(zs)])
    return g0, slope


@model_cache(maxsize=32)
def _terminal_in_eps_cached(model: ControlAffineModel) -> bool:
    return _terminal_in_eps(model) is not None


def terminal_in_eps(model: ControlAffineModel) -> bool:
    """Whether ``eps`` can be an NLP parameter of ``model`` (see :func:`_terminal_in_eps`)."""
    return bool(_terminal_in_eps_cached(model))


def _interval_functions(model: ControlAffineModel, substeps: int, compiled: bool) -> dict:
    """Per-interval SX functions of one RK4 step in the scaled variables, maybe compiled to C.

    With ``x = (zs, v, s)`` (scaled state, scaled control, scaled horizon),
    ``q = (beta, c, D)`` (``c = T_ref h / tf``, ``h`` the interval) and the model's
    parameter vector ``p``, ``phi(x, q, p) = F(D zs, beta v, c s) / D`` is the scaled end
    state of the interval;
    ``phi_jac`` its dense Jacobian in ``x`` (column-major), ``phi_hess`` the upper triangle
    (row-major order of ``numpy.triu_indices``) of the Hessian of ``mu^T phi`` in ``x``. They
    depend neither on N nor on the model's numbers, so one compiled library (cached on disk by
    :func:`acrobot_ocp.codegen.compile_functions`) serves every grid and every parameter set
    (see :func:`~acrobot_ocp.dynamics.parametric_model`).
    """
    return dict(_interval_functions_cached(parametric_model(model), substeps, compiled))


@model_cache(maxsize=32)
def _interval_functions_cached(
    model: ParametricModel, substeps: int, compiled: bool
) -> tuple[tuple[str, ca.Function], ...]:
    nx = model.nx
    fp = model.functions["f"]
    b = ca.DM(model.b)
    x = ca.SX.sym("x", nx + 2)
    q = ca.SX.sym("q", nx + 2)
    p = ca.SX.sym("p", model.p.size)
    mu = ca.SX.sym("mu", nx)
    beta, c, D = q[0], q[1], q[2:]

    def f(z: Any) -> Any:
        return fp(z, p)

    y = _rk4_step(f, b, D * x[:nx], beta * x[nx], c * x[nx + 1], substeps) / D
    hess = ca.densify(ca.hessian(ca.dot(mu, y), x)[0])
    rows, cols = np.triu_indices(nx + 2)
    phi = ca.Function("ocp_phi", [x, q, p], [y])
    fns = {
        "ocp_phi": phi,
        # First derivatives of phi under the names CasADi's External looks up in the same
        # library, so that the compiled phi stays differentiable inside the MX graph.
        "fwd1_ocp_phi": phi.forward(1),
        "adj1_ocp_phi": phi.reverse(1),
        "ocp_phi_jac": ca.Function(
            "ocp_phi_jac", [x, q, p], [ca.vec(ca.densify(ca.jacobian(y, x)))]
        ),
        "ocp_phi_hess": ca.Function(
            "ocp_phi_hess",
            [x, q, p, mu],
            [ca.vertcat(*[hess[int(i), int(j)] for i, j in zip(rows, cols, strict=True)])],
        ),
    }
    if compiled:
        from ..codegen import compile_functions

        ext = compile_functions(fns, tag="ocp_rk4")
        if ext is not None:
            fns = ext
    return tuple(fns.items())


def _csc(nrow: int, ncol: int, rows: list[int], cols: list[int], values: ca.MX) -> ca.MX:
    """Sparse MX matrix from triplets (no duplicates) whose values are listed in ``values``."""
    r, c = np.asarray(rows), np.asarray(cols)
    order = np.lexsort((r, c))  # CasADi stores nonzeros column by column, rows ascending
    sp = ca.Sparsity.triplet(nrow, ncol, r[order].tolist(), c[order].tolist())
    if sp.nnz() != len(r):
        raise AssertionError("duplicate entries in a sparse assembly")  # a bug, not input
    return ca.MX(sp, values[order.tolist()])


def _nlp_symbols(nx: int, N: int) -> tuple[ca.MX, ...]:
    """The NLP's variables ``s`` (tf / T_ref), ``zs`` (scaled node states), ``v`` (u / beta),
    its parameters ``z0, beta, eps, T_ref, D`` (state scales), ``rho`` (homotopy weight),
    ``c`` (the intervals as fractions of ``tf``, summing to 1), and the parameter vector ``p``
    stacking them."""
    s, zs, v = ca.MX.sym("s"), ca.MX.sym("zs", nx, N + 1), ca.MX.sym("v", N)
    z0, beta, eps = ca.MX.sym("z0", nx), ca.MX.sym("beta"), ca.MX.sym("eps")
    T_ref, D, rho = ca.MX.sym("T_ref"), ca.MX.sym("D", nx), ca.MX.sym("rho")
    c = ca.MX.sym("c", N)
    p = ca.vertcat(z0, beta, eps, T_ref, D, rho, c)
    return s, zs, v, z0, beta, eps, T_ref, D, rho, c, p


def _scaled_terminal(
    model: ControlAffineModel, eps_key: float | None
) -> tuple[ca.Function, ca.Function, int]:
    """Terminal constraint on the scaled last node, with its Jacobian and Hessian.

    Returns ``term(zN, D, eps) -> (g, vec dg/dzN)``, ``term_hess(zN, D, eps, nu)`` (upper
    triangle of the Hessian of ``nu^T g``, row-major) and the number of constraints ``ng``.
    """
    nx = model.nx
    zN, Dn, en = ca.SX.sym("zN", nx), ca.SX.sym("D", nx), ca.SX.sym("eps")
    if eps_key is None:
        affine = _terminal_in_eps(model)
        assert affine is not None  # eps_key is None only for a terminal affine in eps
        g0, g1 = affine
        gTs = g0(Dn * zN) + en * g1(Dn * zN)
    else:
        gTs = model.terminal_function(eps_key)(Dn * zN)
    ng = int(gTs.numel())
    nu = ca.SX.sym("nu", ng)
    hT = ca.densify(ca.hessian(ca.dot(nu, gTs), zN)[0])
    tri = np.triu_indices(nx)
    term = ca.Function("ocp_term", [zN, Dn, en], [gTs, ca.vec(ca.densify(ca.jacobian(gTs, zN)))])
    h_tri = ca.vertcat(*[hT[int(i), int(j)] for i, j in zip(*tri, strict=True)])
    term_hess = ca.Function("ocp_term_hess", [zN, Dn, en, nu], [h_tri])
    return term, term_hess, ng


@dataclass(frozen=True)
class _Layout:
    """Indices into ``w = [s, zs_0 .. zs_N, v_0 .. v_{N-1}]``."""

    nx: int
    N: int

    def iz(self, k: int, i: int) -> int:
        """Index of ``zs_k[i]`` in ``w``."""
        return 1 + self.nx * k + i

    def local(self, k: int, a: int) -> int:
        """Index in ``w`` of entry ``a`` of the block ``x_k = (zs_k, v_k, s)``."""
        nx, N = self.nx, self.N
        return self.iz(k, a) if a < nx else (1 + nx * (N + 1) + k if a == nx else 0)


def _jacobian_pattern(lay: _Layout, ng: int) -> tuple[list[int], list[int]]:
    """Triplet rows and columns of the Jacobian of ``g``: identity for ``z_0``, the blocks
    ``d phi_k / d x_k`` and ``-I`` for ``z_{k+1}``, the terminal row."""
    nx, N, n6 = lay.nx, lay.N, lay.nx + 2
    rows: list[int] = list(range(nx))
    cols: list[int] = [lay.iz(0, i) for i in range(nx)]
    for k in range(N):
        for a in range(n6):
            rows += [nx * (k + 1) + i for i in range(nx)]
            cols += [lay.local(k, a)] * nx
    for k in range(N):
        rows += [nx * (k + 1) + i for i in range(nx)]
        cols += [lay.iz(k + 1, i) for i in range(nx)]
    for j in range(nx):
        rows += [nx * (N + 1) + i for i in range(ng)]
        cols += [lay.iz(N, j)] * ng
    return rows, cols


def _hessian_pattern(
    lay: _Layout, pairs: list[tuple[int, int]], keep: list[int]
) -> tuple[list[int], list[int]]:
    """Triplet rows and columns of the upper triangle of the Lagrangian Hessian: the kept
    per-interval block entries, the (tf, tf) entry, the terminal block."""
    rows: list[int] = []
    cols: list[int] = []
    for k in range(lay.N):
        for t in keep:
            ga, gb = lay.local(k, pairs[t][0]), lay.local(k, pairs[t][1])
            rows.append(min(ga, gb))
            cols.append(max(ga, gb))
    rows.append(0)
    cols.append(0)
    for i, j in zip(*np.triu_indices(lay.nx), strict=True):
        rows.append(lay.iz(lay.N, int(i)))
        cols.append(lay.iz(lay.N, int(j)))
    return rows, cols


def _build_rk4(
    model: ControlAffineModel,
    N: int,
    method: RK4,
    ipopt: tuple[tuple[str, Any], ...],
    eps_key: float | None,
) -> _Built:
    """The RK4 NLP with its exact derivatives assembled from per-interval blocks.

    Row block ``k`` of the constraint Jacobian depends on ``(z_k, u_k, tf)`` only, and the
    Lagrangian Hessian is block-diagonal in ``(z_k, u_k)`` with an arrow in ``tf``. One small
    SX function per block (compiled to C), mapped over the intervals, replaces CasADi's
    differentiation of the whole expanded NLP, with the same numbers to rounding.
    """
    nx = model.nx
    n6 = nx + 2
    fns = _interval_functions(model, method.substeps, method.compiled)
    phi, jac, hess = (fns[k].map(N) for k in ("ocp_phi", "ocp_phi_jac", "ocp_phi_hess"))
    s, zs, v, z0, beta, eps, T_ref, D, rho, c, p = _nlp_symbols(nx, N)
    w = ca.vertcat(s, ca.vec(zs), v)
    q = ca.vertcat(ca.repmat(beta, 1, N), T_ref * c.T, ca.repmat(D, 1, N))  # column k: interval k
    P = ca.DM(parametric_model(model).p)  # the model's numbers, constant in the NLP
    X = ca.vertcat(zs[:, :N], v.T, ca.repmat(s, 1, N))  # column k: (zs_k, v_k, s)
    defect = phi(X, q, P) - zs[:, 1:]  # scaled: (F(z_k, u_k) - z_{k+1}) / D
    term, term_hess, ng = _scaled_terminal(model, eps_key)
    gT, jT = term(zs[:, N], D, eps)
    g = ca.vertcat(zs[:, 0] - z0 / D, ca.vec(defect), gT)
    n_g = nx * (N + 1) + ng
    n_w = 1 + nx * (N + 1) + N
    J = s + rho * ca.sumsqr(v) / N
    lay = _Layout(nx, N)

    rows, cols = _jacobian_pattern(lay, ng)
    jac_values = ca.vertcat(ca.DM.ones(nx), ca.vec(jac(X, q, P)), -ca.DM.ones(nx * N), jT)
    jac_g = _csc(n_g, n_w, rows, cols, jac_values)

    # Upper triangle of the Hessian of lam_f J + lam_g^T g: per-interval blocks, the (tf, tf)
    # entry summed over the intervals, the terminal block, and lam_f 2 rho / N on the v's.
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", n_g)
    blocks = hess(X, q, P, ca.reshape(lam_g[nx : nx * (N + 1)], nx, N))  # (n6 (n6+1)/2, N)
    pairs = [(int(i), int(j)) for i, j in zip(*np.triu_indices(n6), strict=True)]
    ss = pairs.index((n6 - 1, n6 - 1))
    vv = pairs.index((nx, nx))
    keep = [t for t in range(len(pairs)) if t != ss]
    bump = ca.DM([1.0 if t == vv else 0.0 for t in keep])
    per_interval = blocks[keep, :] + ca.repmat(bump * (2.0 * rho * lam_f / N), 1, N)
    rows, cols = _hessian_pattern(lay, pairs, keep)
    hess_values = ca.vertcat(
        ca.vec(per_interval), ca.sum2(blocks[ss, :]), term_hess(zs[:, N], D, eps, lam_g[-ng:])
    )
    hess_l = _csc(n_w, n_w, rows, cols, hess_values)

    opts: dict[str, Any] = {
        "ipopt": dict(ipopt),
        "print_time": False,
        # A trial point where the flow overflows is NaN; IPOPT backtracks from it. Not news.
        "show_eval_warnings": False,
        "jac_g": ca.Function("nlp_jac_g", [w, p], [g, jac_g], ["x", "p"], ["g", "jac_g_x"]),
        "hess_lag": ca.Function(
            "nlp_hess_l",
            [w, p, lam_f, lam_g],
            [hess_l],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        ),
    }
    solver = ca.nlpsol("ocp", "ipopt", {"x": w, "p": p, "f": J, "g": g}, opts)
    defects = ca.Function("defects", [w, p], [ca.diag(D) @ defect])
    lam = ca.MX.sym("lam", n_g)
    grad = ca.mtimes(jac_g[:, n_w - N :].T, lam) + 2.0 * rho * v / N
    grad_v = ca.Function("grad_v", [w, p, lam], [grad])
    return _Built(solver=solver, nx=nx, ng=ng, N=N, defects=defects, grad_v=grad_v)


def _build_cvodes(
    model: ControlAffineModel,
    N: int,
    method: CVODES,
    ipopt: tuple[tuple[str, Any], ...],
    eps_key: float | None,
) -> _Built:
    """The CVODES NLP: an MX graph around the integrator, mapped over the intervals."""
    nx = model.nx
    b = ca.DM(np.asarray(model.b, dtype=float))
    f = model.casadi["f"]
    s, zs, v, z0, beta, eps, T_ref, D, rho, c, p = _nlp_symbols(nx, N)
    h = T_ref * s * c.T
    Z = ca.diag(D) @ zs  # physical states, column k = node k
    U = beta * v
    zk, uk, hk = ca.SX.sym("z", nx), ca.SX.sym("u"), ca.SX.sym("h")
    dae = {"x": zk, "p": ca.vertcat(uk, hk), "ode": hk * (f(zk) + b * uk)}
    integ = ca.integrator(
        "F", "cvodes", dae, 0.0, 1.0, {"abstol": method.abstol, "reltol": method.reltol}
    )
    Znext = integ.map(N)(x0=Z[:, :N], p=ca.vertcat(U.T, h))["xf"]
    defect = Znext - Z[:, 1:]
    if eps_key is None:
        affine = _terminal_in_eps(model)
        assert affine is not None  # eps_key is None only for a terminal affine in eps
        g0, g1 = affine
        gT = g0(Z[:, N]) + eps * g1(Z[:, N])
    else:
        gT = model.terminal_function(eps_key)(Z[:, N])
    ng = int(gT.numel())
    g = ca.vertcat((Z[:, 0] - z0) / D, ca.vec(defect / ca.repmat(D, 1, N)), gT)
    w = ca.vertcat(s, ca.vec(zs), v)
    # Objective tf / T_ref (order one), plus the homotopy term rho * mean(v^2) of the
    # regularised strategy (rho = 0 in the problem proper).
    J = s + rho * ca.sumsqr(v) / N
    opts: dict[str, Any] = {"ipopt": dict(ipopt), "print_time": False, "show_eval_warnings": False}
    if not method.exact_hessian:
        opts["ipopt"]["hessian_approximation"] = "limited-memory"
    solver = ca.nlpsol("ocp", "ipopt", {"x": w, "p": p, "f": J, "g": g}, opts)
    defects = ca.Function("defects", [w, p], [defect])
    lam = ca.MX.sym("lam_g", g.shape[0])
    grad_v = ca.Function("grad_v", [w, p, lam], [ca.gradient(J + ca.dot(lam, g), v)])
    return _Built(solver=solver, nx=nx, ng=ng, N=N, defects=defects, grad_v=grad_v)


@model_cache(maxsize=32)
def build_nlp(
    model: ControlAffineModel,
    N: int,
    method: Method,
    ipopt: tuple[tuple[str, Any], ...],
    eps_key: float | None,
) -> _Built:
    """The NLP solver of ``N`` intervals (cached per model, N, method, options and eps key).

    ``eps_key`` is ``None`` when ``eps`` is an NLP parameter (see :func:`terminal_in_eps`),
    otherwise the ``eps`` baked into the terminal constraint.
    """
    if isinstance(method, RK4):
        return _build_rk4(model, N, method, ipopt, eps_key)
    return _build_cvodes(model, N, method, ipopt, eps_key)
