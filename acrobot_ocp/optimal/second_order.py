"""Dense samples of an extremal and the second-order sufficient conditions of a bang-bang one.

:func:`dense_trajectory` integrates state and costate forward over the arcs and samples every
integration step (``H`` and the switching function included); :func:`second_order_check`
tests strict bang-bang on those samples and positive definiteness of the reduced Hessian of
the switching-time problem's Lagrangian.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..problem import Problem
from .flow import H_FINE, STAGES, Floats, arc_flow, steps_for, sto_gradient, sto_hessian
from .multiple_shooting import Layout, ms_reduced_hessian
from .result import OptimalTrajectory, SwitchingTimeSolution

__all__ = ["dense_trajectory", "second_order_check"]


def dense_trajectory(
    problem: Problem,
    arc_controls: Floats,
    durations: Floats,
    lam0: Floats,
    *,
    h_max: float = H_FINE,
    stages: int = STAGES,
    refine_factor: int = 1,
) -> OptimalTrajectory:
    """Integrate state and costate forward over the arcs and sample every integration step.

    ``refine_factor`` multiplies the number of steps (denser samples, same accuracy order).
    """
    model = problem.model
    nx = int(model.nx)
    b = np.asarray(model.b, dtype=float)
    x = np.concatenate([np.asarray(problem.z0, dtype=float), np.asarray(lam0, dtype=float)])
    ts, xs, us, idx, arcs = [], [], [], [], []
    t0 = 0.0
    for k, (u, d) in enumerate(zip(arc_controls, durations, strict=True)):
        n = steps_for([d], h_max)[0] * int(refine_factor)
        nodes = np.array(arc_flow(model, n, True, stages, True)(x, d, u)).T
        ts.append(t0 + d * np.arange(n + 1) / n)
        xs.append(np.vstack([x, nodes]))
        us.append(np.full(n + 1, float(u)))
        idx.append(np.full(n + 1, k))
        arcs.append((t0, t0 + float(d), float(u)))
        x = nodes[-1]
        t0 += float(d)
    t = np.concatenate(ts)
    X = np.vstack(xs)
    u_all = np.concatenate(us)
    z, lam = X[:, :nx], X[:, nx:]
    fz = np.array(model.casadi["f"](z.T)).T
    H = np.einsum("ij,ij->i", lam, fz + np.outer(u_all, b))
    return OptimalTrajectory(
        t=t,
        z=z,
        lam=lam,
        u=u_all,
        H=H,
        s_a=lam @ b,
        arc_index=np.concatenate(idx),
        arcs=tuple(arcs),
        switch_times=np.cumsum(np.asarray(durations, dtype=float))[:-1],
        tf=float(t0),
    )


def second_order_check(
    problem: Problem,
    sto: SwitchingTimeSolution,
    traj: OptimalTrajectory,
    *,
    stages: int = STAGES,
    h_hessian: float | None = None,
    eig_tol: float = 1e-9,
    hessian: np.ndarray | None = None,
    ms_nodes: tuple[Layout, np.ndarray] | None = None,
    ms_reduced: tuple[np.ndarray, float, int, int] | None = None,
) -> dict[str, Any]:
    """Sufficient second-order conditions of a bang-bang extremal.

    Parameters
    ----------
    problem : Problem
    sto : SwitchingTimeSolution
        The switching-time solution (durations and multiplier ``nu``).
    traj : OptimalTrajectory
        Dense state/costate of the extremal (checks of the switching function).
    h_hessian : float, optional
        Step bound of the grid of the Hessian (default: the solution's own steps, exact).
    eig_tol : float
        Eigenvalues of the reduced Hessian within ``eig_tol`` (relative to its largest
        magnitude) of zero make the verdict inconclusive.
    hessian : numpy.ndarray, shape (m, m), optional
        That Hessian of the Lagrangian (on the grid ``h_hessian`` selects), when already
        computed.
    ms_nodes : (Layout, numpy.ndarray), optional
        A segment layout and the node states of the optimum, ``(n_nodes, nx)``: the reduced
        Hessian is then that of the multiple-shooting problem
        (:func:`~acrobot_ocp.optimal.multiple_shooting.ms_reduced_hessian`), for a horizon
        over which the durations' Hessian loses its small eigenvalues to round-off.
    ms_reduced : tuple, optional
        What :func:`~acrobot_ocp.optimal.multiple_shooting.ms_reduced_hessian` gives at
        ``ms_nodes``, when already computed.

    Returns
    -------
    dict
        ``verdict`` (``"strict_local_minimum"``, ``"saddle"`` -- a direction of descent in the
        switching times --, ``"not_strict_bang_bang"``, ``"not_extremal"`` or
        ``"inconclusive"``), ``min_eigenvalue`` (``nan`` when the tangent space is ``{0}``),
        ``eigenvalues``, ``tangent_dim``, ``strict_bang_bang``, ``sign_ok`` (``u = -beta
        sign(lam4)`` at every interior sample), ``min_abs_s_a_interior`` (relative to
        ``max |lam4|``), ``lam4_dot_at_switches``, ``message``.

    Notes
    -----
    For a bang-bang control with finitely many switches the sufficient conditions of
    Agrachev, Stefani & Zezza (2002) / Osmolovskii & Maurer (2012) are: (i) strict bang-bang,
    ``lam4(t) != 0`` off the switching times and ``d lam4/dt (t_i) != 0`` with the sign that
    makes ``u = -beta sign(lam4)`` change as the control does; (ii) the Hessian of the
    Lagrangian ``L = sum d_k + nu^T g(z(tf))`` of the induced switching-time problem, reduced
    to the tangent space ``{delta d : (dg/dd) delta d = 0}``, positive definite. Both hold ->
    strict strong local minimum. The tangent space is ``{0}`` when there are as many
    terminal constraints as arcs (the double integrator's two arcs to ``z = 0``); (ii) is then
    empty and holds.
    """
    if ms_nodes is None:
        hessian_part = _reduced_hessian(problem, sto, stages, h_hessian, hessian)
    else:
        if ms_reduced is None:
            ms_reduced = ms_reduced_hessian(
                problem, sto.arc_controls, sto.durations, ms_nodes[1], ms_nodes[0], stages
            )
        eig, scale, rank, dim = ms_reduced
        min_eig = float(eig.min()) if eig.size else math.nan
        hessian_part = {"eig": eig, "min_eig": min_eig, "scale": scale, "rank": rank,
                        "tangent_dim": dim}  # fmt: skip
    eig, min_eig, scale = hessian_part["eig"], hessian_part["min_eig"], hessian_part["scale"]
    bang = _strict_bang_bang(problem, sto, traj)
    sign_ok, sdot_ok = bang["sign_ok"], bang["sdot_ok"]
    m, rank = len(sto.arc_controls), hessian_part["rank"]
    if not sign_ok:
        verdict = "not_extremal"
        msg = "u = -beta sign(lam4) fails on some interior sample: not a Pontryagin extremal"
    elif not sdot_ok:
        verdict = "not_strict_bang_bang"
        msg = "d lam4/dt vanishes or has the wrong sign at a switch"
    elif not eig.size:
        verdict = "strict_local_minimum"
        msg = (
            f"strict bang-bang; tangent space of the terminal constraint is {{0}} "
            f"({m} arcs, rank {rank}): the reduced Hessian condition holds trivially"
        )
    elif min_eig > eig_tol * scale:
        verdict = "strict_local_minimum"
        msg = f"strict bang-bang and reduced Hessian positive definite (min eig {min_eig:.3e})"
    elif min_eig < -eig_tol * scale:
        verdict = "saddle"
        msg = f"reduced Hessian has a negative eigenvalue {min_eig:.3e}: not a local minimum"
    else:
        verdict = "inconclusive"
        msg = f"reduced Hessian singular (min eig {min_eig:.3e}): second order inconclusive"
    return {
        "verdict": verdict,
        "min_eigenvalue": min_eig,
        "eigenvalues": eig.tolist(),
        "tangent_dim": hessian_part["tangent_dim"],
        "strict_bang_bang": sign_ok and sdot_ok,
        "sign_ok": sign_ok,
        "min_abs_s_a_interior": bang["min_abs"],
        "lam4_dot_at_switches": bang["sdots"],
        "hessian_scale": scale,
        "nx": int(problem.model.nx),
        "message": msg,
    }


def _reduced_hessian(
    problem: Problem,
    sto: SwitchingTimeSolution,
    stages: int,
    h_hessian: float | None,
    hessian: np.ndarray | None,
) -> dict[str, Any]:
    """Eigenvalues of the Hessian of the Lagrangian on the tangent space of ``g = 0``, their
    smallest (``nan`` on ``{0}``), the scale of the full Hessian, the rank of ``dg/dd`` and
    the tangent dimension."""
    controls = np.asarray(sto.arc_controls, dtype=float)
    m = controls.size
    # The exact Hessian of the discrete problem that was solved (on the search grid it is off
    # by ~2e-4 relative; the verdict should not rest on that).
    h_steps = sto.steps if h_hessian is None else steps_for(sto.durations, h_hessian)
    if hessian is None:
        Hm = sto_hessian(problem, list(controls), sto.durations, sto.nu, h_steps, stages)
    else:
        Hm = np.asarray(hessian, dtype=float).reshape(m, m)
    A = sto_gradient(problem, list(controls), sto.durations, sto.steps, stages)[1]
    # Tangent space of the terminal constraint: null space of dg/dd by SVD.
    _, sv, vt = np.linalg.svd(A)
    rank = int(np.sum(sv > 1e-10 * max(sv.max(initial=0.0), 1.0)))
    Z = vt[rank:].T
    reduced = Z.T @ Hm @ Z if Z.shape[1] else np.zeros((0, 0))
    eig = np.linalg.eigvalsh(0.5 * (reduced + reduced.T)) if reduced.size else np.zeros(0)
    scale = max(float(np.max(np.abs(np.linalg.eigvalsh(Hm)))) if Hm.size else 1.0, 1e-300)
    min_eig = float(eig.min()) if eig.size else math.nan
    return {
        "eig": eig,
        "min_eig": min_eig,
        "scale": scale,
        "rank": rank,
        "tangent_dim": int(Z.shape[1]),
    }


def _strict_bang_bang(
    problem: Problem, sto: SwitchingTimeSolution, traj: OptimalTrajectory
) -> dict[str, Any]:
    """``sign_ok`` (``u = -beta sign(lam4)`` at every interior sample), ``min_abs`` (smallest
    interior ``|lam4|`` relative to its largest), ``sdots`` (``d lam4/dt`` at the switches)
    and ``sdot_ok`` (each with the sign that makes the control change as it does)."""
    beta = float(problem.beta)
    controls = np.asarray(sto.arc_controls, dtype=float)
    m = controls.size
    # Strict bang-bang on the dense grid: interior samples of each arc, sign and size of lam4.
    s = traj.s_a
    s_max = float(np.max(np.abs(s))) if s.size else 1.0
    interior = np.ones(s.size, dtype=bool)
    starts = np.r_[0, np.nonzero(np.diff(traj.arc_index))[0] + 1]
    ends = np.r_[starts[1:] - 1, s.size - 1]
    interior[starts[1:]] = False  # the first sample of every arc after the first is a switch
    interior[ends[:-1]] = False  # the last sample of every arc before the last is a switch
    want = -np.sign(traj.u)
    sign_ok = bool(np.all(np.sign(s[interior]) == want[interior]))
    min_abs = float(np.min(np.abs(s[interior]))) / s_max if interior.any() else math.nan
    # d lam4/dt = -(df/dz^T lam)_4 = -(b^T J^T lam) at the switches.
    b = np.asarray(problem.model.b, dtype=float)
    sdots = []
    for i in starts[1:]:
        J = np.array(problem.model.casadi["jac_f"](traj.z[i]))
        sdots.append(float(-b @ J.T @ traj.lam[i]))
    sdots_arr = np.asarray(sdots)
    # After switch i the control is u_{i+1} = -beta sign(lam4): lam4 must grow towards -u/beta.
    after = controls[1:] / beta if m > 1 else np.zeros(0)
    sdot_ok = bool(np.all(-after * sdots_arr > 0.0)) if m > 1 else True
    return {
        "sign_ok": sign_ok,
        "sdot_ok": sdot_ok,
        "min_abs": min_abs,
        "sdots": sdots_arr.tolist(),
    }
