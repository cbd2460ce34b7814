"""The energy-based swing-up laws.

* :class:`ReducedEnergyLaw` — ``u = -beta * sign(Ehat(z) * chi(z))`` (Banavar & Mahindrakar);
* :class:`GlobalEnergyLaw` — the same law, plus a small kick ``u = delta`` held for a fixed
  time when the state rests on the equilibrium set ``B = {(pi,0,0,0), (pi,pi,0,0), (0,pi,0,0)}``
  (angles mod 2*pi), where ``Ehat * chi = 0`` identically and the reduced law gives ``u = 0``.

The laws here are pointwise formulas (used for plotting and by external callers); the
event-exact hybrid simulation that applies them arc by arc is
:func:`acrobot_ocp.simulation.simulate`. The LQR balance controller lives in
:mod:`acrobot_ocp.balance` (its names are re-exported here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, cast

import casadi as ca
import numpy as np

from .balance import LQRBalance, LQRDesign, lqr_design, wrap_angles
from .caching import model_cache
from .dynamics import Acrobot, as_state

__all__ = [
    "EnergyLaw",
    "GlobalEnergyLaw",
    "LQRBalance",
    "LQRDesign",
    "ReducedEnergyLaw",
    "lqr_design",
    "on_B",
    "switching_function",
    "switching_rate",
    "wrap_angles",
]

#: The equilibria of the set B as (z1, z2) angles; the momenta are zero there.
B_ANGLES: tuple[tuple[float, float], ...] = ((math.pi, 0.0), (math.pi, math.pi), (0.0, math.pi))


def on_B(z: object, tol: float = 1e-6) -> bool | np.ndarray:
    """Whether the state lies on the equilibrium set ``B`` (within ``tol``).

    Parameters
    ----------
    z : array_like, shape (4,) or (n, 4)
        State(s).
    tol : float
        Largest wrapped angle difference (rad) and momentum magnitude (kg m^2/s) counted as on
        ``B``.

    Notes
    -----
    ``B = {(pi, 0, 0, 0), (pi, pi, 0, 0), (0, pi, 0, 0)}`` with the angles taken mod ``2 pi``:
    the three equilibria other than the upright one.
    """
    if not tol > 0.0:
        raise ValueError(f"on_B tolerance must be positive, got {tol!r}")
    arr = np.atleast_2d(as_state(z))
    rest = np.all(np.abs(arr[:, 2:]) <= tol, axis=1)
    near = np.zeros(arr.shape[0], dtype=bool)
    for a1, a2 in B_ANGLES:
        d1 = np.abs(np.pi - np.mod(np.pi - (arr[:, 0] - a1), 2.0 * np.pi))
        d2 = np.abs(np.pi - np.mod(np.pi - (arr[:, 1] - a2), 2.0 * np.pi))
        near |= (d1 <= tol) & (d2 <= tol)
    out = rest & near
    return bool(out[0]) if np.ndim(cast(Any, z)) == 1 else out


def switching_function(model: Acrobot, z: object) -> float | np.ndarray:
    """``s(z) = Ehat(z) * chi(z)``, J rad/s: the energy law is ``u = -beta sign(s)``."""
    return model.Ehat(z) * model.chi(z)


@model_cache(maxsize=16)
def _grad_s_function(model: Acrobot) -> ca.Function:
    z = ca.SX.sym("z", 4)
    s = (model.casadi["energy"](z) - model.E_uu) * model.casadi["chi"](z)
    return ca.Function("grad_s", [z], [ca.gradient(s, z)], ["z"], ["grad_s"])


def switching_rate(model: Acrobot, z: object, u: float) -> float:
    """``ds/dt = grad s(z) . (f(z) + b u)`` at one state under the constant control ``u``.

    Notes
    -----
    ``grad s = chi grad E + Ehat grad chi``; at ``chi = 0`` the control enters through
    ``Ehat (D^-1)_22 u`` with ``(D^-1)_22 > 0``, which is why, below the upright energy
    (``Ehat < 0``), the law cannot slide on ``chi = 0``.
    """
    arr = as_state(z)
    grad = np.array(_grad_s_function(model)(arr)).reshape(-1)
    return float(grad @ model.f(arr, u))


@dataclass(frozen=True)
class ReducedEnergyLaw:
    """The energy law ``u = -beta * sign(Ehat(z) * chi(z))`` alone.

    On ``B`` the state is at rest, ``chi = 0``, so ``sign(0) = 0`` gives ``u = 0`` and an
    equilibrium: the reduced law leaves a state resting on ``B`` where it is. The simulator
    reports that as ``reason = "equilibrium"``.
    """

    name: str = field(default="reduced", init=False)

    def __call__(self, model: Acrobot, z: object, beta: float, delta: float = 0.0) -> float:
        """The control at one state, N m (``delta`` is unused)."""
        del delta
        return float(-beta * np.sign(switching_function(model, as_state(z))))


@dataclass(frozen=True)
class GlobalEnergyLaw:
    """The energy law with the kick ``u = delta`` on the equilibrium set ``B``.

    Parameters
    ----------
    on_B_tol : float
        Tolerance of the "on B" test (:func:`on_B`): wrapped angles within ``on_B_tol`` rad of
        an equilibrium of ``B`` and both momenta below ``on_B_tol``.
    kick_duration : float
        How long the kick ``u = delta`` is held once the state is found on ``B``, s. The
        default 0.1 s raises ``p2`` by ``delta * 0.1`` (1e-3 kg m^2/s for ``delta = 0.01``),
        orders of magnitude beyond ``on_B_tol``, so the state is unambiguously off ``B``; from
        rest a positive torque gives ``chi > 0`` and ``dE/dt = chi delta > 0``, so the kick
        itself does not increase ``V2 = Ehat^2 / 2``.

    Notes
    -----
    ``u = delta`` if ``z`` in ``B`` else ``-beta sign(Ehat chi)``. ``delta`` comes from the
    :class:`~acrobot_ocp.problem.Problem`.
    """

    on_B_tol: float = 1e-6
    kick_duration: float = 0.1
    name: str = field(default="global", init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.on_B_tol) and self.on_B_tol > 0.0):
            raise ValueError(f"on_B_tol must be a positive finite number, got {self.on_B_tol!r}")
        if not (math.isfinite(self.kick_duration) and self.kick_duration > 0.0):
            raise ValueError(
                f"kick_duration must be a positive finite number, got {self.kick_duration!r}"
            )

    def __call__(self, model: Acrobot, z: object, beta: float, delta: float = 0.01) -> float:
        """The control at one state, N m."""
        arr = as_state(z)
        if on_B(arr, self.on_B_tol):
            return float(delta)
        return float(-beta * np.sign(switching_function(model, arr)))


EnergyLaw = GlobalEnergyLaw | ReducedEnergyLaw
