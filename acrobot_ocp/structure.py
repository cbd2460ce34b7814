"""Switching-structure detection: which bang-bang arcs a direct solution or a trajectory has.

A direct solution on ``N`` intervals shows its switches only to within one interval, and its
costate estimates are approximations. :func:`detect_structure` reads the structure from three
independent pieces of evidence and cross-checks them:

* the **control**: saturated intervals give the arc signs, an interval with an intermediate
  value between two opposite bangs holds the switch, at the time that reproduces its mean;
* the **switching function** ``s_a = b^T lam`` built from the multiplier costates: its sign
  changes (linear interpolation between nodes) and ``u = -beta sign(s_a)``;
* the **control-bound multipliers** ``mu_u``: positive on the upper bound, negative on the lower.

It also flags *singular candidates* (a sustained window of unsaturated control with small
``|s_a|``) and *chattering* (short arcs accumulating), which a bang-bang refinement cannot
represent. :func:`structure_from_trajectory` gives the arcs of a feedback trajectory.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["SwitchingStructure", "detect_structure", "signature", "structure_from_trajectory"]


def signature(controls: Sequence[float]) -> str:
    """The signs of the arc controls as a string, e.g. ``"+-+"`` (a structure's name)."""
    return "".join("+" if u > 0 else "-" for u in controls)


@dataclass(frozen=True)
class SwitchingStructure:
    """A bang-bang switching structure with approximate switching times.

    Attributes
    ----------
    arc_controls : tuple of float
        Control on each arc, ``+-beta`` (N m or the model's input unit).
    switch_times : numpy.ndarray, shape (m-1,)
        Approximate switching times, s.
    tf : float
        Final time, s.
    source : str
        ``"direct"`` or ``"feedback"`` (or what the caller named).
    switch_times_s_a : numpy.ndarray, shape (m-1,)
        For each switch, the nearest sign change of ``s_a`` (``nan`` when none within two
        intervals), s.
    switch_time_spread : float
        ``max |switch_times - switch_times_s_a|`` over the switches that have both, s.
    sign_agreement : float
        Fraction of saturated intervals where ``u = -beta sign(s_a)`` (mean of the two node
        values), in ``[0, 1]``.
    multiplier_agreement : float
        Fraction of saturated intervals with a non-negligible bound multiplier whose sign
        matches the saturated bound.
    saturated_fraction : float
        Fraction of intervals with ``|u| >= (1 - sat_tol) beta``.
    singular_windows : tuple of (float, float)
        Windows ``(t0, t1)`` of at least ``min_window`` intervals with unsaturated control and
        ``|s_a| <= singular_tol max |s_a|``.
    chattering : bool
        At least ``chatter_min`` consecutive arcs of at most two intervals each.
    short_arcs : int
        Number of arcs of at most two intervals.
    status : str
        ``"bang_bang"``, ``"singular_candidate"``, ``"chattering"``, ``"no_switch"`` or
        ``"inconsistent"`` (control and switching function disagree).
    message : str
    s_a : numpy.ndarray, shape (N+1,)
        ``s_a / max |s_a|`` at the nodes (empty for a trajectory).
    t_nodes : numpy.ndarray, shape (N+1,)
    """

    arc_controls: tuple[float, ...]
    switch_times: np.ndarray
    tf: float
    source: str = "direct"
    switch_times_s_a: np.ndarray = field(default_factory=lambda: np.zeros(0))
    switch_time_spread: float = math.nan
    sign_agreement: float = math.nan
    multiplier_agreement: float = math.nan
    saturated_fraction: float = math.nan
    singular_windows: tuple[tuple[float, float], ...] = ()
    chattering: bool = False
    short_arcs: int = 0
    status: str = "bang_bang"
    message: str = ""
    s_a: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    t_nodes: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    @property
    def durations(self) -> np.ndarray:
        """Arc durations ``diff(0, t_1, ..., tf)``, s, shape (m,)."""
        return np.diff(np.concatenate([[0.0], self.switch_times, [self.tf]]))

    @property
    def n_arcs(self) -> int:
        return len(self.arc_controls)

    @property
    def signature(self) -> str:
        """The sign pattern, e.g. ``"+-+"`` (see :func:`signature`)."""
        return signature(self.arc_controls)

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON, with the signature."""
        out: dict[str, Any] = {}
        for k in self.__dataclass_fields__:
            v = getattr(self, k)
            out[k] = v.tolist() if isinstance(v, np.ndarray) else v
        out["arc_controls"] = list(self.arc_controls)
        out["singular_windows"] = [list(w) for w in self.singular_windows]
        out["signature"] = self.signature
        return out

    def plot(self, fig: Any = None) -> Any:
        """Figure of ``s_a`` at the nodes with the detected switches and windows."""
        from .plots import _figure

        fig, (ax,) = _figure(fig, 1, 1, figsize=(7.0, 3.0))
        if self.s_a.size:
            ax.plot(self.t_nodes, self.s_a, ".-", ms=3, label="$s_a / \\max|s_a|$")
        for t in self.switch_times:
            ax.axvline(t, color="k", lw=0.8, ls="--")
        for t0, t1 in self.singular_windows:
            ax.axvspan(t0, t1, color="orange", alpha=0.3)
        ax.axhline(0.0, color="grey", lw=0.5)
        ax.set_xlabel("t [s]")
        ax.set_title(f"structure {self.signature} ({self.status})")
        ax.legend(loc="best")
        return fig


def _blocks(signs: np.ndarray) -> list[tuple[int, int, int]]:
    """Runs ``(start, stop, sign)`` of equal entries (``stop`` exclusive)."""
    out = []
    start = 0
    for k in range(1, signs.size + 1):
        if k == signs.size or signs[k] != signs[start]:
            out.append((start, k, int(signs[start])))
            start = k
    return out


def _switching_function(result: Any, u: np.ndarray, beta: float | None) -> tuple[float, np.ndarray]:
    """``beta`` (default from the problem, else ``max |u|``) and ``s_a / max |s_a|`` at the
    nodes."""
    problem = getattr(result, "problem", None)
    if beta is None:
        beta = float(problem.beta) if problem is not None else float(np.max(np.abs(u)))
    if not (math.isfinite(beta) and beta > 0):
        raise ValueError(f"beta must be positive, got {beta!r}")
    lam = np.asarray(result.lam_nodes, dtype=float)
    b = (
        np.asarray(problem.model.b, dtype=float)
        if problem is not None
        else np.eye(lam.shape[1])[-1]
    )
    s_raw = lam @ b
    s_max = float(np.max(np.abs(s_raw))) or 1.0
    return beta, s_raw / s_max


def _multiplier_agreement(result: Any, sat: np.ndarray, sign_u: np.ndarray, N: int) -> float:
    """Fraction of saturated intervals with a non-negligible bound multiplier of the sign of
    their bound (``nan`` without multipliers)."""
    mu = getattr(result, "mu_u", None)
    mult_agreement = math.nan
    if mu is not None and np.size(mu) == N:
        mu = np.asarray(mu, dtype=float)
        big = sat & (np.abs(mu) > 1e-6 * max(float(np.max(np.abs(mu))), 1e-300))
        if big.any():
            mult_agreement = float(np.mean(np.sign(mu[big]) == sign_u[big]))
    return mult_agreement


def _arcs_from_control(
    t: np.ndarray, u: np.ndarray, h: np.ndarray, sat: np.ndarray, sign_u: np.ndarray,
    beta: float,
) -> tuple[list[int], list[float], list[int]]:  # fmt: skip
    """Arc signs, switch times and first intervals of the arcs.

    The saturated intervals decide; unsaturated ones take the sign of u. An unsaturated
    interval next to a switch holds it, at the time that reproduces its mean value.
    """
    arcs: list[int] = []
    times: list[float] = []
    starts: list[int] = []
    for start, _stop, sg in _blocks(sign_u):
        if not arcs:
            arcs.append(sg)
            starts.append(start)
            continue
        # Switch between the previous block (ending at start-1) and this one.
        k_prev, k_next = start - 1, start
        t_sw = t[start]
        for k in (k_prev, k_next):
            if not sat[k]:
                # One intermediate interval: the switch time reproducing its mean value.
                ua, ub = -sg * beta, sg * beta
                frac = (u[k] - ub) / (ua - ub)
                t_sw = t[k] + h[k] * float(np.clip(frac, 0.0, 1.0))
                break
        arcs.append(sg)
        starts.append(start)
        times.append(t_sw)
    return arcs, times, starts


def _longest_short_run(short: np.ndarray) -> int:
    """The longest run of short interior arcs."""
    run = best = 0
    for flag in short[1:-1] if short.size > 2 else []:
        run = run + 1 if flag else 0
        best = max(best, run)
    return best


def _s_a_near_switches(
    t: np.ndarray, s: np.ndarray, h: np.ndarray, times: list[float]
) -> tuple[np.ndarray, float]:
    """For each switch the nearest sign change of ``s_a`` within two intervals (``nan`` if
    none; linear interpolation between nodes), and the largest distance between the two."""
    N = h.size
    zeros = []
    for k in range(N):
        if s[k] == 0.0 or s[k] * s[k + 1] < 0.0:
            frac = s[k] / (s[k] - s[k + 1]) if s[k] != s[k + 1] else 0.0
            zeros.append(t[k] + frac * h[k])
    zeros_arr = np.asarray(zeros)
    near = []
    h_max = float(np.max(h))
    for ts in times:
        if zeros_arr.size:
            j = int(np.argmin(np.abs(zeros_arr - ts)))
            near.append(zeros_arr[j] if abs(zeros_arr[j] - ts) <= 2.0 * h_max else math.nan)
        else:
            near.append(math.nan)
    near_arr = np.asarray(near)
    both = np.isfinite(near_arr)
    spread = (
        float(np.max(np.abs(near_arr[both] - np.asarray(times)[both]))) if both.any() else math.nan
    )
    return near_arr, spread


def _status(
    windows: list[tuple[float, float]], chattering: bool, best: int, n_arcs: int, n_sw: int,
    sign_agreement: float,
) -> tuple[str, str]:  # fmt: skip
    """Status and the first part of the message, in order of precedence."""
    if windows:
        return (
            "singular_candidate",
            f"{len(windows)} window(s) of unsaturated control with |s_a| small: singular arc?",
        )
    if chattering:
        return (
            "chattering",
            f"{best} consecutive arcs of <= 2 intervals: switches accumulate (chattering?)",
        )
    if n_sw == 0:
        return "no_switch", "one bang arc, no switch"
    if math.isfinite(sign_agreement) and sign_agreement < 0.9:
        return (
            "inconsistent",
            f"u = -beta sign(s_a) holds on only {100 * sign_agreement:.0f}% of the saturated "
            "intervals: the costate estimates do not support this structure",
        )
    return "bang_bang", f"{n_arcs} bang arcs, {n_sw} switch(es)"


def detect_structure(
    result: Any,
    *,
    beta: float | None = None,
    sat_tol: float = 1e-3,
    singular_tol: float = 1e-2,
    min_window: int | None = None,
    chatter_min: int = 3,
) -> SwitchingStructure:
    """Detect the switching structure of a direct solution (an ``OCPResult``).

    Parameters
    ----------
    result : OCPResult
        Needs ``t_nodes (N+1,)``, ``u (N,)``, ``lam_nodes (N+1, nx)``; uses ``mu_u (N,)`` and
        ``problem`` (for ``beta`` and ``b``) when present.
    beta : float, optional
        Control bound (default ``result.problem.beta``, else ``max |u|``).
    sat_tol : float
        An interval is saturated when ``|u| >= (1 - sat_tol) beta``.
    singular_tol : float
        ``|s_a| <= singular_tol max |s_a|`` counts as small.
    min_window : int, optional
        Intervals a singular candidate must last (default ``max(3, N // 50)``).
    chatter_min : int
        Consecutive short arcs (at most two intervals) that count as chattering.

    Returns
    -------
    SwitchingStructure

    Notes
    -----
    Arc signs come from the sign of ``u`` on the saturated intervals; an unsaturated interval
    ``k`` between a ``u_a`` bang and a ``u_b`` bang holds the switch at
    ``t_k + h_k (u_k - u_b)/(u_a - u_b)`` (the switch time that reproduces the interval's
    mean). The switching function is ``s_a = b^T lam`` with the costate estimates; Pontryagin's
    ``u = -beta sign(s_a)`` is checked on every saturated interval.
    """
    t = np.asarray(result.t_nodes, dtype=float).reshape(-1)
    u = np.asarray(result.u, dtype=float).reshape(-1)
    N = u.size
    if t.size != N + 1 or N == 0:
        raise ValueError(f"t_nodes must have len(u) + 1 = {N + 1} entries, got {t.size}")
    beta, s = _switching_function(result, u, beta)
    h = np.diff(t)
    if min_window is None:
        min_window = max(3, N // 50)

    sat = np.abs(u) >= (1.0 - sat_tol) * beta
    sign_u = np.where(u >= 0.0, 1, -1)
    s_mid = 0.5 * (s[:-1] + s[1:])
    agree = -np.sign(s_mid) == sign_u
    sign_agreement = float(np.mean(agree[sat])) if sat.any() else math.nan
    mult_agreement = _multiplier_agreement(result, sat, sign_u, N)
    arcs, times, starts = _arcs_from_control(t, u, h, sat, sign_u, beta)
    short = np.diff(np.append(starts, N)) <= 2
    best = _longest_short_run(short)  # chattering: runs of short interior arcs
    chattering = best >= chatter_min
    near_arr, spread = _s_a_near_switches(t, s, h, times)
    # Singular candidates: sustained unsaturated windows with small |s_a|.
    small = (~sat) & (np.abs(s_mid) <= singular_tol)
    windows = [
        (float(t[a]), float(t[z]))
        for a, z, flag in _blocks(small.astype(int))
        if flag and z - a >= min_window
    ]
    status, msg = _status(windows, chattering, best, len(arcs), len(times), sign_agreement)
    sat_frac = float(np.mean(sat))
    msg += (
        f"; saturated {100 * sat_frac:.1f}% of intervals, sign agreement "
        f"{sign_agreement:.3f}, switch spread vs s_a zeros {spread:.2g} s"
    )
    return SwitchingStructure(
        arc_controls=tuple(float(sg * beta) for sg in arcs),
        switch_times=np.asarray(times, dtype=float),
        tf=float(t[-1]),
        source="direct",
        switch_times_s_a=near_arr,
        switch_time_spread=spread,
        sign_agreement=sign_agreement,
        multiplier_agreement=mult_agreement,
        saturated_fraction=sat_frac,
        singular_windows=tuple(windows),
        chattering=chattering,
        short_arcs=int(short.sum()),
        status=status,
        message=msg,
        s_a=s,
        t_nodes=t,
    )


def structure_from_trajectory(traj: Any, problem: Any = None) -> SwitchingStructure:
    """The bang-bang arcs of a feedback trajectory's energy phase (up to ``tf``, ``S = 0``).

    Parameters
    ----------
    traj : Trajectory
        From :func:`acrobot_ocp.simulate.simulate` (``arcs`` with ``t0, t1, u, phase``, ``tf``),
        or anything :func:`acrobot_ocp.pmp.as_arcs` accepts.
    problem : Problem, optional
        Default ``traj.problem``.
    """
    from .pmp import as_arcs

    problem = problem if problem is not None else getattr(traj, "problem", None)
    if problem is None:
        raise ValueError("structure_from_trajectory needs a problem (traj has none)")
    arcs = as_arcs(problem, traj)
    if not arcs.arcs:
        return SwitchingStructure(
            (), np.zeros(0), 0.0, "feedback", status="no_switch", message="no arcs"
        )
    beta = float(problem.beta)
    controls = [math.copysign(beta, a[2]) if a[2] != 0 else beta for a in arcs.arcs]
    bang = all(abs(abs(a[2]) - beta) <= 1e-9 * beta for a in arcs.arcs)
    # Neighbours of equal sign (e.g. a kick of the global law) merge into one bang arc.
    merged_u: list[float] = []
    bounds: list[float] = []
    for (_, t1, _), c in zip(arcs.arcs, controls, strict=True):
        if merged_u and merged_u[-1] == c:
            bounds[-1] = t1
        else:
            merged_u.append(c)
            bounds.append(t1)
    tf = float(arcs.tf)
    switch = np.asarray(bounds[:-1], dtype=float)
    durations = np.diff(np.concatenate([[arcs.t0], switch, [tf]]))
    short = int(np.sum(durations < 1e-3 * max(tf, 1.0)))
    status = "bang_bang" if bang else "not_bang_bang"
    msg = f"{len(merged_u)} arcs from the feedback law, tf = {tf:.6g} s"
    if not bang:
        msg += "; some arcs are not on the bound (snapped to +-beta by sign)"
    return SwitchingStructure(
        arc_controls=tuple(merged_u),
        switch_times=switch,
        tf=tf,
        source="feedback",
        short_arcs=short,
        status=status if len(merged_u) > 1 else "no_switch",
        message=msg,
    )
