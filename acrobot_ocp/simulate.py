"""Event-exact hybrid simulation of the energy-based swing-up → :class:`Trajectory`.

Between events the dynamics are smooth (a constant control, or the LQR on one saturation
mode) and are integrated by :func:`scipy.integrate.solve_ivp` (DOP853, dense output); every
event — a sign switch of ``s = Ehat * chi``, the surface ``S(z) = 0``, the catch
``x^T P x = catch_level``, a saturation change of the LQR — is a root of an event function
located on the dense output (solve_ivp's event detection, then a :func:`scipy.optimize.brentq`
polish), never a time-stepping approximation. The simulation restarts at each event with the
new control.

Phases: ``"energy"`` (the energy law, from ``t = 0`` until ``S = 0`` at ``tf``), ``"coast"``
(``u = 0`` until the LQR catch) and ``"balance"`` (saturated LQR); the last two only with
``balance``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal, NamedTuple

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from .dynamics import Acrobot
from .feedback import (
    EnergyLaw,
    GlobalEnergyLaw,
    LQRBalance,
    LQRDesign,
    ReducedEnergyLaw,
    on_B,
    switching_rate,
)
from .problem import Problem

__all__ = ["Arc", "Event", "Trajectory", "simulate"]

#: ``status`` codes of :class:`Trajectory`, by ``reason``.
STATUS: dict[str, int] = {
    "reached_surface": 0,
    "caught": 0,
    "above_surface": 0,
    "max_time": 1,
    "max_switches": 2,
    "sliding": 3,
    "equilibrium": 4,
    "lost_balance": 5,
    "integration_failed": 6,
}

_SUCCESS = {"reached_surface", "caught", "above_surface"}


class Event(NamedTuple):
    """One event record: time (s), kind and the state there, shape (4,)."""

    t: float
    kind: str
    z: np.ndarray


@dataclass(frozen=True, eq=False)
class Arc:
    """One interval of the hybrid trajectory on which the right-hand side is smooth.

    Attributes
    ----------
    t0, t1 : float
        Start and end time, s.
    u : float or None
        Constant control on the arc (``±beta``, ``delta`` during the kick on ``B``, ``0`` when
        coasting), N m; ``None`` for the LQR.
    phase : str
        ``"energy"``, ``"coast"`` or ``"balance"``.
    sol : callable
        Dense output (a :class:`scipy.integrate.OdeSolution`): ``t -> z`` of shape ``(4,)``
        or, for an array of ``m`` times, ``(4, m)``.
    kind : str
        ``"bang"`` (energy law), ``"kick"`` (``u = delta`` on ``B``), ``"coast"``, or the LQR
        mode ``"linear"``, ``"sat+"``, ``"sat-"``.
    """

    t0: float
    t1: float
    u: float | None
    phase: str
    sol: Callable[[Any], np.ndarray] = field(repr=False)
    kind: str = "bang"


def _empty_sol(z: np.ndarray) -> Callable[[Any], np.ndarray]:
    z = np.array(z, dtype=float)

    def sol(t: Any) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return z.copy() if t.ndim == 0 else np.repeat(z[:, None], t.size, axis=1)

    return sol


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A simulated closed-loop trajectory of the hybrid swing-up controller.

    Attributes
    ----------
    problem : Problem
        The problem simulated.
    t : ndarray, shape (n,)
        Sample times, s: the integrator steps of every arc; each event time appears once.
    z : ndarray, shape (n, 4)
        States at ``t``.
    u : ndarray, shape (n,)
        Control at ``t`` (right-continuous: at an event, the control of the arc that starts
        there; at the very end, that of the last arc), N m.
    switch_times : ndarray, shape (k,)
        Sign switches of the energy law in the energy phase (zeros of ``Ehat * chi``), s.
    tf : float
        End of the energy phase: the first time with ``S(z) = Ehat + eps = 0`` (the swing-up
        time), s; ``nan`` when the surface was not reached (see ``reason``).
    events : tuple of Event
        ``(t, kind, z)`` records; kinds ``"switch"``, ``"kick"``, ``"surface"``, ``"catch"``,
        ``"saturation"``, ``"sliding"``, ``"equilibrium"``, ``"max_time"``, ``"max_switches"``,
        ``"lost_balance"``.
    reason : str
        Why the simulation stopped: ``"reached_surface"`` (energy phase only), ``"caught"``
        (balance held for ``hold_time``), ``"above_surface"`` (``S(z0) >= 0``: empty energy
        phase), ``"max_time"``, ``"max_switches"``, ``"sliding"``, ``"equilibrium"``
        (reduced law resting on ``B``), ``"lost_balance"``, ``"integration_failed"``.
    arcs : tuple of Arc
        The smooth pieces, in time order, with their dense output.
    phase_times : dict
        Start time of each phase: ``{"energy": 0.0, "coast": tf, "balance": t_catch}``; a
        phase that was not entered has ``None``.
    status : int
        0 on success, otherwise a code of :data:`STATUS`.
    message : str
        Human-readable outcome.
    success : bool
        ``status == 0``.
    law : str
        ``"global"`` or ``"reduced"``.
    lqr : LQRDesign or None
        The balance controller, when simulated with ``balance``.
    options : dict
        The integrator options used (``rtol``, ``atol``, ``max_step``, ``max_time``,
        ``max_switches``).
    """

    problem: Problem
    t: np.ndarray
    z: np.ndarray
    u: np.ndarray
    switch_times: np.ndarray
    tf: float
    events: tuple[Event, ...]
    reason: str
    arcs: tuple[Arc, ...]
    phase_times: dict
    status: int
    message: str
    success: bool
    law: str = "global"
    lqr: LQRDesign | None = None
    options: dict = field(default_factory=dict)

    # ----------------------------------------------------------------------------- access
    @property
    def t_end(self) -> float:
        """Last simulated time, s."""
        return float(self.t[-1])

    @property
    def t_catch(self) -> float | None:
        """Start of the balance phase, s (``None`` if never caught)."""
        return self.phase_times.get("balance")

    @property
    def n_switches(self) -> int:
        return int(self.switch_times.size)

    def arc_at(self, t: float) -> Arc:
        """The arc containing time ``t`` (the earlier one at an event time)."""
        ends = np.array([a.t1 for a in self.arcs])
        k = int(np.clip(np.searchsorted(ends, t, side="left"), 0, len(self.arcs) - 1))
        return self.arcs[k]

    def sample(self, times: object) -> np.ndarray:
        """Dense-output states at arbitrary times in ``[0, t_end]``; shape ``(n, 4)``.

        Times outside ``[0, t_end]`` are an error (the dense output would extrapolate).
        """
        ts = np.atleast_1d(np.asarray(times, dtype=float))
        if ts.ndim != 1 or not np.all(np.isfinite(ts)):
            raise ValueError("times must be a finite 1-D array")
        span = 1e-12 * max(1.0, self.t_end)
        if ts.size and (ts.min() < -span or ts.max() > self.t_end + span):
            raise ValueError(
                f"times must lie in [0, {self.t_end:.6g}], got [{ts.min():.6g}, {ts.max():.6g}]"
            )
        ends = np.array([a.t1 for a in self.arcs])
        idx = np.clip(np.searchsorted(ends, ts, side="left"), 0, len(self.arcs) - 1)
        out = np.empty((ts.size, 4))
        for k in np.unique(idx):
            mask = idx == k
            out[mask] = np.asarray(self.arcs[k].sol(ts[mask])).T.reshape(-1, 4)
        return out

    def control(self, times: object) -> np.ndarray:
        """Control at arbitrary times (right-continuous within the arcs), N m; shape ``(n,)``."""
        ts = np.atleast_1d(np.asarray(times, dtype=float))
        zs = self.sample(ts)
        out = np.empty(ts.size)
        ends = np.array([a.t1 for a in self.arcs])
        idx = np.clip(np.searchsorted(ends, ts, side="right"), 0, len(self.arcs) - 1)
        for i, k in enumerate(idx):
            arc = self.arcs[k]
            out[i] = arc.u if arc.u is not None else self._lqr_u(zs[i])
        return out

    def _lqr_u(self, z: np.ndarray) -> float:
        assert self.lqr is not None
        return float(self.lqr.control(z, self.problem.beta))

    def energy_phase(self) -> Trajectory:
        """The part on ``[0, tf]`` (what the optimal-control solution is compared with).

        When the surface was not reached, the energy-phase part of the whole simulation.
        """
        arcs = tuple(a for a in self.arcs if a.phase == "energy")
        if not arcs:  # empty energy phase (S(z0) >= 0)
            arcs = (Arc(0.0, 0.0, 0.0, "energy", _empty_sol(self.problem.z0), "coast"),)
        t_end = arcs[-1].t1
        keep = self.t <= t_end
        # The last sample at tf carries the control of the arc ending there (left limit).
        u = self.u[keep].copy()
        u[-1] = arcs[-1].u if arcs[-1].u is not None else u[-1]
        events = tuple(e for e in self.events if e.t <= t_end and e.kind not in ("catch",))
        if self.reason in ("caught", "lost_balance") or (
            self.reason == "max_time" and self.phase_times.get("coast") is not None
        ):
            reason = "reached_surface"
        else:
            reason = self.reason
        status = STATUS[reason]
        message = (
            f"energy phase of {self.problem.name}: {reason}"
            if reason != self.reason
            else self.message
        )
        return replace(
            self,
            t=self.t[keep],
            z=self.z[keep],
            u=u,
            events=events,
            reason=reason,
            arcs=arcs,
            phase_times={"energy": 0.0, "coast": None, "balance": None},
            status=status,
            message=message,
            success=status == 0,
            lqr=None,
        )

    # ---------------------------------------------------------------------- diagnostics
    def energy(self) -> np.ndarray:
        """``Ehat`` at the samples, J."""
        return np.asarray(self.problem.model.Ehat(self.z))

    def switching(self) -> np.ndarray:
        """``s = Ehat * chi`` at the samples."""
        model = self.problem.model
        return np.asarray(model.Ehat(self.z) * model.chi(self.z))

    def S_tf(self) -> float:
        """``S(z(tf))`` (``nan`` when the surface was not reached)."""
        if not math.isfinite(self.tf):
            return math.nan
        return float(self.problem.model.S(self.sample([self.tf])[0], self.problem.eps))

    def to_dict(self, *, samples: bool = True) -> dict[str, Any]:
        """Plain data for JSON: outcome, switch times, phases, events and (optionally) samples."""
        out: dict[str, Any] = {
            "problem": self.problem.to_dict(),
            "law": self.law,
            "tf": self.tf,
            "S_tf": self.S_tf(),
            "n_switches": self.n_switches,
            "switch_times": self.switch_times.tolist(),
            "reason": self.reason,
            "status": self.status,
            "message": self.message,
            "success": self.success,
            "phase_times": dict(self.phase_times),
            "t_end": self.t_end,
            "events": [
                {"t": e.t, "kind": e.kind, "z": np.asarray(e.z).tolist()} for e in self.events
            ],
            "arcs": [
                {"t0": a.t0, "t1": a.t1, "u": a.u, "phase": a.phase, "kind": a.kind}
                for a in self.arcs
            ],
            "options": dict(self.options),
            "lqr": self.lqr.to_dict() if self.lqr is not None else None,
        }
        if samples:
            out.update(t=self.t.tolist(), z=self.z.tolist(), u=self.u.tolist())
        return out

    def plot(self, fig: Any = None) -> Any:
        """Fig. 2-style figure (:func:`acrobot_ocp.plots.plot_trajectory`)."""
        from .plots import plot_trajectory

        return plot_trajectory(self, fig=fig)


# --------------------------------------------------------------------------- the simulator
@dataclass
class _Run:
    """Mutable accumulator of one simulation (local to one call of :func:`simulate`)."""

    model: Acrobot
    problem: Problem
    rhs_name: str
    rtol: float
    atol: float
    max_step: float
    max_time: float
    arcs: list[Arc] = field(default_factory=list)
    ts: list[np.ndarray] = field(default_factory=list)
    zs: list[np.ndarray] = field(default_factory=list)
    us: list[np.ndarray] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    switches: list[float] = field(default_factory=list)
    # (t, z, u) of the latest point reached: the closing sample of the trajectory.
    _last: tuple[float, np.ndarray, float] = (0.0, np.zeros(4), 0.0)

    def drift(self) -> Callable[[np.ndarray], np.ndarray]:
        fns = self.model.functions
        if self.rhs_name == "numpy":
            f_np = fns.numpy["f"]
            return lambda z: f_np(z.reshape(1, 4))[0]
        return fns.math["f"]

    def integrate(
        self,
        t0: float,
        z0: np.ndarray,
        t_end: float,
        rhs: Callable[[float, np.ndarray], np.ndarray],
        events: Sequence[Callable[[float, np.ndarray], float]],
    ) -> Any:
        return solve_ivp(
            rhs,
            (t0, t_end),
            z0,
            method="DOP853",
            dense_output=True,
            events=list(events),
            rtol=self.rtol,
            atol=self.atol,
            max_step=self.max_step,
        )

    def add_arc(
        self,
        res: Any,
        t1: float,
        u: float | None,
        phase: str,
        kind: str,
        u_of_z: Callable[[np.ndarray], float] | None = None,
    ) -> Arc:
        # The integrator's own step values (the dense output is less accurate between them),
        # plus the end point from the dense output when the arc ends inside a step.
        mask = np.asarray(res.t) <= t1
        t = np.asarray(res.t, dtype=float)[mask]
        z = np.asarray(res.y, dtype=float)[:, mask].T
        sol = res.sol
        if t.size == 0 or t[-1] < t1:
            t = np.append(t, t1)
            z = np.vstack([z, np.asarray(sol(t1), dtype=float)[None, :]])
        arc = Arc(float(t[0]), float(t1), u, phase, sol, kind)
        # Samples [t0, t1): the end point belongs to the next arc (right-continuous control).
        self.arcs.append(arc)
        self.ts.append(t[:-1])
        self.zs.append(z[:-1])
        if u is not None:
            self.us.append(np.full(t.size - 1, float(u)))
        else:
            assert u_of_z is not None
            self.us.append(np.array([u_of_z(zi) for zi in z[:-1]]))
        self._last = (t[-1], z[-1], u if u is not None else (u_of_z(z[-1]) if u_of_z else 0.0))
        return arc

    def finish(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t_last, z_last, u_last = self._last
        t = np.concatenate([*self.ts, [t_last]])
        z = np.concatenate([*self.zs, z_last[None, :]])
        u = np.concatenate([*self.us, [u_last]])
        return t, z, u


def _refine(g: Callable[[float], float], t_prev: float, t_ev: float) -> float:
    """Polish an event time so that ``g`` (on the dense output) vanishes there.

    solve_ivp already brackets the root on the dense output; this makes the root exact to
    ``brentq``'s tolerance also when its value at ``t_ev`` is a few ulps off zero.
    """
    g_ev = g(t_ev)
    if g_ev == 0.0:
        return t_ev
    width = max(1e-14, 1e-14 * abs(t_ev))
    lo, hi = t_ev, t_ev
    for _ in range(40):
        lo = max(t_prev, t_ev - width)
        hi = t_ev + width
        g_lo, g_hi = g(lo), g(hi)
        if g_lo == 0.0:
            return lo
        if g_hi == 0.0:
            return hi
        if g_lo * g_ev < 0.0:
            return brentq(g, lo, t_ev, xtol=1e-16, rtol=4 * np.finfo(float).eps, maxiter=200)
        if g_hi * g_ev < 0.0:
            return brentq(g, t_ev, hi, xtol=1e-16, rtol=4 * np.finfo(float).eps, maxiter=200)
        width *= 4.0
    return t_ev


def _option(
    name: str, given: Any, settings: Mapping[str, Any], default: Any, convert: Callable = float
) -> Any:
    value = given if given is not None else settings.get(name, default)
    try:
        return convert(value)
    except (TypeError, ValueError):
        raise ValueError(f"simulate option {name!r} has an invalid value {value!r}") from None


def _resolve_law(law: EnergyLaw | str | None, settings: Mapping[str, Any]) -> EnergyLaw:
    if isinstance(law, (GlobalEnergyLaw, ReducedEnergyLaw)):
        return law
    name = law if law is not None else settings.get("law", "global")
    if name == "global":
        return GlobalEnergyLaw(
            on_B_tol=_option("on_B_tol", None, settings, 1e-6),
            kick_duration=_option("kick_duration", None, settings, 0.1),
        )
    if name == "reduced":
        return ReducedEnergyLaw()
    raise ValueError(f"unknown energy law {name!r}; use 'global', 'reduced' or a law object")


def _resolve_balance(
    balance: bool | LQRBalance | None, settings: Mapping[str, Any]
) -> LQRBalance | None:
    if isinstance(balance, LQRBalance):
        return balance
    flag = settings.get("balance", False) if balance is None else balance
    if not isinstance(flag, bool):
        raise ValueError(f"balance must be true or false, got {flag!r}")
    if not flag:
        return None
    kwargs = {k: settings[k] for k in ("Q", "R", "catch_level", "hold_time") if k in settings}
    return LQRBalance(**kwargs)


def simulate(
    problem: Problem,
    *,
    law: EnergyLaw | Literal["global", "reduced"] | None = None,
    balance: bool | LQRBalance | None = None,
    max_time: float | None = None,
    max_switches: int | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    max_step: float | None = None,
    rhs: Literal["scalar", "numpy"] = "scalar",
) -> Trajectory:
    """Simulate the energy-based swing-up (and optionally the coast and LQR balance), exactly.

    Parameters
    ----------
    problem : Problem
        Acrobot, ``z0``, ``beta``, ``eps``, ``delta``; its ``[feedback]`` settings give the
        defaults of the options below (keyword arguments override them).
    law : GlobalEnergyLaw, ReducedEnergyLaw, "global" or "reduced"
        The energy law (default: the global law with ``on_B_tol`` from the settings, 1e-6).
    balance : bool or LQRBalance
        Continue after the surface: coast with ``u = 0`` until the LQR catch region is
        entered, then balance with the saturated LQR for ``hold_time``. ``True`` uses
        :class:`LQRBalance` with ``Q``/``R``/``catch_level`` from the settings.
    max_time : float
        Simulated time limit, s (default 100; 300 with ``balance``, since the coast until the
        state enters the catch region can take minutes).
    max_switches : int
        Largest number of sign switches of the energy law (default 10000).
    rtol, atol : float
        DOP853 tolerances (default 1e-12 both).
    max_step : float
        Largest integrator step, s (default ``inf``; lower it only if the switching function
        could change sign twice within one step).
    rhs : {"scalar", "numpy"}
        Right-hand side back end: the generated scalar ``math`` functions (fast) or the
        vectorised NumPy function on a ``(1, 4)`` batch (the benchmark baseline).

    The ``[feedback]`` table of a problem file may hold ``law``, ``on_B_tol``,
    ``kick_duration`` (see :class:`~acrobot_ocp.feedback.GlobalEnergyLaw`), ``balance``,
    ``Q``, ``R``, ``catch_level``, ``hold_time`` (see :class:`~acrobot_ocp.feedback.LQRBalance`),
    ``max_time``, ``max_switches``, ``rtol``, ``atol`` and ``max_step``.

    Returns
    -------
    Trajectory
        ``reason == "reached_surface"`` (``balance`` off) or ``"caught"`` on success; failures
        (time or switch limit, sliding, equilibrium) are reported in ``reason``/``status``.

    Notes
    -----
    The energy law is ``u = -beta sign(s)``, ``s = Ehat chi``. On an arc with ``sign(s) = σ``
    the event function is ``σ s(z)`` with direction ``-1``: it is positive inside the arc, and
    after a switch the restarted arc can only stop when ``σ s`` comes back down through zero,
    so a switch cannot re-fire at the crossing it has just made. At a switch the new control
    must push ``s`` into its own region (``σ ds/dt > 0``); if it pushes back, both controls
    point at ``s = 0`` and the law would slide (chatter) there, which is reported as
    ``reason = "sliding"``. With ``Ehat < 0`` this cannot happen, because ``d(ds/dt)/du =
    Ehat (D^-1)_22 < 0`` at ``chi = 0`` (see :func:`~acrobot_ocp.feedback.switching_rate`).
    Along the law ``dV2/dt = Ehat dE/dt = Ehat chi u = -beta |Ehat chi| <= 0``.
    """
    model = problem.model
    if not isinstance(model, Acrobot):
        raise ValueError(
            f"simulate needs an Acrobot model (energy, chi), got {type(model).__name__}"
        )
    settings = problem.section("feedback")
    energy_law = _resolve_law(law, settings)
    lqr_opts = _resolve_balance(balance, settings)
    rtol_v = _option("rtol", rtol, settings, 1e-12)
    atol_v = _option("atol", atol, settings, 1e-12)
    # The coast to the LQR catch can be long (Table I: up to ~170 s), hence a larger default.
    max_time_v = _option("max_time", max_time, settings, 300.0 if lqr_opts else 100.0)
    max_step_v = _option("max_step", max_step, settings, math.inf)
    max_sw = _option("max_switches", max_switches, settings, 10000, int)
    for name, v in (("rtol", rtol_v), ("atol", atol_v), ("max_time", max_time_v)):
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"simulate option {name!r} must be positive and finite, got {v!r}")
    if not max_step_v > 0.0:
        raise ValueError(f"simulate option 'max_step' must be positive, got {max_step_v!r}")
    if max_sw < 0:
        raise ValueError(f"simulate option 'max_switches' must be >= 0, got {max_sw!r}")
    if rhs not in ("scalar", "numpy"):
        raise ValueError(f"rhs must be 'scalar' or 'numpy', got {rhs!r}")

    run = _Run(model, problem, rhs, rtol_v, atol_v, max_step_v, max_time_v)
    lqr = lqr_opts.design(model) if lqr_opts is not None else None
    options = {
        "rtol": rtol_v,
        "atol": atol_v,
        "max_step": max_step_v,
        "max_time": max_time_v,
        "max_switches": max_sw,
        "rhs": rhs,
    }
    phase_times: dict[str, float | None] = {"energy": 0.0, "coast": None, "balance": None}
    if lqr is not None and lqr_opts is not None and lqr.inside(problem.z0, problem.beta):
        # The supervisor hands a start inside the catch region straight to the LQR.
        phase_times = {"energy": None, "coast": None, "balance": 0.0}
        reason, message, _ = _coast_and_balance(run, lqr, lqr_opts, 0.0, problem.z0.copy())
        tf = math.nan
        return _trajectory(problem, run, tf, reason, message, phase_times, energy_law, lqr, options)
    reason, message, t, z = _energy_phase(run, energy_law, max_sw)
    tf = t if reason in ("reached_surface", "above_surface") else math.nan
    if lqr is not None and lqr_opts is not None and reason in ("reached_surface", "above_surface"):
        phase_times["coast"] = t
        reason, message, t_catch = _coast_and_balance(run, lqr, lqr_opts, t, z)
        phase_times["balance"] = t_catch
    return _trajectory(problem, run, tf, reason, message, phase_times, energy_law, lqr, options)


def _trajectory(
    problem: Problem,
    run: _Run,
    tf: float,
    reason: str,
    message: str,
    phase_times: dict[str, float | None],
    law: EnergyLaw,
    lqr: LQRDesign | None,
    options: dict[str, Any],
) -> Trajectory:
    t_s, z_s, u_s = run.finish()
    status = STATUS[reason]
    return Trajectory(
        problem=problem,
        t=t_s,
        z=z_s,
        u=u_s,
        switch_times=np.array(run.switches, dtype=float),
        tf=float(tf),
        events=tuple(run.events),
        reason=reason,
        arcs=tuple(run.arcs),
        phase_times=phase_times,
        status=status,
        message=message,
        success=status == 0,
        law=law.name,
        lqr=lqr,
        options=options,
    )


def _energy_phase(
    run: _Run, law: EnergyLaw, max_switches: int
) -> tuple[str, str, float, np.ndarray]:
    """Energy pumping from ``z0`` until ``S = 0``; returns ``(reason, message, t, z)``."""
    model, problem = run.model, run.problem
    beta, eps, delta = problem.beta, problem.eps, problem.delta
    E_uu = model.E_uu
    fm = model.functions.math
    energy_f, chi_f = fm["energy"], fm["chi"]
    drift = run.drift()

    def s_of(z: np.ndarray) -> float:
        return (float(energy_f(z)[0]) - E_uu) * float(chi_f(z)[0])

    def S_of(z: np.ndarray) -> float:
        return float(energy_f(z)[0]) - E_uu + eps

    t, z = 0.0, np.array(problem.z0, dtype=float)
    if S_of(z) >= 0.0:
        run._last = (t, z, 0.0)
        run.arcs.append(Arc(0.0, 0.0, 0.0, "energy", _empty_sol(z), "coast"))
        run.events.append(Event(0.0, "surface", z.copy()))
        return (
            "above_surface",
            f"S(z0) = {S_of(z):.6g} >= 0: z0 is already at or above the target energy level; "
            "the energy phase is empty",
            0.0,
            z,
        )

    def surface_event(_t: float, y: np.ndarray) -> float:
        return S_of(y)

    surface_event.terminal = True  # type: ignore[attr-defined]
    surface_event.direction = 1  # type: ignore[attr-defined]

    sigma: int | None = None  # sign of s on the previous arc (None: start or after a kick)
    while True:
        if t >= run.max_time:
            run.events.append(Event(t, "max_time", z.copy()))
            return "max_time", f"max_time = {run.max_time} s reached in the energy phase", t, z
        kick = isinstance(law, GlobalEnergyLaw) and on_B(z, law.on_B_tol)
        if kick:
            assert isinstance(law, GlobalEnergyLaw)
            u = delta
            kind = "kick"
            run.events.append(Event(t, "kick", z.copy()))
            t_stop = min(t + law.kick_duration, run.max_time)
            events = [surface_event]
            new_sigma = None
        else:
            s0 = s_of(z)
            if sigma is not None:
                new_sigma = -sigma
            else:
                new_sigma = _start_sign(model, z, s0, beta)
            if new_sigma == 0:
                # Reduced law resting on B: s = 0 and sign(0) = 0 give u = 0 at an equilibrium.
                run._last = (t, z, 0.0)
                if not run.arcs:
                    run.arcs.append(Arc(t, t, 0.0, "energy", _empty_sol(z), "coast"))
                run.events.append(Event(t, "equilibrium", z.copy()))
                return (
                    "equilibrium",
                    "the reduced law rests at an equilibrium of B (s = Ehat*chi = 0 there gives "
                    "u = 0); the global law's delta-kick exists to leave it",
                    t,
                    z,
                )
            u = -beta * new_sigma
            # The new control must drive s into its own region, else both controls point at
            # s = 0: sliding. At t = 0 the sign of s0 already decides, so only check switches.
            if sigma is not None and new_sigma * switching_rate(model, z, u) < 0.0:
                run._last = (t, z, u)
                run.events.append(Event(t, "sliding", z.copy()))
                return (
                    "sliding",
                    f"sliding on s = Ehat*chi = 0 at t = {t:.12g} s: both controls push s back",
                    t,
                    z,
                )
            kind = "bang"
            sig = float(new_sigma)

            def switch_event(_t: float, y: np.ndarray, sig: float = sig) -> float:
                return sig * s_of(y)

            switch_event.terminal = True  # type: ignore[attr-defined]
            switch_event.direction = -1  # type: ignore[attr-defined]

            # Local minima of σ s (zeros of its rate, direction +1), recorded but not stopping:
            # a double zero of s inside one step shows no sign change at the step ends, but its
            # minimum between them is negative.
            def rate_event(_t: float, y: np.ndarray, sig: float = sig, u: float = u) -> float:
                return sig * switching_rate(model, y, u)

            rate_event.direction = 1  # type: ignore[attr-defined]
            events = [surface_event, switch_event, rate_event]
            t_stop = run.max_time

        def rhs_fn(_t: float, y: np.ndarray, u: float = u) -> np.ndarray:
            out = drift(y)
            out[3] += u
            return out

        res = run.integrate(t, z, t_stop, rhs_fn, events)
        if res.status == -1:
            run._last = (t, z, u)
            return "integration_failed", f"solve_ivp failed: {res.message}", t, z
        missed = _missed_switch(res, s_of, float(new_sigma or 0), t) if kind == "bang" else None
        if res.status == 1 and res.t_events[0].size and missed is None:
            # The surface, located on the dense output.
            t_ev = float(res.t_events[0][0])
            t_prev = float(res.t[-2]) if res.t.size > 1 else t
            t_ev = _refine(lambda tt, sol=res.sol: S_of(sol(tt)), t_prev, t_ev)
            z_ev = np.asarray(res.sol(t_ev), dtype=float)
            run.add_arc(res, t_ev, u, "energy", kind)
            run._last = (t_ev, z_ev, u)
            run.events.append(Event(t_ev, "surface", z_ev.copy()))
            return (
                "reached_surface",
                f"reached S = 0 at tf = {t_ev:.12g} s after {len(run.switches)} switches",
                t_ev,
                z_ev,
            )
        if missed is not None or (
            res.status == 1 and len(res.t_events) > 1 and res.t_events[1].size
        ):
            sig = float(new_sigma)  # type: ignore[arg-type]
            if missed is not None:
                t_ev = missed
            else:
                t_ev = float(res.t_events[1][0])
                t_prev = float(res.t[-2]) if res.t.size > 1 else t
                t_ev = _refine(lambda tt, sol=res.sol, sg=sig: sg * s_of(sol(tt)), t_prev, t_ev)
            z_ev = np.asarray(res.sol(t_ev), dtype=float)
            run.add_arc(res, t_ev, u, "energy", kind)
            if len(run.switches) >= max_switches:
                run._last = (t_ev, z_ev, u)
                run.events.append(Event(t_ev, "max_switches", z_ev.copy()))
                return (
                    "max_switches",
                    f"max_switches = {max_switches} reached at t = {t_ev:.12g} s",
                    t_ev,
                    z_ev,
                )
            run.switches.append(t_ev)
            run.events.append(Event(t_ev, "switch", z_ev.copy()))
            t, z, sigma = t_ev, z_ev, new_sigma
            continue
        # No event: the end of the kick or max_time.
        t_end = float(res.t[-1])
        z_end = np.asarray(res.y[:, -1], dtype=float)
        run.add_arc(res, t_end, u, "energy", kind)
        run._last = (t_end, z_end, u)
        t, z = t_end, z_end
        if kick:
            sigma = None
            continue
        run.events.append(Event(t, "max_time", z.copy()))
        return "max_time", f"max_time = {run.max_time} s reached in the energy phase", t, z


def _missed_switch(
    res: Any, s_of: Callable[[np.ndarray], float], sig: float, t0: float
) -> float | None:
    """First zero of ``σ s`` that solve_ivp's sign test at the step ends could not see.

    Checks the local minima of ``σ s`` (the third event) before the arc's terminal event; a
    negative minimum means ``s`` crossed zero twice within one step. Returns the first crossing
    (brentq on the dense output) or ``None``.
    """
    if len(res.t_events) < 3 or not res.t_events[2].size:
        return None
    t_stop = float(res.t[-1])
    for t_min in res.t_events[2]:
        if t_min >= t_stop:
            break
        if sig * s_of(res.sol(t_min)) < 0.0:
            steps = res.t[res.t < t_min]
            t_a = next((float(ts) for ts in steps[::-1] if sig * s_of(res.sol(ts)) > 0.0), t0)
            return float(
                brentq(
                    lambda tt: sig * s_of(res.sol(tt)),
                    t_a,
                    float(t_min),
                    xtol=1e-16,
                    rtol=4 * np.finfo(float).eps,
                    maxiter=200,
                )
            )
    return None


def _start_sign(model: Acrobot, z: np.ndarray, s0: float, beta: float) -> int:
    """Sign of ``s`` on the first arc from ``z`` (0: at rest on ``s = 0``, the law gives u = 0).

    Away from ``s = 0`` it is the sign of ``s``; on ``s = 0`` (e.g. starting at rest) it is the
    sign ``σ`` whose control ``-beta σ`` moves ``s`` into its own region, preferring the
    direction of the drift when both do.
    """
    scale = max(1.0, abs(model.E_uu))
    if abs(s0) > 1e-13 * scale:
        return 1 if s0 > 0.0 else -1
    drift_rate = switching_rate(model, z, 0.0)
    ok = [sg for sg in (1, -1) if sg * switching_rate(model, z, -beta * sg) > 0.0]
    if abs(drift_rate) > 1e-13 * scale:
        want = 1 if drift_rate > 0 else -1
        if want in ok:
            return want
    if np.max(np.abs(model.f(z))) <= 1e-12 * scale and abs(s0) <= 1e-13 * scale:
        return 0  # an equilibrium with s = 0: the reduced law's sign(0) = 0
    return ok[0] if ok else -1


def _coast_and_balance(
    run: _Run, lqr: LQRDesign, opts: LQRBalance, t: float, z: np.ndarray
) -> tuple[str, str, float | None]:
    """Coast with ``u = 0`` from the surface until the catch, then balance with the LQR."""
    beta = run.problem.beta
    drift = run.drift()
    P, K, level = lqr.P, lqr.K, lqr.catch_level

    def wrap(y: np.ndarray) -> np.ndarray:
        x = np.array(y, dtype=float)
        x[:2] = np.pi - np.mod(np.pi - x[:2], 2.0 * np.pi)
        return x

    def cost(y: np.ndarray) -> float:
        x = wrap(y)
        return float(x @ P @ x)

    def catch_fn(y: np.ndarray) -> float:
        # Positive inside the catch region: below the level and not saturated.
        x = wrap(y)
        return min(level - float(x @ P @ x), beta - abs(float(K @ x)))

    # Coast: the catch is the first time the state enters the catch region. A short visit
    # that begins and ends within one integrator step has no sign change at the step ends, so
    # the local minima of the cost-to-go (zeros of its rate, direction +1) are recorded too
    # and the region is checked at each of them.
    if catch_fn(z) <= 0.0:

        def catch_event(_t: float, y: np.ndarray) -> float:
            return catch_fn(y)

        catch_event.terminal = True  # type: ignore[attr-defined]
        catch_event.direction = 1  # type: ignore[attr-defined]

        def cost_rate(_t: float, y: np.ndarray) -> float:
            return 2.0 * float(wrap(y) @ P @ drift(y))

        cost_rate.direction = 1  # type: ignore[attr-defined]

        def coast_rhs(_t: float, y: np.ndarray) -> np.ndarray:
            return drift(y)

        res = run.integrate(t, z, run.max_time, coast_rhs, [catch_event, cost_rate])
        if res.status == -1:
            run._last = (t, z, 0.0)
            return "integration_failed", f"solve_ivp failed while coasting: {res.message}", None
        t_hit = float(res.t_events[0][0]) if res.status == 1 and res.t_events[0].size else None
        for t_min in res.t_events[1]:
            if t_hit is not None and t_min >= t_hit:
                break
            if catch_fn(res.sol(t_min)) > 0.0:
                steps = res.t[res.t < t_min]
                t_a = next((float(ts) for ts in steps[::-1] if catch_fn(res.sol(ts)) <= 0.0), t)
                t_hit = brentq(
                    lambda tt, sol=res.sol: catch_fn(sol(tt)), t_a, float(t_min), xtol=1e-15
                )
                break
        if t_hit is not None:
            t_prev = float(res.t[res.t < t_hit][-1]) if np.any(res.t < t_hit) else t
            t_ev = _refine(lambda tt, sol=res.sol: catch_fn(sol(tt)), t_prev, t_hit)
            run.add_arc(res, t_ev, 0.0, "coast", "coast")
            t, z = t_ev, np.asarray(res.sol(t_ev), dtype=float)
        else:
            t_end = float(res.t[-1])
            z_end = np.asarray(res.y[:, -1], dtype=float)
            run.add_arc(res, t_end, 0.0, "coast", "coast")
            run._last = (t_end, z_end, 0.0)
            run.events.append(Event(t_end, "max_time", z_end.copy()))
            return (
                "max_time",
                f"no catch before max_time = {run.max_time} s (coasting with u = 0 never entered "
                f"x^T P x < {level} with |K x| < beta)",
                None,
            )
    t_catch = t
    run.events.append(Event(t, "catch", np.array(z, dtype=float)))

    # Balance: smooth pieces between saturation changes of u = clip(-K x, -beta, beta).
    t_stop = min(t_catch + opts.hold_time, run.max_time)
    lost_level = 100.0 * level

    def v_lin(y: np.ndarray) -> float:
        return -float(K @ wrap(y))

    v = v_lin(z)
    mode = "sat+" if v > beta else ("sat-" if v < -beta else "linear")
    while t < t_stop:

        def lost_event(_t: float, y: np.ndarray) -> float:
            return lost_level - cost(y)

        lost_event.terminal = True  # type: ignore[attr-defined]
        lost_event.direction = -1  # type: ignore[attr-defined]

        if mode == "linear":

            def hi(_t: float, y: np.ndarray) -> float:
                return v_lin(y) - beta

            def lo(_t: float, y: np.ndarray) -> float:
                return v_lin(y) + beta

            hi.terminal, hi.direction = True, 1  # type: ignore[attr-defined]
            lo.terminal, lo.direction = True, -1  # type: ignore[attr-defined]
            sat_events = [hi, lo]

            def rhs_fn(_t: float, y: np.ndarray) -> np.ndarray:
                out = drift(y)
                out[3] += v_lin(y)
                return out

            u_arc: float | None = None
        else:
            level_u = beta if mode == "sat+" else -beta

            def back(_t: float, y: np.ndarray, level_u: float = level_u) -> float:
                return v_lin(y) - level_u

            back.terminal = True  # type: ignore[attr-defined]
            back.direction = -1 if mode == "sat+" else 1  # type: ignore[attr-defined]
            sat_events = [back]

            def rhs_fn(_t: float, y: np.ndarray, level_u: float = level_u) -> np.ndarray:
                out = drift(y)
                out[3] += level_u
                return out

            u_arc = level_u
        res = run.integrate(t, z, t_stop, rhs_fn, [lost_event, *sat_events])
        if res.status == -1:
            run._last = (t, z, 0.0)
            return "integration_failed", f"solve_ivp failed in balance: {res.message}", t_catch

        def u_of(y: np.ndarray) -> float:
            return float(np.clip(v_lin(y), -beta, beta))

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
    if t_stop < t_catch + opts.hold_time:
        run.events.append(Event(t, "max_time", z.copy()))
        return (
            "max_time",
            f"caught at t = {t_catch:.6g} s but max_time = {run.max_time} s cut the balance phase",
            t_catch,
        )
    return (
        "caught",
        f"caught at t = {t_catch:.6g} s, balanced for {opts.hold_time} s "
        f"(final x^T P x = {cost(z):.3g})",
        t_catch,
    )
