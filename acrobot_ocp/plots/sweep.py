"""Figures of a sweep table (:mod:`acrobot_ocp.sweep`) and of a field of extremals."""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ._base import _figure

__all__ = ["plot_extremal_field", "plot_gap_heatmap", "plot_gap_vs_beta", "plot_switch_histogram"]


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


#: Readable names of the sweep table's columns, for axis labels and titles.
_SWEEP_NAMES = {
    "beta": r"torque bound $\beta$",
    "gap_percent": "optimality gap of the energy law",
    "tf_feedback": "feedback swing-up time",
    "tf_direct": "direct solution time",
    "tf_optimal": "time-optimal swing-up time",
    "switches_feedback": "switches of the energy law",
    "switches_optimal": "switches of the optimal control",
    "pmp_feedback_residual": "PMP violation of the energy law",
    "pmp_optimal_residual": "PMP residual of the optimum",
}


def _sweep_name(name: str) -> str:
    return _SWEEP_NAMES.get(name, name)


def _sweep_label(name: str) -> str:
    unit = _SWEEP_UNITS.get(name)
    text = _sweep_name(name)
    return f"{text} ({unit})" if unit else text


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


def _sweep_values(cols: dict[str, np.ndarray], value: str) -> np.ndarray:
    """The column to draw, NaN where a point has no value: for the gap also where the
    optimal status is not ``"optimal"`` (a table written before gaps were withheld)."""
    vs = _sweep_float(cols, value)
    if value == "gap_percent" and "optimal_status" in cols:
        vs[np.asarray(cols["optimal_status"], dtype=object) != "optimal"] = np.nan
    return vs


def _missing_text(value: str) -> str:
    """What a grey mark means."""
    return "no verified optimum" if value == "gap_percent" else "no value"


#: Style of the points (or cells) without a value: grey, hatched.
_MISSING: dict[str, Any] = {
    "facecolor": "0.85",
    "edgecolor": "0.45",
    "hatch": "///",
    "linewidth": 0.0,
}


def _grey_cells(ax: Any, ux: np.ndarray, uy: np.ndarray, empty: np.ndarray) -> int:
    """Hatched grey rectangles on the grid cells that hold points but no value."""
    from matplotlib.patches import Rectangle

    ex, ey = _edges(ux), _edges(uy)
    for i, j in zip(*np.nonzero(empty), strict=True):
        ax.add_patch(Rectangle((ex[j], ey[i]), ex[j + 1] - ex[j], ey[i + 1] - ey[i], **_MISSING))
    return int(empty.sum())


def _edges(u: np.ndarray) -> np.ndarray:
    """Cell edges of grid values (cells centred on them)."""
    mid = (u[1:] + u[:-1]) / 2
    return np.concatenate([[2 * u[0] - mid[0]], mid, [2 * u[-1] - mid[-1]]])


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
    coloured markers. Points without a value -- for the gap, every point whose optimal status
    is not ``"optimal"`` -- are never coloured: grey hatched cells, or grey crosses, with a
    legend entry and the colorbar label saying so.
    """
    cols = _sweep_columns(data)
    xs, ys, vs = _sweep_float(cols, x), _sweep_float(cols, y), _sweep_values(cols, value)
    if ax is not None:
        fig = ax.figure
    else:
        fig, axes = _figure(fig, 1, 1, figsize=(6.0, 4.8))
        ax = axes[0]
    ux, uy = np.unique(xs), np.unique(ys)
    title = f"{_sweep_name(value)} over ({x}, {y})"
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
        mesh = ax.pcolormesh(_edges(ux), _edges(uy), np.ma.masked_invalid(grid), cmap=cmap)
        held = np.zeros_like(grid, dtype=bool)
        held[np.searchsorted(uy, ys), np.searchsorted(ux, xs)] = True
        n_grey = _grey_cells(ax, ux, uy, held & (counts == 0))
        grey = (f"{n_grey} cell(s)", _MISSING) if n_grey else None
    else:
        ok = np.isfinite(vs)
        mesh = ax.scatter(xs[ok], ys[ok], c=vs[ok], cmap=cmap, s=36, edgecolors="k",
                          linewidths=0.3)  # fmt: skip
        if not ok.all():
            mesh.set_clim(*(np.nanmin(vs), np.nanmax(vs)) if ok.any() else (0.0, 1.0))
            ax.scatter(xs[~ok], ys[~ok], marker="x", s=30, color="0.45", linewidths=1.0,
                       label=f"{_missing_text(value)} ({int((~ok).sum())} points)")  # fmt: skip
        grey = None
    bad = int(np.sum(~np.isfinite(vs)))
    label = _sweep_label(value)
    if bad:
        title += f"; {bad} point(s) without a value"
        label += f"; grey: {_missing_text(value)}"
        _missing_legend(ax, value, grey)
    fig.colorbar(mesh, ax=ax, label=label)
    ax.set_xlabel(_sweep_label(x))
    ax.set_ylabel(_sweep_label(y))
    ax.set_title(title, fontsize="medium")
    return fig


def _missing_legend(ax: Any, value: str, patch: tuple[str, dict[str, Any]] | None) -> None:
    """The legend of the grey marks (a patch for grey cells, the crosses' own entry else)."""
    handles, labels = ax.get_legend_handles_labels()
    if patch is not None:
        from matplotlib.patches import Patch

        handles.append(Patch(**patch[1]))
        labels.append(f"{_missing_text(value)} ({patch[0]})")
    if handles:
        ax.legend(handles, labels, loc="best", fontsize="small")


def plot_gap_vs_beta(
    data: Any,
    *,
    value: str = "gap_percent",
    ax: Any = None,
    fig: Figure | None = None,
) -> Figure:
    """A sweep column (the optimality gap by default) against the torque bound ``beta``.

    Every point is a marker; when several points share a ``beta`` the median per ``beta`` is
    drawn as a line. Points without a value (failed points; for the gap, every point whose
    optimal status is not ``"optimal"``) are left out of both and marked by grey crosses along
    the bottom edge, with a legend entry.
    """
    cols = _sweep_columns(data)
    beta, vs = _sweep_float(cols, "beta"), _sweep_values(cols, value)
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
    if not ok.all():
        ax.plot(beta[~ok], np.full(int((~ok).sum()), 0.03), "x", color="0.45",
                transform=ax.get_xaxis_transform(),
                label=f"{_missing_text(value)} ({int((~ok).sum())} points)")  # fmt: skip
    if len(ub) < ok.sum() or not ok.all():
        ax.legend(loc="best", fontsize="small")
    ax.set_xlabel(_sweep_label("beta"))
    ax.set_ylabel(_sweep_label(value))
    title = f"{_sweep_name(value)} vs torque bound ({int(ok.sum())} points)"
    ax.set_title(title, fontsize="medium")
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
        offset = (k - (len(present) - 1) / 2) * width
        ax.bar(counts + offset, freq, width=width, label=_sweep_name(name))
    ax.set_xticks(counts)
    ax.set_xlabel("number of switches")
    ax.set_ylabel("points")
    ax.legend(loc="best", fontsize="small")
    ax.set_title("switch counts", fontsize="medium")
    return fig


# ------------------------------------------------------------------ field of extremals
def plot_extremal_field(
    field: Any, *, starts: int = 4, ax: Any = None, fig: Figure | None = None
) -> Figure:
    """First hitting times of a field of extremals, earliest first, its ``starts`` marked.

    ``field`` is an :class:`~acrobot_ocp.extremals.ExtremalField`; the curve is the sorted
    finite ``t_hit`` (the extremals that reached the surface), the markers the earliest
    distinct extremals (:meth:`~acrobot_ocp.extremals.ExtremalField.starts`).
    """
    if ax is not None:
        fig = ax.figure
    else:
        fig, axes = _figure(fig, 1, 1, figsize=(6.0, 4.0))
        ax = axes[0]
    hits = np.sort(field.t_hit[np.isfinite(field.t_hit)])
    ax.plot(np.arange(1, hits.size + 1), hits, lw=1.0, label="extremals that reach g = 0")
    chosen = field.starts(starts)
    if chosen:
        rank = [int(np.searchsorted(hits, t)) + 1 for t, _, _ in chosen]
        ax.plot(rank, [t for t, _, _ in chosen], "o", label="distinct starts")
    ax.set_xscale("log")
    ax.set_xlabel("rank")
    ax.set_ylabel("first hitting time, s")
    ax.legend(loc="best", fontsize="small")
    title = f"field of {field.t_hit.size} extremals ({field.reached} reach g = 0)"
    ax.set_title(title, fontsize="medium")
    return fig
