"""Figures of the solutions: the comparison of one case, a direct solution, the optimum."""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ._base import _figure

__all__ = ["plot_comparison", "plot_ocp", "plot_optimal"]


# ---------------------------------------------------------- feedback vs optimal comparison
def _normalised(values: np.ndarray) -> np.ndarray:
    scale = np.max(np.abs(values)) if values.size else 0.0
    return values / scale if scale > 0 else values


def _switch_lines(ax: Any, times: Any, label: str, **style: Any) -> None:
    """Vertical lines at switching times, labelled once for the legend."""
    for k, t in enumerate(np.asarray(times)):
        ax.axvline(t, label=label if k == 0 else None, **style)


def _comparison_states(axes: list, case: Any) -> None:
    """Angles and momenta of the three solutions (direct at its nodes)."""
    fb, direct, opt = case.feedback, case.direct, case.optimal.trajectory
    for ax, comps, name in ((axes[0], (0, 1), "z"), (axes[1], (2, 3), "p")):
        for i, style in zip(comps, ("-", "--"), strict=True):
            k = i + 1 if name == "z" else i - 1
            ax.plot(fb.t, fb.z[:, i], "C0" + style, label=f"feedback ${name}_{k}$")
            if direct is not None:
                ax.plot(direct.t_nodes, direct.z_nodes[:, i], "C2" + style, lw=0.9,
                        label=f"direct ${name}_{k}$")  # fmt: skip
            if opt is not None:
                ax.plot(opt.t, opt.z[:, i], "C3" + style, label=f"optimal ${name}_{k}$")
    axes[0].set(ylabel="angle (rad)", title="joint angles")
    axes[1].set(ylabel="momentum (kg m$^2$/s)", title="momenta")


def plot_comparison(case: Any, fig: Figure | None = None) -> Figure:
    """Feedback law vs direct solution vs time-optimal solution of one problem.

    ``case`` is a ``CaseComparison``. Panels: joint angles, momenta, torques (the direct
    control piecewise constant on its grid), and the switching functions: the energy law's
    ``s = Ehat chi`` with the costate ``s_a = lam4`` integrated along it, and the optimal
    ``s_a``, each normalised by its maximum, with the switching times marked. A fallback
    result (no dense trajectory, no costate) is drawn as its control only, and the torque
    panel says why there is no gap.
    """
    fig, axes = _figure(fig, 2, 2, figsize=(11.0, 7.5))
    fb, direct, opt = case.feedback, case.direct, case.optimal.trajectory
    _comparison_states(axes, case)
    ax = axes[2]
    ax.step(fb.t, fb.u, "C0", where="post", label=f"feedback, tf = {fb.tf:.4f} s")
    if direct is not None:
        ax.stairs(direct.u, direct.t_nodes, baseline=None, color="C2", lw=0.9,
                  label=f"direct, tf = {direct.tf:.4f} s")  # fmt: skip
    result = case.optimal
    label = f"{result.status}, tf = {result.tf:.4f} s"
    if opt is not None:
        ax.plot(opt.t, opt.u, "C3", label=label)
    elif result.arc_controls:
        edges = np.concatenate([[0.0], result.switch_times, [result.tf]])
        ax.stairs(result.arc_controls, edges, baseline=None, color="C3", label=label)
    gap = case.gap_percent
    why = f"gap {gap:.2f} %" if np.isfinite(gap) else f"no gap: optimal status {result.status}"
    ax.set(ylabel="u (N m)", title=f"torque ({why})")
    ax = axes[3]
    pmp = case.feedback_pmp
    if pmp is not None and pmp.t.size:
        if pmp.s.size:
            ax.plot(pmp.t, _normalised(pmp.s), "C0", label=r"feedback $s = \hat E \chi$")
        ax.plot(pmp.t, _normalised(pmp.s_a), "C0--", label=r"feedback $s_a = \lambda_4$")
    if opt is not None:
        ax.plot(opt.t, _normalised(opt.s_a), "C3", label=r"optimal $s_a = \lambda_4$")
    _switch_lines(ax, fb.switch_times, "feedback switches", color="C0", lw=0.6, alpha=0.5)
    _switch_lines(ax, case.optimal.switch_times, "optimal switches", color="C3", lw=0.6, ls=":")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(ylabel="normalised", title="switching functions")
    for ax in axes:
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"{case.problem.name}: feedback vs direct vs time-optimal")
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------ direct OCP
def _ocp_reference(reference: Any) -> tuple[Any, Any, Any]:
    """Dense samples ``(t, z, u)`` of a feedback reference (``None``s without one)."""
    if reference is None:
        return None, None, None
    ref = reference.energy_phase() if hasattr(reference, "energy_phase") else reference
    ref_t = np.linspace(0.0, float(ref.tf), 2000)
    ref_z = ref.sample(ref_t) if hasattr(ref, "sample") else None
    ref_u = ref.control(ref_t) if hasattr(ref, "control") else None
    return ref_t, ref_z, ref_u


def _ocp_target(ax: Any, result: Any) -> None:
    """The distance to the target, ``S(z)`` at the nodes (0 at ``tf``), in the spare panel."""
    problem = result.problem
    s = np.array([float(problem.S(z)) for z in result.z_nodes])
    ax.plot(result.t_nodes, s, ".-", ms=3, lw=1.2, color="C4", label="direct")
    ax.axhline(0.0, color="k", lw=0.8, ls="--", label="target S = 0")
    ax.set_ylabel(r"$S(z) = \hat E + \epsilon$ (J)" if problem.model.nx == 4 else "S(z)")


def plot_ocp(result: Any, fig: Figure | None = None, reference: Any = None) -> Figure:
    """States and control of a direct solution (:class:`~acrobot_ocp.ocp.OCPResult`).

    One panel per state component at the nodes, the control as the zero-order hold it is
    (piecewise constant on the grid, no ramps to zero at the ends) with the bounds ``±beta``,
    and the distance to the target ``S(z)`` at the nodes. ``reference`` (a feedback
    ``Trajectory``) is overlaid dashed, with its final time marked, so the two swing-ups can
    be compared on one time axis.
    """
    nx = result.z_nodes.shape[1]
    ncols = 2
    nrows = (nx + 2 + ncols - 1) // ncols
    fig, axes = _figure(fig, nrows, ncols, figsize=(11.0, 2.6 * nrows + 0.6))
    labels = (
        [r"$z_1 = q_1 - \pi/2$ (rad)", r"$z_2 = q_2$ (rad)", r"$p_1$ (kg m$^2$/s)",
         r"$p_2$ (kg m$^2$/s)"]
        if nx == 4
        else [f"$z_{i + 1}$" for i in range(nx)]
    )  # fmt: skip
    ref_t, ref_z, ref_u = _ocp_reference(reference)
    for i in range(nx):
        ax = axes[i]
        ax.plot(result.t_nodes, result.z_nodes[:, i], ".-", ms=3, lw=1.2, label="direct")
        if ref_z is not None:
            ax.plot(ref_t, ref_z[:, i], "--", color="0.4", lw=1.0, label="feedback")
        ax.set_ylabel(labels[i])
    ax_u = axes[nx]
    beta = result.problem.beta
    ax_u.stairs(result.u, result.t_nodes, baseline=None, color="C3", lw=1.4, label="direct")
    if ref_u is not None:
        ax_u.plot(ref_t, ref_u, "--", color="0.4", lw=1.0, label="feedback")
    for sign in (-1.0, 1.0):
        ax_u.axhline(sign * beta, color="0.6", lw=0.8, ls=":")
    ax_u.set_ylabel(r"torque $u$ (N m)")
    _ocp_target(axes[nx + 1], result)
    for ax in axes[: nx + 2]:
        ax.axvline(result.tf, color="C0", lw=0.7, ls="--")
        if ref_t is not None:
            ax.axvline(ref_t[-1], color="0.4", lw=0.7, ls=":")
        ax.grid(alpha=0.3)
        ax.set_xlabel("t (s)")
    axes[0].legend(loc="best", fontsize=8)
    axes[nx + 1].legend(loc="best", fontsize=8)
    for ax in axes[nx + 2 :]:
        ax.set_visible(False)
    gap = ""
    if ref_t is not None and ref_t[-1] > 0:
        pct = 100.0 * (ref_t[-1] - result.tf) / ref_t[-1]
        gap = f", feedback {ref_t[-1]:.4f} s ({pct:.2f} % faster)"
    fig.suptitle(
        f"{result.problem.name}: direct N = {result.N}, tf = {result.tf:.6f} s{gap}, "
        f"{result.switch_count} switches, {result.status}"
    )
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------- refined optimal solution
def plot_optimal(result: Any, fig: Figure | None = None) -> Figure:
    """States, control, switching function ``s_a`` and ``H + 1`` of an ``OptimalResult``."""
    fig, axes = _figure(fig, 2, 2, figsize=(11.0, 6.5))
    traj = result.trajectory
    if traj is None:
        axes[0].text(0.5, 0.5, f"no trajectory ({result.status})", ha="center")
        return fig
    for i in range(traj.z.shape[1]):
        axes[0].plot(traj.t, traj.z[:, i], label=f"$z_{i + 1}$")
    axes[0].set(xlabel="t (s)", title=f"state, tf = {result.tf:.10g} s")
    axes[1].plot(traj.t, traj.u, "C3")
    axes[1].set(xlabel="t (s)", ylabel="u", title=f"control {result.signature}")
    axes[2].plot(traj.t, traj.s_a, "C2", label=r"$s_a = b^T \lambda$")
    axes[2].axhline(0.0, color="k", lw=0.5)
    axes[2].set(xlabel="t (s)", title="switching function")
    axes[3].plot(traj.t, traj.H + 1.0, "C4", label="H + 1")
    axes[3].set(xlabel="t (s)", title="Hamiltonian (H = -1 on an extremal)")
    for ax in axes:
        for t in result.switch_times:
            ax.axvline(t, color="k", lw=0.6, ls=":")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"time-optimal solution: {result.status}, second order "
                 f"{result.second_order.get('verdict')}")  # fmt: skip
    fig.tight_layout()
    return fig
