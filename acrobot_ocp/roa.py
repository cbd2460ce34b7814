"""The region of attraction of the saturated balance LQR, estimated, and its closed loop.

The balance controller ``u = clip(-K w, -beta, beta)`` (``w`` the state wrapped around
upright, :func:`acrobot_ocp.balance.lqr_design`) has the Lyapunov candidate
``V(w) = w^T P w`` of its linear design. :func:`catch_level` estimates the largest level
``rho`` whose sublevel set ``{V <= rho}`` the saturated closed loop never leaves:

1. dense samples, uniform in the ellipsoid ``{V <= rho_0}`` of a generous level, give
   ``rho`` = the smallest ``V`` of a sample where ``dV/dt >= 0`` (so that ``dV/dt < 0`` on
   every sample below it); a second pass, uniform in ``{V <= 1.5 rho}``, refines it where
   the samples of the first pass were sparse;
2. a safety factor keeps the level below the first violation; fresh samples of the final set
   are checked again;
3. closed-loop simulations from samples of the boundary ``V = rho`` must all converge to
   ``|w| <= 1e-3``; if one does not, ``rho`` shrinks and step 3 is repeated.

Sampling is not a proof: the result is called an *estimate* and reports its sample counts.
It is cached per model, ``beta`` and LQR weights.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .balance import LQRDesign, lqr_design, wrap_angles
from .caching import model_cache
from .dynamics import Acrobot

__all__ = ["CatchEstimate", "catch_level", "closed_loop", "time_to_balance", "v_dot"]

#: Balanced: the wrapped state within this Euclidean distance of upright.
BALANCED = 1e-3


@dataclass(frozen=True, eq=False)
class CatchEstimate:
    """The estimated region of attraction ``{w^T P w <= rho}`` of the saturated LQR.

    Attributes
    ----------
    P, K : numpy.ndarray
        The LQR's Riccati solution (4x4) and gain (4,).
    rho : float
        The level.
    beta : float
        The torque bound the estimate holds for, N m.
    how : str
        The method and its sample counts, in one sentence.
    samples : int
        Samples of ``dV/dt`` (both passes and the fresh check).
    simulations : int
        Closed-loop simulations from the boundary, all converged.
    first_violation : float
        The smallest ``V`` of a sample with ``dV/dt >= 0`` (``inf`` when none was found).
    """

    P: np.ndarray
    K: np.ndarray
    rho: float
    beta: float
    how: str
    samples: int
    simulations: int
    first_violation: float

    def to_dict(self) -> dict:
        """Plain data for JSON."""
        return {
            "rho": self.rho,
            "beta": self.beta,
            "method": "estimate",
            "how": self.how,
            "samples": self.samples,
            "simulations": self.simulations,
            "first_violation": self.first_violation,
        }


def v_dot(model: Acrobot, lqr: LQRDesign, beta: float, w: np.ndarray) -> np.ndarray:
    """``dV/dt = 2 w^T P (f(w) + b sat(-K w))`` at a batch of wrapped states ``(n, 4)``."""
    u = np.clip(-(w @ lqr.K), -beta, beta)
    return 2.0 * np.einsum("ni,ij,nj->n", w, lqr.P, model.f(w, u))


def _in_ellipsoid(P: np.ndarray, level: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` samples uniform in ``{w^T P w <= level}``."""
    d = rng.normal(size=(n, 4))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = rng.uniform(size=(n, 1)) ** 0.25  # uniform in the 4-ball
    L = np.linalg.cholesky(np.linalg.inv(P))  # P^-1 = L L^T maps the unit ball onto V <= 1
    return math.sqrt(level) * (r * d) @ L.T


def _on_boundary(P: np.ndarray, level: float, n: int, rng: np.random.Generator) -> np.ndarray:
    d = rng.normal(size=(n, 4))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return math.sqrt(level) * d @ np.linalg.cholesky(np.linalg.inv(P)).T


def _first_violation(
    model: Acrobot, lqr: LQRDesign, beta: float, level: float, n: int, rng: np.random.Generator
) -> float:
    """The smallest ``V`` of ``n`` samples of ``{V <= level}`` with ``dV/dt >= 0``, or inf."""
    w = _in_ellipsoid(lqr.P, level, n, rng)
    bad = v_dot(model, lqr, beta, w) >= 0.0
    if not np.any(bad):
        return math.inf
    return float(np.min(np.einsum("ni,ij,nj->n", w[bad], lqr.P, w[bad])))


def closed_loop(
    model: Acrobot, lqr: LQRDesign, beta: float, z0: np.ndarray, t_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """The saturated LQR from a batch of states ``(n, 4)`` for ``t_max``: times and states.

    The batch is one stacked ODE (RK45, ``rtol = 1e-9``), since the closed loops are
    independent; returns ``t`` ``(m,)`` and ``z`` ``(m, n, 4)``.
    """
    z0 = np.atleast_2d(np.asarray(z0, dtype=float))
    n = z0.shape[0]

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        z = y.reshape(n, 4)
        u = np.clip(-(wrap_angles(z) @ lqr.K), -beta, beta)
        return np.asarray(model.f(z, u)).reshape(-1)

    sol = solve_ivp(rhs, (0.0, t_max), z0.reshape(-1), rtol=1e-9, atol=1e-11)
    return sol.t, sol.y.T.reshape(-1, n, 4)


def _converged(model: Acrobot, lqr: LQRDesign, beta: float, w0: np.ndarray, t: float) -> bool:
    _, z = closed_loop(model, lqr, beta, w0, t)
    return bool(np.all(np.linalg.norm(wrap_angles(z[-1]), axis=1) <= BALANCED))


def _angle_cap(P: np.ndarray) -> float:
    """Largest level whose ellipsoid keeps both angles within ``(-pi, pi)``: beyond it the
    wrapped ``V`` is no longer the quadratic form."""
    Pinv = np.linalg.inv(P)
    return float(0.99 * math.pi**2 / max(Pinv[0, 0], Pinv[1, 1]))


@model_cache(maxsize=32)
def catch_level(
    model: Acrobot,
    beta: float,
    Q: object = (10.0, 10.0, 1.0, 1.0),
    R: float = 1.0,
    *,
    samples: int = 100_000,
    simulations: int = 48,
    t_sim: float = 30.0,
    safety: float = 0.9,
    seed: int = 0,
) -> CatchEstimate:
    """Estimate the region of attraction ``{w^T P w <= rho}`` of ``u = clip(-K w, +-beta)``.

    Parameters
    ----------
    model : Acrobot
        The numeric model.
    beta : float
        Torque bound, N m.
    Q, R : weights
        The LQR weights (see :func:`~acrobot_ocp.balance.lqr_design`).
    samples : int
        Samples of ``dV/dt`` per pass (three passes).
    simulations : int
        Closed-loop simulations from the boundary ``V = rho``.
    t_sim : float
        Time each of them has to reach ``|w| <= 1e-3``, s.
    safety : float
        ``rho`` = ``safety`` times the first violation; the factor by which ``rho`` shrinks
        when a simulation does not converge.
    seed : int
        Seed of the samples (the estimate is reproducible).

    Returns
    -------
    CatchEstimate
    """
    lqr = lqr_design(model, Q, R)
    rng = np.random.default_rng(seed)
    cap = _angle_cap(lqr.P)
    level = min(cap, 100.0 * lqr.linear_level(beta))
    first = _first_violation(model, lqr, beta, level, samples, rng)
    level2 = min(cap, 1.5 * first) if math.isfinite(first) else level
    first = min(first, _first_violation(model, lqr, beta, level2, samples, rng))
    rho = safety * min(first, cap)
    # Fresh samples of the final set: none may violate dV/dt < 0 (else shrink).
    while _first_violation(model, lqr, beta, rho, samples, rng) <= rho:
        rho *= safety
    boundary = _on_boundary(lqr.P, rho, simulations, rng)
    shrinks = 0
    while not _converged(model, lqr, beta, boundary, t_sim):
        rho *= safety
        boundary *= math.sqrt(safety)
        shrinks += 1
    how = (
        f"estimate: largest level with dV/dt < 0 on {2 * samples} uniform samples of "
        f"sublevel sets (first violation at V = {first:.6g}), times {safety}"
        + (f", shrunk {shrinks} times by {safety}" if shrinks else "")
        + f"; dV/dt < 0 on {samples} fresh samples of V <= rho and {simulations} closed-loop "
        f"simulations from V = rho all reach |w| <= {BALANCED:g} within {t_sim:g} s"
    )
    return CatchEstimate(
        P=lqr.P, K=lqr.K, rho=float(rho), beta=float(beta), how=how,
        samples=3 * samples, simulations=simulations, first_violation=first,
    )  # fmt: skip


def time_to_balance(
    model: Acrobot, lqr: LQRDesign, beta: float, z0: object, t_max: float = 30.0
) -> float | None:
    """Time of the saturated LQR from ``z0`` until ``|w| <= 1e-3``; ``None`` if not by
    ``t_max``.

    An event on ``|w|^2 - 1e-6`` (``w`` wrapped) ends the simulation at its first root.
    """
    z_start = np.asarray(z0, dtype=float).reshape(4)
    if np.linalg.norm(wrap_angles(z_start)) <= BALANCED:
        return 0.0

    def rhs(_t: float, z: np.ndarray) -> np.ndarray:
        u = float(np.clip(-(wrap_angles(z) @ lqr.K), -beta, beta))
        return np.asarray(model.f(z, u), dtype=float)

    def balanced(_t: float, z: np.ndarray) -> float:
        w = wrap_angles(z)
        return float(w @ w) - BALANCED**2

    balanced.terminal = True  # type: ignore[attr-defined]
    balanced.direction = -1  # type: ignore[attr-defined]
    sol = solve_ivp(rhs, (0.0, t_max), z_start, events=balanced, rtol=1e-10, atol=1e-12)
    return float(sol.t_events[0][0]) if sol.t_events[0].size else None
