"""The figure of the whole manoeuvre: the feedback swing-up, coast and catch against the
time-optimal swing-ups to the balance targets."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..balance import wrap_angles
from ._base import _figure

__all__ = ["animate_manoeuvre", "plot_balance"]


def _series(comparison: Any) -> list[tuple[str, np.ndarray, np.ndarray, float | None]]:
    """``(label, t, z, mark)`` of each trajectory; ``mark`` the catch or final time."""
    fb = comparison.feedback
    traj = fb.trajectory
    stop = fb.catch_time if fb.catch_time is not None else float(traj.t[-1])
    keep = np.asarray(traj.t) <= stop
    out = [("feedback (energy law, coast)", traj.t[keep], traj.z[keep], fb.catch_time)]
    for name, man in comparison.optimal.items():
        opt = man.optimal
        if opt is not None and opt.trajectory is not None:
            out.append((f"optimal to {name}", opt.trajectory.t, opt.trajectory.z, man.tf))
        elif man.direct is not None and man.direct.success:
            out.append((f"direct to {name}", man.direct.t_nodes, man.direct.z_nodes, man.tf))
    return out


def plot_balance(comparison: Any, fig: Figure | None = None) -> Figure:
    """Angles and the distance to upright of the feedback and the optimal manoeuvres.

    Parameters
    ----------
    comparison : BalanceComparison
        From :func:`acrobot_ocp.manoeuvre.compare_balance`.
    fig : Figure, optional
        Drawn into (cleared) when given.

    Returns
    -------
    Figure
        Three panels: ``z1`` and ``z2`` wrapped to ``(-pi, pi]``, and ``V(w) = w^T P w`` on a
        log scale with the catch level ``rho``; a dot marks each catch or final time.
    """
    fig, axes = _figure(fig, 3, 1, figsize=(8.0, 8.0))
    P, rho = comparison.estimate.P, comparison.estimate.rho
    for label, t, z, mark in _series(comparison):
        w = wrap_angles(np.asarray(z, dtype=float))
        v = np.einsum("ni,ij,nj->n", w, P, w)
        for k, ax in enumerate(axes[:2]):
            ax.plot(t, w[:, k], lw=1.0, label=label)
        (line,) = axes[2].semilogy(t, np.maximum(v, 1e-12), lw=1.0, label=label)
        if mark is not None:
            axes[2].plot([t[-1]], [max(v[-1], 1e-12)], "o", color=line.get_color())
    axes[2].axhline(rho, color="k", ls="--", lw=0.8, label=f"rho = {rho:.3g} (estimate)")
    axes[0].set_ylabel("z1 wrapped [rad]")
    axes[1].set_ylabel("z2 wrapped [rad]")
    axes[2].set_ylabel("V(w) = w^T P w")
    axes[2].set_xlabel("t [s]")
    axes[0].legend(fontsize=8, loc="best")
    axes[2].legend(fontsize=8, loc="best")
    name = getattr(comparison.problem, "name", "")
    axes[0].set_title(f"{name}: swing-up to balance")
    fig.tight_layout()
    return fig


@dataclass(frozen=True)
class _Sampled:
    """A sampled trajectory with what :func:`~acrobot_ocp.plots.trajectory.animate` reads."""

    problem: Any
    t: np.ndarray
    z: np.ndarray
    u: np.ndarray
    phase: str

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    def sample(self, ts: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(ts, self.t, self.z[:, k]) for k in range(4)])

    def control(self, ts: np.ndarray) -> np.ndarray:
        idx = np.clip(np.searchsorted(self.t, ts, side="right") - 1, 0, len(self.u) - 1)
        return np.asarray(self.u, dtype=float)[idx]

    def arc_at(self, _t: float) -> Any:
        return SimpleNamespace(phase=self.phase)


def animate_manoeuvre(manoeuvre: Any, path: str | Path, **options: Any) -> Path:
    """GIF of the time-optimal swing-up of an :class:`~acrobot_ocp.manoeuvre.OptimalManoeuvre`.

    ``options`` go to :func:`~acrobot_ocp.plots.trajectory.animate` (``fps``, ``speed``, ...).
    Raises ``ValueError`` when the manoeuvre has no refined trajectory.
    """
    from .trajectory import animate

    opt = manoeuvre.optimal
    if opt is None or opt.trajectory is None:
        raise ValueError("the manoeuvre has no refined trajectory to animate")
    tr = opt.trajectory
    kind = manoeuvre.problem.terminal_set.kind
    sampled = _Sampled(manoeuvre.problem, tr.t, tr.z, tr.u, f"optimal to {kind}")
    return Path(animate(sampled, path, **options))
