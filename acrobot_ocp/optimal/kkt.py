"""Newton's method on the KKT system of the switching-time problem (:func:`kkt_newton`).

The accurate polish of :func:`~acrobot_ocp.optimal.switching.solve_switching_times`: from a
search solution ``(d, nu)`` on the coarse grid, a chord iteration on the accurate grid with
the Hessian of the Lagrangian evaluated once.
"""

from __future__ import annotations

import numpy as np

from ..problem import Problem
from .flow import Floats, sto_gradient, sto_hessian

__all__ = ["kkt_newton"]


def kkt_newton(
    problem: Problem,
    controls: Floats,
    d0: np.ndarray,
    nu0: np.ndarray,
    steps: tuple[int, ...],
    stages: int,
    *,
    hess_steps: tuple[int, ...] | None = None,
    hessian: np.ndarray | None = None,
    tol: float = 1e-12,
    max_iter: int = 12,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, float, float, str]:
    """Newton (chord) iteration on the KKT system of the switching-time problem.

    ``F = (1 + (dg/dd)^T nu, g) = 0`` with the matrix ``[[H, A^T], [A, 0]]``; the Hessian
    ``H`` is evaluated once (on ``hess_steps``, which may be coarser: near the solution a
    Hessian with a relative error e gives a contraction factor ~e, and e ~ 2e-4 on the default
    search grid), the gradient ``A`` and ``g`` at every iterate with the accurate ``steps``.
    ``hessian``: such a Hessian already evaluated (an earlier chord's, near ``d0``), used
    instead.

    Returns ``d, nu, H, iterations, max|g|, max|stationarity|, status``.
    """
    p_controls = [float(u) for u in controls]
    d, nu = np.asarray(d0, dtype=float).copy(), np.asarray(nu0, dtype=float).copy()
    m, ng = d.size, nu.size
    if hessian is not None:
        Hm = np.asarray(hessian, dtype=float)
    else:
        Hm = sto_hessian(
            problem, p_controls, d, nu, steps if hess_steps is None else hess_steps, stages
        )

    def residual(d: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g, A, _ = sto_gradient(problem, p_controls, d, steps, stages)
        return np.concatenate([1.0 + A.T @ nu, g]), A

    F, A = residual(d, nu)
    best = float(np.max(np.abs(F)))
    status = "max_iter"
    it = 0
    for it in range(1, max_iter + 1):
        if best <= tol:
            status, it = "converged", it - 1
            break
        K = np.block([[Hm, A.T], [A, np.zeros((ng, ng))]])
        try:
            delta = np.linalg.solve(K, -F)
        except np.linalg.LinAlgError:
            status = "singular"
            break
        d_new, nu_new = d + delta[:m], nu + delta[m:]
        if np.any(d_new <= 0.0):
            status = "left_bounds"
            break
        F_new, A_new = residual(d_new, nu_new)
        r_new = float(np.max(np.abs(F_new)))
        if not np.isfinite(r_new) or r_new >= best:
            status = "converged" if best <= 1e3 * tol else "stalled"
            break
        d, nu, F, A, best = d_new, nu_new, F_new, A_new, r_new
    else:
        if best <= tol:
            status = "converged"
    g_res = float(np.max(np.abs(F[m:])))
    st_res = float(np.max(np.abs(F[:m])))
    return d, nu, Hm, it, g_res, st_res, status
