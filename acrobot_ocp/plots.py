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


__all__ += ["plot_extremal_field"]


# ------------------------------------------------------------------ feedback trajectories
def _trajectory_grid(traj: Any, n: int = 4000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Uniform dense samples of a trajectory plus every event time (for smooth curves)."""
    ts = np.union1d(np.linspace(0.0, traj.t_end, n), [e.t for e in traj.events])
    ts = ts[(ts >= 0.0) & (ts <= traj.t_end)]
    zs = traj.sample(ts)
    return ts, zs, traj.control(ts)


def plot_trajectory(traj: Any, fig: Figure | None = None) -> Figure:
    """Fig. 2-style figure of a feedback :class:`~acrobot_ocp.simulate.Trajectory`.

    Six panels over time: joint angles ``z1 = q1 - pi/2`` and ``z2 = q2`` (rad), torque ``u``
    (N m), momenta ``p1, p2`` (kg m^2/s), energy ``E`` with the target ``E_uu - eps`` and
    ``E_uu`` (J), the Lyapunov function ``V2 = Ehat^2 / 2`` (J^2) and the switching function
    ``s = Ehat chi`` (J rad/s) with the located switches. The coast and balance phases are
    shaded; the end of the energy phase ``tf`` is a dashed line.
    """
    fig, axes = _figure(fig, 3, 2, figsize=(11.0, 8.5))
    problem = traj.problem
    model = problem.model
    ts, zs, us = _trajectory_grid(traj)
    Ehat = np.asarray(model.Ehat(zs))
    chi = np.asarray(model.chi(zs))
    ax_q, ax_u, ax_p, ax_e, ax_v, ax_s = axes
    ax_q.plot(ts, zs[:, 0], label=r"$z_1 = q_1 - \pi/2$")
    ax_q.plot(ts, zs[:, 1], label=r"$z_2 = q_2$")
    ax_q.set_ylabel("angle (rad)")
    ax_u.plot(ts, us, color="C3", drawstyle="steps-post")
    ax_u.axhline(problem.beta, color="0.6", lw=0.8, ls=":")
    ax_u.axhline(-problem.beta, color="0.6", lw=0.8, ls=":")
    ax_u.set_ylabel(r"torque $u$ (N m)")
    ax_p.plot(ts, zs[:, 2], label="$p_1$")
    ax_p.plot(ts, zs[:, 3], label="$p_2$")
    ax_p.set_ylabel(r"momentum (kg m$^2$/s)")
    ax_e.plot(ts, Ehat + model.E_uu, color="C2", label="$E$")
    ax_e.axhline(model.E_uu - problem.eps, color="k", lw=0.8, ls="--", label=r"$E_{uu}-\epsilon$")
    ax_e.axhline(model.E_uu, color="0.5", lw=0.8, ls=":", label="$E_{uu}$")
    ax_e.set_ylabel("energy (J)")
    ax_v.plot(ts, Ehat**2 / 2, color="C4")
    ax_v.set_ylabel(r"$V_2 = \hat E^2/2$ (J$^2$)")
    ax_v.set_yscale("symlog", linthresh=max(problem.eps**2 / 2, 1e-12))
    energy_phase = ts <= (traj.tf if np.isfinite(traj.tf) else traj.t_end)
    ax_s.plot(ts[energy_phase], (Ehat * chi)[energy_phase], color="C1")
    if traj.switch_times.size:
        ax_s.plot(traj.switch_times, np.zeros(traj.switch_times.size), "kx", label="switches")
        ax_s.legend(loc="best", fontsize=8)
    ax_s.axhline(0.0, color="0.6", lw=0.8)
    ax_s.set_ylabel(r"$s = \hat E\,\chi$")
    for ax in (ax_q, ax_p, ax_e):
        ax.legend(loc="best", fontsize=8)
    coast, catch = traj.phase_times.get("coast"), traj.phase_times.get("balance")
    for ax in axes:
        if coast is not None:
            ax.axvspan(coast, catch if catch is not None else traj.t_end, color="0.9", lw=0)
        if catch is not None:
            ax.axvspan(catch, traj.t_end, color="#dfeedd", lw=0)
        if np.isfinite(traj.tf):
            ax.axvline(traj.tf, color="k", lw=0.7, ls="--")
        ax.set_xlim(0.0, traj.t_end)
        ax.grid(alpha=0.3)
    for ax in axes[-2:]:
        ax.set_xlabel("t (s)")
    tf_text = f"tf = {traj.tf:.4f} s" if np.isfinite(traj.tf) else f"({traj.reason})"
    fig.suptitle(
        f"{problem.name}: energy law, beta = {problem.beta:g} N m, eps = {problem.eps:g} J, "
        f"{tf_text}, {traj.n_switches} switches"
    )
    fig.tight_layout()
    return fig


def animate(
    traj: Any,
    path: str | Any,
    *,
    fps: int = 25,
    speed: float = 1.0,
    t_max: float | None = None,
    dpi: int = 80,
) -> Any:
    """GIF of the two links moving along a trajectory (matplotlib's Pillow writer).

    Parameters
    ----------
    traj : Trajectory
        The simulated trajectory.
    path : str or Path
        Output ``.gif`` file (its folder is created).
    fps : int
        Frames per second of the GIF.
    speed : float
        Simulated seconds per second of animation.
    t_max : float, optional
        Animate only ``[0, t_max]`` (default: the whole trajectory).
    dpi : int
        Resolution.

    Returns
    -------
    Path
        The file written.

    Notes
    -----
    Elbow at ``l1 (cos q1, sin q1)``, tip at the elbow plus ``l2 (cos(q1 + q2), sin(q1 + q2))``
    with ``q1 = z1 + pi/2`` measured from the horizontal (``z1 = 0`` points up).
    """
    from pathlib import Path

    from matplotlib.animation import FuncAnimation, PillowWriter

    if fps <= 0 or not speed > 0:
        raise ValueError(f"fps and speed must be positive, got fps={fps!r}, speed={speed!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    params = traj.problem.model.params
    l1, l2 = params.l1, params.l2
    t_end = traj.t_end if t_max is None else min(float(t_max), traj.t_end)
    n_frames = max(2, round(t_end / speed * fps) + 1)
    ts = np.linspace(0.0, t_end, n_frames)
    zs = traj.sample(ts)
    us = traj.control(ts)
    q1 = zs[:, 0] + np.pi / 2
    q12 = q1 + zs[:, 1]
    x1, y1 = l1 * np.cos(q1), l1 * np.sin(q1)
    x2, y2 = x1 + l2 * np.cos(q12), y1 + l2 * np.sin(q12)
    fig = plt.figure(figsize=(4.5, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    reach = 1.05 * (l1 + l2)
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.plot([0], [0], "ks")
    ax.axhline(0.0, color="0.85", lw=0.8)
    ax.plot([0, 0], [0, l1 + l2], color="0.8", ls=":", lw=1)
    (links,) = ax.plot([], [], "o-", lw=3, color="C0", markersize=6)
    (trace,) = ax.plot([], [], "-", lw=0.8, color="C1", alpha=0.6)
    label = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)

    def phase_of(t: float) -> str:
        return traj.arc_at(t).phase

    def update(k: int) -> tuple:
        links.set_data([0.0, x1[k], x2[k]], [0.0, y1[k], y2[k]])
        lo = max(0, k - 3 * fps)
        trace.set_data(x2[lo : k + 1], y2[lo : k + 1])
        label.set_text(f"t = {ts[k]:5.2f} s  u = {us[k]:+.2f} N m  [{phase_of(ts[k])}]")
        return links, trace, label

    anim = FuncAnimation(fig, update, frames=n_frames, blit=True)
    anim.save(str(path), writer=PillowWriter(fps=fps), dpi=dpi)
    plt.close(fig)
    return path


__all__ += ["animate", "plot_trajectory"]


# ---------------------------------------------------------- feedback vs optimal comparison
def _normalised(values: np.ndarray) -> np.ndarray:
    scale = np.max(np.abs(values)) if values.size else 0.0
    return values / scale if scale > 0 else values


def plot_comparison(case: Any, fig: Figure | None = None) -> Figure:
    """Feedback law vs time-optimal solution of one problem (a ``CaseComparison``).

    Panels: joint angles, momenta, torques, and the switching functions — the energy law's
    ``s = Ehat chi`` with the costate ``s_a = lam4`` integrated along it, and the optimal
    ``s_a`` — each normalised by its maximum, with the switching times marked.
    """
    fig, axes = _figure(fig, 2, 2, figsize=(11.0, 7.0))
    fb, opt = case.feedback, case.optimal.trajectory
    ax = axes[0]
    for i, style in ((0, "-"), (1, "--")):
        ax.plot(fb.t, fb.z[:, i], "C0" + style, label=f"feedback $z_{i + 1}$")
        ax.plot(opt.t, opt.z[:, i], "C3" + style, label=f"optimal $z_{i + 1}$")
    ax.set(ylabel="angle (rad)", title="joint angles")
    ax = axes[1]
    for i, style in ((2, "-"), (3, "--")):
        ax.plot(fb.t, fb.z[:, i], "C0" + style, label=f"feedback $p_{i - 1}$")
        ax.plot(opt.t, opt.z[:, i], "C3" + style, label=f"optimal $p_{i - 1}$")
    ax.set(ylabel="momentum (kg m$^2$/s)", title="momenta")
    ax = axes[2]
    ax.step(fb.t, fb.u, "C0", where="post", label=f"feedback, tf = {fb.tf:.4f} s")
    ax.plot(opt.t, opt.u, "C3", label=f"optimal, tf = {case.optimal.tf:.4f} s")
    ax.set(xlabel="t (s)", ylabel="u (N m)", title=f"torque (gap {case.gap_percent:.2f} %)")
    ax = axes[3]
    pmp = case.feedback_pmp
    if pmp.t.size:
        if pmp.s.size:
            ax.plot(pmp.t, _normalised(pmp.s), "C0", label=r"feedback $s = \hat E \chi$")
        ax.plot(pmp.t, _normalised(pmp.s_a), "C0--", label=r"feedback $s_a = \lambda_4$")
    ax.plot(opt.t, _normalised(opt.s_a), "C3", label=r"optimal $s_a = \lambda_4$")
    for t in fb.switch_times:
        ax.axvline(t, color="C0", lw=0.6, alpha=0.5)
    for t in case.optimal.switch_times:
        ax.axvline(t, color="C3", lw=0.6, ls=":")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(xlabel="t (s)", ylabel="normalised", title="switching functions")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"{case.problem.name}: feedback vs time-optimal")
    fig.tight_layout()
    return fig


__all__ += ["plot_comparison"]


# ------------------------------------------------------------------------------ direct OCP
def plot_ocp(result: Any, fig: Figure | None = None, reference: Any = None) -> Figure:
    """States and control of a direct solution (:class:`~acrobot_ocp.ocp.OCPResult`).

    One panel per state component at the nodes, and the piecewise-constant control with the
    bounds ``±beta``. ``reference`` (a feedback ``Trajectory``) is overlaid dashed, with its
    final time marked, so the two swing-ups can be compared on one time axis.
    """
    nx = result.z_nodes.shape[1]
    ncols = 2
    nrows = (nx + 1 + ncols - 1) // ncols
    fig, axes = _figure(fig, nrows, ncols, figsize=(11.0, 2.6 * nrows + 0.6))
    labels = (
        [r"$z_1 = q_1 - \pi/2$ (rad)", r"$z_2 = q_2$ (rad)", r"$p_1$ (kg m$^2$/s)",
         r"$p_2$ (kg m$^2$/s)"]
        if nx == 4
        else [f"$z_{i + 1}$" for i in range(nx)]
    )  # fmt: skip
    ref_t = ref_z = ref_u = None
    if reference is not None:
        ref = reference.energy_phase() if hasattr(reference, "energy_phase") else reference
        tf_ref = float(ref.tf)
        ref_t = np.linspace(0.0, tf_ref, 2000)
        ref_z = ref.sample(ref_t) if hasattr(ref, "sample") else None
        ref_u = ref.control(ref_t) if hasattr(ref, "control") else None
    for i in range(nx):
        ax = axes[i]
        ax.plot(result.t_nodes, result.z_nodes[:, i], ".-", ms=3, lw=1.2, label="direct")
        if ref_z is not None:
            ax.plot(ref_t, ref_z[:, i], "--", color="0.4", lw=1.0, label="feedback")
        ax.set_ylabel(labels[i])
    ax_u = axes[nx]
    beta = result.problem.beta
    ax_u.stairs(result.u, result.t_nodes, color="C3", lw=1.4, label="direct")
    if ref_u is not None:
        ax_u.plot(ref_t, ref_u, "--", color="0.4", lw=1.0, label="feedback")
    for sign in (-1.0, 1.0):
        ax_u.axhline(sign * beta, color="0.6", lw=0.8, ls=":")
    ax_u.set_ylabel(r"torque $u$ (N m)")
    for ax in axes[: nx + 1]:
        ax.axvline(result.tf, color="C0", lw=0.7, ls="--")
        if ref_t is not None:
            ax.axvline(ref_t[-1], color="0.4", lw=0.7, ls=":")
        ax.grid(alpha=0.3)
        ax.set_xlabel("t (s)")
    axes[0].legend(loc="best", fontsize=8)
    for ax in axes[nx + 1 :]:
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


__all__ += ["plot_ocp"]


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


__all__ += ["plot_optimal"]
