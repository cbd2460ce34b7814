"""Figures and animations of a feedback trajectory (:mod:`acrobot_ocp.simulate`)."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from ._base import _figure

__all__ = ["animate", "plot_trajectory"]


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
    fps: float = 25,
    speed: float = 1.0,
    t_max: float | None = None,
    dpi: int = 80,
    progress: Callable[[int, int], None] | None = None,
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
    progress : callable, optional
        Called as ``progress(frames_done, n_frames)`` after each frame (long renders).

    Returns
    -------
    Path
        The file written. It is rendered to a temporary file next to it and then renamed,
        so an interrupted render never leaves a truncated GIF under the final name.

    Notes
    -----
    Elbow at ``l1 (cos q1, sin q1)``, tip at the elbow plus ``l2 (cos(q1 + q2), sin(q1 + q2))``
    with ``q1 = z1 + pi/2`` measured from the horizontal (``z1 = 0`` points up).
    """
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
        lo = max(0, k - round(3 * fps))
        trace.set_data(x2[lo : k + 1], y2[lo : k + 1])
        label.set_text(f"t = {ts[k]:5.2f} s  u = {us[k]:+.2f} N m  [{phase_of(ts[k])}]")
        return links, trace, label

    anim = FuncAnimation(fig, update, frames=n_frames, blit=True)
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    try:
        anim.save(
            str(tmp),
            writer=PillowWriter(fps=fps),  # type: ignore[arg-type]  # a float rate works
            dpi=dpi,
            progress_callback=None if progress is None else lambda i, n: progress(i + 1, n),
        )
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
        plt.close(fig)
    return path
