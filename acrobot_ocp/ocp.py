"""Direct multiple shooting for the minimum-time problem, solved with IPOPT through CasADi.

The question: the least time ``tf`` in which ``zdot = f(z) + b u``, ``|u| <= beta``, carries
``z(0) = z0`` onto the terminal set ``g(z(tf)) = 0`` (the energy surface ``S = 0`` for the
acrobot, the origin for the double integrator). :func:`solve_min_time` transcribes it on a
time-scaled horizon with piecewise-constant control, warm-starts every node from a feasible
trajectory (by default the feedback trajectory of the energy law), reaches the bang-bang
optimum through a regularised homotopy whose last stage holds the switching structure (with
the plain solve, a horizon continuation and a grid continuation as fallbacks), and turns the
multipliers of the continuity constraints into costate estimates in the convention of the
design (``H = lam^T (f + b u) = -1``, ``u = -beta sign(lam4)``, ``lam(tf) = nu grad S``).

The NLP is built once per (model, N, method, options) and cached; ``z0``, ``beta``, ``eps``
and the scalings are NLP parameters and ``tf_max`` is a bound passed at call time, so one
built solver serves every problem of a suite. With RK4 its exact derivatives are assembled
from blocks of one interval (the step, its Jacobian, the Hessian of ``mu^T step``: small SX
functions compiled to C once per model and cached on disk, evaluated over the intervals with
``map``) rather than by differentiating the whole expanded NLP, which made the first build
take seconds and each IPOPT iteration several times longer.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .caching import model_cache
from .dynamics import ControlAffineModel
from .io import to_plain
from .problem import Problem

__all__ = [
    "CVODES",
    "RK4",
    "OCPResult",
    "count_switches",
    "solve_min_time",
]


# ------------------------------------------------------------------------------------ methods
@dataclass(frozen=True)
class RK4:
    """Classic Runge-Kutta of order 4 with ``substeps`` equal steps per control interval.

    The step, its Jacobian and the Hessian of ``mu^T step`` are small SX functions of one
    interval, evaluated over all intervals with ``map``; the exact Hessian of the NLP is
    assembled from them. With ``compiled`` (default) they are compiled to C once per model
    and ``substeps`` (cached on disk, see :func:`acrobot_ocp.codegen.compile_functions`;
    CasADi's virtual machine when no C compiler is available).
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

#: IPOPT options used unless a problem's ``[direct]`` table or the call overrides them.
_DEFAULT_TOL = 1e-10
_DEFAULT_MAX_ITER = 200
#: Tolerance of the acceptance test on the unscaled constraints (continuity defects and the
#: terminal constraint), independent of IPOPT's own scaled convergence test.
_FEAS_TOL = 1e-9
#: Wall-time cap of one IPOPT call, s: a bad problem ends with a status, never a hang.
_MAX_WALL = 60.0
#: The strategies tried in turn until one converges (see :func:`solve_min_time`).
_CHAIN = ("regularised-homotopy", "direct", "tf-continuation", "grid-continuation")
#: Weights of the regularised homotopy (the problem proper, rho = 0, follows with the
#: switching structure held), and the weights tried in turn for its first, cold stage: IPOPT
#: from the feedback start fails (iteration cap) on 20-40 % of the cases for any one weight,
#: on different cases for different weights. Measured on the 23 suite cases plus 40 more
#: random starts of the random20 distribution: the first two weights alone leave 9 of the 63
#: to the other strategies (2 unsolved); all five, none.
_RHOS = (30.0, 10.0, 1.0, 1e-1, 1e-2, 1e-3)
_RHO_START = (1e-1, 1.0, 10.0, 30.0, 3.0)
#: Halvings (in log rho) of a failed continuation step before the homotopy gives up.
_BISECT = 2


# ------------------------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class OCPResult:
    """Solution of the direct minimum-time problem.

    Attributes
    ----------
    problem : Problem
        The problem solved.
    N : int
        Number of control intervals.
    t_nodes : numpy.ndarray, shape (N+1,)
        Node times ``k tf / N``, s.
    z_nodes : numpy.ndarray, shape (N+1, nx)
        States at the nodes.
    u : numpy.ndarray, shape (N,)
        Piecewise-constant control on each interval, N m.
    tf : float
        Final time, s.
    lam_nodes : numpy.ndarray, shape (N+1, nx)
        Costate estimates at the nodes, convention ``H = lam^T (f + b u) = -1``.
    nu : numpy.ndarray, shape (ng,)
        Multiplier of the terminal constraint: ``lam(tf) = nu grad g(z(tf))``.
    mu_u : numpy.ndarray, shape (N,)
        Multipliers of the bounds ``-beta <= u_k <= beta`` in the same scaling as ``lam``
        (positive on the upper bound, negative on the lower, zero when inactive).
    status : str
        IPOPT's return status of the accepted solve (or of the last attempt).
    success : bool
        IPOPT converged and the unscaled defects and terminal residual are below the
        acceptance tolerance and ``tf <= tf_max``.
    message : str
        Human-readable account (strategy, residuals, failures met on the way).
    iterations : int
        IPOPT iterations summed over all attempts.
    solve_time : float
        Wall time of the call, s: all attempts, and building the NLP where it was not cached
        yet (the first call per model, N, method and options in a process; see
        ``stats["build_time"]``).
    stats : dict
        ``tf_max``, ``tf_guess``, ``max_defect``, ``terminal_residual``, ``build_time`` (s
        spent building NLP solvers in this call, 0 when all were cached), ``attempts`` (one
        entry per IPOPT call: strategy, N, status, iterations, time, tf).
    strategy : str
        What produced the result: ``"regularised-homotopy"``, ``"direct"``,
        ``"tf-continuation"``, ``"grid-continuation"`` or ``"best-iterate"`` (nothing
        converged).
    """

    problem: Problem
    N: int
    t_nodes: np.ndarray
    z_nodes: np.ndarray
    u: np.ndarray
    tf: float
    lam_nodes: np.ndarray
    nu: np.ndarray
    mu_u: np.ndarray
    status: str
    success: bool
    message: str
    iterations: int
    solve_time: float
    stats: dict[str, Any] = field(default_factory=dict)
    strategy: str = "direct"

    @property
    def switch_count(self) -> int:
        """Number of sign changes of the control (see :func:`count_switches`)."""
        return count_switches(self.u, self.problem.beta)

    @property
    def bang_fraction(self) -> float:
        """Fraction of intervals with ``|u| >= beta (1 - 1e-6)``."""
        return float(np.mean(np.abs(self.u) >= self.problem.beta * (1.0 - 1e-6)))

    def hamiltonian(self) -> np.ndarray:
        """``H_k = lam_k^T (f(z_k) + b u)`` at the nodes, shape (N+1,).

        Node ``k < N`` uses the control of interval ``k``, the last node that of interval
        ``N - 1`` (the control is discontinuous at the nodes).
        """
        model = self.problem.model
        u_nodes = np.append(self.u, self.u[-1])
        zdot = model.f(self.z_nodes, u_nodes)
        return np.einsum("ij,ij->i", self.lam_nodes, zdot)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (lists and numbers) for JSON."""
        return {
            "problem": self.problem.to_dict(),
            "N": self.N,
            "t_nodes": self.t_nodes.tolist(),
            "z_nodes": self.z_nodes.tolist(),
            "u": self.u.tolist(),
            "tf": self.tf,
            "lam_nodes": self.lam_nodes.tolist(),
            "nu": self.nu.tolist(),
            "mu_u": self.mu_u.tolist(),
            "status": self.status,
            "success": self.success,
            "message": self.message,
            "iterations": self.iterations,
            "solve_time": self.solve_time,
            "switch_count": self.switch_count,
            "bang_fraction": self.bang_fraction,
            "strategy": self.strategy,
            "stats": to_plain(self.stats),
        }

    def plot(self, fig: Any = None, reference: Any = None) -> Any:
        """Figure of states and control (see :func:`acrobot_ocp.plots.plot_ocp`)."""
        from .plots import plot_ocp

        return plot_ocp(self, fig=fig, reference=reference)


def count_switches(u: np.ndarray, beta: float, *, tol: float = 1e-3) -> int:
    """Sign changes of a piecewise-constant control.

    Intervals with ``|u| < tol * beta`` carry no sign and are skipped, so an interval caught
    half-way through a switch (``u`` between the bounds) does not count twice.
    """
    u = np.asarray(u, dtype=float)
    signs = np.sign(u[np.abs(u) >= tol * beta])
    return int(np.count_nonzero(signs[1:] != signs[:-1]))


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
    # Layout of p = [z0 (nx), beta, eps, T_ref, D (nx), rho].


def _rk4_step(f: ca.Function, b: ca.DM, z: Any, u: Any, h: Any, substeps: int) -> Any:
    dt = h / substeps
    for _ in range(substeps):
        k1 = f(z) + b * u
        k2 = f(z + dt / 2 * k1) + b * u
        k3 = f(z + dt / 2 * k2) + b * u
        k4 = f(z + dt * k3) + b * u
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return z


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


def _interval_functions(model: ControlAffineModel, substeps: int, compiled: bool) -> dict:
    """Per-interval SX functions of one RK4 step in the scaled variables, maybe compiled to C.

    With ``x = (zs, v, s)`` (scaled state, scaled control, scaled horizon) and
    ``q = (beta, c, D)`` (``c = T_ref / N``), ``phi(x, q) = F(D zs, beta v, c s) / D`` is the
    scaled end state of the interval; ``phi_jac`` its dense Jacobian in ``x`` (column-major),
    ``phi_hess`` the upper triangle (row-major order of ``numpy.triu_indices``) of the Hessian
    of ``mu^T phi`` in ``x``. They do not depend on N, so one compiled library (cached on disk
    by :func:`acrobot_ocp.codegen.compile_functions`) serves every grid.
    """
    return dict(_interval_functions_cached(model, substeps, compiled))


@model_cache(maxsize=32)
def _interval_functions_cached(
    model: ControlAffineModel, substeps: int, compiled: bool
) -> tuple[tuple[str, ca.Function], ...]:
    nx = model.nx
    f = model.casadi["f"]
    b = ca.DM(np.asarray(model.b, dtype=float))
    x = ca.SX.sym("x", nx + 2)
    q = ca.SX.sym("q", nx + 2)
    mu = ca.SX.sym("mu", nx)
    beta, c, D = q[0], q[1], q[2:]
    y = _rk4_step(f, b, D * x[:nx], beta * x[nx], c * x[nx + 1], substeps) / D
    hess = ca.densify(ca.hessian(ca.dot(mu, y), x)[0])
    rows, cols = np.triu_indices(nx + 2)
    phi = ca.Function("ocp_phi", [x, q], [y])
    fns = {
        "ocp_phi": phi,
        # First derivatives of phi under the names CasADi's External looks up in the same
        # library, so that the compiled phi stays differentiable inside the MX graph.
        "fwd1_ocp_phi": phi.forward(1),
        "adj1_ocp_phi": phi.reverse(1),
        "ocp_phi_jac": ca.Function("ocp_phi_jac", [x, q], [ca.vec(ca.densify(ca.jacobian(y, x)))]),
        "ocp_phi_hess": ca.Function(
            "ocp_phi_hess",
            [x, q, mu],
            [ca.vertcat(*[hess[i, j] for i, j in zip(rows, cols, strict=True)])],
        ),
    }
    if compiled:
        from .codegen import compile_functions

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
    its parameters ``z0, beta, eps, T_ref, D`` (state scales), ``rho`` (homotopy weight), and
    the parameter vector ``p`` stacking them."""
    s, zs, v = ca.MX.sym("s"), ca.MX.sym("zs", nx, N + 1), ca.MX.sym("v", N)
    z0, beta, eps = ca.MX.sym("z0", nx), ca.MX.sym("beta"), ca.MX.sym("eps")
    T_ref, D, rho = ca.MX.sym("T_ref"), ca.MX.sym("D", nx), ca.MX.sym("rho")
    return s, zs, v, z0, beta, eps, T_ref, D, rho, ca.vertcat(z0, beta, eps, T_ref, D, rho)


def _build_rk4(
    model: ControlAffineModel,
    N: int,
    method: RK4,
    ipopt: tuple[tuple[str, Any], ...],
    eps_key: float | None,
) -> _Built:
    # The constraint Jacobian and the Lagrangian Hessian of multiple shooting are assembled
    # from per-interval blocks: row block k of the Jacobian depends on (z_k, u_k, tf) only,
    # and the Hessian is block-diagonal in (z_k, u_k) with an arrow in tf. One small SX
    # function per block (compiled to C), mapped over the intervals, replaces CasADi's
    # differentiation of the whole expanded NLP: ~20x faster to build and ~10x faster to
    # evaluate, with the same numbers to rounding.
    nx = model.nx
    n6 = nx + 2
    fns = _interval_functions(model, method.substeps, method.compiled)
    phi, jac, hess = (fns[k].map(N) for k in ("ocp_phi", "ocp_phi_jac", "ocp_phi_hess"))
    s, zs, v, z0, beta, eps, T_ref, D, rho, p = _nlp_symbols(nx, N)
    w = ca.vertcat(s, ca.vec(zs), v)
    q = ca.vertcat(beta, T_ref / N, D)
    X = ca.vertcat(zs[:, :N], v.T, ca.repmat(s, 1, N))  # column k: (zs_k, v_k, s)
    defect = phi(X, q) - zs[:, 1:]  # scaled: (F(z_k, u_k) - z_{k+1}) / D

    # Terminal constraint on the scaled last node, with its Jacobian and Hessian.
    zN, Dn, en = ca.SX.sym("zN", nx), ca.SX.sym("D", nx), ca.SX.sym("eps")
    if eps_key is None:
        g0, g1 = _terminal_in_eps(model)
        gTs = g0(Dn * zN) + en * g1(Dn * zN)
    else:
        gTs = model.terminal_function(eps_key)(Dn * zN)
    ng = int(gTs.numel())
    nu = ca.SX.sym("nu", ng)
    hT = ca.densify(ca.hessian(ca.dot(nu, gTs), zN)[0])
    tri = np.triu_indices(nx)
    term = ca.Function("ocp_term", [zN, Dn, en], [gTs, ca.vec(ca.densify(ca.jacobian(gTs, zN)))])
    h_tri = ca.vertcat(*[hT[i, j] for i, j in zip(*tri, strict=True)])
    term_hess = ca.Function("ocp_term_hess", [zN, Dn, en, nu], [h_tri])
    gT, jT = term(zs[:, N], D, eps)
    g = ca.vertcat(zs[:, 0] - z0 / D, ca.vec(defect), gT)
    n_g = nx * (N + 1) + ng
    n_w = 1 + nx * (N + 1) + N
    J = s + rho * ca.sumsqr(v) / N

    def iz(k: int, i: int) -> int:  # index of zs_k[i] in w
        return 1 + nx * k + i

    def local(k: int, a: int) -> int:  # index in w of entry a of the block x_k = (zs_k, v_k, s)
        return iz(k, a) if a < nx else (1 + nx * (N + 1) + k if a == nx else 0)

    # Jacobian of g: identity for z_0, the blocks d phi_k / d x_k and -I for z_{k+1}, the
    # terminal row.
    rows: list[int] = list(range(nx))
    cols: list[int] = [iz(0, i) for i in range(nx)]
    for k in range(N):
        for a in range(n6):
            rows += [nx * (k + 1) + i for i in range(nx)]
            cols += [local(k, a)] * nx
    for k in range(N):
        rows += [nx * (k + 1) + i for i in range(nx)]
        cols += [iz(k + 1, i) for i in range(nx)]
    for j in range(nx):
        rows += [nx * (N + 1) + i for i in range(ng)]
        cols += [iz(N, j)] * ng
    jac_values = ca.vertcat(ca.DM.ones(nx), ca.vec(jac(X, q)), -ca.DM.ones(nx * N), jT)
    jac_g = _csc(n_g, n_w, rows, cols, jac_values)

    # Upper triangle of the Hessian of lam_f J + lam_g^T g: per-interval blocks, the (tf, tf)
    # entry summed over the intervals, the terminal block, and lam_f 2 rho / N on the v's.
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", n_g)
    blocks = hess(X, q, ca.reshape(lam_g[nx : nx * (N + 1)], nx, N))  # (n6 (n6+1)/2, N)
    pairs = list(zip(*np.triu_indices(n6), strict=True))
    ss = pairs.index((n6 - 1, n6 - 1))
    vv = pairs.index((nx, nx))
    keep = [t for t in range(len(pairs)) if t != ss]
    bump = ca.DM([1.0 if t == vv else 0.0 for t in keep])
    per_interval = blocks[keep, :] + ca.repmat(bump * (2.0 * rho * lam_f / N), 1, N)
    rows, cols = [], []
    for k in range(N):
        for t in keep:
            ga, gb = local(k, pairs[t][0]), local(k, pairs[t][1])
            rows.append(min(ga, gb))
            cols.append(max(ga, gb))
    rows.append(0)
    cols.append(0)
    for i, j in zip(*tri, strict=True):
        rows.append(iz(N, i))
        cols.append(iz(N, j))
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


@model_cache(maxsize=32)
def _build(
    model: ControlAffineModel,
    N: int,
    method: Method,
    ipopt: tuple[tuple[str, Any], ...],
    eps_key: float | None,
) -> _Built:
    if isinstance(method, RK4):
        return _build_rk4(model, N, method, ipopt, eps_key)
    # CVODES: an MX graph around the integrator, mapped over the intervals.
    nx = model.nx
    b = ca.DM(np.asarray(model.b, dtype=float))
    f = model.casadi["f"]
    s, zs, v, z0, beta, eps, T_ref, D, rho, p = _nlp_symbols(nx, N)
    h = T_ref * s / N
    Z = ca.diag(D) @ zs  # physical states, column k = node k
    U = beta * v
    zk, uk, hk = ca.SX.sym("z", nx), ca.SX.sym("u"), ca.SX.sym("h")
    dae = {"x": zk, "p": ca.vertcat(uk, hk), "ode": hk * (f(zk) + b * uk)}
    integ = ca.integrator(
        "F", "cvodes", dae, 0.0, 1.0, {"abstol": method.abstol, "reltol": method.reltol}
    )
    Znext = integ.map(N)(x0=Z[:, :N], p=ca.vertcat(U.T, ca.repmat(h, 1, N)))["xf"]
    defect = Znext - Z[:, 1:]
    if eps_key is None:
        g0, g1 = _terminal_in_eps(model)
        gT = g0(Z[:, N]) + eps * g1(Z[:, N])
    else:
        gT = model.terminal_function(eps_key)(Z[:, N])
    ng = int(gT.numel())
    g = ca.vertcat((Z[:, 0] - z0) / D, ca.vec(defect / ca.repmat(D, 1, N)), gT)
    w = ca.vertcat(s, ca.vec(zs), v)
    # Objective tf / T_ref (order one), plus the homotopy term rho * mean(v^2) of the
    # regularised fallback (rho = 0 in the problem proper).
    J = s + rho * ca.sumsqr(v) / N
    opts: dict[str, Any] = {"ipopt": dict(ipopt), "print_time": False, "show_eval_warnings": False}
    if not method.exact_hessian:
        opts["ipopt"]["hessian_approximation"] = "limited-memory"
    solver = ca.nlpsol("ocp", "ipopt", {"x": w, "p": p, "f": J, "g": g}, opts)
    defects = ca.Function("defects", [w, p], [defect])
    lam = ca.MX.sym("lam_g", g.shape[0])
    grad_v = ca.Function("grad_v", [w, p, lam], [ca.gradient(J + ca.dot(lam, g), v)])
    return _Built(solver=solver, nx=nx, ng=ng, N=N, defects=defects, grad_v=grad_v)


# --------------------------------------------------------------------------------- warm start
@dataclass(frozen=True)
class _Guess:
    tf: float
    z: np.ndarray  # (N+1, nx) at the nodes k tf / N
    u: np.ndarray  # (N,)


def _resample(t: np.ndarray, z: np.ndarray, times: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(times, t, z[:, i]) for i in range(z.shape[1])])


def _interval_means(arcs: Any, tf: float, N: int) -> np.ndarray:
    """Exact mean of the piecewise-constant feedback control over each interval."""
    edges = np.linspace(0.0, tf, N + 1)
    out = np.zeros(N)
    for arc in arcs:
        # Feedback arcs carry t0, t1, u; an optimal trajectory's are (t0, t1, u) tuples.
        t0, t1, u = (arc.t0, arc.t1, arc.u) if hasattr(arc, "t0") else arc
        lo = np.clip(edges[:-1], t0, t1)
        hi = np.clip(edges[1:], t0, t1)
        out += (hi - lo) * float(u)
    return out / (tf / N)


def _guess_from(obj: Any, problem: Problem, N: int) -> _Guess:
    """Warm start at ``N`` intervals from a feedback Trajectory, an OCPResult or a _Guess."""
    if isinstance(obj, _Guess):
        tf, t_src, z_src = obj.tf, np.linspace(0.0, obj.tf, len(obj.z)), obj.z
        u_src = obj.u
        t_u = np.linspace(0.0, tf, len(u_src) + 1)
    elif isinstance(obj, OCPResult):
        tf, t_src, z_src, u_src, t_u = obj.tf, obj.t_nodes, obj.z_nodes, obj.u, obj.t_nodes
    else:  # a feedback Trajectory (duck-typed: t, z, u, tf, optional arcs / sample)
        if hasattr(obj, "energy_phase"):  # drop a coast / balance phase after the surface
            obj = obj.energy_phase()
        tf = float(obj.tf)
        if not (math.isfinite(tf) and tf > 0.0):
            raise ValueError(f"guess trajectory has no positive final time (tf = {tf!r})")
        nodes = np.linspace(0.0, tf, N + 1)
        if hasattr(obj, "sample"):
            z = np.asarray(obj.sample(nodes), dtype=float)
        else:
            z = _resample(np.asarray(obj.t), np.asarray(obj.z), nodes)
        arcs = getattr(obj, "arcs", None)
        if arcs:
            u = _interval_means(arcs, tf, N)
        else:
            # Mean over each interval of the sampled control, 16 points per interval.
            fine = np.linspace(0.0, tf, 16 * N + 1)
            uf = np.asarray(obj.u, dtype=float)[
                np.clip(np.searchsorted(obj.t, fine, side="right") - 1, 0, len(obj.t) - 1)
            ]
            u = 0.5 * (uf[:-1] + uf[1:]).reshape(N, 16).mean(axis=1)
        return _Guess(tf, z, np.clip(u, -problem.beta, problem.beta))
    nodes = np.linspace(0.0, tf, N + 1)
    z = _resample(t_src, z_src, nodes)
    # Piecewise-constant control of the source, averaged over the new intervals.
    fine = np.linspace(0.0, tf, 16 * N + 1)[:-1] + tf / (32 * N)
    idx = np.clip(np.searchsorted(t_u, fine, side="right") - 1, 0, len(u_src) - 1)
    u = np.asarray(u_src)[idx].reshape(N, 16).mean(axis=1)
    return _Guess(tf, z, u)


def _constant_guess(problem: Problem, N: int, tf: float) -> _Guess:
    return _Guess(tf, np.tile(problem.z0, (N + 1, 1)), np.zeros(N))


# ---------------------------------------------------------------------------------- one solve
@dataclass(frozen=True)
class _Attempt:
    strategy: str
    N: int
    status: str
    ipopt_ok: bool
    iterations: int
    time: float
    tf: float
    z: np.ndarray
    u: np.ndarray
    lam: np.ndarray
    nu: np.ndarray
    mu_u: np.ndarray
    max_defect: float
    terminal: float
    feasible: bool
    # Raw NLP primal-dual point and its scaling, to warm-start the next stage of a homotopy.
    raw: tuple[np.ndarray, np.ndarray, np.ndarray] = field(repr=False, default=())
    T_ref: float = 1.0
    scale: np.ndarray = field(repr=False, default_factory=lambda: np.ones(1))

    def summary(self) -> dict[str, Any]:
        return {
            "strategy": self.strategy,
            "N": self.N,
            "status": self.status,
            "iterations": self.iterations,
            "time": self.time,
            "tf": self.tf,
            "max_defect": self.max_defect,
            "terminal_residual": self.terminal,
        }


def _solve_once(
    built: _Built,
    problem: Problem,
    guess: _Guess,
    *,
    tf_max: float,
    scale: np.ndarray,
    rho: float,
    strategy: str,
    feas_tol: float,
    T_ref: float | None = None,
    mult: tuple[np.ndarray, np.ndarray] | None = None,
    tf_min: float = 0.0,
    fix: np.ndarray | None = None,
) -> _Attempt:
    N, nx = built.N, built.nx
    beta = problem.beta
    T_ref = guess.tf if T_ref is None else T_ref
    p = np.concatenate([problem.z0, [beta, problem.eps, T_ref], scale, [rho]])
    s0 = min(guess.tf, tf_max) / T_ref
    w0 = np.concatenate(
        [[s0], (guess.z / scale).ravel(), np.clip(guess.u / beta, -1.0, 1.0)]
    )  # ravel of (N+1, nx) row-major = vec of the (nx, N+1) column-major block
    n_w = 1 + nx * (N + 1) + N
    lbx = np.full(n_w, -np.inf)
    ubx = np.full(n_w, np.inf)
    # 0 < tf <= tf_max: a strictly positive floor keeps h = tf / N away from zero.
    lbx[0], ubx[0] = max(1e-6 * tf_max, tf_min) / T_ref, tf_max / T_ref
    lbx[-N:], ubx[-N:] = -1.0, 1.0
    if fix is not None:
        # Fixed switching structure: the intervals marked +-1 are held on that bound.
        held = fix != 0
        lbx[-N:][held] = ubx[-N:][held] = fix[held]
        w0[-N:][held] = fix[held]
    n_g = nx * (N + 1) + built.ng
    start = time.perf_counter()
    kw = {} if mult is None else {"lam_x0": mult[0], "lam_g0": mult[1]}
    sol = built.solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=np.zeros(n_g), ubg=np.zeros(n_g), **kw)
    elapsed = time.perf_counter() - start
    st = built.solver.stats()
    status = str(st.get("return_status", "unknown"))
    w = np.array(sol["x"]).ravel()
    lam_g = np.array(sol["lam_g"]).ravel()
    lam_x = np.array(sol["lam_x"]).ravel()
    tf = float(w[0] * T_ref)
    z = (w[1 : 1 + nx * (N + 1)].reshape(N + 1, nx)) * scale
    u = beta * w[-N:]
    defect = np.array(built.defects(w, p))
    max_defect = float(np.max(np.abs(defect))) if np.all(np.isfinite(defect)) else math.inf
    gT = np.array(problem.terminal_function()(z[-1])).ravel()
    terminal = float(np.max(np.abs(gT))) if np.all(np.isfinite(gT)) else math.inf
    # Multipliers -> costate. CasADi's Lagrangian is J + lam_g^T g with J = tf / T_ref and the
    # constraints scaled by 1/D, so the physical multiplier of "F(z_k) - z_{k+1} = 0" in
    # tf + sum lam^T (F - z) is T_ref * lam_g / D. Stationarity in z_{k+1} gives the discrete
    # adjoint lam_{k+1} = Phi_{k+1}^T lam_{k+2}: the multiplier of interval k is the costate at
    # node k+1 (its right end), and the terminal row gives lam_N = nu grad g(z_N). Stationarity
    # in z_0 gives lam_0 = -(multiplier of z_0 - z0 = 0).
    mult = T_ref * lam_g[: nx * (N + 1)].reshape(N + 1, nx) / scale
    lam = np.vstack([-mult[0], mult[1:]])
    nu = T_ref * lam_g[nx * (N + 1) :]
    # Bound multipliers of v = u / beta, rescaled to the bound on u itself. They are taken
    # from the reduced gradient, -(dJ/dv + lam_g^T dg/dv), which equals IPOPT's lam_x at a
    # KKT point and is also defined for controls held fixed on a bound.
    grad_v = np.array(built.grad_v(w, p, lam_g)).ravel()
    mu_u = -T_ref * grad_v / beta
    ipopt_ok = bool(st.get("success", False)) and status in ("Solve_Succeeded",)
    feasible = (
        max_defect <= feas_tol
        and terminal <= feas_tol
        and tf <= tf_max * (1.0 + 1e-12)
        and bool(np.all(np.abs(u) <= beta * (1.0 + 1e-9)))
    )
    return _Attempt(
        strategy=strategy,
        N=N,
        status=status,
        ipopt_ok=ipopt_ok,
        iterations=int(st.get("iter_count", 0)),
        time=elapsed,
        tf=tf,
        z=z,
        u=u,
        lam=lam,
        nu=nu,
        mu_u=mu_u,
        max_defect=max_defect,
        terminal=terminal,
        feasible=feasible,
        raw=(w, lam_x, lam_g),
        T_ref=T_ref,
        scale=scale,
    )


# ------------------------------------------------------------------------------ public solver
def _ipopt_options(
    tol: float, max_iter: int, max_wall: float, *, warm: bool = False
) -> tuple[tuple[str, Any], ...]:
    opts = {
        "print_level": 0,
        "sb": "yes",
        "tol": tol,
        "constr_viol_tol": tol,
        "max_iter": max_iter,
        "max_wall_time": max_wall,
        # The result must lie inside |u| <= beta and tf <= tf_max, not in IPOPT's
        # relaxed bounds.
        "honor_original_bounds": "yes",
        # Start near the warm start and stay there: a small monotone barrier (the
        # adaptive rule and mu_init = 0.1 first push the iterate far into the interior,
        # where the long-horizon shooting blows up), controls allowed to start on
        # their bounds, and the filter's ceiling on the constraint violation
        # (theta_max = theta_max_fact * max(1, theta_0)) lowered from 1e4 to 1 so that
        # steps cannot trade feasibility for a shorter horizon.
        "mu_strategy": "monotone",
        "mu_init": 1e-4,
        "bound_push": 1e-6,
        "bound_frac": 1e-6,
        "theta_max_fact": 1.0,
    }
    if warm:
        # Continue from a converged primal-dual point of a neighbouring problem: keep it
        # (multipliers included) and start with a barrier as small as the previous end.
        opts.update(
            warm_start_init_point="yes",
            warm_start_bound_push=1e-9,
            warm_start_bound_frac=1e-9,
            warm_start_mult_bound_push=1e-9,
            warm_start_slack_bound_push=1e-9,
            warm_start_slack_bound_frac=1e-9,
            mu_init=1e-7,
        )
    return tuple(sorted(opts.items()))


def _state_scale(guess: _Guess, problem: Problem) -> np.ndarray:
    """Per-component state scale: the largest magnitude of the warm start, at least 1."""
    mag = np.max(np.abs(np.vstack([guess.z, problem.z0])), axis=0)
    return np.maximum(mag, 1.0)


def solve_min_time(
    problem: Problem,
    guess: Any = None,
    *,
    N: int | None = None,
    method: Method | None = None,
    tf_max: float | None = None,
    tol: float | None = None,
    max_iter: int | None = None,
    fallback: bool | None = None,
    strategies: tuple[str, ...] | None = None,
    feas_tol: float = _FEAS_TOL,
) -> OCPResult:
    """Minimum-time transfer to the terminal set by direct multiple shooting and IPOPT.

    Parameters
    ----------
    problem : Problem
        Model, ``z0``, ``beta``, ``eps``; its ``[direct]`` table may set ``N``, ``substeps``,
        ``integrator`` (``"rk4"``/``"cvodes"``), ``tf_max``, ``tol``, ``max_iter``,
        ``fallback``. Explicit arguments win over the table.
    guess : Trajectory, OCPResult or None
        Warm start. A feedback ``Trajectory`` (``t``, ``z``, ``u``, ``tf``, optionally ``arcs``
        and ``sample``) is sampled at the scaled nodes and gives the default ``tf_max`` (its
        final time, which it proves feasible); an optimal solution's ``trajectory``
        (:class:`~acrobot_ocp.optimal.OptimalTrajectory`) serves too, with an explicit
        ``tf_max`` (the grid's optimum lies above the exact one). ``None``: the feedback law
        is simulated for an
        :class:`~acrobot_ocp.dynamics.Acrobot`; other models get a constant guess and need
        ``tf_max``.
    N : int
        Number of control intervals (default 100).
    method : RK4 or CVODES
        Integrator over one interval (default ``RK4(substeps=4)``).
    tf_max : float
        Upper bound on ``tf``, s.
    tol : float
        IPOPT tolerance (``tol`` and ``constr_viol_tol``), default 1e-10.
    max_iter : int
        IPOPT iteration cap per attempt (default 400).
    fallback : bool
        Run the strategies after the first when it fails (default True).
    strategies : tuple of str
        Order of the strategies (default: all four, in the order of the Notes).
    feas_tol : float
        Acceptance tolerance on the unscaled continuity defects and ``|g(z_N)|``.

    Returns
    -------
    OCPResult
        ``success`` is False with a message when nothing converged; the point returned is
        then the attempt with the smallest constraint violation.

    Raises
    ------
    ValueError
        Invalid ``N``, ``tf_max``, or a guess without a positive final time.

    Notes
    -----
    With ``tau = t / tf`` in ``[0, 1]`` and ``h = tf / N``, the NLP is

    .. math::

        \\min_{tf, z_k, u_k} tf \\quad\\text{s.t.}\\quad z_0 = z0,\\;
        F_h(z_k, u_k) - z_{k+1} = 0,\\; g(z_N) = 0,\\; |u_k| \\le \\beta,\\;
        0 < tf \\le tf_{max},

    with ``F_h`` one RK4 (or CVODES) step of ``zdot = f(z) + b u``. Variables are scaled
    (``tf = T_ref s``, ``z = D zs``, ``u = beta v``; ``T_ref`` the warm start's time, ``D`` its
    largest state magnitudes). Strategies, tried in turn until one converges (``strategies``):

    1. ``"regularised-homotopy"``: ``tf / T_ref + rho mean(v^2)`` from the warm start with
       ``rho = 0.1`` (or, if IPOPT fails there, ``1``, ``10``, ``30``, ``3``), then the
       weights of ``(30, 10, 1, 0.1, 1e-2, 1e-3)`` below it, each stage warm-started with the
       previous primal-dual point (a failed step is halved in ``log rho``, at most twice);
       then ``rho = 0`` with the switching structure held
       (saturated intervals fixed on their bound, tf and the intervals around switches
       free), freeing any held interval whose bound multiplier has the wrong sign, and a
       final polish of the full problem from that primal-dual point;
    2. ``"direct"``: the plain problem from the warm start;
    3. ``"tf-continuation"``: a floor ``tf >= tf_floor`` lowered by 3 % per stage;
    4. ``"grid-continuation"``: ``N/4 -> N/2 -> N``, each level interpolated into the next.

    Every stage keeps ``tf <= tf_max``, so no strategy returns a slower answer than the
    warm start. Costates: ``lam_{k+1} = T_ref lam_g[k] / D`` (the
    continuity multiplier of interval ``k`` is the costate at its right node),
    ``lam_0 = -`` the multiplier of ``z_0 = z0``, ``nu = T_ref lam_g[terminal]``.
    """
    settings = problem.section("direct")
    N = int(N if N is not None else settings.get("N", 100))
    if N < 2:
        raise ValueError(f"N must be an integer >= 2, got {N}")
    if method is None:
        integrator = str(settings.get("integrator", "rk4")).lower()
        if integrator == "rk4":
            method = RK4(substeps=int(settings.get("substeps", 4)))
        elif integrator == "cvodes":
            method = CVODES()
        else:
            raise ValueError(f"[direct] integrator must be 'rk4' or 'cvodes', got {integrator!r}")
    if not isinstance(method, (RK4, CVODES)):
        raise ValueError(f"method must be RK4(...) or CVODES(...), got {method!r}")
    tol = float(tol if tol is not None else settings.get("tol", _DEFAULT_TOL))
    max_iter = int(
        max_iter if max_iter is not None else settings.get("max_iter", _DEFAULT_MAX_ITER)
    )
    fallback = bool(fallback if fallback is not None else settings.get("fallback", True))
    if tf_max is None and "tf_max" in settings:
        tf_max = float(settings["tf_max"])

    if guess is None and settings.get("warm_start", "feedback") == "feedback":
        guess = _feedback_guess(problem)
    if guess is not None and not isinstance(guess, (_Guess, OCPResult)):
        if getattr(guess, "success", True) is False:
            raise ValueError("guess trajectory did not reach the terminal surface (success=False)")
        if tf_max is None:
            tf_max = float(guess.tf)
    elif isinstance(guess, OCPResult) and tf_max is None:
        tf_max = float(guess.stats.get("tf_max", guess.tf))
    if tf_max is None:
        raise ValueError("tf_max is required when no feedback trajectory is given as guess")
    if not (math.isfinite(tf_max) and tf_max > 0.0):
        raise ValueError(f"tf_max must be a positive finite time, got {tf_max!r}")

    ipopt = _ipopt_options(tol, max_iter, _MAX_WALL)
    ipopt_warm = _ipopt_options(tol, max_iter, _MAX_WALL, warm=True)
    eps_key = None if _terminal_in_eps_cached(problem.model) else problem.eps

    def warm(n: int, source: Any) -> _Guess:
        if source is None:
            return _constant_guess(problem, n, tf_max)
        return _guess_from(source, problem, n)

    build_time = [0.0]

    def build(n: int, opts: tuple[tuple[str, Any], ...]) -> _Built:
        t0 = time.perf_counter()
        built = _build(problem.model, n, method, opts, eps_key)
        build_time[0] += time.perf_counter() - t0
        return built

    def run(
        n: int,
        g: _Guess,
        rho: float,
        strategy: str,
        *,
        prev: _Attempt | None = None,
        cap: float = tf_max,
        floor: float = 0.0,
        fix: np.ndarray | None = None,
    ) -> _Attempt:
        if prev is not None:
            # Next stage of a homotopy on the same grid: the previous primal-dual point in the
            # previous scaling, so that its multipliers carry over unchanged.
            built = build(n, ipopt_warm)
            g = _Guess(prev.tf, prev.z, prev.u)
            return _solve_once(
                built, problem, g, tf_max=cap, scale=prev.scale, rho=rho, strategy=strategy,
                feas_tol=feas_tol, T_ref=prev.T_ref, mult=(prev.raw[1], prev.raw[2]),
                tf_min=floor,
            )  # fmt: skip
        built = build(n, ipopt)
        return _solve_once(
            built, problem, g, tf_max=cap, scale=_state_scale(g, problem), rho=rho,
            strategy=strategy, feas_tol=feas_tol, tf_min=floor, fix=fix,
        )  # fmt: skip

    def ok(a: _Attempt) -> bool:
        return a.ipopt_ok and a.feasible and a.tf <= tf_max * (1.0 + 1e-12)

    attempts: list[_Attempt] = []
    start = time.perf_counter()
    g_N = warm(N, guess)

    def horizon_continuation(step: float, strategy: str, stages: int) -> _Attempt | None:
        # A floor tf >= tf_floor below the warm start's time acts as a trust region on the
        # horizon: each stage is a modest step from a feasible point, and the first stage
        # whose floor is inactive at the solution solves the original problem (the floor
        # is lowered by the factor (1 - step) per stage, each stage warm-started with the
        # previous primal-dual point).
        prev: _Attempt | None = None
        floor = min(g_N.tf, tf_max)
        for _ in range(stages):
            floor *= 1.0 - step
            a = run(N, g_N, 0.0, strategy, prev=prev, floor=floor)
            attempts.append(a)
            if not (a.ipopt_ok and a.feasible):
                return None
            prev = a
            if a.tf > floor * (1.0 + 1e-6):
                return a if ok(a) else None
            strategy = strategy if strategy.endswith("continuation") else "tf-continuation"
        return None

    def direct() -> _Attempt | None:
        # The plain solve from the warm start.
        a = run(N, g_N, 0.0, "direct")
        attempts.append(a)
        return a if ok(a) else None

    def homotopy() -> _Attempt | None:
        # J = tf / T_ref + rho mean(v^2) is smooth and strictly convex in the controls; the
        # first stage starts from the feedback warm start, each later stage from the previous
        # primal-dual point, down to rho = _RHOS[-1], then the fixed-structure stage.
        # First stage: the weights of _RHO_START in turn (see there).
        prev: _Attempt | None = None
        for rho in _RHO_START:
            a = run(N, g_N, rho, "regularised-homotopy")
            attempts.append(a)
            if a.ipopt_ok and a.feasible:
                prev = a
                break
        if prev is None:
            return None
        # Continuation in rho; a failed step is retried from the previous stage's states and
        # controls only (the primal-dual point can be too close to the bounds for a stage that
        # moves far), then halved in log(rho), at most _BISECT times per step.
        todo = [r for r in _RHOS if r < rho]
        halvings = 0
        while todo:
            target = todo[0]
            a = run(N, g_N, target, "regularised-homotopy", prev=prev)
            attempts.append(a)
            if not (a.ipopt_ok and a.feasible):
                a = run(N, _Guess(prev.tf, prev.z, prev.u), target, "regularised-homotopy")
                attempts.append(a)
            if a.ipopt_ok and a.feasible:
                prev, rho = a, target
                todo.pop(0)
                halvings = 0
                continue
            if halvings >= _BISECT:
                return None
            halvings += 1
            todo.insert(0, math.sqrt(rho * target))
        return fixed_structure(prev, "regularised-homotopy")

    def fixed_structure(src: _Attempt, strategy: str) -> _Attempt | None:
        # The last stage, rho = 0, with the switching structure of the regularised solution
        # held: intervals on a bound there (and not next to a switch) are fixed on it, the
        # others and tf stay free. That problem is a near-square Newton problem and converges
        # in a few iterations. It is a KKT point of the full problem when every held
        # interval's bound multiplier has the sign of its bound (mu_u u >= 0); an interval
        # with the wrong sign is freed and the stage repeated. A final unconstrained polish
        # from the primal-dual point confirms it on the problem proper.
        v = src.u / problem.beta
        fix = np.where(v >= 1 - 1e-3, 1.0, np.where(v <= -1 + 1e-3, -1.0, 0.0))
        free = fix == 0
        near = free | np.r_[free[1:], False] | np.r_[False, free[:-1]]
        fix[near] = 0.0
        cur = src
        for _ in range(4):
            a = run(N, _Guess(cur.tf, cur.z, cur.u), 0.0, strategy, fix=fix)
            attempts.append(a)
            if not (a.ipopt_ok and a.feasible):
                return None
            wrong = (fix != 0) & (a.mu_u * fix < 0)
            cur = a
            if not wrong.any():
                break
            fix[wrong] = 0.0
        else:
            return None
        polish = run(N, g_N, 0.0, strategy, prev=cur)
        attempts.append(polish)
        if ok(polish):
            return polish
        return cur if ok(cur) else None

    def grid() -> _Attempt | None:
        # N/4 -> N/2 -> N, each level interpolated into the next. A coarse grid is a
        # restriction of the fine one and may not reach the terminal set within tf_max, so
        # the coarse levels get a 25 % longer horizon.
        src: Any = guess
        for n in [n for n in (N // 4, N // 2) if n >= 4]:
            a = run(n, warm(n, src), 0.0, "grid-continuation", cap=1.25 * tf_max)
            attempts.append(a)
            if a.feasible:
                src = _Guess(a.tf, a.z, a.u)
        a = run(N, warm(N, src), 0.0, "grid-continuation")
        attempts.append(a)
        return a if ok(a) else None

    chain = {
        "direct": direct,
        "regularised-homotopy": homotopy,
        "tf-continuation": lambda: horizon_continuation(0.03, "tf-continuation", 12),
        "grid-continuation": grid,
    }
    order = tuple(strategies) if strategies is not None else _CHAIN
    unknown = [k for k in order if k not in chain]
    if unknown:
        raise ValueError(f"unknown strategies {unknown}; choose from {sorted(chain)}")
    if not fallback:
        order = order[:1]
    accepted = None
    for name in order:
        accepted = chain[name]()
        if accepted is not None:
            break

    total = time.perf_counter() - start
    iterations = sum(a.iterations for a in attempts)
    if accepted is not None:
        chosen, success, strategy = accepted, True, accepted.strategy
        message = (
            f"{strategy}: tf = {chosen.tf:.10g} s (tf_max {tf_max:.10g}), max defect "
            f"{chosen.max_defect:.2e}, |g(z_N)| {chosen.terminal:.2e}"
        )
        if len(attempts) > 1:
            message += "; earlier attempts: " + ", ".join(
                f"{a.strategy}/N={a.N}: {a.status}" for a in attempts if a is not chosen
            )
    else:
        # Nothing converged: the attempt with the smallest violation (feasible ones first,
        # then the fastest), flagged as a failure.
        at_N = [a for a in attempts if a.N == N] or attempts
        chosen = min(at_N, key=lambda a: (not a.feasible, max(a.max_defect, a.terminal), a.tf))
        success, strategy = False, "best-iterate"
        tried = ", ".join(f"{a.strategy}/N={a.N}: {a.status}" for a in attempts)
        message = (
            f"IPOPT did not converge ({tried}); "
            f"returning the least-violating iterate: tf = {chosen.tf:.6g} s, max defect "
            f"{chosen.max_defect:.2e}, |g(z_N)| {chosen.terminal:.2e}"
        )
        if any(a.status == "Infeasible_Problem_Detected" for a in attempts):
            message += (
                f"; IPOPT reports the problem locally infeasible: the terminal set may be "
                f"unreachable within tf_max = {tf_max:.6g} s with |u| <= {problem.beta:g}"
            )
    return OCPResult(
        problem=problem,
        N=N,
        t_nodes=np.linspace(0.0, chosen.tf, N + 1),
        z_nodes=chosen.z,
        u=chosen.u,
        tf=chosen.tf,
        lam_nodes=chosen.lam,
        nu=chosen.nu,
        mu_u=chosen.mu_u,
        status=chosen.status,
        success=success,
        message=message,
        iterations=iterations,
        solve_time=total,
        stats={
            "tf_max": tf_max,
            "tf_guess": g_N.tf,
            "max_defect": chosen.max_defect,
            "terminal_residual": chosen.terminal,
            "build_time": build_time[0],
            "method": repr(method),
            "attempts": [a.summary() for a in attempts],
        },
        strategy=strategy,
    )


@model_cache(maxsize=32)
def _terminal_in_eps_cached(model: ControlAffineModel) -> bool:
    return _terminal_in_eps(model) is not None


def _feedback_guess(problem: Problem) -> Any:
    """The feedback trajectory of the energy law (acrobot only), or None for other models."""
    from .dynamics import Acrobot

    if not isinstance(problem.model, Acrobot):
        return None
    from .simulate import simulate  # the feedback simulator; imported late (optional module)

    return simulate(problem, balance=False)
