"""Fixed-step integrators and the Pontryagin right-hand sides, as CasADi expressions.

The solvers differentiate through their integration (exact derivatives of the discrete
flow), so the integrators here are explicit, fixed-step and built symbolically: given a
right-hand side ``rhs(y)`` (a Python callable or a ``casadi.Function`` on CasADi symbols) they
return the expression of one step, which a caller wraps in a ``casadi.Function`` and, for
speed, compiles with :func:`compile_step`.

- :func:`rk4`: the classical fourth-order Runge-Kutta step, with equal substeps.
- :func:`extrapolated_midpoint`: one Gragg-Bulirsch-Stoer step (explicit midpoint rule with
  Aitken-Neville extrapolation on a fixed step sequence), order ``2 stages``.
- :func:`costate_rhs`: ``lamdot = -(df/dz)^T lam`` for the Hamiltonian
  ``H = lam^T (f(z) + b u)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca

from .codegen import compile_functions

__all__ = [
    "compile_step",
    "costate_rhs",
    "extrapolated_midpoint",
    "rk4",
]

#: A right-hand side ``y -> ydot`` on CasADi symbols (a callable or a ``casadi.Function``).
RHS = Callable[[Any], Any]


def rk4(rhs: RHS, y: Any, h: Any, substeps: int = 1) -> Any:
    """The state after ``substeps`` classical Runge-Kutta steps of size ``h / substeps``.

    Parameters
    ----------
    rhs : callable
        ``y -> ydot`` on CasADi expressions.
    y : casadi.SX or casadi.MX
        The state at the start.
    h : casadi expression or float
        The total step, s.
    substeps : int
        Equal substeps within ``h``.

    Returns
    -------
    casadi expression
        The state at ``h``.
    """
    # One step keeps h itself in the graph (no division by 1), as the callers always had.
    dt = h if substeps == 1 else h / substeps
    for _ in range(substeps):
        k1 = rhs(y)
        k2 = rhs(y + dt / 2 * k1)
        k3 = rhs(y + dt / 2 * k2)
        k4 = rhs(y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def extrapolated_midpoint(rhs: RHS, x: Any, H: Any, stages: int) -> Any:
    """One Gragg-Bulirsch-Stoer step of size ``H``: midpoint rule + Aitken-Neville.

    Parameters
    ----------
    rhs : callable
        ``x -> xdot`` on CasADi expressions.
    x : casadi.SX or casadi.MX
        The state at the start.
    H : casadi expression or float
        The step, s.
    stages : int
        Number of extrapolation stages (order ``2 stages``).

    Returns
    -------
    casadi expression
        The state at ``H``.

    Notes
    -----
    With ``n_j = 2 j`` midpoint substeps (``j = 1..stages``) the explicit midpoint rule has an
    error expansion in even powers of ``H / n_j`` (Gragg); extrapolating the ``stages`` values
    to zero step gives order ``2 stages``. The step sequence is fixed, so the map is smooth in
    ``x`` and ``H`` and CasADi's derivatives are exact derivatives of the discrete flow.
    """
    seq = [2 * (j + 1) for j in range(stages)]
    f0 = rhs(x)
    table: list[list[Any]] = []
    for n in seq:
        h = H / n
        prev, cur = x, x + h * f0
        for _ in range(n - 1):
            prev, cur = cur, prev + 2 * h * rhs(cur)
        row = [cur]
        for k in range(1, len(table) + 1):
            ratio = (n / seq[len(table) - k]) ** 2 - 1.0
            row.append(row[k - 1] + (row[k - 1] - table[-1][k - 1]) / ratio)
        table.append(row)
    return table[-1][-1]


def costate_rhs(jac_f: Callable[[Any], Any], z: Any, lam: Any) -> Any:
    """``lamdot = -(df/dz)^T lam``: the costate equation of ``H = lam^T (f(z) + b u)``.

    ``b`` is constant, so the control does not enter; ``jac_f`` is ``z -> df/dz``.
    """
    return -ca.mtimes(jac_f(z).T, lam)


def compile_step(
    functions: Sequence[ca.Function], *, tag: str, optimization: str = "-O1"
) -> ca.Function:
    """The first of ``functions`` compiled to C, the others (its derivatives) in its library.

    CasADi's External finds the derivatives of a compiled function by name in the same
    library, so a compiled step stays differentiable. The library is cached on disk by content
    hash (:func:`~acrobot_ocp.codegen.compile_functions`); without a C compiler the function
    itself is returned (CasADi's virtual machine, the same numbers).
    """
    main = functions[0]
    lib = compile_functions({f.name(): f for f in functions}, tag=tag, optimization=optimization)
    return lib[main.name()] if lib is not None else main
