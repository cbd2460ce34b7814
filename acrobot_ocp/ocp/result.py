"""The result of the direct minimum-time solve (:class:`OCPResult`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..io import to_plain
from ..problem import Problem

__all__ = ["OCPResult", "count_switches"]


@dataclass(frozen=True, eq=False)
class OCPResult:
    """Solution of the direct minimum-time problem.

    Attributes
    ----------
    problem : Problem
        The problem solved.
    N : int
        Number of control intervals.
    t_nodes : numpy.ndarray, shape (N+1,)
        Node times, s: ``k tf / N``, or with a node on every switch of the warm start (a
        long swing-up; see :func:`~acrobot_ocp.ocp.warmstart.knot_grid`).
    z_nodes : numpy.ndarray, shape (N+1, nx)
        States at the nodes.
    u : numpy.ndarray, shape (N,)
        Piecewise-constant control on each interval, N m.
    tf : float
        Final time, s.
    lam_nodes : numpy.ndarray, shape (N+1, nx)
        Costate estimates at the nodes, convention ``H = lam^T (f + b u) = -1``.
    nu : numpy.ndarray, shape (ng,)
        Multiplier of the terminal constraint: ``lam(tf) = nu grad g(z(tf))``.
    mu_u : numpy.ndarray, shape (N,)
        Multipliers of the bounds ``-beta <= u_k <= beta`` in the same scaling as ``lam``
        (positive on the upper bound, negative on the lower, zero when inactive).
    status : str
        IPOPT's return status of the accepted solve (or of the last attempt).
    success : bool
        IPOPT converged and the unscaled defects and terminal residual are below the
        acceptance tolerance and ``tf <= tf_max``.
    message : str
        Human-readable account (strategy, residuals, failures met on the way).
    iterations : int
        IPOPT iterations summed over all attempts.
    solve_time : float
        Wall time of the call, s: all attempts, and building the NLP where it was not cached
        yet (the first call per model, N, method and options in a process; see
        ``stats["build_time"]``).
    stats : dict
        ``tf_max``, ``tf_guess``, ``max_defect``, ``terminal_residual``, ``build_time`` (s
        spent building NLP solvers in this call, 0 when all were cached), ``attempts`` (one
        entry per IPOPT call: strategy, N, status, iterations, time, tf).
    strategy : str
        What produced the result: ``"regularised-homotopy"``, ``"direct"``,
        ``"tf-continuation"``, ``"grid-continuation"`` or ``"best-iterate"`` (nothing
        converged).
    """

    problem: Problem
    N: int
    t_nodes: np.ndarray
    z_nodes: np.ndarray
    u: np.ndarray
    tf: float
    lam_nodes: np.ndarray
    nu: np.ndarray
    mu_u: np.ndarray
    status: str
    success: bool
    message: str
    iterations: int
    solve_time: float
    stats: dict[str, Any] = field(default_factory=dict)
    strategy: str = "direct"

    @property
    def switch_count(self) -> int:
        """Number of sign changes of the control (see :func:`count_switches`)."""
        return count_switches(self.u, self.problem.beta)

    @property
    def bang_fraction(self) -> float:
        """Fraction of intervals with ``|u| >= beta (1 - 1e-6)``."""
        return float(np.mean(np.abs(self.u) >= self.problem.beta * (1.0 - 1e-6)))

    def hamiltonian(self) -> np.ndarray:
        """``H_k = lam_k^T (f(z_k) + b u)`` at the nodes, shape (N+1,).

        Node ``k < N`` uses the control of interval ``k``, the last node that of interval
        ``N - 1`` (the control is discontinuous at the nodes).
        """
        model = self.problem.model
        u_nodes = np.append(self.u, self.u[-1])
        zdot = model.f(self.z_nodes, u_nodes)
        return np.einsum("ij,ij->i", self.lam_nodes, zdot)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (lists and numbers) for JSON."""
        return {
            "problem": self.problem.to_dict(),
            "N": self.N,
            "t_nodes": self.t_nodes.tolist(),
            "z_nodes": self.z_nodes.tolist(),
            "u": self.u.tolist(),
            "tf": self.tf,
            "lam_nodes": self.lam_nodes.tolist(),
            "nu": self.nu.tolist(),
            "mu_u": self.mu_u.tolist(),
            "status": self.status,
            "success": self.success,
            "message": self.message,
            "iterations": self.iterations,
            "solve_time": self.solve_time,
            "switch_count": self.switch_count,
            "bang_fraction": self.bang_fraction,
            "strategy": self.strategy,
            "stats": to_plain(self.stats),
        }

    def plot(self, fig: Any = None, reference: Any = None) -> Any:
        """Figure of states and control (see :func:`acrobot_ocp.plots.plot_ocp`)."""
        from ..plots import plot_ocp

        return plot_ocp(self, fig=fig, reference=reference)


def count_switches(u: np.ndarray, beta: float, *, tol: float = 1e-3) -> int:
    """Sign changes of a piecewise-constant control.

    Intervals with ``|u| < tol * beta`` carry no sign and are skipped, so an interval caught
    half-way through a switch (``u`` between the bounds) does not count twice.
    """
    u = np.asarray(u, dtype=float)
    signs = np.sign(u[np.abs(u) >= tol * beta])
    return int(np.count_nonzero(signs[1:] != signs[:-1]))
