"""The terminal constraint ``g(z) = 0`` of a problem and its derivatives.

A model gives its terminal set as a CasADi function ``z -> g(z)`` (``terminal_function(eps)``):
the energy surface ``S = Ehat + eps`` of the acrobot (one constraint), the target ``z = 0`` of
the double integrator (``nx`` constraints). The solvers need ``g``, its Jacobian ``dg/dz``
(transversality ``lam(tf) = (dg/dz)^T nu``) and the Hessian of ``nu^T g`` (second-order
conditions); they are built once per model and ``eps``.
"""

from __future__ import annotations

import casadi as ca

from .caching import model_cache
from .dynamics import ControlAffineModel

__all__ = ["terminal_constraint", "terminal_derivatives"]


def terminal_constraint(model: ControlAffineModel, eps: float) -> tuple[ca.Function, int]:
    """``z -> g(z)`` and the number ``ng`` of terminal constraints."""
    g = model.terminal_function(eps)
    return g, int(g.size1_out(0))


@model_cache(maxsize=64)
def terminal_derivatives(model: ControlAffineModel, eps: float) -> tuple[ca.Function, ca.Function]:
    """``z -> (g, dg/dz)`` and ``(z, nu) -> d^2 (nu^T g)/dz^2`` of the terminal constraint."""
    g_fun, ng = terminal_constraint(model, eps)
    z, nu = ca.SX.sym("z", int(model.nx)), ca.SX.sym("nu", ng)
    g = g_fun(z)
    return (
        ca.Function("g_G", [z], [g, ca.jacobian(g, z)]),
        ca.Function("g_W", [z, nu], [ca.hessian(ca.dot(nu, g), z)[0]]),
    )
