"""The field of extremals: a global source of starts for the minimum-time search.

For a scalar terminal surface ``g(z) = 0`` every bounded control is admissible, so every
extremal of the Pontryagin system

    zdot = f(z) + b u,   lamdot = -(df/dz)^T lam,   u = -beta sign(b^T lam),

started at ``z0`` is a feasible trajectory once it reaches the surface, at its first hitting
time ``T(lam0)``. No trajectory reaches the surface before the optimum ``tf*``, and the
optimal trajectory (bang-bang, no singular arc) is the extremal of its own initial costate, so

    tf* = min over lam0 of T(lam0).

The control depends on the direction of the costate only, so ``lam0`` ranges over the unit
sphere ``S^(nx-1)``: a search over 3 numbers for the acrobot, whatever the number of switches.
:func:`sample_extremals` integrates many directions at once (scrambled Sobol points mapped to
the sphere, RK4 with a compiled step) and records where each extremal switches and when it
first reaches the surface; :meth:`ExtremalField.starts` picks the earliest distinct ones as
bang-bang starts of the switching-time optimisation (:func:`acrobot_ocp.optimal.refine`).
The sampling is coarse (a fixed step, switches and hits interpolated linearly): the starts
are near optima, the switching-time optimisation makes them exact.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from functools import partial
from typing import Any

import casadi as ca
import numpy as np
import scipy

from .caching import model_cache
from .disk_cache import cache_dir, read_entry, store_entry
from .dynamics import ParametricModel, parametric_model
from .integrators import compile_step, costate_rhs, rk4
from .io import to_plain
from .parallel import Executor, ForkedProcesses, Serial
from .problem import Problem

__all__ = ["ExtremalField", "costate_directions", "sample_extremals", "sample_field"]


@model_cache(maxsize=8)
def _costate_step(model: ParametricModel) -> ca.Function:
    """``(y, h, beta, p) -> (y(h), b^T lam(h))`` for ``y = (z, lam)``: one RK4 step of the
    extremal, the costate renormalised (only its direction matters); compiled to C when a
    compiler is available. The model's parameters ``p`` are an input, so one library serves
    every model (see :func:`~acrobot_ocp.dynamics.parametric_model`)."""
    nx = model.nx
    b = ca.DM(model.b)
    f, jac = model.functions["f"], model.functions["jac_f"]
    y, h, beta = ca.SX.sym("y", 2 * nx), ca.SX.sym("h"), ca.SX.sym("beta")
    p = ca.SX.sym("p", model.p.size)

    def rhs(w: Any) -> Any:
        z, lam = w[:nx], w[nx:]
        u = -beta * ca.sign(ca.dot(b, lam))
        return ca.vertcat(f(z, p) + b * u, costate_rhs(lambda x: jac(x, p), z, lam))

    w = rk4(rhs, y, h)
    lam = w[nx:] / ca.norm_2(w[nx:])
    step = ca.Function("extremal_step", [y, h, beta, p], [ca.vertcat(w[:nx], lam), ca.dot(b, lam)])
    return compile_step([step], tag="extremal_rk4")


@dataclass(frozen=True)
class ExtremalField:
    """Sampled extremals from ``z0``: initial costate directions, first hitting times, switches.

    Attributes
    ----------
    lam0 : numpy.ndarray, shape (M, nx)
        Unit initial costate directions.
    t_hit : numpy.ndarray, shape (M,)
        First time each extremal reaches ``g = 0``, s; ``inf`` if not by ``t_max``.
    u0 : numpy.ndarray, shape (M,)
        Control on the first arc, ``-beta sign(b^T lam0)``.
    switch_times : tuple of numpy.ndarray
        Per extremal, the sign changes of ``b^T lam`` before ``t_hit`` (all of them before
        ``t_max`` if it never hits), s.
    t_max : float
        Integration horizon, s.
    h : float
        RK4 step, s.
    status : str
        ``"sampled"`` (some extremal reached the surface) or ``"none_reached"``.
    message : str
    """

    lam0: np.ndarray
    t_hit: np.ndarray
    u0: np.ndarray
    switch_times: tuple[np.ndarray, ...]
    t_max: float
    h: float
    status: str
    message: str

    @property
    def reached(self) -> int:
        """Number of extremals that reached the surface by ``t_max``."""
        return int(np.isfinite(self.t_hit).sum())

    def starts(
        self, count: int, *, separation: float = 0.05
    ) -> list[tuple[float, list[float], list[float]]]:
        """The ``count`` earliest distinct extremals as bang-bang starts.

        Parameters
        ----------
        count : int
            Largest number of starts.
        separation : float
            Two extremals are the same start when their first controls and arc counts agree
            and no arc duration differs by ``separation`` s or more.

        Returns
        -------
        list of (t_hit, arc controls, arc durations)
            Earliest first; durations sum to ``t_hit``.
        """
        out: list[tuple[float, list[float], list[float]]] = []
        kept: list[tuple[float, np.ndarray]] = []
        for i in np.argsort(self.t_hit, kind="stable"):
            t = float(self.t_hit[i])
            if len(out) >= count or not math.isfinite(t):
                break
            d = np.diff([0.0, *self.switch_times[i], t])
            u0 = float(self.u0[i])
            if any(
                u == u0 and dd.size == d.size and float(np.max(np.abs(dd - d))) < separation
                for u, dd in kept
            ):
                continue
            kept.append((u0, d))
            out.append((t, [u0 * (-1.0) ** k for k in range(d.size)], d.tolist()))
        return out

    def to_dict(self) -> dict[str, Any]:
        return to_plain(
            {
                "lam0": self.lam0,
                "t_hit": self.t_hit,
                "u0": self.u0,
                "switch_times": [list(s) for s in self.switch_times],
                "t_max": self.t_max,
                "h": self.h,
                "status": self.status,
                "message": self.message,
            }
        )

    def plot(self, ax: Any = None) -> Any:
        from .plots import plot_extremal_field

        return plot_extremal_field(self, ax=ax)


#: How :func:`costate_directions` makes the directions, part of their cache key: change it
#: with the formula.
DIRECTIONS_RECIPE = "scrambled Sobol, norm.ppf of the points clipped to [1e-12, 1 - 1e-12], unit"


@model_cache(maxsize=4)
def costate_directions(nx: int, samples: int, seed: int) -> np.ndarray:
    """The initial costate directions of a field: ``samples`` unit vectors of ``R^nx``.

    Parameters
    ----------
    nx : int
        Dimension of the costate.
    samples : int
        Number of directions (a power of 2 keeps the Sobol points balanced).
    seed : int
        Seed of the Sobol scrambling.

    Returns
    -------
    ndarray, shape (samples, nx)
        Read-only.

    Notes
    -----
    ``lam0 = n / |n|`` with ``n`` the inverse normal CDF of scrambled Sobol points in
    ``[0, 1)^nx`` (uniform on the sphere). They depend on nothing else, so they are kept in
    the disk cache (:mod:`~acrobot_ocp.disk_cache`), keyed by :data:`DIRECTIONS_RECIPE`, the
    arguments and the versions: a warm run does not import ``scipy.stats``, slow to import.
    """
    key = (
        f"{DIRECTIONS_RECIPE}|{nx}|{samples}|{seed}"
        f"|scipy {scipy.__version__}|numpy {np.__version__}"
    )
    name = f"field_directions_{hashlib.sha256(key.encode()).hexdigest()[:16]}.pickle"
    lam0 = read_entry(name, key)
    if not (isinstance(lam0, np.ndarray) and lam0.shape == (samples, nx)):
        from scipy.stats import norm, qmc

        points = qmc.Sobol(nx, scramble=True, seed=seed).random(samples)
        lam0 = norm.ppf(np.clip(points, 1e-12, 1.0 - 1e-12))
        lam0 /= np.linalg.norm(lam0, axis=1, keepdims=True)
        store_entry(cache_dir() / name, key, lam0)
    lam0.setflags(write=False)
    return lam0


def sample_extremals(
    problem: Problem,
    *,
    t_max: float,
    samples: int = 2048,
    h: float = 0.02,
    seed: int = 0,
    fork: bool = False,
) -> ExtremalField:
    """Integrate ``samples`` extremals from ``problem.z0`` and record their switches and hits.

    Parameters
    ----------
    problem : Problem
        Model, ``z0``, ``beta`` and a scalar terminal constraint ``g(z) = 0``.
    t_max : float
        Horizon, s: extremals that have not reached the surface by then are not starts
        (a known trajectory's time, e.g. the feedback law's or the direct solution's, bounds
        the useful ones).
    samples : int
        Number of costate directions ``M`` (a power of 2 keeps the Sobol points balanced).
    h : float
        RK4 step, s. The sampled hits and switches carry the step's error: the default keeps
        the earliest extremals within a few per cent of the optima, in their basins; a step
        twice as long lets the earliest starts miss the best basin on some cases.
    seed : int
        Seed of the Sobol scrambling: the field is deterministic for a seed.
    fork : bool
        Integrate half of the directions in a forked child (see
        :func:`~acrobot_ocp.parallel.side_by_side`): the same numbers in about half the time
        on two cores.

    Returns
    -------
    ExtremalField

    Notes
    -----
    The directions are :func:`costate_directions`. Every step renormalises ``lam``; a hit is
    a sign change of ``g`` from its sign at ``z0``, a switch a sign change of ``b^T lam``,
    both located by linear interpolation within the step.
    """
    executor = ForkedProcesses(2) if fork else Serial()
    return sample_field(problem, t_max=t_max, samples=samples, h=h, seed=seed, executor=executor)


def sample_field(
    problem: Problem,
    *,
    t_max: float,
    samples: int = 2048,
    h: float = 0.02,
    seed: int = 0,
    executor: Executor,
) -> ExtremalField:
    """:func:`sample_extremals` on an executor: with more than one process, half of the
    directions are integrated beside the other half (the same numbers either way)."""
    if isinstance(samples, bool) or not float(samples).is_integer() or samples < 1:
        raise ValueError(f"samples must be a positive integer, got {samples!r}")
    for name, value in (("t_max", t_max), ("h", h)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} must be positive and finite, got {value}")
    model = problem.model
    nx = int(model.nx)
    g_fun = model.terminal_function(float(problem.eps))
    if int(g_fun.size1_out(0)) != 1:
        raise ValueError(
            "the field of extremals needs a scalar terminal surface g(z) = 0, "
            f"the problem has {int(g_fun.size1_out(0))} terminal constraints"
        )
    z0 = np.asarray(problem.z0, dtype=float)
    g0 = float(g_fun(z0))
    beta = float(problem.beta)
    lam0 = costate_directions(nx, int(samples), int(seed))
    b = np.asarray(model.b, dtype=float).reshape(-1)
    # Directions with H(0) = lam^T (f + b u) > 0 are never optimal (H = -1 along a time-optimal
    # extremal), yet they are kept as starts: the earliest extremals of the others can miss
    # the best optimum's basin, which a direction with H(0) > 0 reaches.
    M = lam0.shape[0]
    u0 = -beta * np.sign(lam0 @ b)
    if g0 == 0.0:
        return ExtremalField(
            lam0, np.full(M, math.inf), u0, tuple(np.zeros(0) for _ in range(M)), float(t_max),
            float(h), "none_reached", "z0 lies on the terminal surface: no extremal to sample",
        )  # fmt: skip

    def integrate(part: slice) -> tuple[np.ndarray, list[list[float]]]:
        return _integrate(problem, lam0[part], g0, float(t_max), float(h))

    half = M // 2 if executor.processes > 1 else M
    (hits_a, sw_a), (hits_b, sw_b) = executor.side_by_side(
        partial(integrate, slice(0, half)), partial(integrate, slice(half, M))
    )
    t_hit, switches = np.concatenate([hits_a, hits_b]), sw_a + sw_b
    # A switch interpolated past the hit within the same step does not belong to the arcs.
    times = tuple(
        np.array([s for s in sw if s < t_hit[i]], dtype=float) for i, sw in enumerate(switches)
    )
    reached = int(np.isfinite(t_hit).sum())
    if reached:
        status = "sampled"
        message = (
            f"{reached} of {M} extremals reached g = 0 by {t_max:.4g} s; "
            f"the earliest at {float(np.min(t_hit)):.6g} s"
        )
    else:
        status, message = "none_reached", f"none of {M} extremals reached g = 0 by {t_max:.4g} s"
    return ExtremalField(lam0, t_hit, u0, times, float(t_max), float(h), status, message)


def _integrate(
    problem: Problem, lam0: np.ndarray, g0: float, t_max: float, h: float
) -> tuple[np.ndarray, list[list[float]]]:
    """First hitting times, shape ``(n,)``, and the switch times of the extremals from
    ``problem.z0`` with the initial costate directions ``lam0``, shape ``(n, nx)``."""
    n = lam0.shape[0]
    t_hit = np.full(n, math.inf)
    switches: list[list[float]] = [[] for _ in range(n)]
    if n == 0:
        return t_hit, switches
    model = problem.model
    nx = int(model.nx)
    b = np.asarray(model.b, dtype=float).reshape(-1)
    z0 = np.asarray(problem.z0, dtype=float)
    view = parametric_model(model)
    # p is the same for every extremal: a non-repeated input of the map, not copied n times.
    step, p = _costate_step(view).map("extremal_map", "serial", n, [3], []), ca.DM(view.p)
    g_map = model.terminal_function(float(problem.eps)).map(n)
    y = ca.DM(np.vstack([np.tile(z0[:, None], (1, n)), lam0.T]))
    s_prev, g_prev = lam0 @ b, np.full(n, g0)
    alive = np.ones(n, dtype=bool)
    for k in range(math.ceil(t_max / h)):
        y, s_dm = step(y, h, float(problem.beta), p)
        s_new = np.array(s_dm).reshape(-1)
        g_new = np.array(g_map(y[:nx, :])).reshape(-1)
        t = k * h
        for i in np.nonzero(alive & (np.sign(s_new) != np.sign(s_prev)))[0]:
            switches[i].append(t + h * s_prev[i] / (s_prev[i] - s_new[i]))
        hit = alive & (np.sign(g_new) != np.sign(g0))
        t_hit[hit] = t + h * g_prev[hit] / (g_prev[hit] - g_new[hit])
        alive &= ~hit
        s_prev, g_prev = s_new, g_new
        if not alive.any():
            break
    return t_hit, switches
