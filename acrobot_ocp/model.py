"""Symbolic derivation of the acrobot from its Lagrangian (sympy).

Everything the numerical modules use is derived here, once, and never typed in by hand:
the inertia matrix ``D(q)`` and potential ``V`` from the link kinematics, the Hamiltonian
``H(q, p)``, the vector field ``f(z)`` of ``zdot = f(z) + b u`` in the coordinates
``z = (q1 - pi/2, q2, p1, p2)``, the energy, the passive output ``chi``, the terminal
surface ``S`` and the derivatives the costate and second-order computations need.

The derivation is carried out in the physical parameters ``m1 .. I2`` and then rewritten,
by an invertible change of parameters, in the paper's constants ``c1 .. c5``; the numerical
model substitutes the values of :class:`~acrobot_ocp.params.AcrobotParams`.

The derivation takes seconds of symbolic work, so its result is also kept on disk, beside the
compiled code (:mod:`acrobot_ocp.disk_cache`), under a key of everything it depends
on (:func:`derivation_key`); see :func:`cached_derivation`.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .caching import model_cache
from .disk_cache import cache_dir, load_entry, read_entry, store_entry

if TYPE_CHECKING:  # sympy is imported by the derivation only: a warm run reads its result
    import sympy as sp

__all__ = [
    "SymbolicModel",
    "cached_derivation",
    "derivation_count",
    "derivation_key",
    "derive",
    "load_entry",
    "physical_symbols",
    "store_entry",
]


def physical_symbols() -> dict[str, sp.Symbol]:
    """The physical parameter symbols ``m1 m2 l1 l2 lc1 lc2 I1 I2 g b1 b2`` (positive reals)."""
    import sympy as sp

    names = ["m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g"]
    out = {n: sp.Symbol(n, positive=True) for n in names}
    out.update({n: sp.Symbol(n, nonnegative=True) for n in ("b1", "b2")})
    return out


@dataclass(frozen=True)
class SymbolicModel:
    """The derived acrobot, as sympy expressions in ``z``, ``u``, ``lam`` and the constants.

    Attributes
    ----------
    z : sympy.Matrix, shape (4, 1)
        State symbols ``(z1, z2, z3, z4) = (q1 - pi/2, q2, p1, p2)``.
    u, eps : sympy.Symbol
        Elbow torque (N m) and the energy offset of the terminal surface (J).
    lam : sympy.Matrix, shape (4, 1)
        Costate symbols.
    constants : tuple of sympy.Symbol
        ``(c1, c2, c3, c4, c5, g, b1, b2)``, the parameters the expressions depend on.
    D, Dinv : sympy.Matrix, shape (2, 2)
        Inertia matrix ``D(q)`` (kg m^2) and its inverse.
    V, T, E : sympy.Expr
        Potential, kinetic (in the momenta) and total energy, J. ``E`` equals the Hamiltonian.
    E_uu, Ehat, chi, S : sympy.Expr
        Upright energy ``(c4 + c5) g``, ``E - E_uu``, passive output ``chi = qdot2`` (rad/s)
        and surface ``S = Ehat + eps``.
    f, b : sympy.Matrix, shape (4, 1)
        Drift and input vector: ``zdot = f(z) + b u``.
    jac_f : sympy.Matrix, shape (4, 4)
        ``df/dz``.
    grad_S, hess_S : sympy.Matrix, shapes (4, 1) and (4, 4)
        Gradient and Hessian of ``S`` (equal to those of ``E``).
    lam_f_zz : sympy.Matrix, shape (4, 4)
        ``d^2 (lam^T f) / dz^2``, the second derivative of the Pontryagin Hamiltonian, needed by
        second-order sensitivities of the costate equation.
    equilibrium_energies : dict
        ``E_dd, E_du, E_ud, E_uu`` at the four equilibria (first letter: link 1 down/up,
        second: link 2 down/up in the world frame).
    """

    z: sp.Matrix
    u: sp.Symbol
    eps: sp.Symbol
    lam: sp.Matrix
    constants: tuple[sp.Symbol, ...]
    D: sp.Matrix
    Dinv: sp.Matrix
    V: sp.Expr
    T: sp.Expr
    E: sp.Expr
    E_uu: sp.Expr
    Ehat: sp.Expr
    chi: sp.Expr
    S: sp.Expr
    f: sp.Matrix
    b: sp.Matrix
    jac_f: sp.Matrix
    grad_S: sp.Matrix
    hess_S: sp.Matrix
    lam_f_zz: sp.Matrix
    equilibria: dict[str, tuple[sp.Expr, sp.Expr, int, int]]
    equilibrium_energies: dict[str, sp.Expr]

    @property
    def zdot(self) -> sp.Matrix:
        """``f(z) + b u``."""
        return self.f + self.b * self.u


def _lagrangian_physical() -> tuple[sp.Matrix, sp.Expr, sp.Matrix]:
    """``D(q)`` and ``V`` from the link kinematics, in the physical parameters.

    Returns ``(D, V, z_angles)`` with the angles ``(z1, z2)``; ``q1 = z1 + pi/2`` is measured
    from the horizontal, ``q2`` relative to link 1.
    """
    import sympy as sp

    s = physical_symbols()
    z1, z2 = sp.symbols("z1 z2", real=True)
    qd1, qd2 = sp.symbols("qdot1 qdot2", real=True)
    q1 = z1 + sp.pi / 2
    q2 = z2
    qdot = sp.Matrix([qd1, qd2])

    def point(x: sp.Expr, y: sp.Expr) -> sp.Matrix:
        return sp.Matrix([x, y])

    com1 = point(s["lc1"] * sp.cos(q1), s["lc1"] * sp.sin(q1))
    com2 = point(
        s["l1"] * sp.cos(q1) + s["lc2"] * sp.cos(q1 + q2),
        s["l1"] * sp.sin(q1) + s["lc2"] * sp.sin(q1 + q2),
    )
    angles = sp.Matrix([z1, z2])
    v1 = com1.jacobian(angles) * qdot
    v2 = com2.jacobian(angles) * qdot
    omega1 = qd1
    omega2 = qd1 + qd2
    kinetic = (
        s["m1"] * (v1.T * v1)[0] / 2
        + s["m2"] * (v2.T * v2)[0] / 2
        + s["I1"] * omega1**2 / 2
        + s["I2"] * omega2**2 / 2
    )
    D = sp.hessian(kinetic, qdot).applyfunc(lambda e: sp.trigsimp(sp.expand(sp.expand_trig(e))))
    V = sp.expand(s["g"] * (s["m1"] * com1[1] + s["m2"] * com2[1]))
    return D, V, angles


def _to_constants(expr: sp.Expr, c: dict[str, sp.Symbol]) -> sp.Expr:
    """Rewrite an expression in ``m1 .. I2`` in the constants ``c1 .. c5``.

    The map ``(m1, m2, l1, I1, I2) -> (c1 .. c5)`` at fixed ``lc1, lc2`` is invertible; after the
    inverse substitution ``lc1`` and ``lc2`` must cancel, which is checked.
    """
    import sympy as sp

    s = physical_symbols()
    m2 = c["c5"] / s["lc2"]
    l1 = c["c3"] / c["c5"]
    m1 = (c["c4"] - m2 * l1) / s["lc1"]
    inverse = {
        s["I1"]: c["c1"] - m1 * s["lc1"] ** 2 - m2 * l1**2,
        s["I2"]: c["c2"] - m2 * s["lc2"] ** 2,
        s["m1"]: m1,
        s["m2"]: m2,
        s["l1"]: l1,
    }
    out = sp.factor_terms(sp.expand(expr.subs(inverse, simultaneous=True)))
    leftover = out.free_symbols & {s[k] for k in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2")}
    if leftover:  # pragma: no cover - would mean the kinematics are not an acrobot's
        raise RuntimeError(f"expression does not reduce to c1..c5: {leftover}")
    return out


@model_cache(maxsize=1)
def derive() -> SymbolicModel:
    """Derive the acrobot symbolically (cached in memory and on disk; the result is immutable).

    Returns
    -------
    SymbolicModel
        All expressions in the constants ``c1 .. c5, g, b1, b2``; see :func:`cached_derivation`
        for the disk cache.
    """
    return cached_derivation()


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - a vendored copy
        return "unknown"


@model_cache(maxsize=1)
def derivation_key() -> str:
    """Key of the derivation's disk cache: a hash of what the cached expressions and the code
    printed from them depend on (the source of this module and of
    :mod:`acrobot_ocp.codegen`, the sympy and casadi versions, the Python version)."""
    here = Path(__file__)
    digest = hashlib.sha256()
    for source in (here, here.with_name("codegen.py")):
        digest.update(source.read_bytes() if source.exists() else b"")
    parts = (_version("sympy"), _version("casadi"), f"{sys.version_info[:2]}")
    digest.update("|".join(parts).encode())
    return digest.hexdigest()[:16]


_DERIVATIONS = [0]


def derivation_count() -> int:
    """How many times this process has carried out the symbolic derivation (misses of the
    memory and disk caches): zero for a run that only reads the disk cache."""
    return _DERIVATIONS[0]


def cached_derivation(directory: Path | None = None) -> SymbolicModel:
    """The derivation read from the disk cache, or derived and stored there.

    Parameters
    ----------
    directory : Path, optional
        Cache directory; default the user cache, then the prebuilt cache of an installed wheel
        (see :mod:`acrobot_ocp.disk_cache`). The entry is named by :func:`derivation_key`; a
        damaged entry, or one of another key, is never used: the prebuilt copy serves instead
        if there is one, else the model is derived again and the entry replaced.
    """
    key = derivation_key()
    name = f"derivation_{key}.pickle"
    if directory is None:
        model = read_entry(name, key)
        directory = cache_dir()
    else:
        model = load_entry(Path(directory) / name, key)
    if isinstance(model, SymbolicModel):
        return model
    model = _derive()
    store_entry(Path(directory) / name, key, model)
    return model


def _derive() -> SymbolicModel:
    """Derive the acrobot symbolically.

    Returns
    -------
    SymbolicModel
        All expressions in the constants ``c1 .. c5, g, b1, b2``.

    Notes
    -----
    With generalized momenta ``p = D(q) qdot`` the Hamiltonian is
    ``H = 1/2 p^T D(q)^-1 p + V(q)`` and Hamilton's equations with the elbow torque ``u`` and
    viscous damping ``-b_i qdot_i`` read

    .. math::

        \\dot q = \\partial H/\\partial p = D^{-1} p, \\qquad
        \\dot p = -\\partial H/\\partial q - \\mathrm{diag}(b_1, b_2) D^{-1} p + (0, u)^T,

    so that ``zdot = f(z) + b u`` with ``b = (0, 0, 0, 1)``. Without damping
    ``dE/dt = chi u`` with ``chi = (D^-1 p)_2`` (passivity).
    """
    import sympy as sp

    _DERIVATIONS[0] += 1
    s = physical_symbols()
    c = {f"c{i}": sp.Symbol(f"c{i}", positive=True) for i in range(1, 6)}
    g, b1, b2 = s["g"], s["b1"], s["b2"]

    D_phys, V_phys, angles = _lagrangian_physical()
    D = D_phys.applyfunc(lambda e: _to_constants(e, c))
    V = _to_constants(V_phys, c)

    z1, z2 = angles
    p1, p2 = sp.symbols("z3 z4", real=True)
    z = sp.Matrix([z1, z2, p1, p2])
    p = sp.Matrix([p1, p2])
    u = sp.Symbol("u", real=True)
    eps = sp.Symbol("eps", positive=True)
    lam = sp.Matrix(sp.symbols("lam1:5", real=True))

    det = sp.expand(D.det())
    Dinv = D.adjugate() / det
    T = sp.cancel((p.T * Dinv * p)[0] / 2)
    E = T + V
    qdot = (Dinv * p).applyfunc(sp.cancel)
    chi = qdot[1]
    damping = sp.diag(b1, b2)
    # Kinetic, potential and damping parts are kept as separate terms: combined over the common
    # denominator the expressions triple in size and print unreadably.
    pdot = (
        -sp.Matrix([sp.factor(sp.cancel(sp.diff(T, zi))) for zi in (z1, z2)])
        - sp.Matrix([sp.diff(V, zi) for zi in (z1, z2)])
        - damping * qdot
    )
    f = sp.Matrix([qdot[0], qdot[1], pdot[0], pdot[1]])
    b = sp.Matrix([0, 0, 0, 1])

    E_uu = (c["c4"] + c["c5"]) * g
    Ehat = E - E_uu
    S = Ehat + eps
    grad_S = sp.Matrix([sp.diff(S, zi) for zi in z]).applyfunc(sp.cancel)
    hess_S = sp.hessian(S, z)
    jac_f = f.jacobian(z)
    lam_f_zz = sp.hessian((lam.T * f)[0], z)

    # (z1, z2) of the equilibria; z1 = 0 is link 1 up, z1 + z2 = 0 link 2 up (world frame).
    equilibria = {
        "dd": (sp.pi, sp.Integer(0), 0, 0),
        "du": (sp.pi, sp.pi, 0, 0),
        "ud": (sp.Integer(0), sp.pi, 0, 0),
        "uu": (sp.Integer(0), sp.Integer(0), 0, 0),
    }
    energies = {f"E_{k}": sp.factor(V.subs({z1: v[0], z2: v[1]})) for k, v in equilibria.items()}
    return SymbolicModel(
        z=z,
        u=u,
        eps=eps,
        lam=lam,
        constants=(c["c1"], c["c2"], c["c3"], c["c4"], c["c5"], g, b1, b2),
        D=D,
        Dinv=Dinv,
        V=V,
        T=T,
        E=E,
        E_uu=E_uu,
        Ehat=Ehat,
        chi=chi,
        S=S,
        f=f,
        b=b,
        jac_f=jac_f,
        grad_S=grad_S,
        hess_S=hess_S,
        lam_f_zz=lam_f_zz,
        equilibria=equilibria,
        equilibrium_energies=energies,
    )
