"""The referee's judgement: :func:`verify_control` re-simulates a control and judges its claim."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from ..external import ExternalControl, _one_line, _readonly
from .report import ControlVerification, has_energy
from .resimulation import Run, resimulate

if TYPE_CHECKING:
    from .. import OptimalResult, PMPReport, Problem

__all__ = ["verify_control"]


def verify_control(
    problem: Problem,
    control: ExternalControl,
    *,
    optimum: OptimalResult | float | None = None,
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
    run = resimulate(problem, control, T, time_tol, rtol, atol)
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
        unit="J" if has_energy(problem) else "",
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


def _arrival(
    problem: Problem, run: Run, T: float, miss_tol: float
) -> tuple[float, float, np.ndarray]:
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


def _check_input(problem: Problem, control: object, **tolerances: float) -> None:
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


def _optimum_tf(optimum: object) -> float:
    if optimum is None:
        return math.nan
    value: Any = getattr(optimum, "tf", optimum)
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
    problem: Problem,
    control: ExternalControl,
    t_end: float,
    reached: bool,
    tol: float,
    rtol: float,
    atol: float,
) -> tuple[PMPReport | None, str]:
    """Pontryagin's check of the arcs up to ``t_end`` (piecewise-constant controls only)."""
    if not control.piecewise_constant:
        return None, (
            "not checked: a first-order-hold control is not piecewise constant, and the "
            "bang-bang conditions of Pontryagin's principle are checked on constant arcs"
        )
    if t_end <= 0.0:
        return None, "not checked: z0 lies on the target, nothing to verify"
    from .. import verify as pmp_verify  # the package's public PMP check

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
