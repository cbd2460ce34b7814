"""Balancing upright: the LQR designed on the linearisation at the upright equilibrium, and
the coast-and-balance phase of the hybrid simulation.

* :class:`LQRBalance` -- options of the balance controller; :func:`lqr_design` ->
  :class:`LQRDesign` (gain, Riccati solution, closed-loop eigenvalues, saturated control,
  catch test on the cost-to-go ``x^T P x``);
* :func:`coast_and_balance` -- after the energy phase, coast with ``u = 0`` until the state
  enters the catch region, then balance with the saturated LQR, event-exactly (the catch
  ``x^T P x = catch_level`` and every saturation change are roots located on the dense
  output).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from scipy.optimize import brentq

from .dynamics import Acrobot, as_state
from .hybrid import Run, refine_root
from .trajectory import Event

__all__ = ["LQRBalance", "LQRDesign", "coast_and_balance", "lqr_design", "wrap_angles"]


def wrap_angles(z: object) -> np.ndarray:
    """The state with both angles wrapped to ``(-pi, pi]``; shape of ``z``.

    Notes
    -----
    ``wrap(a) = pi - ((pi - a) mod 2 pi)``.
    """
    arr = np.array(as_state(z), dtype=float)
    arr[..., :2] = np.pi - np.mod(np.pi - arr[..., :2], 2.0 * np.pi)
    return arr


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
    The defaults suit the paper's model with ``beta = 4``: the saturated LQR (large gains)
    has a small region of attraction, and the coast on ``Ehat = -eps`` comes near upright only
    rarely, so the level trades an early catch against losing the acrobot after it. The
    level is not a certificate: only inside the ellipsoid ``x^T P x < beta^2 / (K P^-1 K^T)``
    (:meth:`LQRDesign.linear_level`) does the linear loop never saturate.
    """

    Q: object = (10.0, 10.0, 1.0, 1.0)
    R: float = 1.0
    catch_level: float = 10.0
    hold_time: float = 5.0

    def __post_init__(self) -> None:
        q = _weight_matrix(self.Q, 4, "Q")
        if np.min(np.linalg.eigvalsh(q)) < 0.0:
            raise ValueError(f"Q must be positive semidefinite, got {q.tolist()}")
        r: Any = self.R  # validated here: any scalar float() accepts
        scalar = bool(np.isscalar(r))
        if not (scalar and math.isfinite(float(r)) and float(r) > 0.0):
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
        """Plain data for JSON."""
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


# ------------------------------------------------------------------ the coast-and-balance phase
_Event = Callable[[float, np.ndarray], float]
_Rhs = Callable[[float, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class _CatchRegion:
    """The LQR's catch test along a simulation: wrapped state, cost-to-go, catch function."""

    P: np.ndarray
    K: np.ndarray
    level: float
    beta: float

    def wrap(self, y: np.ndarray) -> np.ndarray:
        x = np.array(y, dtype=float)
        x[:2] = np.pi - np.mod(np.pi - x[:2], 2.0 * np.pi)
        return x

    def cost(self, y: np.ndarray) -> float:
        x = self.wrap(y)
        return float(x @ self.P @ x)

    def catch_fn(self, y: np.ndarray) -> float:
        """Positive inside the catch region: below the level and not saturated."""
        x = self.wrap(y)
        return min(self.level - float(x @ self.P @ x), self.beta - abs(float(self.K @ x)))

    def v_lin(self, y: np.ndarray) -> float:
        """The unsaturated LQR control ``-K x``."""
        return -float(self.K @ self.wrap(y))


def _coast(
    run: Run, region: _CatchRegion, drift: Callable[[np.ndarray], np.ndarray], t: float,
    z: np.ndarray,
) -> tuple[float, np.ndarray] | tuple[str, str, None]:  # fmt: skip
    """Coast with ``u = 0`` until the state enters the catch region: ``(t, z)`` there, or
    ``(reason, message, None)`` when it never does.

    The catch is the first time the state enters the catch region. A short visit that begins
    and ends within one integrator step has no sign change at the step ends, so the local
    minima of the cost-to-go (zeros of its rate, direction +1) are recorded too and the
    region is checked at each of them.
    """
    catch_fn, P = region.catch_fn, region.P

    def catch_event(_t: float, y: np.ndarray) -> float:
        return catch_fn(y)

    catch_event.terminal = True  # type: ignore[attr-defined]
    catch_event.direction = 1  # type: ignore[attr-defined]

    def cost_rate(_t: float, y: np.ndarray) -> float:
        return 2.0 * float(region.wrap(y) @ P @ drift(y))

    cost_rate.direction = 1  # type: ignore[attr-defined]

    def coast_rhs(_t: float, y: np.ndarray) -> np.ndarray:
        return drift(y)

    res = run.integrate(t, z, run.max_time, coast_rhs, [catch_event, cost_rate])
    if res.status == -1:
        run.last = (t, z, 0.0)
        return "integration_failed", f"solve_ivp failed while coasting: {res.message}", None
    sol = res.sol
    t_hit = float(res.t_events[0][0]) if res.status == 1 and res.t_events[0].size else None
    for t_min in res.t_events[1]:
        if t_hit is not None and t_min >= t_hit:
            break
        if catch_fn(res.sol(t_min)) > 0.0:
            steps = res.t[res.t < t_min]
            t_a = next((float(ts) for ts in steps[::-1] if catch_fn(res.sol(ts)) <= 0.0), t)
            t_hit = brentq(lambda tt: catch_fn(sol(tt)), t_a, float(t_min), xtol=1e-15)
            break
    if t_hit is not None:
        t_prev = float(res.t[res.t < t_hit][-1]) if np.any(res.t < t_hit) else t
        t_ev = refine_root(lambda tt: catch_fn(sol(tt)), t_prev, t_hit)
        run.add_arc(res, t_ev, 0.0, "coast", "coast")
        return t_ev, np.asarray(res.sol(t_ev), dtype=float)
    t_end = float(res.t[-1])
    z_end = np.asarray(res.y[:, -1], dtype=float)
    run.add_arc(res, t_end, 0.0, "coast", "coast")
    run.last = (t_end, z_end, 0.0)
    run.events.append(Event(t_end, "max_time", z_end.copy()))
    return (
        "max_time",
        f"no catch before max_time = {run.max_time} s (coasting with u = 0 never entered "
        f"x^T P x < {region.level} with |K x| < beta)",
        None,
    )


def _mode_dynamics(
    mode: str, region: _CatchRegion, drift: Callable[[np.ndarray], np.ndarray]
) -> tuple[_Rhs, list[_Event], float | None]:
    """Right-hand side, saturation events and constant control (``None``: the linear LQR)
    of one saturation mode of ``u = clip(-K x, -beta, beta)``."""
    beta, v_lin = region.beta, region.v_lin
    if mode == "linear":

        def hi(_t: float, y: np.ndarray) -> float:
            return v_lin(y) - beta

        def lo(_t: float, y: np.ndarray) -> float:
            return v_lin(y) + beta

        hi.terminal, hi.direction = True, 1  # type: ignore[attr-defined]
        lo.terminal, lo.direction = True, -1  # type: ignore[attr-defined]

        def rhs_fn(_t: float, y: np.ndarray) -> np.ndarray:
            out = drift(y)
            out[3] += v_lin(y)
            return out

        return rhs_fn, [hi, lo], None
    level_u = beta if mode == "sat+" else -beta

    def back(_t: float, y: np.ndarray, level_u: float = level_u) -> float:
        return v_lin(y) - level_u

    back.terminal = True  # type: ignore[attr-defined]
    back.direction = -1 if mode == "sat+" else 1  # type: ignore[attr-defined]

    def rhs_sat(_t: float, y: np.ndarray, level_u: float = level_u) -> np.ndarray:
        out = drift(y)
        out[3] += level_u
        return out

    return rhs_sat, [back], level_u


def _balance(
    run: Run, region: _CatchRegion, drift: Callable[[np.ndarray], np.ndarray], hold_time: float,
    t: float, z: np.ndarray,
) -> tuple[str, str, float | None]:  # fmt: skip
    """Balance with the saturated LQR from the catch at ``(t, z)`` for ``hold_time``: smooth
    pieces between saturation changes of ``u = clip(-K x, -beta, beta)``."""
    beta, t_catch = region.beta, t
    t_stop = min(t_catch + hold_time, run.max_time)
    lost_level = 100.0 * region.level
    v = region.v_lin(z)
    mode = "sat+" if v > beta else ("sat-" if v < -beta else "linear")
    while t < t_stop:

        def lost_event(_t: float, y: np.ndarray) -> float:
            return lost_level - region.cost(y)

        lost_event.terminal = True  # type: ignore[attr-defined]
        lost_event.direction = -1  # type: ignore[attr-defined]
        rhs_fn, sat_events, u_arc = _mode_dynamics(mode, region, drift)
        res = run.integrate(t, z, t_stop, rhs_fn, [lost_event, *sat_events])
        if res.status == -1:
            run.last = (t, z, 0.0)
            return "integration_failed", f"solve_ivp failed in balance: {res.message}", t_catch

        def u_of(y: np.ndarray) -> float:
            return float(np.clip(region.v_lin(y), -beta, beta))

        fired = [k for k, te in enumerate(res.t_events) if te.size]
        if res.status == 1 and fired:
            k = min(fired, key=lambda j: res.t_events[j][0])
            t_ev = float(res.t_events[k][0])
            run.add_arc(res, t_ev, u_arc, "balance", mode, u_of)
            t, z = t_ev, np.asarray(res.sol(t_ev), dtype=float)
            if k == 0:
                run.events.append(Event(t, "lost_balance", z.copy()))
                return (
                    "lost_balance",
                    f"the LQR lost the acrobot at t = {t:.6g} s (x^T P x > {lost_level:.3g})",
                    t_catch,
                )
            run.events.append(Event(t, "saturation", z.copy()))
            # The mode follows from the event that fired, not from v at the boundary (where
            # v = ±beta to rounding and a test on v could restart the arc it just left).
            if mode == "linear":
                mode = "sat+" if sat_events[k - 1] is sat_events[0] else "sat-"
            else:
                mode = "linear"
            continue
        t_end = float(res.t[-1])
        run.add_arc(res, t_end, u_arc, "balance", mode, u_of)
        t, z = t_end, np.asarray(res.y[:, -1], dtype=float)
    if t_stop < t_catch + hold_time:
        run.events.append(Event(t, "max_time", z.copy()))
        return (
            "max_time",
            f"caught at t = {t_catch:.6g} s but max_time = {run.max_time} s cut the balance phase",
            t_catch,
        )
    return (
        "caught",
        f"caught at t = {t_catch:.6g} s, balanced for {hold_time} s "
        f"(final x^T P x = {region.cost(z):.3g})",
        t_catch,
    )


def coast_and_balance(
    run: Run, lqr: LQRDesign, opts: LQRBalance, t: float, z: np.ndarray
) -> tuple[str, str, float | None]:
    """Coast with ``u = 0`` from the surface until the catch, then balance with the LQR.

    Returns ``(reason, message, t_catch)``; ``t_catch`` is ``None`` when never caught.
    """
    region = _CatchRegion(lqr.P, lqr.K, lqr.catch_level, run.problem.beta)
    drift = run.drift()
    if region.catch_fn(z) <= 0.0:
        coast: Any = _coast(run, region, drift, t, z)
        if isinstance(coast[0], str):
            return coast
        t, z = coast
    run.events.append(Event(t, "catch", np.array(z, dtype=float)))
    return _balance(run, region, drift, opts.hold_time, t, z)
