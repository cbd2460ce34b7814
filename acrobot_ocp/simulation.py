"""Event-exact hybrid simulation of the energy-based swing-up -> :class:`Trajectory`.

Between events the dynamics are smooth (a constant control, or the LQR on one saturation
mode) and are integrated by :func:`scipy.integrate.solve_ivp` (DOP853, dense output); every
event — a sign switch of ``s = Ehat * chi``, the surface ``S(z) = 0``, the catch
``x^T P x = catch_level``, a saturation change of the LQR — is a root of an event function
located on the dense output (solve_ivp's event detection, then a :func:`scipy.optimize.brentq`
polish), never a time-stepping approximation. The simulation restarts at each event with the
new control (:mod:`acrobot_ocp.hybrid`).

Phases: ``"energy"`` (the energy law, from ``t = 0`` until ``S = 0`` at ``tf``; here),
``"coast"`` (``u = 0`` until the LQR catch) and ``"balance"`` (saturated LQR); the last two
only with ``balance`` (:func:`acrobot_ocp.balance.coast_and_balance`).

This module is ``acrobot_ocp.simulation``; the package exports its function
:func:`simulate` under the name ``acrobot_ocp.simulate``, and the old module path
``acrobot_ocp.simulate`` still serves ``from acrobot_ocp.simulate import ...``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from scipy.optimize import brentq

from .balance import LQRBalance, LQRDesign, coast_and_balance
from .dynamics import Acrobot
from .feedback import EnergyLaw, GlobalEnergyLaw, ReducedEnergyLaw, on_B, switching_rate
from .hybrid import Run, refine_root
from .options import FeedbackOptions
from .problem import Problem
from .trajectory import STATUS, Arc, Event, Trajectory, constant_sol

__all__ = ["Arc", "Event", "Trajectory", "simulate"]


def _resolve_law(law: EnergyLaw | str | None, opts: FeedbackOptions) -> EnergyLaw:
    """The energy law object from an object, a name or the ``[feedback]`` options."""
    if isinstance(law, (GlobalEnergyLaw, ReducedEnergyLaw)):
        return law
    name = law if law is not None else opts.law
    if name == "global":
        return GlobalEnergyLaw(on_B_tol=opts.on_B_tol, kick_duration=opts.kick_duration)
    if name == "reduced":
        return ReducedEnergyLaw()
    raise ValueError(f"unknown energy law {name!r}; use 'global', 'reduced' or a law object")


def _resolve_balance(balance: bool | LQRBalance | None, opts: FeedbackOptions) -> LQRBalance | None:
    """The balance options from an object, a flag or the ``[feedback]`` options (``None``: no
    balance)."""
    if isinstance(balance, LQRBalance):
        return balance
    if not opts.merged(source="simulate", balance=balance).balance:
        return None
    return LQRBalance(Q=opts.Q, R=opts.R, catch_level=opts.catch_level, hold_time=opts.hold_time)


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
    table = problem.options("feedback")
    energy_law = _resolve_law(law, table)
    lqr_opts = _resolve_balance(balance, table)
    opts = table.merged(
        source="simulate", max_time=max_time, max_switches=max_switches, rtol=rtol, atol=atol,
        max_step=max_step,
    )  # fmt: skip
    rtol_v, atol_v, max_step_v, max_sw = opts.rtol, opts.atol, opts.max_step, opts.max_switches
    # The coast until the LQR catch can take minutes, hence a larger default.
    max_time_v = opts.time_limit(balance=lqr_opts is not None)
    if rhs not in ("scalar", "numpy"):
        raise ValueError(f"rhs must be 'scalar' or 'numpy', got {rhs!r}")

    run = Run(model, problem, rhs, rtol_v, atol_v, max_step_v, max_time_v)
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
        reason, message, _ = coast_and_balance(run, lqr, lqr_opts, 0.0, problem.z0.copy())
        tf = math.nan
        return _trajectory(problem, run, tf, reason, message, phase_times, energy_law, lqr, options)
    reason, message, t, z = _energy_phase(run, energy_law, max_sw)
    tf = t if reason in ("reached_surface", "above_surface") else math.nan
    if lqr is not None and lqr_opts is not None and reason in ("reached_surface", "above_surface"):
        phase_times["coast"] = t
        reason, message, t_catch = coast_and_balance(run, lqr, lqr_opts, t, z)
        phase_times["balance"] = t_catch
    return _trajectory(problem, run, tf, reason, message, phase_times, energy_law, lqr, options)


def _trajectory(
    problem: Problem,
    run: Run,
    tf: float,
    reason: str,
    message: str,
    phase_times: dict[str, float | None],
    law: EnergyLaw,
    lqr: LQRDesign | None,
    options: dict[str, Any],
) -> Trajectory:
    """The :class:`Trajectory` of a finished run."""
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


# ------------------------------------------------------------------------ the energy phase
_Stop = tuple[str, str, float, np.ndarray]


@dataclass(frozen=True)
class _Energy:
    """``s = Ehat chi`` and ``S = Ehat + eps`` from the model's generated scalar functions."""

    energy_f: Callable[[np.ndarray], Any]
    chi_f: Callable[[np.ndarray], Any]
    E_uu: float
    eps: float

    def s(self, z: np.ndarray) -> float:
        return (float(self.energy_f(z)[0]) - self.E_uu) * float(self.chi_f(z)[0])

    def S(self, z: np.ndarray) -> float:
        return float(self.energy_f(z)[0]) - self.E_uu + self.eps


@dataclass(frozen=True)
class _Step:
    """One arc of the energy phase about to be integrated."""

    u: float
    kind: str  # "kick" or "bang"
    events: list[Callable[[float, np.ndarray], float]]
    t_stop: float
    new_sigma: int | None  # sign of s on the arc (None on a kick)


@dataclass(frozen=True)
class _Continue:
    """Where the next arc of the energy phase starts."""

    t: float
    z: np.ndarray
    sigma: int | None


def _above_surface(run: Run, en: _Energy, z: np.ndarray) -> _Stop:
    """The empty energy phase of a start with ``S(z0) >= 0``."""
    run.last = (0.0, z, 0.0)
    run.arcs.append(Arc(0.0, 0.0, 0.0, "energy", constant_sol(z), "coast"))
    run.events.append(Event(0.0, "surface", z.copy()))
    return (
        "above_surface",
        f"S(z0) = {en.S(z):.6g} >= 0: z0 is already at or above the target energy level; "
        "the energy phase is empty",
        0.0,
        z,
    )


def _next_step(
    run: Run, law: EnergyLaw, en: _Energy, surface_event: Callable[[float, np.ndarray], float],
    t: float, z: np.ndarray, sigma: int | None,
) -> _Step | _Stop:  # fmt: skip
    """The arc that starts at ``(t, z)``: a kick on ``B``, or a bang of the law; or the end
    of the phase when the law rests at an equilibrium or would slide."""
    model, beta = run.model, run.problem.beta
    if isinstance(law, GlobalEnergyLaw) and on_B(z, law.on_B_tol):
        run.events.append(Event(t, "kick", z.copy()))
        t_stop = min(t + law.kick_duration, run.max_time)
        return _Step(run.problem.delta, "kick", [surface_event], t_stop, None)
    s0 = en.s(z)
    new_sigma = -sigma if sigma is not None else _start_sign(model, z, s0, beta)
    if new_sigma == 0:
        # Reduced law resting on B: s = 0 and sign(0) = 0 give u = 0 at an equilibrium.
        run.last = (t, z, 0.0)
        if not run.arcs:
            run.arcs.append(Arc(t, t, 0.0, "energy", constant_sol(z), "coast"))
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
        run.last = (t, z, u)
        run.events.append(Event(t, "sliding", z.copy()))
        return (
            "sliding",
            f"sliding on s = Ehat*chi = 0 at t = {t:.12g} s: both controls push s back",
            t,
            z,
        )
    sig = float(new_sigma)

    def switch_event(_t: float, y: np.ndarray, sig: float = sig) -> float:
        return sig * en.s(y)

    switch_event.terminal = True  # type: ignore[attr-defined]
    switch_event.direction = -1  # type: ignore[attr-defined]

    # Local minima of σ s (zeros of its rate, direction +1), recorded but not stopping:
    # a double zero of s inside one step shows no sign change at the step ends, but its
    # minimum between them is negative.
    def rate_event(_t: float, y: np.ndarray, sig: float = sig, u: float = u) -> float:
        return sig * switching_rate(model, y, u)

    rate_event.direction = 1  # type: ignore[attr-defined]
    return _Step(u, "bang", [surface_event, switch_event, rate_event], run.max_time, new_sigma)


def _end_of_arc(
    run: Run, en: _Energy, step: _Step, res: Any, t: float, max_switches: int
) -> _Continue | _Stop:
    """Record the integrated arc up to its first event: the surface (end of the phase), a
    switch of the law (next arc), or none (end of a kick, or ``max_time``)."""
    u, kind = step.u, step.kind
    missed = _missed_switch(res, en.s, float(step.new_sigma or 0), t) if kind == "bang" else None
    if res.status == 1 and res.t_events[0].size and missed is None:
        # The surface, located on the dense output.
        t_ev = float(res.t_events[0][0])
        t_prev = float(res.t[-2]) if res.t.size > 1 else t
        sol = res.sol
        t_ev = refine_root(lambda tt: en.S(sol(tt)), t_prev, t_ev)
        z_ev = np.asarray(res.sol(t_ev), dtype=float)
        run.add_arc(res, t_ev, u, "energy", kind)
        run.last = (t_ev, z_ev, u)
        run.events.append(Event(t_ev, "surface", z_ev.copy()))
        msg = f"reached S = 0 at tf = {t_ev:.12g} s after {len(run.switches)} switches"
        return "reached_surface", msg, t_ev, z_ev
    if missed is not None or (res.status == 1 and len(res.t_events) > 1 and res.t_events[1].size):
        sig = float(step.new_sigma)  # type: ignore[arg-type]
        if missed is not None:
            t_ev = missed
        else:
            t_ev = float(res.t_events[1][0])
            t_prev = float(res.t[-2]) if res.t.size > 1 else t
            sol = res.sol
            t_ev = refine_root(lambda tt: sig * en.s(sol(tt)), t_prev, t_ev)
        z_ev = np.asarray(res.sol(t_ev), dtype=float)
        run.add_arc(res, t_ev, u, "energy", kind)
        if len(run.switches) >= max_switches:
            run.last = (t_ev, z_ev, u)
            run.events.append(Event(t_ev, "max_switches", z_ev.copy()))
            msg = f"max_switches = {max_switches} reached at t = {t_ev:.12g} s"
            return "max_switches", msg, t_ev, z_ev
        run.switches.append(t_ev)
        run.events.append(Event(t_ev, "switch", z_ev.copy()))
        return _Continue(t_ev, z_ev, step.new_sigma)
    # No event: the end of the kick or max_time.
    t_end = float(res.t[-1])
    z_end = np.asarray(res.y[:, -1], dtype=float)
    run.add_arc(res, t_end, u, "energy", kind)
    run.last = (t_end, z_end, u)
    if kind == "kick":
        return _Continue(t_end, z_end, None)
    run.events.append(Event(t_end, "max_time", z_end.copy()))
    return "max_time", f"max_time = {run.max_time} s reached in the energy phase", t_end, z_end


def _energy_phase(run: Run, law: EnergyLaw, max_switches: int) -> _Stop:
    """Energy pumping from ``z0`` until ``S = 0``; returns ``(reason, message, t, z)``."""
    model, problem = run.model, run.problem
    fm = model.functions.math
    en = _Energy(fm["energy"], fm["chi"], model.E_uu, problem.eps)
    drift = run.drift()
    t, z = 0.0, np.array(problem.z0, dtype=float)
    if en.S(z) >= 0.0:
        return _above_surface(run, en, z)

    def surface_event(_t: float, y: np.ndarray) -> float:
        return en.S(y)

    surface_event.terminal = True  # type: ignore[attr-defined]
    surface_event.direction = 1  # type: ignore[attr-defined]

    sigma: int | None = None  # sign of s on the previous arc (None: start or after a kick)
    while True:
        if t >= run.max_time:
            run.events.append(Event(t, "max_time", z.copy()))
            return "max_time", f"max_time = {run.max_time} s reached in the energy phase", t, z
        step = _next_step(run, law, en, surface_event, t, z, sigma)
        if isinstance(step, tuple):
            return step

        def rhs_fn(_t: float, y: np.ndarray, u: float = step.u) -> np.ndarray:
            out = drift(y)
            out[3] += u
            return out

        res = run.integrate(t, z, step.t_stop, rhs_fn, step.events)
        if res.status == -1:
            run.last = (t, z, step.u)
            return "integration_failed", f"solve_ivp failed: {res.message}", t, z
        nxt = _end_of_arc(run, en, step, res, t, max_switches)
        if isinstance(nxt, tuple):
            return nxt
        t, z, sigma = nxt.t, nxt.z, nxt.sigma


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
