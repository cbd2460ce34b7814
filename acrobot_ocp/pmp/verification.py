"""Pontryagin's necessary conditions of minimum time checked on a piecewise-constant control.

:func:`verify` runs as a sequence of named stages: the switches of the control
(:func:`_switches`), the terminal costate from transversality and ``H(tf) = -1``
(:func:`_transversality`), dense samples along the arcs (:func:`_samples`), the switching
checks (:func:`_switching_checks`), the comparison with a direct solution's multiplier
costates (:func:`_costate_comparison`), and the verdict (:func:`_verdict`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import brentq

from ..problem import Problem
from ..terminal import terminal_jacobian
from .arcs import ControlArcs, as_arcs
from .flow import ArcFlow, propagate
from .report import PMPReport, empty_report
from .segments import SegmentFlow, propagate_segments

__all__ = ["verify"]


def _zeros(values: Callable[[int, np.ndarray], np.ndarray], grids: list[np.ndarray]) -> np.ndarray:
    """Zeros of a function continuous in t, by sign changes on the grids and Brent's method.

    ``values(i, t)`` evaluates the function on arc ``i`` at the times ``t``. A double root
    without a sign change is not found (documented limitation of sampling).
    """
    zeros: list[float] = []
    for i, grid in enumerate(grids):
        v = values(i, grid)
        for k in range(grid.size - 1):
            if v[k] == 0.0:
                zeros.append(float(grid[k]))
            elif v[k] * v[k + 1] < 0.0:
                root = brentq(
                    lambda t, i=i: float(values(i, np.array([t]))[0]),
                    grid[k],
                    grid[k + 1],
                    xtol=1e-15,
                    rtol=4 * np.finfo(float).eps,
                )
                zeros.append(float(root))
        if v[-1] == 0.0:
            zeros.append(float(grid[-1]))
    zeros.sort()
    out: list[float] = []
    for z in zeros:  # a zero on an arc boundary is seen from both arcs
        if not out or z - out[-1] > 1e-13 * max(1.0, abs(z)):
            out.append(z)
    return np.array(out)


# ----------------------------------------------------------------------------------- the verify
def _fit_costate(G: np.ndarray, h: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray | None, str]:
    """``nu`` with ``h^T nu = -1`` minimising ``|rows nu|`` (minimum norm among minimisers).

    Used when there are ``m > 1`` terminal constraints: transversality then leaves ``m``
    unknowns, of which ``H(tf) = -1`` fixes one; the switching conditions ``s_a(t_si) = 0``
    (``rows``, normalised to unit length) fix the rest in the least-squares sense.
    """
    del G
    hn = float(h @ h)
    if hn == 0.0:
        return None, "H(tf) = -1 cannot hold: f(z(tf)) + b u(tf) is tangent to the target"
    nu_p = -h / hn
    m = h.size
    # Orthonormal basis of the null space of h^T (the directions that keep H(tf) = -1).
    q, _ = np.linalg.qr(np.column_stack([h, np.eye(m)]))
    null = q[:, 1:m]
    note = ""
    if rows.size and null.size:
        y, *_ = np.linalg.lstsq(rows @ null, -rows @ nu_p, rcond=None)
        nu = nu_p + null @ y
        n_free = m - 1
        if rows.shape[0] < n_free:
            note = (
                f"lam(tf) is not fixed by H(tf) = -1 and {rows.shape[0]} switching condition(s) "
                f"for {m} terminal constraints: minimum-norm choice"
            )
        else:
            note = (
                f"lam(tf) fitted to H(tf) = -1 and the {rows.shape[0]} switching condition(s) "
                f"({m} terminal constraints): the switching residual tests only the "
                f"{rows.shape[0] - n_free} condition(s) beyond the {n_free} used to fix it"
            )
    else:
        nu = nu_p
        if m > 1:
            note = f"lam(tf) not fixed by H(tf) = -1 alone for {m} terminal constraints: "
            note += "minimum-norm choice"
    return nu, note


# ------------------------------------------------------------------------------------ stages
@dataclass(frozen=True)
class _Switches:
    """The control's arcs as numbers: controls, switches between arcs, bang arcs."""

    controls: np.ndarray
    switch_idx: np.ndarray  # switch between arc k and k + 1
    switch_times: np.ndarray
    on_bound: np.ndarray

    @property
    def p(self) -> int:
        return int(self.switch_times.size)


def _switches(arcs: ControlArcs, beta: float, bang_tol: float) -> _Switches:
    """Where the control changes by more than ``bang_tol beta``, and which arcs are bangs."""
    controls = arcs.controls
    jumps = np.abs(np.diff(controls)) > bang_tol * beta
    switch_idx = np.flatnonzero(jumps)
    switch_times = np.array([arcs.arcs[k][1] for k in switch_idx])
    on_bound = np.abs(np.abs(controls) - beta) <= bang_tol * beta
    return _Switches(controls, switch_idx, switch_times, on_bound)


@dataclass(frozen=True)
class _Terminal:
    """The terminal costate and what it was computed from."""

    lam_tf: np.ndarray
    nu: np.ndarray
    alpha: np.ndarray
    f_tf: np.ndarray
    u_tf: float
    terminal_residual: float
    fit_note: str


def _undefined(problem: Problem, arcs: ControlArcs, sw: _Switches, message: str, tol: float,
               terminal_residual: float) -> PMPReport:  # fmt: skip
    return empty_report(
        problem, arcs, "undefined_costate", message, tol, terminal_residual=terminal_residual,
        switch_times=sw.switch_times, n_switches=sw.p,
    )  # fmt: skip


def _transversality(
    problem: Problem, arcs: ControlArcs, flow: ArcFlow, sw: _Switches, tol: float
) -> _Terminal | PMPReport:
    """``lam(tf) = (dg/dz)^T nu`` with ``H(tf) = -1`` (and, for ``m > 1``, the switching
    conditions in the least-squares sense); a report when it is undefined."""
    model = problem.model
    nx = int(model.nx)
    b = np.asarray(model.b, dtype=float)
    u_tf = float(sw.controls[-1])
    z_tf = flow.z_nodes[-1]
    g_val, G = terminal_jacobian(model, problem.eps, z_tf)
    m = g_val.size
    f_tf = np.asarray(model.f(z_tf, 0.0), dtype=float)
    h = G @ (f_tf + b * u_tf)  # (m,): dH(tf)/dnu
    terminal_residual = float(np.max(np.abs(g_val)))
    fit_note = ""
    # The trajectory meets the target tangentially when dg/dt = G (f + b u) vanishes relative
    # to its factors: then nu = -1/(G (f + b u)) is undefined (or meaninglessly large).
    tangent_tol = 1e-9 * float(np.linalg.norm(G)) * float(np.linalg.norm(f_tf + b * u_tf))
    if m == 1:
        gb = float(G[0] @ b)
        if u_tf == 0.0 or abs(gb) <= 1e-9 * float(np.linalg.norm(G)) or abs(h[0]) <= tangent_tol:
            why = []
            if u_tf == 0.0:
                why.append("u(tf) = 0")
            if abs(gb) <= 1e-9 * float(np.linalg.norm(G)):
                why.append(f"dS/dz . b = chi(z(tf)) = {gb:.3g} = 0")
            if not why:
                why.append(f"dS/dz . (f + b u) = {h[0]:.3g} = 0 at tf")
            msg = (
                f"{' and '.join(why)}: nu = -1/(u(tf) chi(z(tf))) is undefined, so lam(tf) "
                "is not fixed by transversality and H(tf) = -1"
            )
            return _undefined(problem, arcs, sw, msg, tol, terminal_residual)
        nu = np.array([-1.0 / h[0]])
        alpha = G[0] / gb
    else:
        p = sw.p
        rows = np.array([b @ flow.phi_nodes[k + 1] @ G.T for k in sw.switch_idx]).reshape(p, m)
        norms = np.linalg.norm(rows, axis=1)
        rows = rows[norms > 0] / norms[norms > 0, None]
        nu_fit, fit_note = _fit_costate(G, h, rows)
        if nu_fit is None:
            msg = f"{fit_note}; lam(tf) is undefined"
            return _undefined(problem, arcs, sw, msg, tol, terminal_residual)
        nu = nu_fit
        alpha = np.full(nx, np.nan)
    lam_tf = G.T @ nu
    if m > 1:
        lam4_tf = float(b @ lam_tf)
        alpha = lam_tf / lam4_tf if lam4_tf != 0.0 else lam_tf.copy()
    return _Terminal(lam_tf, nu, alpha, f_tf, u_tf, terminal_residual, fit_note)


@dataclass(frozen=True)
class _Extremal:
    """State and costate on every arc, from one flow or from a candidate's segments."""

    z_on: Callable[[int, np.ndarray], np.ndarray]  # arc i, times (n,) -> (n, nx)
    lam_on: Callable[[int, np.ndarray], np.ndarray]
    z_ends: np.ndarray  # (m, 2, nx): at the start and the end of every arc
    lam_ends: np.ndarray
    impulse: np.ndarray  # (m + 1, nx): Phi(t_j, tf)^T b at every arc boundary


def _along_flow(flow: ArcFlow, lam_tf: np.ndarray, b: np.ndarray) -> _Extremal:
    """The extremal of one state flow from ``z0`` and the costate ``Phi(t, tf) lam(tf)``."""
    nx = flow.nx

    def z_on(i: int, t: np.ndarray) -> np.ndarray:
        return np.asarray(flow.state[i](t), dtype=float).T.reshape(-1, nx)

    def lam_on(i: int, t: np.ndarray) -> np.ndarray:
        return np.asarray(flow.stm[i](t), dtype=float).T.reshape(-1, nx, nx) @ lam_tf

    lam_nodes = flow.phi_nodes @ lam_tf
    ends = np.stack([flow.z_nodes[:-1], flow.z_nodes[1:]], axis=1)
    lam_ends = np.stack([lam_nodes[:-1], lam_nodes[1:]], axis=1)
    return _Extremal(z_on, lam_on, ends, lam_ends, np.transpose(flow.phi_nodes, (0, 2, 1)) @ b)


def _along_segments(seg: SegmentFlow, nx: int) -> _Extremal:
    """The extremal of a candidate's nodes, every segment integrated from its own."""

    def z_on(i: int, t: np.ndarray) -> np.ndarray:
        return np.asarray(seg.state[i](t), dtype=float).T.reshape(-1, nx)

    def lam_on(i: int, t: np.ndarray) -> np.ndarray:
        return np.asarray(seg.costate[i](t), dtype=float).T.reshape(-1, nx)

    return _Extremal(z_on, lam_on, seg.z_ends, seg.lam_ends, seg.impulse)


def _terminal_costate(
    problem: Problem, z_tf: np.ndarray, lam_tf: np.ndarray, u_tf: float
) -> tuple[_Terminal, float]:
    """The terminal quantities of a candidate that carries its costate, and how far
    ``lam(tf)`` is from the span of ``(dg/dz)^T`` (transversality, relative to ``|lam(tf)|``):
    ``nu`` is the least-squares multiplier, and ``H(tf) = -1`` is the Hamiltonian's check."""
    model = problem.model
    b = np.asarray(model.b, dtype=float)
    g_val, G = terminal_jacobian(model, problem.eps, z_tf)
    nu, *_ = np.linalg.lstsq(G.T, lam_tf, rcond=None)
    norm = float(np.linalg.norm(lam_tf))
    miss = float(np.linalg.norm(lam_tf - G.T @ nu)) / norm if norm > 0 else math.inf
    lam4_tf = float(b @ lam_tf)
    alpha = lam_tf / lam4_tf if lam4_tf != 0.0 else lam_tf.copy()
    f_tf = np.asarray(model.f(z_tf, 0.0), dtype=float)
    terminal = float(np.max(np.abs(g_val)))
    return _Terminal(lam_tf, nu, alpha, f_tf, u_tf, terminal, ""), miss


@dataclass(frozen=True)
class _Samples:
    """Dense samples for plots and the per-arc evaluators of ``s_a`` and ``s``."""

    grids: list[np.ndarray]
    t: np.ndarray
    lam: np.ndarray
    H: np.ndarray
    u: np.ndarray
    s: np.ndarray
    s_a: np.ndarray
    s_a_on: Callable[[int, np.ndarray], np.ndarray]
    s_on: Callable[[int, np.ndarray], np.ndarray] | None


def _samples(problem: Problem, arcs: ControlArcs, ext: _Extremal, n_samples: int) -> _Samples:
    """Dense samples, each arc with both ends; more samples on longer arcs."""
    model = problem.model
    nx = int(model.nx)
    b = np.asarray(model.b, dtype=float)
    controls = arcs.controls
    T = arcs.tf - arcs.t0
    grids = []
    for t0, t1, _u in arcs.arcs:
        n = max(8, math.ceil(n_samples * (t1 - t0) / T))
        grids.append(np.linspace(t0, t1, n + 1))
    z_on, lam_on = ext.z_on, ext.lam_on

    def s_a_on(i: int, t: np.ndarray) -> np.ndarray:
        return lam_on(i, t) @ b

    has_energy = hasattr(model, "Ehat") and hasattr(model, "chi")

    def s_on(i: int, t: np.ndarray) -> np.ndarray:
        zz = z_on(i, t)
        m: Any = model  # an Acrobot: has_energy
        return np.asarray(m.Ehat(zz), dtype=float) * np.asarray(m.chi(zz), dtype=float)

    t_all, lam_all, H_all, u_all, s_all = [], [], [], [], []
    for i, grid in enumerate(grids):
        zz = z_on(i, grid)
        ll = lam_on(i, grid)
        u_i = controls[i]
        fz = np.asarray(model.f(zz, 0.0), dtype=float).reshape(-1, nx) + b * u_i
        t_all.append(grid)
        lam_all.append(ll)
        H_all.append(np.einsum("ij,ij->i", ll, fz))
        u_all.append(np.full(grid.size, u_i))
        if has_energy:
            s_all.append(s_on(i, grid))
    lam_s = np.concatenate(lam_all)
    return _Samples(
        grids=grids,
        t=np.concatenate(t_all),
        lam=lam_s,
        H=np.concatenate(H_all),
        u=np.concatenate(u_all),
        s=np.concatenate(s_all) if has_energy else np.zeros(0),
        s_a=lam_s @ b,
        s_a_on=s_a_on,
        s_on=s_on if has_energy else None,
    )


@dataclass(frozen=True)
class _Checks:
    """Hamiltonian, switching function and sign checks."""

    H_ends: np.ndarray
    lam4_max: float
    s_a_zeros: np.ndarray
    s_zeros: np.ndarray
    lam4_sw_n: np.ndarray
    ortho: np.ndarray
    gaps: np.ndarray
    sign_agreement: float


def _switching_checks(
    problem: Problem, arcs: ControlArcs, ext: _Extremal, sw: _Switches, term: _Terminal,
    smp: _Samples, bang_tol: float,
) -> _Checks:  # fmt: skip
    """``H`` at both ends of every arc, ``s_a`` at the switches, Theorem 4, the gaps to the
    zeros of ``s_a`` and the measure of time where ``u = -beta sign(s_a)``."""
    model = problem.model
    beta = float(problem.beta)
    b = np.asarray(model.b, dtype=float)
    alpha = term.alpha
    # H at both ends of every arc, from the integrator's end values (H is constant on an arc,
    # so these are all its values; the dense samples are for plots).
    H_ends = []
    for i, u_i in enumerate(sw.controls):
        for end in (0, 1):
            fz = np.asarray(model.f(ext.z_ends[i, end], 0.0), dtype=float) + b * u_i
            H_ends.append(float(ext.lam_ends[i, end] @ fz))
    lam4_max = float(max(np.max(np.abs(smp.s_a)), np.max(np.abs(ext.lam_ends @ b))))
    s_a_zeros = _zeros(smp.s_a_on, smp.grids)
    s_zeros = _zeros(smp.s_on, smp.grids) if smp.s_on is not None else np.zeros(0)

    lam4_sw = np.array([float(ext.lam_ends[k, 1] @ b) for k in sw.switch_idx])
    lam4_sw_n = lam4_sw / lam4_max if lam4_max > 0 else lam4_sw
    ortho = []
    for k in sw.switch_idx:
        v = ext.impulse[k + 1]
        den = float(np.linalg.norm(alpha) * np.linalg.norm(v))
        ortho.append(float(alpha @ v) / den if den > 0 else float("nan"))
    if s_a_zeros.size:
        gaps = np.array([float(np.min(np.abs(s_a_zeros - t))) for t in sw.switch_times])
    else:
        gaps = np.full(sw.p, np.inf)

    # Measure of the time where u = -beta sign(s_a), exactly between the zeros of s_a.
    agree = 0.0
    for i, (t0, t1, u_i) in enumerate(arcs.arcs):
        cuts = [t0, *[z for z in s_a_zeros if t0 < z < t1], t1]
        for a0, a1 in itertools.pairwise(cuts):
            sgn = float(np.sign(smp.s_a_on(i, np.array([0.5 * (a0 + a1)]))[0]))
            if sgn != 0.0 and abs(u_i + beta * sgn) <= bang_tol * beta:
                agree += a1 - a0
    sign_agreement = agree / (arcs.tf - arcs.t0)
    return _Checks(
        np.array(H_ends), lam4_max, s_a_zeros, s_zeros, lam4_sw_n, np.array(ortho), gaps,
        sign_agreement,
    )  # fmt: skip


def _residuals(sw: _Switches, term: _Terminal, chk: _Checks) -> dict[str, float]:
    """The named normalised residuals whose maximum the tolerance is applied to."""
    return {
        "terminal": term.terminal_residual,
        "H": float(np.max(np.abs(chk.H_ends + 1.0))),
        "switching": float(np.max(np.abs(chk.lam4_sw_n))) if sw.p else 0.0,
        "sign": max(0.0, 1.0 - chk.sign_agreement),
    }


def _costate_comparison(
    arcs: ControlArcs, flow: ArcFlow, lam_tf: np.ndarray, nx: int
) -> tuple[float | None, float | None, float | None]:
    """A direct solution's multiplier costates against the STM costate at its nodes:
    relative difference, best-fitting scale, relative difference after that scaling."""
    costate_rel_diff = costate_scale = costate_rel_diff_scaled = None
    if arcs.lam_nodes is not None and arcs.t_nodes is not None and arcs.lam_nodes.size:
        lam_ocp = np.asarray(arcs.lam_nodes, dtype=float).reshape(-1, nx)
        if lam_ocp.shape[0] == arcs.t_nodes.size:
            lam_ref = np.array([flow.Phi(t) @ lam_tf for t in arcs.t_nodes])
            scale = float(np.max(np.linalg.norm(lam_ref, axis=1)))
            if scale > 0 and np.all(np.isfinite(lam_ocp)):
                diff = float(np.max(np.linalg.norm(lam_ocp - lam_ref, axis=1)))
                costate_rel_diff = diff / scale
                costate_scale = float(np.sum(lam_ocp * lam_ref) / np.sum(lam_ref * lam_ref))
                diff_c = np.max(np.linalg.norm(lam_ocp - costate_scale * lam_ref, axis=1))
                costate_rel_diff_scaled = float(diff_c) / (abs(costate_scale) * scale)
    return costate_rel_diff, costate_scale, costate_rel_diff_scaled


def _verdict(
    arcs: ControlArcs, sw: _Switches, residuals: dict[str, float], tol: float, term: _Terminal
) -> tuple[str, bool, str]:
    """Status, ``satisfied`` and the message of the report."""
    p, on_bound = sw.p, sw.on_bound
    T = arcs.tf - arcs.t0
    if p == 0:
        status = "no_switching"
        note = "no switching: Theorem 4 is vacuous"
    elif not np.all(on_bound):
        status = "not_bang_bang"
        off = float(sum(a[1] - a[0] for a, ok in zip(arcs.arcs, on_bound, strict=True) if not ok))
        note = (
            f"not bang-bang: |u| < beta on {int(np.sum(~on_bound))} arc(s), "
            f"{100 * off / T:.3g} % of the time"
        )
    else:
        status = "ok"
        note = f"bang-bang with {p} switch(es)"
    failed = [f"{k} {v:.3g}" for k, v in residuals.items() if not v <= tol]
    satisfied = not failed
    verdict = "all checks pass" if satisfied else "fails: " + ", ".join(failed)
    message = f"{note}; {verdict} (tol {tol:g})"
    if residuals["terminal"] > tol:
        message += (
            f"; the control does not end on the target: |g(z(tf))| = {term.terminal_residual:.3g}"
        )
    if arcs.note:
        message += f"; {arcs.note}"
    if term.fit_note:
        message += f"; {term.fit_note}"
    return status, satisfied, message


def _costate_stage(
    problem: Problem, arcs: ControlArcs, sw: _Switches, tol: float, rtol: float, atol: float
) -> tuple[_Terminal, _Extremal, str, dict[str, float], tuple[Any, Any, Any]] | PMPReport:
    """The terminal costate and the extremal: segment by segment from a candidate's nodes,
    else one flow; what it was, its extra residuals and the multiplier comparison (one flow
    only). A report when an integration failed or ``lam(tf)`` is undefined."""
    nx = int(problem.model.nx)
    if arcs.nodes is not None:
        seg = propagate_segments(problem, arcs, rtol=rtol, atol=atol)
        if not seg.success:
            return empty_report(problem, arcs, "integration_failed", seg.message, tol)
        term, miss = _terminal_costate(problem, seg.z_ends[-1, 1], seg.lam_ends[-1, 1],
                                       float(sw.controls[-1]))  # fmt: skip
        extra = {"continuity": max(seg.defect_z, seg.defect_lam), "transversality": miss}
        how = f"{seg.segments} segments integrated from the candidate's own nodes"
        return term, _along_segments(seg, nx), how, extra, (None, None, None)
    flow = propagate(problem, arcs, rtol=rtol, atol=atol)
    if not flow.success:
        return empty_report(problem, arcs, "integration_failed", flow.message, tol)
    single = _transversality(problem, arcs, flow, sw, tol)
    if isinstance(single, PMPReport):
        return single
    b = np.asarray(problem.model.b, dtype=float)
    comparison = _costate_comparison(arcs, flow, single.lam_tf, nx)
    return single, _along_flow(flow, single.lam_tf, b), "", {}, comparison


def verify(
    problem: Problem,
    trajectory_or_result: object,
    *,
    tol: float = 1e-6,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    bang_tol: float = 1e-6,
    n_samples: int = 2000,
) -> PMPReport:
    """Check Pontryagin's necessary conditions of minimum time on a piecewise-constant control.

    Parameters
    ----------
    problem : Problem
        Model, ``z0``, ``beta`` and the terminal constraint ``g(z) = 0`` (the surface ``S`` of
        the acrobot, ``z = 0`` for the double integrator).
    trajectory_or_result : object
        A feedback ``Trajectory``, an ``OCPResult``, an ``OptimalResult``, :class:`ControlArcs`
        or a list of ``(t0, t1, u)`` arcs (see :func:`as_arcs`).
    tol : float
        Tolerance on every normalised residual for ``satisfied``.
    rtol, atol : float
        Tolerances of the state and costate integrations (DOP853).
    bang_tol : float
        Relative tolerance (of ``beta``) for "the control is on a bound" and for a switch.
    n_samples : int
        Approximate number of dense samples (spread over the arcs by duration).

    Returns
    -------
    PMPReport
        Degenerate inputs (too short, no switch, not bang-bang, ``u(tf) = 0`` or
        ``chi(z(tf)) = 0``) give a report with a status and message, never an exception.

    Notes
    -----
    With terminal constraint(s) ``g(z(tf)) = 0`` (``m`` of them), transversality gives
    ``lam(tf) = (dg/dz)^T nu``. For ``m = 1`` (the acrobot, ``g = S``) ``H(tf) = -1`` fixes

    ``nu = -1 / (dS/dz . (f(z(tf)) + b u(tf)))``,

    which without damping (``dS/dz . f = dE/dt|_{u=0} = 0``, Remark 3) is
    ``nu = -1/(u(tf) chi(z(tf)))`` and ``lam(tf) = lam4(tf) [alpha, 1]`` with
    ``lam4(tf) = -1/u(tf)`` and ``alpha_i = (dS/dz_i)/(dS/dz4)`` -- the paper's construction;
    ``<f(z(tf)), lam(tf)>`` is reported (``remark3``) so a model with damping shows the
    difference. For ``m > 1`` (e.g. the double integrator's ``z(tf) = 0``, ``m = nx``) ``nu`` is
    the minimum-norm minimiser of the normalised switching conditions ``|s_a(t_si)|`` subject to
    ``H(tf) = -1`` (a least-squares fit; the report's message says how many conditions it
    consumed). Then ``lam(t) = Phi(t, tf) lam(tf)`` (:func:`propagate`),
    ``H(t) = lam^T (f + b u)`` on every arc (constant on each arc; at a switch it jumps by
    ``s_a(t_si) (u+ - u-)``), and the Theorem-4 inner products are
    ``<alpha, Phi(t_si, tf)^T b> = s_a(t_si) / s_a(tf)``, reported as cosines.

    A candidate that carries its nodes (``ControlArcs.nodes``: a multiple-shooting indirect
    answer) is integrated segment by segment from them (:mod:`~acrobot_ocp.pmp.segments`):
    one flow over a long chaotic horizon amplifies round-off beyond any tolerance. The costate
    is then the candidate's, ``nu`` the least-squares multiplier, and ``continuity`` (the
    largest node defect) and ``transversality`` (``|lam(tf) - (dg/dz)^T nu| / |lam(tf)|``)
    join the residuals.
    """
    if not (math.isfinite(tol) and tol > 0.0):
        raise ValueError(f"tol must be a positive finite number, got {tol!r}")
    arcs = as_arcs(problem, trajectory_or_result)
    if not arcs.arcs or arcs.tf - arcs.t0 <= 1e-12 * max(1.0, abs(arcs.tf)):
        msg = (
            f"too short: the control has {len(arcs.arcs)} arc(s) of total length "
            f"{arcs.tf - arcs.t0:.3g} s; nothing to verify"
        )
        return empty_report(problem, arcs, "too_short", msg, tol)
    sw = _switches(arcs, float(problem.beta), bang_tol)
    costate = _costate_stage(problem, arcs, sw, tol, rtol, atol)
    if isinstance(costate, PMPReport):
        return costate
    term, ext, how, extra, (rel_diff, c_scale, rel_diff_scaled) = costate
    b = np.asarray(problem.model.b, dtype=float)
    smp = _samples(problem, arcs, ext, n_samples)
    chk = _switching_checks(problem, arcs, ext, sw, term, smp, bang_tol)
    residuals = _residuals(sw, term, chk) | extra
    status, satisfied, message = _verdict(arcs, sw, residuals, tol, term)
    if how:
        message += f"; {how}"
    return PMPReport(
        lam_tf=term.lam_tf,
        nu=np.asarray(term.nu, dtype=float).reshape(-1),
        alpha=term.alpha,
        H_tf=float(term.lam_tf @ (term.f_tf + b * term.u_tf)),
        H_range=(float(np.min(chk.H_ends)), float(np.max(chk.H_ends))),
        lam4_at_switches=chk.lam4_sw_n,
        lam4_max=chk.lam4_max,
        sign_agreement=float(chk.sign_agreement),
        orthogonality=chk.ortho,
        switch_time_gaps=chk.gaps,
        switch_times=sw.switch_times,
        s_zeros=chk.s_zeros,
        s_a_zeros=chk.s_a_zeros,
        remark3=float(term.f_tf @ term.lam_tf),
        terminal_residual=term.terminal_residual,
        residuals=residuals,
        max_residual=float(max(residuals.values())),
        satisfied=bool(satisfied),
        tol=float(tol),
        status=status,
        message=message,
        source=arcs.source,
        tf=float(arcs.tf),
        n_switches=sw.p,
        u_tf=term.u_tf,
        costate_rel_diff=rel_diff,
        costate_scale=c_scale,
        costate_rel_diff_scaled=rel_diff_scaled,
        t=smp.t,
        lam=smp.lam,
        H=smp.H,
        s_a=smp.s_a,
        s=smp.s,
        u=smp.u,
        problem=problem,
    )
