"""Figures. Every function takes ``ax=`` or ``fig=``, returns the figure and never calls
``show()``; the result objects' ``.plot()`` methods delegate here.
"""

from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

__all__: list[str] = ["plot_hamiltonian", "plot_switching"]


def _figure(
    fig: Figure | None, nrows: int, ncols: int, *, figsize: tuple[float, float]
) -> tuple[Figure, list]:
    """The given figure cleared and filled with a grid of axes, or a new one."""
    if fig is None:
        fig = plt.figure(figsize=figsize)
    else:
        fig.clf()
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, [ax for row in axes for ax in row]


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


# ------------------------------------------------------------------ sweeps (acrobot_ocp.sweep)
_SWEEP_UNITS = {
    "z1": "rad",
    "z2": "rad",
    "z3": "kg m^2/s",
    "z4": "kg m^2/s",
    "beta": "N m",
    "gap_percent": "%",
    "tf_feedback": "s",
    "tf_direct": "s",
    "tf_optimal": "s",
}


def _sweep_columns(data: Any) -> dict[str, np.ndarray]:
    """Columns of a sweep table: a ``SweepResult``, a mapping of columns, or a list of records."""
    if hasattr(data, "columns") and not isinstance(data, dict):
        return dict(data.columns)
    if isinstance(data, dict):
        return {k: np.asarray(v) for k, v in data.items()}
    records = list(data)
    keys = records[0].keys() if records else []
    return {k: np.asarray([r.get(k) for r in records]) for k in keys}


def _sweep_label(name: str) -> str:
    unit = _SWEEP_UNITS.get(name)
    return f"{name} ({unit})" if unit else name


def _sweep_float(cols: dict[str, np.ndarray], name: str) -> np.ndarray:
    if name not in cols:
        raise ValueError(f"the sweep table has no column {name!r}; columns: {sorted(cols)}")
    out = np.full(len(cols[name]), np.nan)
    for i, v in enumerate(cols[name]):
        try:
            out[i] = float(v)
        except (TypeError, ValueError):
            pass
    return out


def plot_gap_heatmap(
    data: Any,
    *,
    x: str = "z1",
    y: str = "z3",
    value: str = "gap_percent",
    ax: Any = None,
    fig: Figure | None = None,
    cmap: str = "viridis",
) -> Figure:
    """Heat map of a sweep column (the optimality gap by default) over two swept quantities.

    Parameters
    ----------
    data : SweepResult, mapping of columns or list of records
        The sweep table.
    x, y : str
        Swept columns on the axes (``z1..z4`` or ``beta``).
    value : str
        Column to colour, e.g. ``"gap_percent"`` = ``100 (tf_feedback - tf_optimal) /
        tf_optimal`` or ``"tf_feedback"``.
    ax, fig : optional
        Axes to draw on, or a figure to clear and fill.

    Notes
    -----
    A full grid is drawn cell by cell (``pcolormesh``, cells centred on the grid values);
    points that share ``(x, y)`` (other quantities also swept) are averaged, ignoring NaN
    (failed points), and the title says so. Scattered points (a random sample) are drawn as
    coloured markers.
    """
    cols = _sweep_columns(data)
    xs, ys, vs = _sweep_float(cols, x), _sweep_float(cols, y), _sweep_float(cols, value)
    if ax is not None:
        fig = ax.figure
    else:
        fig, axes = _figure(fig, 1, 1, figsize=(6.0, 4.8))
        ax = axes[0]
    ux, uy = np.unique(xs), np.unique(ys)
    title = f"{value} over ({x}, {y})"
    if len(ux) * len(uy) <= max(4, 2 * len(xs)) and len(ux) > 1 and len(uy) > 1:
        grid = np.full((len(uy), len(ux)), np.nan)
        counts = np.zeros_like(grid)
        for xi, yi, vi in zip(xs, ys, vs, strict=True):
            if np.isfinite(vi):
                i, j = np.searchsorted(uy, yi), np.searchsorted(ux, xi)
                grid[i, j] = vi if counts[i, j] == 0 else grid[i, j] + vi
                counts[i, j] += 1
        with np.errstate(invalid="ignore", divide="ignore"):
            grid = grid / np.where(counts > 0, counts, np.nan)
        if counts.max(initial=0) > 1:
            title += f" (mean of {int(counts.max())} points per cell)"

        def edges(u: np.ndarray) -> np.ndarray:
            mid = (u[1:] + u[:-1]) / 2
            return np.concatenate([[2 * u[0] - mid[0]], mid, [2 * u[-1] - mid[-1]]])

        mesh = ax.pcolormesh(edges(ux), edges(uy), np.ma.masked_invalid(grid), cmap=cmap)
    else:
        mesh = ax.scatter(xs, ys, c=vs, cmap=cmap, s=36, edgecolors="k", linewidths=0.3)
    bad = int(np.sum(~np.isfinite(vs)))
    if bad:
        title += f"; {bad} point(s) without a value"
    fig.colorbar(mesh, ax=ax, label=_sweep_label(value))
    ax.set_xlabel(_sweep_label(x))
    ax.set_ylabel(_sweep_label(y))
    ax.set_title(title, fontsize="medium")
    return fig


def plot_gap_vs_beta(
    data: Any,
    *,
    value: str = "gap_percent",
    ax: Any = None,
    fig: Figure | None = None,
) -> Figure:
    """A sweep column (the optimality gap by default) against the torque bound ``beta``.

    Every point is a marker; when several points share a ``beta`` the median per ``beta`` is
    drawn as a line (NaN values, failed points, are left out).
    """
    cols = _sweep_columns(data)
    beta, vs = _sweep_float(cols, "beta"), _sweep_float(cols, value)
    if ax is not None:
        fig = ax.figure
    else:
        fig, axes = _figure(fig, 1, 1, figsize=(6.0, 4.0))
        ax = axes[0]
    ok = np.isfinite(vs)
    ax.plot(beta[ok], vs[ok], "o", ms=4, alpha=0.6, label="points")
    ub = np.unique(beta[ok])
    if len(ub) < ok.sum():
        med = [np.median(vs[ok][beta[ok] == b]) for b in ub]
        ax.plot(ub, med, "-", lw=2, color="C3", label="median per beta")
        ax.legend(loc="best", fontsize="small")
    ax.set_xlabel(_sweep_label("beta"))
    ax.set_ylabel(_sweep_label(value))
    ax.set_title(f"{value} vs torque bound ({int(ok.sum())} points)", fontsize="medium")
    ax.grid(True, alpha=0.3)
    return fig


def plot_switch_histogram(
    data: Any,
    *,
    columns: tuple[str, ...] = ("switches_feedback", "switches_optimal"),
    ax: Any = None,
    fig: Figure | None = None,
) -> Figure:
    """Histogram of the switch counts over a sweep (feedback law vs optimal, side by side).

    Columns absent from the table are skipped; integer bins, one per count.
    """
    cols = _sweep_columns(data)
    present = [c for c in columns if c in cols]
    if not present:
        raise ValueError(f"the sweep table has none of the columns {list(columns)}")
    if ax is not None:
        fig = ax.figure
    else:
        fig, axes = _figure(fig, 1, 1, figsize=(6.0, 4.0))
        ax = axes[0]
    values = [_sweep_float(cols, c) for c in present]
    finite = np.concatenate([v[np.isfinite(v)] for v in values])
    lo, hi = (int(finite.min()), int(finite.max())) if finite.size else (0, 1)
    counts = np.arange(lo, hi + 1)
    width = 0.8 / len(present)
    for k, (name, v) in enumerate(zip(present, values, strict=True)):
        freq = [int(np.sum(v == c)) for c in counts]
        ax.bar(counts + (k - (len(present) - 1) / 2) * width, freq, width=width, label=name)
    ax.set_xticks(counts)
    ax.set_xlabel("number of switches")
    ax.set_ylabel("points")
    ax.legend(loc="best", fontsize="small")
    ax.set_title("switch counts", fontsize="medium")
    return fig


__all__ += ["plot_gap_heatmap", "plot_gap_vs_beta", "plot_switch_histogram"]
