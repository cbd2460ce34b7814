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

__all__ = ["verify"]


def _zeros(
    flow: ArcFlow, values: Callable[[int, np.ndarray], np.ndarray], grids: list[np.ndarray]
) -> np.ndarray:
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


def _samples(
    problem: Problem, arcs: ControlArcs, flow: ArcFlow, lam_tf: np.ndarray, n_samples: int
) -> _Samples:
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

    def z_on(i: int, t: np.ndarray) -> np.ndarray:
        return np.asarray(flow.state[i](t), dtype=float).T.reshape(-1, nx)

    def lam_on(i: int, t: np.ndarray) -> np.ndarray:
        phi = np.asarray(flow.stm[i](t), dtype=float).T.reshape(-1, nx, nx)
        return phi @ lam_tf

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
    problem: Problem, arcs: ControlArcs, flow: ArcFlow, sw: _Switches, term: _Terminal,
    smp: _Samples, bang_tol: float,
) -> _Checks:  # fmt: skip
    """``H`` at both ends of every arc, ``s_a`` at the switches, Theorem 4, the gaps to the
    zeros of ``s_a`` and the measure of time where ``u = -beta sign(s_a)``."""
    model = problem.model
    beta = float(problem.beta)
    b = np.asarray(model.b, dtype=float)
    lam_tf, alpha = term.lam_tf, term.alpha
    # H at both ends of every arc, from the integrator's end values (H is constant on an arc,
    # so these are all its values; the dense samples are for plots).
    lam_nodes = flow.phi_nodes @ lam_tf
    H_ends = []
    for i, u_i in enumerate(sw.controls):
        for j in (i, i + 1):
            fz = np.asarray(model.f(flow.z_nodes[j], 0.0), dtype=float) + b * u_i
            H_ends.append(float(lam_nodes[j] @ fz))
    lam4_max = float(max(np.max(np.abs(smp.s_a)), np.max(np.abs(lam_nodes @ b))))
    s_a_zeros = _zeros(flow, smp.s_a_on, smp.grids)
    s_zeros = _zeros(flow, smp.s_on, smp.grids) if smp.s_on is not None else np.zeros(0)

    lam4_sw = np.array([float(lam_nodes[k + 1] @ b) for k in sw.switch_idx])
    lam4_sw_n = lam4_sw / lam4_max if lam4_max > 0 else lam4_sw
    ortho = []
    for k in sw.switch_idx:
        v = flow.phi_nodes[k + 1].T @ b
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
    """
    if not (math.isfinite(tol) and tol > 0.0):
        raise ValueError(f"tol must be a positive finite number, got {tol!r}")
    arcs = as_arcs(problem, trajectory_or_result)
    nx = int(problem.model.nx)
    if not arcs.arcs or arcs.tf - arcs.t0 <= 1e-12 * max(1.0, abs(arcs.tf)):
        msg = (
            f"too short: the control has {len(arcs.arcs)} arc(s) of total length "
            f"{arcs.tf - arcs.t0:.3g} s; nothing to verify"
        )
        return empty_report(problem, arcs, "too_short", msg, tol)
    flow = propagate(problem, arcs, rtol=rtol, atol=atol)
    if not flow.success:
        return empty_report(problem, arcs, "integration_failed", flow.message, tol)
    sw = _switches(arcs, float(problem.beta), bang_tol)
    term = _transversality(problem, arcs, flow, sw, tol)
    if isinstance(term, PMPReport):
        return term
    smp = _samples(problem, arcs, flow, term.lam_tf, n_samples)
    chk = _switching_checks(problem, arcs, flow, sw, term, smp, bang_tol)
    residuals = _residuals(sw, term, chk)
    rel_diff, c_scale, rel_diff_scaled = _costate_comparison(arcs, flow, term.lam_tf, nx)
    status, satisfied, message = _verdict(arcs, sw, residuals, tol, term)
    b = np.asarray(problem.model.b, dtype=float)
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
