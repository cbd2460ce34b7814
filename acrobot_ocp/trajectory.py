"""The result of a feedback simulation: :class:`Trajectory`, its :class:`Arc` s and
:class:`Event` s.

A trajectory of the hybrid swing-up controller is a sequence of arcs on which the
right-hand side is smooth (a constant control, or the LQR on one saturation mode), each with
its dense output, plus the integrator's samples and the events that ended the arcs. The
simulator that builds it is :func:`acrobot_ocp.simulation.simulate`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, NamedTuple, cast

import numpy as np

from .dynamics import Acrobot
from .problem import Problem

if TYPE_CHECKING:  # balance imports this module
    from .balance import LQRDesign

__all__ = ["STATUS", "Arc", "Event", "Trajectory", "constant_sol"]

#: ``status`` codes of :class:`Trajectory`, by ``reason``.
STATUS: dict[str, int] = {
    "reached_surface": 0,
    "caught": 0,
    "above_surface": 0,
    "max_time": 1,
    "max_switches": 2,
    "sliding": 3,
    "equilibrium": 4,
    "lost_balance": 5,
    "integration_failed": 6,
}


class Event(NamedTuple):
    """One event record: time (s), kind and the state there, shape (4,)."""

    t: float
    kind: str
    z: np.ndarray


@dataclass(frozen=True, eq=False)
class Arc:
    """One interval of the hybrid trajectory on which the right-hand side is smooth.

    Attributes
    ----------
    t0, t1 : float
        Start and end time, s.
    u : float or None
        Constant control on the arc (``±beta``, ``delta`` during the kick on ``B``, ``0`` when
        coasting), N m; ``None`` for the LQR.
    phase : str
        ``"energy"``, ``"coast"`` or ``"balance"``.
    sol : callable
        Dense output (a :class:`scipy.integrate.OdeSolution`): ``t -> z`` of shape ``(4,)``
        or, for an array of ``m`` times, ``(4, m)``.
    kind : str
        ``"bang"`` (energy law), ``"kick"`` (``u = delta`` on ``B``), ``"coast"``, or the LQR
        mode ``"linear"``, ``"sat+"``, ``"sat-"``.
    """

    t0: float
    t1: float
    u: float | None
    phase: str
    sol: Callable[[Any], np.ndarray] = field(repr=False)
    kind: str = "bang"


def constant_sol(z: np.ndarray) -> Callable[[Any], np.ndarray]:
    """Dense output of an empty arc: the state ``z`` at every time."""
    z = np.array(z, dtype=float)

    def sol(t: Any) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return z.copy() if t.ndim == 0 else np.repeat(z[:, None], t.size, axis=1)

    return sol


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A simulated closed-loop trajectory of the hybrid swing-up controller.

    Attributes
    ----------
    problem : Problem
        The problem simulated.
    t : ndarray, shape (n,)
        Sample times, s: the integrator steps of every arc; each event time appears once.
    z : ndarray, shape (n, 4)
        States at ``t``.
    u : ndarray, shape (n,)
        Control at ``t`` (right-continuous: at an event, the control of the arc that starts
        there; at the very end, that of the last arc), N m.
    switch_times : ndarray, shape (k,)
        Sign switches of the energy law in the energy phase (zeros of ``Ehat * chi``), s.
    tf : float
        End of the energy phase: the first time with ``S(z) = Ehat + eps = 0`` (the swing-up
        time), s; ``nan`` when the surface was not reached (see ``reason``).
    events : tuple of Event
        ``(t, kind, z)`` records; kinds ``"switch"``, ``"kick"``, ``"surface"``, ``"catch"``,
        ``"saturation"``, ``"sliding"``, ``"equilibrium"``, ``"max_time"``, ``"max_switches"``,
        ``"lost_balance"``.
    reason : str
        Why the simulation stopped: ``"reached_surface"`` (energy phase only), ``"caught"``
        (balance held for ``hold_time``), ``"above_surface"`` (``S(z0) >= 0``: empty energy
        phase), ``"max_time"``, ``"max_switches"``, ``"sliding"``, ``"equilibrium"``
        (reduced law resting on ``B``), ``"lost_balance"``, ``"integration_failed"``.
    arcs : tuple of Arc
        The smooth pieces, in time order, with their dense output.
    phase_times : dict
        Start time of each phase: ``{"energy": 0.0, "coast": tf, "balance": t_catch}``; a
        phase that was not entered has ``None``.
    status : int
        0 on success, otherwise a code of :data:`STATUS`.
    message : str
        Human-readable outcome.
    success : bool
        ``status == 0``.
    law : str
        ``"global"`` or ``"reduced"``.
    lqr : LQRDesign or None
        The balance controller, when simulated with ``balance``.
    options : dict
        The integrator options used (``rtol``, ``atol``, ``max_step``, ``max_time``,
        ``max_switches``).
    """

    problem: Problem
    t: np.ndarray
    z: np.ndarray
    u: np.ndarray
    switch_times: np.ndarray
    tf: float
    events: tuple[Event, ...]
    reason: str
    arcs: tuple[Arc, ...]
    phase_times: dict
    status: int
    message: str
    success: bool
    law: str = "global"
    lqr: LQRDesign | None = None
    options: dict = field(default_factory=dict)

    # ----------------------------------------------------------------------------- access
    @property
    def t_end(self) -> float:
        """Last simulated time, s."""
        return float(self.t[-1])

    @property
    def t_catch(self) -> float | None:
        """Start of the balance phase, s (``None`` if never caught)."""
        return self.phase_times.get("balance")

    @property
    def n_switches(self) -> int:
        return int(self.switch_times.size)

    def arc_at(self, t: float) -> Arc:
        """The arc containing time ``t`` (the earlier one at an event time)."""
        ends = np.array([a.t1 for a in self.arcs])
        k = int(np.clip(np.searchsorted(ends, t, side="left"), 0, len(self.arcs) - 1))
        return self.arcs[k]

    def sample(self, times: object) -> np.ndarray:
        """Dense-output states at arbitrary times in ``[0, t_end]``; shape ``(n, 4)``.

        Times outside ``[0, t_end]`` are an error (the dense output would extrapolate).
        """
        ts = np.atleast_1d(np.asarray(times, dtype=float))
        if ts.ndim != 1 or not np.all(np.isfinite(ts)):
            raise ValueError("times must be a finite 1-D array")
        span = 1e-12 * max(1.0, self.t_end)
        if ts.size and (ts.min() < -span or ts.max() > self.t_end + span):
            raise ValueError(
                f"times must lie in [0, {self.t_end:.6g}], got [{ts.min():.6g}, {ts.max():.6g}]"
            )
        ends = np.array([a.t1 for a in self.arcs])
        idx = np.clip(np.searchsorted(ends, ts, side="left"), 0, len(self.arcs) - 1)
        out = np.empty((ts.size, 4))
        for k in np.unique(idx):
            mask = idx == k
            out[mask] = np.asarray(self.arcs[k].sol(ts[mask])).T.reshape(-1, 4)
        return out

    def control(self, times: object) -> np.ndarray:
        """Control at arbitrary times (right-continuous within the arcs), N m; shape ``(n,)``."""
        ts = np.atleast_1d(np.asarray(times, dtype=float))
        zs = self.sample(ts)
        out = np.empty(ts.size)
        ends = np.array([a.t1 for a in self.arcs])
        idx = np.clip(np.searchsorted(ends, ts, side="right"), 0, len(self.arcs) - 1)
        for i, k in enumerate(idx):
            arc = self.arcs[k]
            out[i] = arc.u if arc.u is not None else self._lqr_u(zs[i])
        return out

    def _lqr_u(self, z: np.ndarray) -> float:
        assert self.lqr is not None
        return float(self.lqr.control(z, self.problem.beta))

    def energy_phase(self) -> Trajectory:
        """The part on ``[0, tf]`` (what the optimal-control solution is compared with).

        When the surface was not reached, the energy-phase part of the whole simulation.
        """
        arcs = tuple(a for a in self.arcs if a.phase == "energy")
        if not arcs:  # empty energy phase (S(z0) >= 0)
            arcs = (Arc(0.0, 0.0, 0.0, "energy", constant_sol(self.problem.z0), "coast"),)
        t_end = arcs[-1].t1
        keep = self.t <= t_end
        # The last sample at tf carries the control of the arc ending there (left limit).
        u = self.u[keep].copy()
        u[-1] = arcs[-1].u if arcs[-1].u is not None else u[-1]
        events = tuple(e for e in self.events if e.t <= t_end and e.kind not in ("catch",))
        if self.reason in ("caught", "lost_balance") or (
            self.reason == "max_time" and self.phase_times.get("coast") is not None
        ):
            reason = "reached_surface"
        else:
            reason = self.reason
        status = STATUS[reason]
        message = (
            f"energy phase of {self.problem.name}: {reason}"
            if reason != self.reason
            else self.message
        )
        return replace(
            self,
            t=self.t[keep],
            z=self.z[keep],
            u=u,
            events=events,
            reason=reason,
            arcs=arcs,
            phase_times={"energy": 0.0, "coast": None, "balance": None},
            status=status,
            message=message,
            success=status == 0,
            lqr=None,
        )

    # ---------------------------------------------------------------------- diagnostics
    @property
    def _acrobot(self) -> Acrobot:
        # The simulator accepts only an Acrobot (energy, chi, S).
        return cast(Acrobot, self.problem.model)

    def energy(self) -> np.ndarray:
        """``Ehat`` at the samples, J."""
        return np.asarray(self._acrobot.Ehat(self.z))

    def switching(self) -> np.ndarray:
        """``s = Ehat * chi`` at the samples."""
        model = self._acrobot
        return np.asarray(model.Ehat(self.z) * model.chi(self.z))

    def S_tf(self) -> float:
        """``S(z(tf))`` (``nan`` when the surface was not reached)."""
        if not math.isfinite(self.tf):
            return math.nan
        return float(self._acrobot.S(self.sample([self.tf])[0], self.problem.eps))

    def to_dict(self, *, samples: bool = True) -> dict[str, Any]:
        """Plain data for JSON: outcome, switch times, phases, events and (optionally) samples."""
        out: dict[str, Any] = {
            "problem": self.problem.to_dict(),
            "law": self.law,
            "tf": self.tf,
            "S_tf": self.S_tf(),
            "n_switches": self.n_switches,
            "switch_times": self.switch_times.tolist(),
            "reason": self.reason,
            "status": self.status,
            "message": self.message,
            "success": self.success,
            "phase_times": dict(self.phase_times),
            "t_end": self.t_end,
            "events": [
                {"t": e.t, "kind": e.kind, "z": np.asarray(e.z).tolist()} for e in self.events
            ],
            "arcs": [
                {"t0": a.t0, "t1": a.t1, "u": a.u, "phase": a.phase, "kind": a.kind}
                for a in self.arcs
            ],
            "options": dict(self.options),
            "lqr": self.lqr.to_dict() if self.lqr is not None else None,
        }
        if samples:
            out.update(t=self.t.tolist(), z=self.z.tolist(), u=self.u.tolist())
        return out

    def plot(self, fig: Any = None) -> Any:
        """Fig. 2-style figure (:func:`acrobot_ocp.plots.plot_trajectory`)."""
        from .plots import plot_trajectory

        return plot_trajectory(self, fig=fig)
