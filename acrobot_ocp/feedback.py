"""The energy-based swing-up laws and the LQR balance controller.

* :class:`ReducedEnergyLaw` — ``u = -beta * sign(Ehat(z) * chi(z))`` (Banavar & Mahindrakar);
* :class:`GlobalEnergyLaw` — the same law, plus a small kick ``u = delta`` held for a fixed
  time when the state rests on the equilibrium set ``B = {(pi,0,0,0), (pi,pi,0,0), (0,pi,0,0)}``
  (angles mod 2*pi), where ``Ehat * chi = 0`` identically and the reduced law gives ``u = 0``;
* :class:`LQRBalance` — options of the balance controller designed on the linearisation at
  the upright equilibrium, :func:`lqr_design` → :class:`LQRDesign` (gain, Riccati solution,
  closed-loop eigenvalues, saturated control, catch test on the cost-to-go ``x^T P x``).

The laws here are pointwise formulas (used for plotting and by external callers); the
event-exact hybrid simulation that applies them arc by arc is :func:`acrobot_ocp.simulate.simulate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg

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


def wrap_angles(z: object) -> np.ndarray:
    """The state with both angles wrapped to ``(-pi, pi]``; shape of ``z``.

    Notes
    -----
    ``wrap(a) = pi - ((pi - a) mod 2 pi)``.
    """
    arr = np.array(as_state(z), dtype=float)
    arr[..., :2] = np.pi - np.mod(np.pi - arr[..., :2], 2.0 * np.pi)
    return arr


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
    return bool(out[0]) if np.ndim(z) == 1 else out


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


def _weight_matrix(value: object, n: int, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.eye(n) * float(arr)
    elif arr.ndim == 1:
        if arr.shape != (n,):
            raise ValueError(f"{what} diagonal must have {n} entries, got {arr.tolist()}")
        arr = np.diag(arr)
    if arr.shape != (n, n) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be a finite {n}x{n} matrix, got shape {arr.shape}")
    arr = 0.5 * (arr + arr.T)
    return arr


@dataclass(frozen=True)
class LQRBalance:
    """Options of the LQR balance phase.

    Parameters
    ----------
    Q : float, sequence of 4 or 4x4 array
        State weight (scalar: ``Q * I``; sequence: the diagonal); symmetric positive
        semidefinite.
    R : float
        Control weight, positive.
    catch_level : float
        The LQR takes over when ``x^T P x < catch_level`` (``x`` the state with wrapped angles)
        and its control is not saturated there, ``|K x| < beta``.
    hold_time : float
        How long the balance phase is simulated after the catch, s.

    Notes
    -----
    The defaults were chosen on the paper's model with ``beta = 4``: the saturated LQR
    (gains ``|K| ~ 600``) has a small region of attraction, and the coast on ``Ehat = -eps``
    comes near upright only rarely. With ``Q = diag(10, 10, 1, 1)``, ``R = 1`` and level 10
    the three Table I cases are caught (after long coasts) and balanced; larger levels (100)
    catch earlier but lose the acrobot. The level is not a certificate: inside the ellipsoid
    ``x^T P x < beta^2 / (K P^-1 K^T)`` (about 0.9 here) the linear loop never saturates.
    """

    Q: object = (10.0, 10.0, 1.0, 1.0)
    R: float = 1.0
    catch_level: float = 10.0
    hold_time: float = 5.0

    def __post_init__(self) -> None:
        q = _weight_matrix(self.Q, 4, "Q")
        if np.min(np.linalg.eigvalsh(q)) < 0.0:
            raise ValueError(f"Q must be positive semidefinite, got {q.tolist()}")
        if not (np.isscalar(self.R) and math.isfinite(float(self.R)) and float(self.R) > 0.0):
            raise ValueError(f"R must be a positive finite number, got {self.R!r}")
        if not (math.isfinite(self.catch_level) and self.catch_level > 0.0):
            raise ValueError(f"catch_level must be positive and finite, got {self.catch_level!r}")
        if not (math.isfinite(self.hold_time) and self.hold_time >= 0.0):
            raise ValueError(f"hold_time must be >= 0 and finite, got {self.hold_time!r}")

    def design(self, model: Acrobot) -> LQRDesign:
        """The LQR designed for ``model`` with these weights."""
        return lqr_design(model, self.Q, self.R, catch_level=self.catch_level)


@dataclass(frozen=True, eq=False)
class LQRDesign:
    """LQR on the linearisation at upright: ``u = sat_beta(-K x)``.

    Attributes
    ----------
    A : ndarray, shape (4, 4)
        ``df/dz`` at ``z = 0``.
    B : ndarray, shape (4, 1)
        Input matrix ``b``.
    Q, R : ndarray, shapes (4, 4) and (1, 1)
        Weights.
    P : ndarray, shape (4, 4)
        Stabilising solution of ``A^T P + P A - P B R^-1 B^T P + Q = 0``.
    K : ndarray, shape (4,)
        Gain ``R^-1 B^T P``.
    eigenvalues : ndarray, shape (4,)
        Closed-loop eigenvalues of ``A - B K`` (all real parts negative).
    catch_level : float
        Catch region ``x^T P x < catch_level``.
    """

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    K: np.ndarray
    eigenvalues: np.ndarray
    catch_level: float

    def cost_to_go(self, z: object) -> float | np.ndarray:
        """``x^T P x`` with ``x`` the state with wrapped angles (scalar or ``(n,)``)."""
        x = wrap_angles(z)
        out = np.einsum("...i,ij,...j->...", x, self.P, x)
        return float(out) if np.ndim(out) == 0 else out

    def control(self, z: object, beta: float) -> float | np.ndarray:
        """``clip(-K x, -beta, beta)``, N m."""
        out = np.clip(-(wrap_angles(z) @ self.K), -beta, beta)
        return float(out) if np.ndim(out) == 0 else out

    def inside(self, z: object, beta: float) -> bool | np.ndarray:
        """Whether the state lies in the catch region: ``x^T P x < level`` and ``|K x| < beta``."""
        unsat = np.abs(wrap_angles(z) @ self.K) < beta
        out = (self.cost_to_go(z) < self.catch_level) & unsat
        return bool(out) if np.ndim(out) == 0 else out

    def linear_level(self, beta: float) -> float:
        """Largest level whose ellipsoid ``x^T P x < c`` lies where ``|K x| <= beta``.

        Notes
        -----
        ``c = beta^2 / (K P^-1 K^T)``.
        """
        return float(beta**2 / (self.K @ np.linalg.solve(self.P, self.K)))

    def to_dict(self) -> dict:
        return {
            "K": self.K.tolist(),
            "P": self.P.tolist(),
            "Q": self.Q.tolist(),
            "R": float(self.R[0, 0]),
            "eigenvalues_real": self.eigenvalues.real.tolist(),
            "eigenvalues_imag": self.eigenvalues.imag.tolist(),
            "catch_level": self.catch_level,
        }


def lqr_design(
    model: Acrobot, Q: object = (10.0, 10.0, 1.0, 1.0), R: float = 1.0, *, catch_level: float = 10.0
) -> LQRDesign:
    """Design the balance LQR on the linearisation at the upright equilibrium ``z = 0``.

    Parameters
    ----------
    model : Acrobot
        The numeric model.
    Q : float, sequence of 4 or 4x4 array
        State weight.
    R : float
        Control weight.
    catch_level : float
        Level of the catch region ``x^T P x < catch_level``.

    Returns
    -------
    LQRDesign

    Notes
    -----
    ``A = df/dz(0)``, ``B = b``; ``P`` solves the continuous algebraic Riccati equation
    ``A^T P + P A - P B R^-1 B^T P + Q = 0`` (:func:`scipy.linalg.solve_continuous_are`),
    ``K = R^-1 B^T P`` and the cost-to-go of the linear closed loop is ``x^T P x``.
    """
    q = _weight_matrix(Q, 4, "Q")
    r = np.array([[float(R)]])
    if not r[0, 0] > 0.0:
        raise ValueError(f"R must be positive, got {R!r}")
    A = np.asarray(model.jac_f(np.zeros(4)), dtype=float)
    B = np.asarray(model.b, dtype=float).reshape(4, 1)
    P = scipy.linalg.solve_continuous_are(A, B, q, r)
    P = 0.5 * (P + P.T)
    K = np.linalg.solve(r, B.T @ P).reshape(-1)
    eig = np.linalg.eigvals(A - B @ K.reshape(1, 4))
    return LQRDesign(A=A, B=B, Q=q, R=r, P=P, K=K, eigenvalues=eig, catch_level=float(catch_level))
