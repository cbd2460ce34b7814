"""The numeric acrobot: generated functions bound to one parameter set.

:class:`Acrobot` is what every numerical module works with. It is immutable and built by
:func:`make_acrobot` from an :class:`~acrobot_ocp.params.AcrobotParams` (or a preset name);
each method accepts one state of shape ``(4,)`` or a batch of shape ``(n, 4)``.

Any other control-affine model used with the solvers (for instance the double integrator of
:mod:`acrobot_ocp.reference`) offers the same small interface: ``nx``, ``b``, ``f``,
``jac_f``, ``casadi["f"]``, ``casadi["jac_f"]`` and ``terminal_function(eps)``.

Compiled solvers build their code from :func:`parametric_model`: the model's functions with
its parameters as a run-time input, keyed by what the code depends on (for the acrobot: only
whether it is damped), so that a model built from new parameters reuses every compiled
library and every cached integrator built from them.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from .caching import model_cache
from .params import AcrobotParams, load_model

if TYPE_CHECKING:
    import casadi as ca

    from .codegen import ModelFunctions

__all__ = [
    "Acrobot",
    "ControlAffineModel",
    "ParametricModel",
    "as_state",
    "make_acrobot",
    "parametric_model",
]


class ControlAffineModel(Protocol):
    """What the direct and indirect solvers need of a model ``zdot = f(z) + b u``."""

    @property
    def name(self) -> str: ...

    @property
    def nx(self) -> int: ...

    @property
    def b(self) -> np.ndarray: ...

    @property
    def casadi(self) -> dict[str, ca.Function]: ...

    @property
    def cache_key(self) -> object:
        """Equal keys mean interchangeable models (see :mod:`acrobot_ocp.caching`)."""
        ...

    def f(self, z: np.ndarray, u: float | np.ndarray = 0.0) -> np.ndarray: ...

    def jac_f(self, z: np.ndarray) -> np.ndarray: ...

    def terminal_function(self, eps: float) -> ca.Function: ...


def as_state(z: object, *, nx: int = 4, what: str = "state z") -> np.ndarray:
    """Validate a state or a batch of states.

    Returns a float array of shape ``(nx,)`` or ``(n, nx)``; raises ``ValueError`` naming the
    problem (wrong shape, non-finite entries).
    """
    try:
        arr = np.asarray(z, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be numeric, got {z!r}") from None
    if arr.ndim not in (1, 2) or arr.shape[-1] != nx:
        raise ValueError(f"{what} must have shape ({nx},) or (n, {nx}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} contains non-finite values (NaN or inf): {arr.tolist()}")
    return arr


@dataclass(frozen=True, eq=False)
class Acrobot:
    """Numeric model of one acrobot.

    Parameters
    ----------
    params : AcrobotParams
        Physical parameters.
    functions : ModelFunctions
        Generated back ends (see :func:`acrobot_ocp.codegen.generate`).

    Notes
    -----
    State ``z = (q1 - pi/2, q2, p1, p2)`` (rad, rad, kg m^2/s, kg m^2/s), dynamics
    ``zdot = f(z) + b u`` with ``b = (0, 0, 0, 1)`` and ``u`` the elbow torque (N m). The energy
    is ``E = 1/2 p^T D(q)^-1 p + V(q)``, ``Ehat = E - E_uu`` with ``E_uu = (c4 + c5) g``, the
    passive output ``chi = (D^-1 p)_2`` and the terminal surface ``S = Ehat + eps``.
    """

    params: AcrobotParams
    functions: ModelFunctions = field(repr=False)
    nx: int = 4

    @property
    def cache_key(self) -> tuple[AcrobotParams, bool]:
        """What the numeric functions depend on: the parameters and whether they are compiled.

        Equal keys mean interchangeable models, so solver caches are shared between them."""
        return (self.params, self.functions.compiled is not None)

    def __reduce__(self) -> tuple[object, tuple[Any, ...]]:
        # Pickled as its parameters (the generated functions are closures): a result sent
        # back by a forked worker unpickles to this process's cached model of them.
        return (_cached, self.cache_key)

    @property
    def name(self) -> str:
        return self.params.name

    @property
    def b(self) -> np.ndarray:
        """Input vector ``(0, 0, 0, 1)``."""
        return np.array([0.0, 0.0, 0.0, 1.0])

    @property
    def casadi(self) -> dict[str, ca.Function]:
        """CasADi SX functions (see :class:`~acrobot_ocp.codegen.ModelFunctions`)."""
        return self.functions.casadi

    @property
    def compiled(self) -> dict[str, ca.Function] | None:
        return self.functions.compiled

    @property
    def parametric(self) -> dict[str, ca.Function]:
        """The CasADi functions with the parameter vector as a last input, ``f(z, p)``, ...
        (see :func:`~acrobot_ocp.codegen.parametric_functions`)."""
        return self.functions.parametric

    @property
    def parameter_vector(self) -> np.ndarray:
        """This model's ``p`` for :attr:`parametric` (see
        :func:`~acrobot_ocp.codegen.parameter_names`)."""
        return self.functions.p.copy()

    @property
    def structure_key(self) -> Hashable:
        """What the :attr:`parametric` functions depend on: equal keys, the same code."""
        return ("acrobot", self.params.damped)

    @property
    def E_uu(self) -> float:
        """Energy of the upright equilibrium ``(c4 + c5) g``, J."""
        p = self.params
        return (p.c4 + p.c5) * p.g

    def _eval(self, name: str, z: object, lam: object | None = None) -> np.ndarray:
        arr = as_state(z)
        if arr.ndim == 1:
            lam_arr = None if lam is None else as_state(lam, what="costate lam")
            if lam_arr is not None and lam_arr.ndim != 1:
                raise ValueError(
                    f"costate lam must have shape (4,) for one state, got {lam_arr.shape}"
                )
            return self.functions.math[name](arr, lam_arr)
        lam_arr = (
            None if lam is None else np.broadcast_to(as_state(lam, what="costate lam"), arr.shape)
        )
        return self.functions.numpy[name](arr, lam_arr)

    def f(self, z: object, u: float | np.ndarray = 0.0) -> np.ndarray:
        """``zdot = f(z) + b u``; shape of ``z``. ``u`` is a scalar or one value per state."""
        out = self._eval("f", z)
        out[..., 3] += u
        return out

    def jac_f(self, z: object, u: float | np.ndarray = 0.0) -> np.ndarray:
        """``d zdot / dz``, shape ``(4, 4)`` or ``(n, 4, 4)``, independent of ``u``."""
        del u
        return self._eval("jac_f", z)

    def energy(self, z: object) -> np.ndarray | float:
        """Total energy ``E(z)``, J."""
        return self._scalar(self._eval("energy", z))

    def Ehat(self, z: object) -> np.ndarray | float:
        """``E(z) - E_uu``, J."""
        return self.energy(z) - self.E_uu

    def chi(self, z: object) -> np.ndarray | float:
        """Passive output ``qdot2``, rad/s."""
        return self._scalar(self._eval("chi", z))

    def S(self, z: object, eps: float) -> np.ndarray | float:
        """Terminal surface ``S(z) = Ehat(z) + eps``, J."""
        return self.Ehat(z) + eps

    def grad_S(self, z: object) -> np.ndarray:
        """``dS/dz``, shape ``(4,)`` or ``(n, 4)``."""
        return self._eval("grad_S", z)

    def hess_S(self, z: object) -> np.ndarray:
        """``d^2 S / dz^2``, shape ``(4, 4)`` or ``(n, 4, 4)``."""
        return self._eval("hess_S", z)

    def lam_f_zz(self, z: object, lam: object) -> np.ndarray:
        """``d^2 (lam^T f)/dz^2``, shape ``(4, 4)`` or ``(n, 4, 4)``."""
        return self._eval("lam_f_zz", z, lam)

    @staticmethod
    def _scalar(values: np.ndarray) -> np.ndarray | float:
        # A single state gives shape (1,), a batch (n, 1).
        return float(values[0]) if values.ndim == 1 else values.reshape(-1)

    def equilibria(self) -> dict[str, np.ndarray]:
        """The four equilibria at rest, keyed ``dd, du, ud, uu`` (link 1 / link 2 down or up)."""
        pi = np.pi
        return {
            "dd": np.array([pi, 0.0, 0.0, 0.0]),
            "du": np.array([pi, pi, 0.0, 0.0]),
            "ud": np.array([0.0, pi, 0.0, 0.0]),
            "uu": np.zeros(4),
        }

    def equilibrium_energies(self) -> dict[str, float]:
        """``E_dd, E_du, E_ud, E_uu`` = ``(-c4 - c5) g, (-c4 + c5) g, (c4 - c5) g, (c4 + c5) g``."""
        return {f"E_{k}": float(self.energy(z)) for k, z in self.equilibria().items()}

    def terminal_function(self, eps: float) -> ca.Function:
        """CasADi function ``z -> S(z)`` of the surface ``Ehat + eps = 0``."""
        import casadi as ca  # deferred with the model machinery (see make_acrobot)

        z = ca.SX.sym("z", 4)
        return ca.Function("S", [z], [self.casadi["energy"](z) - self.E_uu + eps], ["z"], ["S"])


@dataclass(frozen=True, eq=False)
class ParametricModel:
    """The parts of a model that compiled code is built from, and the numbers it is called with.

    Attributes
    ----------
    functions : dict of str to casadi.Function
        ``f(z, p)`` and ``jac_f(z, p)``.
    p : numpy.ndarray
        The model's parameter vector (empty for a model without parameters).
    nx : int
        State dimension.
    b : numpy.ndarray
        Input vector.
    key : Hashable
        Equal for models whose ``functions`` are the same code.
    """

    functions: dict[str, ca.Function] = field(repr=False)
    p: np.ndarray
    nx: int
    b: np.ndarray
    key: Hashable

    @property
    def cache_key(self) -> Hashable:
        """Caches of compiled code key on the code, not on the numbers (see
        :mod:`acrobot_ocp.caching`)."""
        return self.key


def _with_empty_p(fn: ca.Function) -> ca.Function:
    """``fn(z)`` as ``fn(z, p)`` with an empty ``p``: the shape of a parametric function."""
    import casadi as ca

    z, p = ca.SX.sym("z", fn.size1_in(0)), ca.SX.sym("p", 0)
    return ca.Function(fn.name(), [z, p], [fn(z)], ["z", "p"], fn.name_out())


def parametric_model(model: ControlAffineModel) -> ParametricModel:
    """The parametric view of a control-affine model, for building compiled integrators.

    An :class:`Acrobot` gives its :attr:`~Acrobot.parametric` functions, keyed by its
    :attr:`~Acrobot.structure_key`; any other :class:`ControlAffineModel` (no parameter
    vector) gives its ``casadi`` functions with an empty ``p``, keyed by the model itself.
    """
    nx, b = int(model.nx), np.asarray(model.b, dtype=float)
    if isinstance(model, Acrobot):
        fns = {k: model.parametric[k] for k in ("f", "jac_f")}
        return ParametricModel(fns, model.parameter_vector, nx, b, model.structure_key)
    fns = {k: _with_empty_p(model.casadi[k]) for k in ("f", "jac_f")}
    return ParametricModel(fns, np.zeros(0), nx, b, ("model", model.cache_key))


@model_cache(maxsize=16)
def _cached(params: AcrobotParams, compiled: bool) -> Acrobot:
    # Imported here: the code generator pulls in sympy, which a state check (as_state) or a
    # problem file rejected before its model is built does not need.
    from .codegen import generate

    return Acrobot(params=params, functions=generate(params, compiled=compiled))


def make_acrobot(
    params: AcrobotParams | str | Path | None = None, *, compiled: bool = False
) -> Acrobot:
    """Build the numeric acrobot for a parameter set, a preset name or a model file.

    Parameters
    ----------
    params : AcrobotParams, str or Path, optional
        Parameters, or anything :func:`~acrobot_ocp.params.load_model` accepts; default the
        paper's model.
    compiled : bool
        Also provide compiled-C functions (``Acrobot.compiled``).

    Notes
    -----
    Models are cached per parameter set: the same parameters give the same object, so the
    solvers built on its functions are reused across problems.
    """
    if not isinstance(params, AcrobotParams):
        params = load_model(params)
    return _cached(params, compiled)
