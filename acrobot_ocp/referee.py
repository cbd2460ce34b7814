"""The referee: verify a swing-up control computed by any other tool.

Another tool (Drake, rockit, acados, a script) reports a control and a final time. Whether the
answer is feasible is a question about the control alone: integrate it accurately from ``z0``
and see where the state meets the terminal set. :func:`verify_control` does that for an
:class:`~acrobot_ocp.external.ExternalControl` (read by :func:`load_control`, written by
:func:`export_control`): it re-simulates the control (DOP853 at tight tolerances, restarted at
every interval boundary so that the control's corners are exact), finds the first arrival on
the surface ``g(z) = 0`` event-exactly, and reports the miss at the claimed time, the torque
bound violation, Pontryagin's verdict (:func:`acrobot_ocp.verify`, for piecewise-constant
controls) and the gap to an optimum, as a :class:`ControlVerification`;
:func:`plot_verification` draws the re-simulated energy against the claim.

Times are in s, torques in N m, the surface value ``g = S = Ehat + eps`` in J (for the
double integrator ``g = z``, in state units). A failure of the control (it misses, it violates
the bound, the integration blows up) is a status of the result; exceptions are raised only for
invalid input.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from .external import (
    HOLDS,
    KINDS,
    ExternalControl,
    _one_line,
    _readonly,
    export_control,
    load_control,
)

__all__ = [
    "HOLDS",
    "KINDS",
    "STATUSES",
    "ControlVerification",
    "ExternalControl",
    "export_control",
    "load_control",
    "plot_verification",
    "verify_control",
]

#: Statuses of a :class:`ControlVerification`.
STATUSES = ("verified", "infeasible", "bound_violation", "integration_failed")


# ----------------------------------------------------------------------------- re-simulation
@dataclass(frozen=True)
class _Run:
    """The re-simulation: samples, the state at the horizon, the first arrival."""

    t: np.ndarray
    z: np.ndarray
    z_T: np.ndarray
    t_reach: float
    t_event: float
    success: bool
    message: str
    nfev: int


def _drift(model: Any) -> Callable[[np.ndarray], np.ndarray]:
    """``f(z)`` for the right-hand side: the generated scalar function where the model has one."""
    generated = getattr(getattr(model, "functions", None), "math", None)
    if generated is not None and "f" in generated:
        return generated["f"]
    return lambda z: np.asarray(model.f(z, 0.0), dtype=float)


def _pieces(
    control: ExternalControl, T: float, ext: float
) -> list[tuple[float, float, float, float]]:
    """Segments ``(a, b, c0, c1)`` with ``u(t) = c0 + c1 (t - a)`` on ``[a, b]``, up to ``T +
    ext``; beyond ``t[-1]`` the last value holds."""
    t = control.t
    edges = np.concatenate([[0.0], t[(t > 0.0) & (t < T)], [T]])
    if ext > 0.0:
        edges = np.append(edges, T + ext)
    out = []
    for a, b in itertools.pairwise(edges):
        mid = 0.5 * (a + b)
        if control.piecewise_constant or mid >= t[-1]:
            out.append((a, b, float(control.value(mid)[0]), 0.0))
            continue
        k = int(np.clip(np.searchsorted(t, mid, side="right") - 1, 0, t.size - 2))
        slope = (control.u[k + 1] - control.u[k]) / (t[k + 1] - t[k])
        out.append((a, b, float(control.u[k] + slope * (a - t[k])), float(slope)))
    return out


def _simulate(
    problem: Any, control: ExternalControl, T: float, time_tol: float, rtol: float, atol: float
) -> _Run:
    """Integrate piece by piece; locate the first crossing of a scalar ``g`` from its sign at z0."""
    model = problem.model
    f = _drift(model)
    b = np.asarray(model.b, dtype=float)
    g_fn = problem.terminal_function()
    scalar = g_fn.size1_out(0) * g_fn.size2_out(0) == 1
    z = np.asarray(problem.z0, dtype=float).copy()
    sign0 = float(np.sign(float(g_fn(z)))) if scalar else 0.0
    searching = scalar and sign0 != 0.0
    t_reach = t_event = 0.0 if scalar and sign0 == 0.0 else math.nan
    ts, zs, nfev, z_T = [np.zeros(1)], [z[None, :]], 0, None

    def g(y: np.ndarray) -> float:
        return float(g_fn(y))

    event = (lambda _t, y: g(y)) if searching else None
    if event is not None:
        event.direction = -sign0  # type: ignore[attr-defined]
    for a, bnd, c0, c1 in _pieces(control, T, time_tol if scalar else 0.0):

        def rhs(t: float, y: np.ndarray, a: float = a, c0: float = c0, c1: float = c1) -> Any:
            return f(y) + b * (c0 + c1 * (t - a))

        sol = solve_ivp(
            rhs,
            (a, bnd),
            z,
            method="DOP853",
            rtol=rtol,
            atol=atol,
            events=event if searching else None,
        )
        nfev += sol.nfev
        if sol.status < 0 or not np.all(np.isfinite(sol.y)):
            t_stop = float(sol.t[-1])
            return _Run(
                np.concatenate(ts),
                np.vstack(zs),
                z,
                math.nan,
                math.nan,
                False,
                f"integration failed at t = {t_stop:.6g} s: {sol.message}",
                nfev,
            )
        if searching and sol.t_events[0].size:
            t_event = float(sol.t_events[0][0])
            t_reach = _polish(rhs, g, sol.t, sol.y, t_event, rtol, atol)
            searching = False
        ts.append(sol.t[1:])
        zs.append(sol.y[:, 1:].T)
        z = sol.y[:, -1].copy()
        if bnd == T:
            z_T = z.copy()
    return _Run(np.concatenate(ts), np.vstack(zs), z_T, t_reach, t_event, True, "", nfev)


def _polish(
    rhs: Callable[..., Any],
    g: Callable[[np.ndarray], float],
    t_steps: np.ndarray,
    y_steps: np.ndarray,
    t_event: float,
    rtol: float,
    atol: float,
) -> float:
    """The crossing time by ``brentq`` on ``g`` of states integrated from the step's start (not
    on the interpolant); solve_ivp's estimate when the step does not bracket it."""
    i = int(np.clip(np.searchsorted(t_steps, t_event, side="right"), 1, t_steps.size - 1))
    ta, tb, za = float(t_steps[i - 1]), float(t_steps[i]), y_steps[:, i - 1]

    def h(t: float) -> float:
        if t == ta:
            return g(za)
        sol = solve_ivp(rhs, (ta, t), za, method="DOP853", rtol=rtol, atol=atol)
        return g(sol.y[:, -1])

    ha, hb = h(ta), h(tb)
    if not ha * hb < 0.0:
        return t_event
    return float(brentq(h, ta, tb, xtol=1e-15, rtol=4.0 * np.finfo(float).eps, maxiter=200))


# -------------------------------------------------------------------------------- the report
@dataclass(frozen=True, eq=False)
class ControlVerification:
    """What the re-simulation of an :class:`ExternalControl` found.

    Attributes
    ----------
    status : str
        ``"verified"`` (reaches the target within ``tf_claimed + time_tol`` -- or misses it by
        at most ``miss_tol`` -- and respects the bound), ``"infeasible"`` (does not reach it by
        the claimed time), ``"bound_violation"`` (``max |u| > beta (1 + bound_tol)``, whatever
        else it does) or ``"integration_failed"``.
    message : str
        One sentence saying so, with the numbers.
    reached : bool
        The target is reached by ``tf_claimed + time_tol``.
    t_reach : float
        First arrival, s: the first time ``g(z) = 0`` crosses from its sign at ``z0`` (scalar
        ``g``; event of the integrator polished by ``brentq``), ``nan`` when not reached; for a
        vector target ``tf_claimed`` when ``|g(z(tf_claimed))| <= miss_tol``, else ``nan``.
    t_event : float
        The integrator's own event estimate before the polish, s.
    tf_claimed : float
        The horizon checked, s: the tool's claim, or the control's last time when it claims
        none.
    tf_verified : float
        ``t_reach`` when ``status == "verified"``, else ``nan``.
    miss, miss_abs : float
        ``g(z(tf_claimed))`` (J for the energy surface: negative below it) and its modulus;
        for a vector target both are the norm ``|g(z(tf_claimed))|``.
    bound_violation : float
        ``max(|u| - beta, 0)`` over the control on ``[0, tf_claimed]``, N m (intervals for a
        zero-order hold, nodes and the end value for a first-order hold).
    u_max, beta : float
        ``max |u|`` over the same values and the problem's bound, N m.
    pmp : PMPReport or None
        :func:`acrobot_ocp.verify` of a piecewise-constant control on its arcs up to
        ``t_reach`` when reached, else up to ``tf_claimed``; ``None`` for a first-order hold.
    pmp_note : str
        On which arcs the PMP check ran, or why it did not.
    tf_optimal, gap_percent : float
        The optimum's final time (s) and ``100 (tf_verified - tf_optimal) / tf_optimal``,
        ``nan`` without an optimum or a verified time.
    kind, source : str
        Of the control.
    n_intervals : int
        Control intervals (or arcs) within the horizon.
    time_tol, miss_tol, bound_tol, rtol, atol : float
        The tolerances used.
    nfev : int
        Right-hand-side evaluations of the re-simulation (without the polish).
    wall_time : float
        Seconds spent in :func:`verify_control`.
    t, z, g : numpy.ndarray
        The re-simulated trajectory at the integrator's steps: ``(n,)``, ``(n, nx)``, and
        ``g(z)`` ``(n,)`` (its norm for a vector target).
    control : ExternalControl
    problem : Problem
    """

    status: str
    message: str
    reached: bool
    t_reach: float
    t_event: float
    tf_claimed: float
    tf_verified: float
    miss: float
    miss_abs: float
    bound_violation: float
    u_max: float
    beta: float
    pmp: Any
    pmp_note: str
    tf_optimal: float
    gap_percent: float
    kind: str
    source: str
    n_intervals: int
    time_tol: float
    miss_tol: float
    bound_tol: float
    rtol: float
    atol: float
    nfev: int
    wall_time: float
    t: np.ndarray = field(repr=False)
    z: np.ndarray = field(repr=False)
    g: np.ndarray = field(repr=False)
    control: ExternalControl = field(repr=False)
    problem: Any = field(repr=False)

    _SAMPLES = ("t", "z", "g")

    @property
    def verified(self) -> bool:
        return self.status == "verified"

    def to_dict(self, *, samples: bool = False) -> dict[str, Any]:
        """Plain JSON-able data (NaN and inf become ``None``); the PMP report without samples.

        Parameters
        ----------
        samples : bool
            Include the re-simulated ``t``, ``z``, ``g`` under ``"samples"``.
        """
        out: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            if name in self._SAMPLES or name in ("control", "problem", "pmp"):
                continue
            out[name] = _plain(getattr(self, name))
        out["pmp"] = None if self.pmp is None else _plain(self.pmp.to_dict(samples=False))
        if samples:
            out["samples"] = {k: _plain(getattr(self, k)) for k in self._SAMPLES}
        return out

    def summary(self) -> str:
        """A few lines for the terminal."""
        arrival = f"first arrival {self.t_reach:.12g} s" if self.reached else "target not reached"
        lines = [
            self.message,
            f"{arrival} (claimed tf {self.tf_claimed:.12g} s), g(z(tf)) = {self.miss:.3e}, "
            f"bound violation {self.bound_violation:.3g} N m",
        ]
        if self.pmp is not None:
            verdict = "satisfied" if self.pmp.satisfied else "not satisfied"
            lines.append(
                f"PMP {verdict}: max residual {self.pmp.max_residual:.3g} ({self.pmp.status}); "
                f"{self.pmp_note}"
            )
        else:
            lines.append(f"PMP: {self.pmp_note}")
        if math.isfinite(self.tf_optimal):
            gap = f"gap {self.gap_percent:.6g} %" if self.verified else "no gap: not verified"
            lines.append(f"optimum {self.tf_optimal:.12g} s, {gap}")
        return "\n".join(lines)

    def plot(self, fig: Any = None) -> Any:
        """The re-simulated energy against time; see :func:`plot_verification`."""
        return plot_verification(self, fig=fig)


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()] if value.ndim else _plain(value.item())
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# ------------------------------------------------------------------------------ verification
def verify_control(
    problem: Any,
    control: ExternalControl,
    *,
    optimum: Any = None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    tol: float = 1e-6,
    time_tol: float = 1e-9,
    miss_tol: float = 1e-8,
    bound_tol: float = 1e-6,
) -> ControlVerification:
    """Re-simulate a control from ``problem.z0`` and judge its claim.

    Parameters
    ----------
    problem : Problem
        Model, ``z0``, ``beta`` and the terminal constraint ``g(z) = 0``
        (``problem.terminal_function()``: the surface ``S`` for the acrobot, ``z = 0`` for the
        double integrator).
    control : ExternalControl
        From :func:`load_control` or built directly.
    optimum : OptimalResult or float, optional
        The reference optimum (its ``tf``, s) for ``gap_percent``.
    rtol, atol : float
        Tolerances of the DOP853 integration (and of the PMP check).
    tol : float
        Tolerance of the PMP check (:func:`acrobot_ocp.verify`).
    time_tol : float
        s: an arrival up to this after ``tf_claimed`` counts as reached.
    miss_tol : float
        ``|g(z(tf_claimed))|`` up to this counts as on the target (J for the surface).
    bound_tol : float
        Relative: ``max |u| <= beta (1 + bound_tol)`` respects the bound (solvers sit on their
        bounds only to their tolerance).

    Returns
    -------
    ControlVerification

    Raises
    ------
    ValueError
        ``control`` is no :class:`ExternalControl`, its claimed states have the wrong width,
        or a tolerance is not a positive number.

    Notes
    -----
    The integration restarts at every time of the control (and at ``tf_claimed``), so a
    corner of the control is a boundary of the integration, never inside a step; a
    first-order hold makes the right-hand side ``f(z) + b (c0 + c1 t)`` on each interval.
    For a scalar ``g`` the events of the integrator find the first sign change of ``g``; the
    time is then polished by ``brentq`` on ``g`` of states integrated from the start of the
    step that holds it. The integration runs ``time_tol`` past ``tf_claimed`` (the last value
    held) so that an arrival within the tolerance is seen.
    """
    start = time.perf_counter()
    _check_input(
        problem,
        control,
        rtol=rtol,
        atol=atol,
        tol=tol,
        time_tol=time_tol,
        miss_tol=miss_tol,
        bound_tol=bound_tol,
    )
    T = control.horizon
    run = _simulate(problem, control, T, time_tol, rtol, atol)
    miss, t_reach, g_samples = _arrival(problem, run, T, miss_tol)
    reached = bool(math.isfinite(t_reach) and t_reach <= T + time_tol)
    u_max, violation = _bound(control, T, float(problem.beta))
    status = _status(run.success, violation > bound_tol * problem.beta, reached)
    tf_verified = t_reach if status == "verified" else math.nan
    pmp, pmp_note = _pmp(problem, control, t_reach if reached else T, reached, tol, rtol, atol)
    tf_opt = _optimum_tf(optimum)
    gap = 100.0 * (tf_verified - tf_opt) / tf_opt if math.isfinite(tf_opt) else math.nan
    facts = dict(
        miss=miss,
        t_reach=t_reach,
        T=T,
        u_max=u_max,
        beta=float(problem.beta),
        violation=violation,
        gap=gap,
        unit="J" if _has_energy(problem) else "",
    )
    return ControlVerification(
        status=status,
        message=_message(status, control.source or control.kind, run.message, **facts),
        reached=reached,
        t_reach=t_reach,
        t_event=run.t_event,
        tf_claimed=T,
        tf_verified=tf_verified,
        miss=miss,
        miss_abs=abs(miss),
        bound_violation=violation,
        u_max=u_max,
        beta=float(problem.beta),
        pmp=pmp,
        pmp_note=pmp_note,
        tf_optimal=tf_opt,
        gap_percent=gap,
        kind=control.kind,
        source=control.source,
        n_intervals=int(np.sum(control.t[:-1] < T)),
        time_tol=time_tol,
        miss_tol=miss_tol,
        bound_tol=bound_tol,
        rtol=rtol,
        atol=atol,
        nfev=run.nfev,
        wall_time=time.perf_counter() - start,
        t=_readonly(run.t),
        z=_readonly(run.z),
        g=_readonly(g_samples),
        control=control,
        problem=problem,
    )


def _arrival(problem: Any, run: _Run, T: float, miss_tol: float) -> tuple[float, float, np.ndarray]:
    """``g(z(T))`` (its norm for a vector target), the first arrival, and ``g`` along the run.

    A vector target has no crossing: it is reached at ``T`` when ``|g(z(T))| <= miss_tol``;
    so is a scalar one whose crossing the events missed but whose miss is that small.
    """
    g_fn = problem.terminal_function()
    scalar = g_fn.size1_out(0) * g_fn.size2_out(0) == 1
    g_samples = np.asarray(g_fn(run.z.T), dtype=float)
    g_samples = g_samples.reshape(-1) if scalar else np.linalg.norm(g_samples, axis=0)
    if not run.success:
        return math.nan, math.nan, g_samples
    g_T = np.asarray(g_fn(run.z_T), dtype=float).reshape(-1)
    miss = float(g_T[0]) if scalar else float(np.linalg.norm(g_T))
    t_reach = run.t_reach
    if math.isnan(t_reach) and abs(miss) <= miss_tol:
        t_reach = T
    return miss, t_reach, g_samples


def _check_input(problem: Any, control: Any, **tolerances: float) -> None:
    if not isinstance(control, ExternalControl):
        raise ValueError(
            f"control must be an ExternalControl (see load_control), got {type(control).__name__}"
        )
    for name, value in tolerances.items():
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    nx = int(problem.model.nx)
    if control.z is not None and control.z.shape[1] != nx:
        raise ValueError(
            f"the control's claimed states have {control.z.shape[1]} columns, "
            f"the model has nx = {nx}"
        )


def _bound(control: ExternalControl, T: float, beta: float) -> tuple[float, float]:
    """``max |u|`` on ``[0, T]`` and ``max(|u| - beta, 0)``."""
    t, u = control.t, control.u
    if control.piecewise_constant:
        used = u[:-1][t[:-1] < T]
    else:
        used = np.append(u[t < T], control.value(T))
    u_max = float(np.max(np.abs(used)))
    return u_max, max(u_max - beta, 0.0)


def _status(success: bool, violates: bool, reached: bool) -> str:
    if not success:
        return "integration_failed"
    if violates:
        return "bound_violation"
    return "verified" if reached else "infeasible"


def _has_energy(problem: Any) -> bool:
    return hasattr(problem.model, "Ehat")


def _optimum_tf(optimum: Any) -> float:
    if optimum is None:
        return math.nan
    value = getattr(optimum, "tf", optimum)
    try:
        tf = float(value)
    except (TypeError, ValueError):
        raise ValueError(
            f"optimum must be an OptimalResult or a number, got {type(optimum).__name__}"
        ) from None
    if not (math.isfinite(tf) and tf > 0.0):
        raise ValueError(f"the optimum's tf must be a positive number, got {tf!r}")
    return tf


def _message(status: str, who: str, failure: str, **x: Any) -> str:
    unit = f" {x['unit']}" if x["unit"] else ""
    at = f"g(z(tf)) = {x['miss']:.3g}{unit} at the claimed tf = {x['T']:.10g} s"
    if status == "integration_failed":
        return f"{who}: the re-simulation failed ({failure})."
    if status == "bound_violation":
        reach = (
            f"it reaches the target at t = {x['t_reach']:.10g} s"
            if math.isfinite(x["t_reach"])
            else "it does not reach the target"
        )
        return (
            f"{who}: violates the torque bound by {x['violation']:.3g} N m (max |u| = "
            f"{x['u_max']:.6g} > beta = {x['beta']:g}); {reach}, {at}."
        )
    if status == "infeasible":
        return f"{who}: infeasible, does not reach the target by the claimed tf: {at}."
    gap = f", {x['gap']:+.3g} % from the optimum" if math.isfinite(x["gap"]) else ""
    return (
        f"{who}: verified, reaches the target at t = {x['t_reach']:.10g} s{gap}; "
        f"{at}, max |u| = {x['u_max']:.6g} <= beta = {x['beta']:g}."
    )


def _pmp(
    problem: Any,
    control: ExternalControl,
    t_end: float,
    reached: bool,
    tol: float,
    rtol: float,
    atol: float,
) -> tuple[Any, str]:
    """Pontryagin's check of the arcs up to ``t_end`` (piecewise-constant controls only)."""
    if not control.piecewise_constant:
        return None, (
            "not checked: a first-order-hold control is not piecewise constant, and the "
            "bang-bang conditions of Pontryagin's principle are checked on constant arcs"
        )
    if t_end <= 0.0:
        return None, "not checked: z0 lies on the target, nothing to verify"
    from . import verify as pmp_verify  # the package's public PMP check

    arcs = []
    for t0, t1, u in control.arcs:
        if t0 >= t_end:
            break
        arcs.append((t0, min(t1, t_end), u))
    arcs[-1] = (arcs[-1][0], t_end, arcs[-1][2])  # an arrival within time_tol after the horizon
    where = "the first arrival" if reached else "the claimed tf (target not reached)"
    try:
        report = pmp_verify(problem, arcs, tol=tol, rtol=rtol, atol=atol)
    except ValueError as exc:
        return None, f"not checked: {_one_line(exc)}"
    return report, f"on the {len(report.switch_times) + 1} arcs up to {where}, t = {t_end:.10g} s"


# ---------------------------------------------------------------------------------- plotting
def plot_verification(verification: ControlVerification, ax: Any = None, fig: Any = None) -> Any:
    """The re-simulated energy of a verified control against time, and where it misses.

    Parameters
    ----------
    verification : ControlVerification
        From :func:`verify_control`.
    ax : matplotlib.axes.Axes, optional
        Axes to draw on; otherwise ``fig`` (cleared) or a new figure.
    fig : matplotlib.figure.Figure, optional

    Returns
    -------
    matplotlib.figure.Figure
        Never shown.

    Notes
    -----
    For the acrobot: ``Ehat(z(t))`` (J) of the re-simulated trajectory, the tool's claimed
    ``Ehat`` at its nodes when the control carries claimed states, the surface
    ``Ehat = -eps``, the claimed ``tf`` (dashed) and the first arrival (a cross on the
    surface) and the miss at ``tf`` (a red bar from the surface to the re-simulated energy,
    when it exceeds ``miss_tol``).
    For another model: ``g(z(t))`` (its norm for a vector target) against the target 0.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        if fig is None:
            fig = plt.figure(figsize=(8.0, 3.8))
        else:
            fig.clf()
        ax = fig.add_subplot(1, 1, 1)
    v = verification
    problem = v.problem
    energy = _has_energy(problem)
    level = -float(problem.eps) if energy else 0.0

    def y_of(z: np.ndarray, g: np.ndarray) -> np.ndarray:
        return np.asarray(problem.model.Ehat(z), dtype=float).reshape(-1) if energy else g

    ax.plot(v.t, y_of(v.z, v.g), color="C0", label="re-simulated")
    claimed = v.control.z
    if claimed is not None:
        g_c = np.zeros(claimed.shape[0])
        if not energy:
            g_fn = problem.terminal_function()
            g_c = np.linalg.norm(np.asarray(g_fn(claimed.T), dtype=float), axis=0)
        ax.plot(v.control.t, y_of(claimed, g_c), ".", ms=4, color="C1", label="claimed (nodes)")
    ax.axhline(
        level, color="k", lw=0.8, label=r"surface $\hat E = -\epsilon$" if energy else "target"
    )
    ax.axvline(
        v.tf_claimed, color="C2", ls="--", lw=1.0, label=f"claimed tf = {v.tf_claimed:.6g} s"
    )
    if v.reached:
        ax.plot(
            [v.t_reach],
            [level],
            "x",
            color="C3",
            ms=9,
            mew=2,
            label=f"first arrival {v.t_reach:.6g} s",
        )
    if math.isfinite(v.miss) and v.miss_abs > v.miss_tol:
        at_T = level + v.miss if energy else v.miss
        ax.plot(
            [v.tf_claimed, v.tf_claimed],
            [level, at_T],
            color="C3",
            lw=3,
            alpha=0.7,
            label=f"miss at claimed tf: {v.miss:+.3g}" + (" J" if energy else ""),
        )
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$\hat E$ (J)" if energy else "|g(z)|")
    ax.set_title(f"{v.source or v.kind}: {v.status}", fontsize="medium")
    ax.legend(loc="best", fontsize="small")
    return ax.figure
