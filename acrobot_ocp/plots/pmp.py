"""Figures of a Pontryagin check (:mod:`acrobot_ocp.pmp`): switching functions, Hamiltonian."""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ._base import _figure

__all__ = ["plot_hamiltonian", "plot_switching"]


# ------------------------------------------------------------------------- PMP (acrobot_ocp.pmp)
def _pmp_axes(ax: Any, fig: Figure | None, figsize: tuple[float, float]) -> tuple[Figure, Any]:
    """The given axes, or the first axes of ``fig`` (cleared) or of a new figure."""
    if ax is not None:
        return ax.figure, ax
    fig, axes = _figure(fig, 1, 1, figsize=figsize)
    return fig, axes[0]


def plot_switching(report: Any, ax: Any = None, fig: Figure | None = None) -> Figure:
    """The paper's comparison: ``s(t) = Ehat chi`` and ``s_a(t) = lam4(t)`` on one axis.

    Parameters
    ----------
    report : PMPReport
        From :func:`acrobot_ocp.pmp.verify` (its dense samples ``t``, ``s``, ``s_a``).
    ax : matplotlib.axes.Axes, optional
        Axes to draw on; otherwise ``fig`` (cleared) or a new figure.
    fig : matplotlib.figure.Figure, optional

    Notes
    -----
    Both curves are normalised by their maximum modulus (``s`` is in J rad/s, ``s_a`` in s/(N m)
    after ``H = -1``), so only their zeros and signs are compared; switching times of the control
    are marked on the time axis and the zeros of ``s_a`` with crosses. ``s`` is drawn only for a
    model with an energy (the acrobot).
    """
    fig, ax = _pmp_axes(ax, fig, (8.0, 3.5))
    t = np.asarray(report.t)
    s_a = np.asarray(report.s_a)
    if t.size:
        if np.size(report.s):
            s = np.asarray(report.s)
            smax = float(np.max(np.abs(s))) or 1.0
            ax.plot(t, s / smax, color="C0", label=r"$s = \hat E \chi$ (normalised)")
        amax = float(np.max(np.abs(s_a))) or 1.0
        ax.plot(t, s_a / amax, color="C3", label=r"$s_a = \lambda_4$ (normalised)")
        zeros = np.asarray(report.s_a_zeros)
        if zeros.size:
            ax.plot(zeros, np.zeros_like(zeros), "x", color="C3", label=r"zeros of $s_a$")
    sw = np.asarray(report.switch_times)
    if sw.size:
        ax.plot(sw, np.zeros_like(sw), "o", mfc="none", color="k", label="switches of u")
        for ts in sw:
            ax.axvline(ts, color="k", lw=0.5, alpha=0.3)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("switching functions")
    ax.set_title(f"{report.source}: {report.n_switches} switches, tf = {report.tf:.6g} s")
    if ax.get_legend_handles_labels()[0]:  # nothing to label on an empty (degenerate) report
        ax.legend(loc="best", fontsize="small")
    return fig


def plot_hamiltonian(report: Any, ax: Any = None, fig: Figure | None = None) -> Figure:
    """``H(t) = lam^T (f + b u)`` along the verified control, with the extremal value ``-1``.

    Parameters
    ----------
    report : PMPReport
    ax : matplotlib.axes.Axes, optional
    fig : matplotlib.figure.Figure, optional

    Notes
    -----
    On a time-optimal extremal ``H = -1`` everywhere; along any constant-control arc ``H`` is
    constant, and at a switch it jumps by ``lam4(t_si) (u+ - u-)``.
    """
    fig, ax = _pmp_axes(ax, fig, (8.0, 3.0))
    if np.size(report.t):
        ax.plot(report.t, report.H, color="C2", label="H(t)")
    ax.axhline(-1.0, color="k", ls="--", lw=0.8, label="H = -1")
    # An extremal's H is -1 to rounding: show it on a readable scale, not as an offset.
    ax.ticklabel_format(axis="y", useOffset=False)
    if np.size(report.H) and float(np.max(np.abs(np.asarray(report.H) + 1.0))) < 0.05:
        ax.set_ylim(-1.1, -0.9)
    for ts in np.asarray(report.switch_times):
        ax.axvline(ts, color="k", lw=0.5, alpha=0.3)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("H")
    verdict = "satisfied" if report.satisfied else "not satisfied"
    ax.set_title(f"Hamiltonian: PMP {verdict} (max residual {report.max_residual:.3g})")
    ax.legend(loc="best", fontsize="small")
    return fig
