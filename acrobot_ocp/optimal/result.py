"""The result types of the optimal chain: switching-time and indirect solutions, dense
samples of an extremal and the refined optimum (:class:`OptimalResult`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..io import to_plain
from ..problem import Problem
from ..structure import signature

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..pmp import PMPReport
    from ..structure import SwitchingStructure

__all__ = [
    "IndirectSolution",
    "OptimalResult",
    "OptimalTrajectory",
    "SwitchingTimeSolution",
    "signature",
]


@dataclass(frozen=True)
class SwitchingTimeSolution:
    """Result of the switching-time optimisation of one bang-bang structure.

    Attributes
    ----------
    arc_controls : tuple of float
        Control on each arc (``+-beta``), after collapsed arcs were removed.
    durations : numpy.ndarray, shape (m,)
        Arc durations, s.
    tf : float
        ``sum(durations)``, s.
    switch_times : numpy.ndarray, shape (m-1,)
        Cumulative sums of the durations, s.
    nu : numpy.ndarray, shape (ng,)
        Multiplier of ``g(z(tf)) = 0`` (Lagrangian ``sum d + nu^T g``; equals the PMP ``nu``).
    z_tf : numpy.ndarray, shape (nx,)
        Final state.
    terminal_residual : float
        ``max |g(z(tf))|``.
    kkt_residual : float
        ``max |1 + (dg/dd)^T nu|`` (stationarity in the durations).
    steps : tuple of int
        Integration steps per arc.
    h_max : float
        Step-size bound used, s.
    iterations : int
        IPOPT plus Newton iterations.
    removed : int
        Number of arcs removed (collapsed or merged) on the way.
    hessian : numpy.ndarray, shape (m, m)
        Hessian of the Lagrangian in the durations (from the last Newton polish).
    nodes : (numpy.ndarray, numpy.ndarray) or None
        Times ``(k,)`` and states ``(k, nx)`` at the segment starts of a multiple-shooting
        solve (:mod:`~acrobot_ocp.optimal.multiple_shooting`), the anchors of the starts
        that move from this solution; not written by :meth:`to_dict`.
    status, success, message
        Outcome (``"converged"``; ``"converged_ms"`` when a long horizon's solution is the
        multiple-shooting one on the accurate grid, its node defects below 1e-10, because the
        single flow cannot resolve ``g`` to Newton's tolerance; IPOPT's status when not
        polished, ``"polish_<why>"`` when
        the accurate Newton polish failed -- then ``success`` is false and the durations are
        the search grid's), acceptance and an account of the rounds.
    """

    arc_controls: tuple[float, ...]
    durations: np.ndarray
    tf: float
    switch_times: np.ndarray
    nu: np.ndarray
    z_tf: np.ndarray
    terminal_residual: float
    kkt_residual: float
    steps: tuple[int, ...]
    h_max: float
    iterations: int
    removed: int
    status: str
    success: bool
    message: str
    hessian: np.ndarray | None = field(default=None, repr=False)
    nodes: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return to_plain({k: getattr(self, k) for k in self.__dataclass_fields__ if k != "nodes"})


@dataclass(frozen=True)
class IndirectSolution:
    """Solution of the indirect shooting problem (Newton on the PMP conditions).

    Attributes
    ----------
    lam0 : numpy.ndarray, shape (nx,)
        Initial costate.
    switch_times : numpy.ndarray, shape (m-1,)
        Switching times, s.
    tf : float
        Final time, s.
    nu : numpy.ndarray, shape (ng,)
        Multiplier of the terminal constraint, ``lam(tf) = (dg/dz)^T nu``.
    residual : float
        ``max |F|`` of the shooting residuals at the solution.
    residual_history : tuple of float
        ``max |F|`` per Newton iteration (first entry: the initial guess).
    iterations : int
        Newton iterations.
    jacobian_cond : float
        Condition number of the shooting Jacobian at the solution.
    status, success, message
    node_times : numpy.ndarray, shape (k,)
        Multiple shooting only (else empty): the start of every segment, s, ``0`` first.
    node_states : numpy.ndarray, shape (k, 2 nx)
        The state and costate ``(z, lam)`` at those times, ``(z0, lam(0))`` first: the
        candidate extremal that :func:`~acrobot_ocp.pmp.verify` checks segment by segment.
    """

    arc_controls: tuple[float, ...]
    lam0: np.ndarray
    switch_times: np.ndarray
    tf: float
    nu: np.ndarray
    residual: float
    residual_history: tuple[float, ...]
    iterations: int
    jacobian_cond: float
    steps: tuple[int, ...]
    status: str
    success: bool
    message: str
    node_times: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    node_states: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)

    def to_dict(self) -> dict[str, Any]:
        return to_plain({k: getattr(self, k) for k in self.__dataclass_fields__})


@dataclass(frozen=True)
class OptimalTrajectory:
    """Dense samples of an extremal: state, costate, control, Hamiltonian, switching function.

    Attributes
    ----------
    t : numpy.ndarray, shape (n,)
        Times, s; every arc is sampled at both of its ends (the switch times appear twice).
    z, lam : numpy.ndarray, shape (n, nx)
        State and costate (forward integration from ``z0``, ``lam0``).
    u : numpy.ndarray, shape (n,)
        Control of the arc a sample belongs to.
    H : numpy.ndarray, shape (n,)
        ``lam^T (f(z) + b u)``.
    s_a : numpy.ndarray, shape (n,)
        Switching function ``b^T lam``.
    arc_index : numpy.ndarray of int, shape (n,)
    arcs : tuple of (t0, t1, u)
    switch_times : numpy.ndarray
    tf : float
    """

    t: np.ndarray
    z: np.ndarray
    lam: np.ndarray
    u: np.ndarray
    H: np.ndarray
    s_a: np.ndarray
    arc_index: np.ndarray
    arcs: tuple[tuple[float, float, float], ...]
    switch_times: np.ndarray
    tf: float

    def to_dict(self) -> dict[str, Any]:
        return to_plain({k: getattr(self, k) for k in self.__dataclass_fields__})


@dataclass(frozen=True, eq=False)
class OptimalResult:
    """The refined time-optimal bang-bang solution of one problem.

    Attributes
    ----------
    tf : float
        Optimal final time, s.
    arc_controls : tuple of float
        Control on each arc (``+-beta``).
    switch_times : numpy.ndarray, shape (m-1,)
        Switching times, s.
    lam0 : numpy.ndarray, shape (nx,)
        Initial costate (``H = -1`` normalisation).
    nu : numpy.ndarray, shape (ng,)
        Terminal multiplier, ``lam(tf) = (dg/dz)^T nu``.
    trajectory : OptimalTrajectory or None
        Dense state, costate, ``H`` and ``s_a`` along the solution.
    pmp : PMPReport or None
        :func:`acrobot_ocp.pmp.verify` of the solution (``None`` when not run).
    second_order : dict
        See :func:`second_order_check` (``verdict``, ``min_eigenvalue``, ``strict_bang_bang``).
    local_optima : tuple of dict
        Every distinct local optimum of the multi-start search: ``tf``, ``signature``,
        ``arc_controls``, ``switch_times``, ``durations``, ``nu`` (the multiplier on the search
        grid), ``sources`` (starts that reached it), ``best``.
    stage_times : dict
        Wall time per stage, s (``feedback``, ``direct``, ``structure``, ``search``,
        ``switching_time``, ``indirect``, ``second_order``, ``doubling``, ``pmp``). Where the
        checks fork (see :func:`refine`), ``indirect`` includes the wait for the second-order
        Hessian and ``doubling`` is its child's time, beside ``pmp``.
    status : str
        ``"optimal"`` (every check passed), ``"extremal"`` (PMP holds, second order not a
        strict minimum), ``"unverified"`` (a check failed), or, when the refinement gave no
        successful answer faster than the feedback law, the fastest feasible trajectory the
        run held: ``"fallback_direct"`` (the direct solution's control re-integrated
        accurately, ``tf`` its verified first arrival on the target, no costate) or
        ``"fallback_feedback"`` (the feedback law's arcs); ``"failed"`` when there is none.
        ``message`` names what failed.
    success : bool
    message : str
    sto : SwitchingTimeSolution or None
        The switching-time solution of the chosen structure.
    indirect : IndirectSolution or None
    tf_switching_time, tf_indirect : float
        ``tf`` of the two solutions (they agree to integration accuracy).
    tf_doubling_change : float
        ``|tf(h/2) - tf(h)|`` of the switching-time solution with halved steps, s.
    tf_feedback, tf_direct : float
        Final times of the inputs (``nan`` when not given).
    structure : SwitchingStructure or None
        The structure detected on the direct solution.
    problem : Problem
    """

    tf: float
    arc_controls: tuple[float, ...]
    switch_times: np.ndarray
    lam0: np.ndarray
    nu: np.ndarray
    trajectory: OptimalTrajectory | None
    pmp: PMPReport | None
    second_order: Mapping[str, Any]
    local_optima: tuple[Mapping[str, Any], ...]
    stage_times: Mapping[str, float]
    status: str
    success: bool
    message: str
    sto: SwitchingTimeSolution | None = None
    indirect: IndirectSolution | None = None
    tf_switching_time: float = math.nan
    tf_indirect: float = math.nan
    tf_doubling_change: float = math.nan
    tf_feedback: float = math.nan
    tf_direct: float = math.nan
    structure: SwitchingStructure | None = None
    problem: Problem | None = field(default=None, repr=False)

    @property
    def signature(self) -> str:
        """The arcs' signs, e.g. ``"+-+"``."""
        return signature(self.arc_controls)

    @property
    def durations(self) -> np.ndarray:
        return np.diff(np.concatenate([[0.0], self.switch_times, [self.tf]]))

    @property
    def gap_percent(self) -> float:
        """``100 (tf_feedback - tf) / tf`` when :attr:`status` is ``"optimal"`` (a verified
        strict local minimum), else NaN: a fallback or an unverified answer bounds the optimum
        from above only, so a gap from it would be no finding (``null`` in the JSON)."""
        if self.status != "optimal" or not self.tf > 0.0:
            return math.nan
        return 100.0 * (self.tf_feedback - self.tf) / self.tf

    def to_dict(self, *, samples: bool = False) -> dict[str, Any]:
        """Plain data for JSON (dense samples only with ``samples=True``)."""
        out: dict[str, Any] = {
            "tf": self.tf,
            "arc_controls": list(self.arc_controls),
            "signature": self.signature,
            "switch_times": self.switch_times,
            "lam0": self.lam0,
            "nu": self.nu,
            "second_order": dict(self.second_order),
            "local_optima": [dict(o) for o in self.local_optima],
            "stage_times": dict(self.stage_times),
            "status": self.status,
            "success": self.success,
            "message": self.message,
            "tf_switching_time": self.tf_switching_time,
            "tf_indirect": self.tf_indirect,
            "tf_doubling_change": self.tf_doubling_change,
            "tf_feedback": self.tf_feedback,
            "tf_direct": self.tf_direct,
            "gap_percent": self.gap_percent,
            "sto": self.sto.to_dict() if self.sto is not None else None,
            "indirect": self.indirect.to_dict() if self.indirect is not None else None,
            "structure": self.structure.to_dict() if self.structure is not None else None,
        }
        if self.pmp is not None:
            out["pmp"] = self.pmp.to_dict(samples=samples)
        if samples and self.trajectory is not None:
            out["trajectory"] = self.trajectory.to_dict()
        return to_plain(out)

    def plot(self, fig: Figure | None = None) -> Figure:
        """States, control, switching function and Hamiltonian (:func:`plots.plot_optimal`)."""
        from ..plots import plot_optimal

        return plot_optimal(self, fig=fig)
