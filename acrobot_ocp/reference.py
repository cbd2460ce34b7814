"""Reference problems with known time-optimal solutions, for testing the solver chain.

The minimum-time double integrator ``xddot = u``, ``|u| <= beta``, to the origin has the
closed-form bang-bang solution of every optimal-control textbook; the solvers are checked on
it (``T = 2`` and a switch at ``t = 1`` from ``(1, 0)`` with ``beta = 1``) before they are
trusted on the acrobot. The model offers the same interface as
:class:`~acrobot_ocp.dynamics.Acrobot` (``nx``, ``b``, ``f``, ``jac_f``, ``casadi``,
``terminal_function``), with the target set ``{z = 0}`` in place of the energy surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .dynamics import as_state

__all__ = ["DoubleIntegrator", "DoubleIntegratorOptimum", "double_integrator_optimum"]


def _double_integrator_functions() -> dict[str, ca.Function]:
    z = ca.SX.sym("z", 2)
    f = ca.vertcat(z[1], 0)
    return {
        "f": ca.Function("f", [z], [f], ["z"], ["f"]),
        "jac_f": ca.Function("jac_f", [z], [ca.jacobian(f, z)], ["z"], ["jac_f"]),
    }


@dataclass(frozen=True, eq=False)
class DoubleIntegrator:
    """``zdot = (z2, 0) + (0, 1) u``: position (m) and velocity (m/s), force per unit mass."""

    name: str = "double_integrator"
    nx: int = 2
    casadi: dict[str, ca.Function] = field(default_factory=_double_integrator_functions, repr=False)

    @property
    def cache_key(self) -> str:
        """Every double integrator is the same model (see :mod:`acrobot_ocp.caching`)."""
        return self.name

    @property
    def b(self) -> np.ndarray:
        return np.array([0.0, 1.0])

    def f(self, z: object, u: float | np.ndarray = 0.0) -> np.ndarray:
        arr = as_state(z, nx=2)
        out = np.zeros_like(arr)
        out[..., 0] = arr[..., 1]
        out[..., 1] = u
        return out

    def jac_f(self, z: object, u: float | np.ndarray = 0.0) -> np.ndarray:
        arr = as_state(z, nx=2)
        jac = np.array([[0.0, 1.0], [0.0, 0.0]])
        return jac if arr.ndim == 1 else np.broadcast_to(jac, (arr.shape[0], 2, 2)).copy()

    def terminal_function(self, eps: float) -> ca.Function:
        """Target: the origin, ``g(z) = z`` (``eps`` is not used by this model)."""
        z = ca.SX.sym("z", 2)
        return ca.Function("target", [z], [z], ["z"], ["g"])


@dataclass(frozen=True)
class DoubleIntegratorOptimum:
    """Closed-form minimum-time solution to the origin.

    Attributes
    ----------
    tf : float
        Minimum time, s.
    switch_time : float or None
        Time of the single switch (``None`` when the start lies on the switching curve).
    arc_controls : tuple of float
        Control on each arc.
    lam0 : numpy.ndarray, shape (2,)
        Initial costate normalised so that ``H = lam^T (f + b u) = -1``.
    """

    tf: float
    switch_time: float | None
    arc_controls: tuple[float, ...]
    lam0: np.ndarray


def double_integrator_optimum(z0: object, beta: float = 1.0) -> DoubleIntegratorOptimum:
    """Time-optimal bang-bang solution from ``z0 = (x, v)`` to the origin, ``|u| <= beta``.

    Notes
    -----
    The switching curve is ``x = -v |v| / (2 beta)``. Above it the control is ``-beta`` then
    ``+beta``; with ``sigma`` the first arc's sign, the switch time ``t1`` and final time solve
    ``v + sigma beta t1 = -sigma beta (tf - t1)`` together with the position condition, giving
    ``t1 = (-sigma v + sqrt(v^2/2 - sigma beta x)) / beta``
    for ``sigma = -sign(x + v|v|/(2 beta))``.
    The costate ``lam = (lam1, lam2 - lam1 t)`` vanishes in its second component at ``t1``.
    """
    x, v = (float(c) for c in as_state(z0, nx=2))
    s = x + v * abs(v) / (2.0 * beta)
    if s == 0.0:  # on the switching curve: one arc straight to the origin
        sigma = -math.copysign(1.0, v) if v != 0 else 1.0
        # A constant lam2 = -sigma/beta gives u = sigma beta and H = lam2 u = -1.
        return DoubleIntegratorOptimum(
            abs(v) / beta, None, (sigma * beta,), np.array([0.0, -sigma / beta])
        )
    sigma = -math.copysign(1.0, s)
    t1 = (-sigma * v + math.sqrt(v * v / 2.0 - sigma * beta * x)) / beta
    v1 = v + sigma * beta * t1
    tf = t1 + abs(v1) / beta
    # u = -beta sign(lam2): lam2 = c (t1 - t) with sign(c) = -sigma; H(tf) = lam2(tf) u(tf) = -1.
    c = -sigma / (beta * (tf - t1))
    lam0 = np.array([c, c * t1])
    return DoubleIntegratorOptimum(tf, t1, (sigma * beta, -sigma * beta), lam0)
