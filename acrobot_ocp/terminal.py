"""Terminal sets ``g(z) = 0`` of a problem and their derivatives.

Three targets (:data:`TARGETS`):

* ``"energy"`` -- the model's own terminal function ``terminal_function(eps)``: the energy
  surface ``S = Ehat + eps`` of the acrobot (one constraint), the origin of the double
  integrator (``nx`` constraints);
* ``"upright"`` -- the point ``z = c`` (``nx`` constraints), with ``c`` the upright state
  shifted by whole turns of the angles (``c = (2 pi k1, 2 pi k2, 0, 0)``; zero for a model
  without angles);
* ``"catch"`` -- the boundary of the ellipsoid ``{(z - c)^T P (z - c) <= rho}`` as the scalar
  surface ``g(z) = rho - (z - c)^T P (z - c)`` (``g >= 0`` inside, the sign convention of
  ``S >= 0`` on the energy target).

A problem with a target other than ``"energy"`` carries it in its model
(:func:`with_target`): the model's ``terminal_function`` then returns the target's ``g``, so
every solver that asks the model for its terminal set (direct, switching times, indirect,
PMP) serves the target unchanged. The solvers need ``g``, its Jacobian ``dg/dz``
(transversality ``lam(tf) = (dg/dz)^T nu``) and the Hessian of ``nu^T g`` (second-order
conditions); they are built once per model (with its target) and ``eps``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .caching import model_cache
from .dynamics import Acrobot, ControlAffineModel, make_acrobot
from .target_names import TARGETS, check_target_name

__all__ = [
    "TARGETS",
    "Target",
    "TargetAcrobot",
    "TargetModel",
    "base_model",
    "check_target_name",
    "target_function",
    "terminal_constraint",
    "terminal_derivatives",
    "terminal_jacobian",
    "with_target",
]


def _floats(values: object) -> tuple[float, ...]:
    return tuple(float(c) for c in np.asarray(values, dtype=float).ravel())


@dataclass(frozen=True)
class Target:
    """A terminal set, fully resolved (hashable: it keys the solver caches).

    Parameters
    ----------
    kind : {"energy", "upright", "catch"}
        Which set.
    center : tuple of float
        The point ``c`` of ``"upright"`` and the centre of ``"catch"``; empty for ``"energy"``.
    P : tuple of tuple of float
        The positive definite matrix of ``"catch"`` (``nx x nx``); empty otherwise.
    rho : float
        The level of ``"catch"``; 0 otherwise (a number that equals itself: targets key the
        solver caches).
    how : str
        How ``center`` and ``rho`` were obtained (stated in reports).
    """

    kind: str = "energy"
    center: tuple[float, ...] = ()
    P: tuple[tuple[float, ...], ...] = ()
    rho: float = 0.0
    how: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        check_target_name(self.kind)
        if self.kind == "catch":
            p = np.asarray(self.P, dtype=float)
            n = len(self.center)
            if p.shape != (n, n) or not np.all(np.isfinite(p)):
                raise ValueError(f"catch target: P must be a finite {n}x{n} matrix")
            if np.min(np.linalg.eigvalsh(0.5 * (p + p.T))) <= 0.0:
                raise ValueError("catch target: P must be positive definite")
            if not (math.isfinite(self.rho) and self.rho > 0.0):
                raise ValueError(f"catch target: rho must be positive and finite, got {self.rho}")

    @classmethod
    def point(cls, center: object, how: str = "") -> Target:
        """The point target ``z = center``."""
        return cls("upright", _floats(center), how=how)

    @classmethod
    def ellipsoid(cls, P: object, rho: float, center: object, how: str = "") -> Target:
        """The surface ``(z - center)^T P (z - center) = rho`` (``g = rho - ...``)."""
        p = np.asarray(P, dtype=float)
        rows = tuple(tuple(float(x) for x in row) for row in 0.5 * (p + p.T))
        return cls("catch", _floats(center), rows, float(rho), how)

    @property
    def scalar(self) -> bool:
        """Whether the set is one scalar surface (``"energy"`` on the acrobot, ``"catch"``)."""
        return self.kind != "upright"

    def g(self, z: Any) -> Any:
        """The symbolic ``g(z)`` of ``"upright"`` or ``"catch"`` (CasADi or NumPy ``z``)."""
        c = ca.DM(list(self.center)) if isinstance(z, (ca.SX, ca.MX)) else np.array(self.center)
        w = z - c
        if self.kind == "upright":
            return w
        if self.kind == "catch":
            P = ca.DM(np.array(self.P)) if isinstance(z, (ca.SX, ca.MX)) else np.array(self.P)
            return self.rho - ca.dot(w, ca.mtimes(P, w))
        raise ValueError("the energy target has no g of its own: use the model's")

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON: kind, centre, ``P``, ``rho`` (null unless ``"catch"``), how."""
        return {
            "kind": self.kind,
            "center": list(self.center),
            "P": [list(r) for r in self.P] if self.P else None,
            "rho": self.rho if self.kind == "catch" else None,
            "how": self.how,
        }


def target_function(model: ControlAffineModel, eps: float, target: Target) -> ca.Function:
    """CasADi ``z -> g(z)`` of ``target`` on ``model``.

    ``"energy"`` is the model's own terminal function (of its base model when ``model``
    carries a target).
    """
    if target.kind == "energy":
        return base_model(model).terminal_function(eps)
    nx = int(model.nx)
    if len(target.center) != nx:
        raise ValueError(
            f"{target.kind} target: centre has {len(target.center)} entries, nx = {nx}"
        )
    z = ca.SX.sym("z", nx)
    return ca.Function(target.kind, [z], [target.g(z)], ["z"], ["g"])


# ------------------------------------------------------------------------- models with a target
@dataclass(frozen=True, eq=False)
class TargetAcrobot(Acrobot):
    """An :class:`~acrobot_ocp.dynamics.Acrobot` whose terminal set is ``target``.

    Everything but :meth:`terminal_function` and :attr:`cache_key` is the acrobot's: the
    energy ``S`` (the end of the energy law) and the compiled functions are shared.
    """

    target: Target = field(default_factory=Target)

    @property
    def cache_key(self) -> Any:
        """The acrobot's key and the target: solvers built for one target serve only it."""
        return (*Acrobot.cache_key.fget(self), self.target)  # type: ignore[attr-defined]

    def __reduce__(self) -> tuple[object, tuple[Any, ...]]:
        # As the acrobot's parameters and the target (see Acrobot.__reduce__).
        return (with_target, (base_model(self), self.target))

    def terminal_function(self, eps: float) -> ca.Function:
        """CasADi ``z -> g(z)`` of the target (the surface ``S`` for ``"energy"``)."""
        if self.target.kind == "energy":
            return Acrobot.terminal_function(self, eps)
        return target_function(self, eps, self.target)


@dataclass(frozen=True, eq=False)
class TargetModel:
    """Any :class:`~acrobot_ocp.dynamics.ControlAffineModel` with ``target`` as terminal set."""

    base: ControlAffineModel
    target: Target

    @property
    def name(self) -> str:
        return self.base.name

    @property
    def nx(self) -> int:
        return int(self.base.nx)

    @property
    def b(self) -> np.ndarray:
        return self.base.b

    @property
    def casadi(self) -> dict[str, ca.Function]:
        return self.base.casadi

    @property
    def cache_key(self) -> object:
        """The base model's key and the target."""
        return (getattr(self.base, "cache_key", id(self.base)), self.target)

    def f(self, z: np.ndarray, u: float | np.ndarray = 0.0) -> np.ndarray:
        return self.base.f(z, u)

    def jac_f(self, z: np.ndarray) -> np.ndarray:
        return self.base.jac_f(z)

    def terminal_function(self, eps: float) -> ca.Function:
        """CasADi ``z -> g(z)`` of the target."""
        return target_function(self, eps, self.target)


def base_model(model: ControlAffineModel) -> ControlAffineModel:
    """The model without a target of its own (``model`` itself when it carries none)."""
    if isinstance(model, TargetAcrobot):
        # The cached instance of these parameters (the one make_acrobot gives everywhere).
        return make_acrobot(model.params, compiled=model.compiled is not None)
    if isinstance(model, TargetModel):
        return model.base
    return model


def with_target(model: ControlAffineModel, target: Target) -> ControlAffineModel:
    """``model`` with ``target`` as its terminal set (the base model for ``"energy"``)."""
    base = base_model(model)
    if target.kind == "energy":
        return base
    if isinstance(base, Acrobot):
        return TargetAcrobot(params=base.params, functions=base.functions, target=target)
    return TargetModel(base, target)


# ------------------------------------------------------------------------ derivatives of g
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


def terminal_jacobian(
    model: ControlAffineModel, eps: float, z: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``g(z)``, shape ``(ng,)``, and ``dg/dz``, shape ``(ng, nx)``, at one state ``z``."""
    g_G, _ = terminal_derivatives(model, float(eps))
    g_val, G = g_G(z)
    nx = int(model.nx)
    return np.array(g_val, dtype=float).reshape(-1), np.array(G, dtype=float).reshape(-1, nx)
