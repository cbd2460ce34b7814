"""The referee's report: :class:`ControlVerification` and its figure."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..external import ExternalControl

if TYPE_CHECKING:
    from .. import PMPReport, Problem

__all__ = ["STATUSES", "ControlVerification", "has_energy", "plain", "plot_verification"]

#: Statuses of a :class:`ControlVerification`.
STATUSES = ("verified", "infeasible", "bound_violation", "integration_failed")


@dataclass(frozen=True, eq=False)
class ControlVerification:
    """What the re-simulation of an :class:`ExternalControl` found.

    Attributes
    ----------
    status : str
        ``"verified"`` (reaches the target within ``tf_claimed + time_tol`` -- or misses it by
        at most ``miss_tol`` -- and respects the bound), ``"infeasible"`` (does not reach it by
        the claimed time), ``"bound_violation"`` (``max |u| > beta (1 + bound_tol)``, whatever
        else it does) or ``"integration_failed"``.
    message : str
        One sentence saying so, with the numbers.
    reached : bool
        The target is reached by ``tf_claimed + time_tol``.
    t_reach : float
        First arrival, s: the first time ``g(z) = 0`` crosses from its sign at ``z0`` (scalar
        ``g``; event of the integrator polished by ``brentq``), ``nan`` when not reached; for a
        vector target ``tf_claimed`` when ``|g(z(tf_claimed))| <= miss_tol``, else ``nan``.
    t_event : float
        The integrator's own event estimate before the polish, s.
    tf_claimed : float
        The horizon checked, s: the tool's claim, or the control's last time when it claims
        none.
    tf_verified : float
        ``t_reach`` when ``status == "verified"``, else ``nan``.
    miss, miss_abs : float
        ``g(z(tf_claimed))`` (J for the energy surface: negative below it) and its modulus;
        for a vector target both are the norm ``|g(z(tf_claimed))|``.
    bound_violation : float
        ``max(|u| - beta, 0)`` over the control on ``[0, tf_claimed]``, N m (intervals for a
        zero-order hold, nodes and the end value for a first-order hold).
    u_max, beta : float
        ``max |u|`` over the same values and the problem's bound, N m.
    pmp : PMPReport or None
        :func:`acrobot_ocp.verify` of a piecewise-constant control on its arcs up to
        ``t_reach`` when reached, else up to ``tf_claimed``; ``None`` for a first-order hold.
    pmp_note : str
        On which arcs the PMP check ran, or why it did not.
    tf_optimal, gap_percent : float
        The optimum's final time (s) and ``100 (tf_verified - tf_optimal) / tf_optimal``,
        ``nan`` without an optimum or a verified time.
    kind, source : str
        Of the control.
    n_intervals : int
        Control intervals (or arcs) within the horizon.
    time_tol, miss_tol, bound_tol, rtol, atol : float
        The tolerances used.
    nfev : int
        Right-hand-side evaluations of the re-simulation (without the polish).
    wall_time : float
        Seconds spent in :func:`verify_control`.
    t, z, g : numpy.ndarray
        The re-simulated trajectory at the integrator's steps: ``(n,)``, ``(n, nx)``, and
        ``g(z)`` ``(n,)`` (its norm for a vector target).
    control : ExternalControl
    problem : Problem
    """

    status: str
    message: str
    reached: bool
    t_reach: float
    t_event: float
    tf_claimed: float
    tf_verified: float
    miss: float
    miss_abs: float
    bound_violation: float
    u_max: float
    beta: float
    pmp: PMPReport | None
    pmp_note: str
    tf_optimal: float
    gap_percent: float
    kind: str
    source: str
    n_intervals: int
    time_tol: float
    miss_tol: float
    bound_tol: float
    rtol: float
    atol: float
    nfev: int
    wall_time: float
    t: np.ndarray = field(repr=False)
    z: np.ndarray = field(repr=False)
    g: np.ndarray = field(repr=False)
    control: ExternalControl = field(repr=False)
    problem: Problem = field(repr=False)

    _SAMPLES = ("t", "z", "g")

    @property
    def verified(self) -> bool:
        return self.status == "verified"

    def to_dict(self, *, samples: bool = False) -> dict[str, Any]:
        """Plain JSON-able data (NaN and inf become ``None``); the PMP report without samples.

        Parameters
        ----------
        samples : bool
            Include the re-simulated ``t``, ``z``, ``g`` under ``"samples"``.
        """
        out: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            if name in self._SAMPLES or name in ("control", "problem", "pmp"):
                continue
            out[name] = plain(getattr(self, name))
        out["pmp"] = None if self.pmp is None else plain(self.pmp.to_dict(samples=False))
        if samples:
            out["samples"] = {k: plain(getattr(self, k)) for k in self._SAMPLES}
        return out

    def summary(self) -> str:
        """A few lines for the terminal."""
        arrival = f"first arrival {self.t_reach:.12g} s" if self.reached else "target not reached"
        lines = [
            self.message,
            f"{arrival} (claimed tf {self.tf_claimed:.12g} s), g(z(tf)) = {self.miss:.3e}, "
            f"bound violation {self.bound_violation:.3g} N m",
        ]
        if self.pmp is not None:
            verdict = "satisfied" if self.pmp.satisfied else "not satisfied"
            lines.append(
                f"PMP {verdict}: max residual {self.pmp.max_residual:.3g} ({self.pmp.status}); "
                f"{self.pmp_note}"
            )
        else:
            lines.append(f"PMP: {self.pmp_note}")
        if math.isfinite(self.tf_optimal):
            gap = f"gap {self.gap_percent:.6g} %" if self.verified else "no gap: not verified"
            lines.append(f"optimum {self.tf_optimal:.12g} s, {gap}")
        return "\n".join(lines)

    def plot(self, fig: Any = None) -> Any:
        """The re-simulated energy against time; see :func:`plot_verification`."""
        return plot_verification(self, fig=fig)


def plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return [plain(v) for v in value.tolist()] if value.ndim else plain(value.item())
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return plain(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def has_energy(problem: Problem) -> bool:
    """The model has an energy (the acrobot): its target is the surface ``Ehat = -eps``."""
    return hasattr(problem.model, "Ehat")


def plot_verification(verification: ControlVerification, ax: Any = None, fig: Any = None) -> Any:
    """The re-simulated energy of a verified control against time, and where it misses.

    Parameters
    ----------
    verification : ControlVerification
        From :func:`verify_control`.
    ax : matplotlib.axes.Axes, optional
        Axes to draw on; otherwise ``fig`` (cleared) or a new figure.
    fig : matplotlib.figure.Figure, optional

    Returns
    -------
    matplotlib.figure.Figure
        Never shown.

    Notes
    -----
    For the acrobot: ``Ehat(z(t))`` (J) of the re-simulated trajectory, the tool's claimed
    ``Ehat`` at its nodes when the control carries claimed states, the surface
    ``Ehat = -eps``, the claimed ``tf`` (dashed) and the first arrival (a cross on the
    surface) and the miss at ``tf`` (a red bar from the surface to the re-simulated energy,
    when it exceeds ``miss_tol``).
    For another model: ``g(z(t))`` (its norm for a vector target) against the target 0.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        if fig is None:
            fig = plt.figure(figsize=(8.0, 3.8))
        else:
            fig.clf()
        ax = fig.add_subplot(1, 1, 1)
    v = verification
    problem = v.problem
    energy = has_energy(problem)
    level = -float(problem.eps) if energy else 0.0

    model: Any = problem.model  # Ehat is the acrobot's, not part of ControlAffineModel

    def y_of(z: np.ndarray, g: np.ndarray) -> np.ndarray:
        return np.asarray(model.Ehat(z), dtype=float).reshape(-1) if energy else g

    ax.plot(v.t, y_of(v.z, v.g), color="C0", label="re-simulated")
    claimed = v.control.z
    if claimed is not None:
        g_c = np.zeros(claimed.shape[0])
        if not energy:
            g_fn = problem.terminal_function()
            g_c = np.linalg.norm(np.asarray(g_fn(claimed.T), dtype=float), axis=0)
        ax.plot(v.control.t, y_of(claimed, g_c), ".", ms=4, color="C1", label="claimed (nodes)")
    ax.axhline(
        level, color="k", lw=0.8, label=r"surface $\hat E = -\epsilon$" if energy else "target"
    )
    ax.axvline(
        v.tf_claimed, color="C2", ls="--", lw=1.0, label=f"claimed tf = {v.tf_claimed:.6g} s"
    )
    if v.reached:
        ax.plot(
            [v.t_reach],
            [level],
            "x",
            color="C3",
            ms=9,
            mew=2,
            label=f"first arrival {v.t_reach:.6g} s",
        )
    if math.isfinite(v.miss) and v.miss_abs > v.miss_tol:
        at_T = level + v.miss if energy else v.miss
        ax.plot(
            [v.tf_claimed, v.tf_claimed],
            [level, at_T],
            color="C3",
            lw=3,
            alpha=0.7,
            label=f"miss at claimed tf: {v.miss:+.3g}" + (" J" if energy else ""),
        )
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$\hat E$ (J)" if energy else "|g(z)|")
    ax.set_title(f"{v.source or v.kind}: {v.status}", fontsize="medium")
    ax.legend(loc="best", fontsize="small")
    return ax.figure
