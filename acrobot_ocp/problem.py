"""The swing-up problem: model, initial state, torque bound, target set, solver settings.

A :class:`Problem` is immutable input to every method (``simulate(problem)``,
``solve_min_time(problem)``, ``verify(problem, ...)``). Problem files (``problems/*.toml``) and
suite files are read by :func:`load_problem`, :func:`load_suite` and :func:`load_problems`;
every key is checked and an error names the file and the key. The values of the per-method
settings tables are checked when a problem is built, from a file or in code, by the options
classes of :mod:`acrobot_ocp.options`, which also document each key.
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np

from .dynamics import Acrobot, ControlAffineModel, as_state, make_acrobot
from .options import (
    OPTIONS,
    DirectOptions,
    FeedbackOptions,
    RefineOptions,
    options_class,
    settings_keys,
)
from .params import DEFAULT_MODEL, data_dir, load_model, read_toml
from .terminal import Target, base_model, check_target_name, with_target

if TYPE_CHECKING:
    import casadi as ca

__all__ = [
    "DEFAULT_DELTA",
    "PROBLEM_KEYS",
    "SETTINGS_KEYS",
    "Problem",
    "load_problem",
    "load_problems",
    "load_suite",
    "parse_number",
    "resolve_target",
]

#: Keys allowed in each per-method settings table of a problem file: the fields of the
#: table's options class in :mod:`acrobot_ocp.options`, where each key's type, default, range
#: and meaning are documented. A key not listed here is a typo and rejected when the file is read.
SETTINGS_KEYS: dict[str, frozenset[str]] = settings_keys()

#: Top-level keys of a problem file.
PROBLEM_KEYS = frozenset(
    {"model", "z0", "beta", "eps", "delta", "name", "description", "target"}
) | set(SETTINGS_KEYS)

_BINARY: dict[type[ast.operator], Callable[[float, float], float]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
_UNARY: dict[type[ast.unaryop], Callable[[float], float]] = {
    ast.USub: operator.neg,
    ast.UAdd: operator.pos,
}
_NAMES = {"pi": math.pi, "e": math.e, "tau": math.tau}


def parse_number(value: object, *, what: str = "value") -> float:
    """A number, or a string of arithmetic on numbers and ``pi`` (``"-pi/2"``, ``"3*pi/4"``).

    The string is parsed, never evaluated as code: only numbers, ``pi``/``e``/``tau`` and
    ``+ - * / **`` are accepted.
    """
    if isinstance(value, bool):
        raise ValueError(f"{what} must be a number, got {value!r}")
    if isinstance(value, (int, float)):
        return float(value)
    if not isinstance(value, str):
        raise ValueError(f"{what} must be a number or an expression string, got {value!r}")

    def ev(node: ast.AST) -> float:
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)):
            return float(node.value)
        if isinstance(node, ast.Name) and node.id in _NAMES:
            return _NAMES[node.id]
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            return _BINARY[type(node.op)](ev(node.left), ev(node.right))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            return _UNARY[type(node.op)](ev(node.operand))
        raise ValueError

    try:
        return float(ev(ast.parse(value.strip(), mode="eval")))
    except (ValueError, SyntaxError, ZeroDivisionError, OverflowError):
        raise ValueError(
            f"{what} {value!r} is not a number or an arithmetic expression in pi"
        ) from None


def _positive(value: object, name: str) -> float:
    x = parse_number(value, what=name)
    if not math.isfinite(x) or x <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return x


class _DefaultDelta(float):
    """The kick ``delta`` when none was given: 0.01 N m, or ``beta`` when that is smaller.

    A float that remembers it was not given, so that a problem copied with a smaller ``beta``
    (:meth:`Problem.replace`) takes the default again instead of blaming a ``delta`` nobody set.
    """

    __slots__ = ()


def _checked_values(
    z0: object, nx: int, beta: object, eps: object, delta: object
) -> tuple[np.ndarray, float, float, float]:
    """``z0, beta, eps, delta`` of a problem, checked and normalised; the checks that need no
    model, so that a problem file can be rejected before its model is built."""
    z0_arr = as_state(z0, nx=nx, what="z0")
    if z0_arr.ndim != 1:
        raise ValueError(f"z0 must be one state of shape ({nx},), got {z0_arr.shape}")
    z0_arr = z0_arr.copy()
    z0_arr.setflags(write=False)
    beta_v = _positive(beta, "beta")
    eps_v = _positive(eps, "eps")
    if isinstance(delta, _DefaultDelta):
        delta_v: float = _DefaultDelta(min(DEFAULT_DELTA, beta_v))
    else:
        delta_v = parse_number(delta, what="delta")
        if not math.isfinite(delta_v) or not 0.0 <= delta_v <= beta_v:
            raise ValueError(f"delta must lie in [0, beta] = [0, {beta_v}], got {delta!r}")
    return z0_arr, beta_v, eps_v, delta_v


def _checked_settings(settings: object) -> Mapping[str, Mapping[str, Any]]:
    """The settings tables, each checked by its options class, frozen."""
    if not isinstance(settings, Mapping):
        raise ValueError(f"settings must be a mapping of tables, got {settings!r}")
    unknown = sorted(set(settings) - set(SETTINGS_KEYS), key=str)
    if unknown:
        raise ValueError(f"unknown settings section(s) {unknown}; allowed: {sorted(SETTINGS_KEYS)}")
    for section, table in settings.items():
        if not isinstance(table, Mapping):
            raise ValueError(f"settings [{section}] must be a table, got {table!r}")
        OPTIONS[section].from_table(table)
    return _frozen(settings)


def _frozen(settings: Mapping[str, Mapping[str, Any]]) -> Mapping[str, Mapping[str, Any]]:
    """Read-only views of the settings tables (copies of them, so the caller's stay theirs)."""
    return MappingProxyType({k: MappingProxyType(dict(v)) for k, v in settings.items()})


#: Kick of the global energy law on ``B`` unless the problem gives one, N m.
DEFAULT_DELTA = 0.01


@dataclass(frozen=True, eq=False)
class Problem:
    """A minimum-time swing-up problem.

    Parameters
    ----------
    model : Acrobot or ControlAffineModel
        The numeric model.
    z0 : array_like, shape (nx,)
        Initial state.
    beta : float
        Torque bound, N m: ``|u| <= beta``.
    eps : float
        The swing-up ends on the surface ``S(z) = Ehat(z) + eps = 0``, J; ``eps > 0`` and below
        the energy range ``E_uu - E_dd`` of the acrobot.
    delta : float
        Kick of the global energy law on the equilibrium set ``B``, N m (``0 <= delta <= beta``).
        Default 0.01 N m, or ``beta`` when ``beta`` is smaller.
    name : str
        Label used in tables and file names.
    settings : mapping
        Per-method settings tables (``feedback``, ``direct``, ``optimal``; see
        :data:`SETTINGS_KEYS`), validated by the options classes of :mod:`acrobot_ocp.options`
        when the problem is built and kept as given; :meth:`options` returns them validated.
    description : str
        Free text.
    target : {"energy", "upright", "catch"} or Target
        The terminal set (see :mod:`acrobot_ocp.terminal`): the surface ``S = 0`` (default),
        the upright point, or the boundary of the saturated LQR's estimated region of
        attraction ``V(w) = rho``. A name is resolved when the problem is built (see
        :func:`resolve_target`) and the model returned by :attr:`model` then carries the set;
        :attr:`terminal_set` is the resolved :class:`~acrobot_ocp.terminal.Target`.
    """

    model: ControlAffineModel
    z0: np.ndarray
    beta: float
    eps: float = 0.1
    delta: float = _DefaultDelta(DEFAULT_DELTA)
    name: str = "problem"
    settings: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    description: str = ""
    target: str | Target = "energy"

    def __post_init__(self) -> None:
        z0, beta, eps, delta = _checked_values(
            self.z0, self.model.nx, self.beta, self.eps, self.delta
        )
        object.__setattr__(self, "z0", z0)
        object.__setattr__(self, "beta", beta)
        object.__setattr__(self, "eps", eps)
        object.__setattr__(self, "delta", delta)
        if not isinstance(self.target, Target):
            check_target_name(self.target)
        if isinstance(self.model, Acrobot):
            energies = self.model.equilibrium_energies()
            gap = energies["E_uu"] - energies["E_dd"]
            if self.eps >= gap:
                raise ValueError(
                    f"eps = {self.eps} must be smaller than the energy range E_uu - E_dd = "
                    f"{gap:.6g} J: the surface Ehat = -eps would lie below the lowest energy"
                )
        object.__setattr__(self, "settings", _checked_settings(self.settings))
        # The base model first: a copy (replace) of a problem with a target starts from it.
        object.__setattr__(self, "model", base_model(self.model))
        object.__setattr__(self, "model", with_target(self.model, resolve_target(self)))

    @property
    def terminal_set(self) -> Target:
        """The resolved terminal set (``Target()`` for the energy surface)."""
        return getattr(self.model, "target", None) or Target()

    @overload
    def options(self, method: Literal["feedback"]) -> FeedbackOptions: ...
    @overload
    def options(self, method: Literal["direct"]) -> DirectOptions: ...
    @overload
    def options(self, method: Literal["optimal"]) -> RefineOptions: ...
    @overload
    def options(self, method: str) -> Any: ...

    def options(self, method: str) -> Any:
        """The validated options of one settings table (defaults where the table has none).

        Parameters
        ----------
        method : {"feedback", "direct", "optimal"}
            The table: :class:`~acrobot_ocp.options.FeedbackOptions`,
            :class:`~acrobot_ocp.options.DirectOptions` or
            :class:`~acrobot_ocp.options.RefineOptions`.
        """
        # Cheap (a dozen keys), and the table was checked when the problem was built.
        return options_class(method).from_table(self.section(method))

    @property
    def already_reached(self) -> bool:
        """``z0`` lies on the target or beyond it: ``S(z0) >= 0``, the minimum time is 0.

        For the catch set ``g = rho - V >= 0`` means inside it; for a vector terminal
        constraint (a target point), ``g(z0) = 0``.
        """
        value = np.asarray(self.S(self.z0), dtype=float)
        return bool(value >= 0.0) if value.size == 1 else bool(np.all(value == 0.0))

    def require_unreached(self, where: str = "") -> None:
        """Raise a one-line ``ValueError`` when :attr:`already_reached`: nothing to solve.

        Solvers of the minimum time call this at their entry, so that such a problem is
        reported as what it is (tf = 0) and not as a failing bound further down.
        """
        if not self.already_reached:
            return
        value = np.asarray(self.S(self.z0), dtype=float).reshape(-1)
        where_z0 = (
            f"at or above the target surface (S(z0) = {value[0]:.6g} >= 0)"
            if value.size == 1
            else "on the target point (g(z0) = 0)"
        )
        prefix = f"{where}: " if where else ""
        raise ValueError(
            f"{prefix}{self.name}: z0 is already {where_z0}: the target is reached at tf = 0, "
            "nothing to solve"
        )

    def section(self, method: str) -> Mapping[str, Any]:
        """Settings table of one method (empty when the file has none)."""
        return self.settings.get(method, MappingProxyType({}))

    def terminal_function(self) -> ca.Function:
        """CasADi ``z -> g(z)`` of the terminal constraint ``g(z) = 0`` (the surface ``S``)."""
        return self.model.terminal_function(self.eps)

    def S(self, z: object) -> np.ndarray | float:
        """Terminal constraint value(s) at a state or a batch of states."""
        arr = as_state(z, nx=self.model.nx)
        fn = self.terminal_function()
        out = np.array(fn(arr.T)).T
        if arr.ndim == 1:
            out = out.reshape(-1)
            return float(out[0]) if out.size == 1 else out
        return out[:, 0] if out.shape[1] == 1 else out

    def replace(self, **changes: Any) -> Problem:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def __getstate__(self) -> dict[str, Any]:
        # The frozen settings tables are read-only views, which do not pickle.
        state = dict(self.__dict__)
        state["settings"] = {k: dict(v) for k, v in self.settings.items()}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, value)
        object.__setattr__(self, "settings", _frozen(state["settings"]))
        self.z0.setflags(write=False)  # as __post_init__ leaves it (unpickled, it owns its data)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data description (model name and parameters, z0, beta, eps, delta, settings;
        with a target other than ``"energy"`` also ``target`` and ``target_set``)."""
        params = getattr(self.model, "params", None)
        out: dict[str, Any] = {
            "name": self.name,
            "model": getattr(self.model, "name", type(self.model).__name__),
            "model_params": params.to_dict() if params is not None else None,
            "z0": self.z0.tolist(),
            "beta": self.beta,
            "eps": self.eps,
            "delta": float(self.delta),
            "settings": {k: dict(v) for k, v in self.settings.items()},
        }
        if self.terminal_set.kind != "energy":
            out["target"] = self.terminal_set.kind
            out["target_set"] = self.terminal_set.to_dict()
        return out


def _upright_turns(problem: Problem) -> tuple[np.ndarray, str]:
    """The upright state nearest, in whole turns of each angle, to the end of the start guess.

    The start guess of the direct solver is the energy law's trajectory to ``S = 0``
    (:func:`acrobot_ocp.simulation.simulate`); its end angles rounded to multiples of
    ``2 pi`` give the centre ``(2 pi k1, 2 pi k2, 0, 0)``. A model that is not an acrobot has
    no angles: its centre is the origin.
    """
    nx = int(problem.model.nx)
    if not isinstance(problem.model, Acrobot):
        return np.zeros(nx), "the origin"
    from .simulation import simulate  # late: the simulator imports this module

    guess = simulate(replace(problem, target="energy"), balance=False)
    z_end = np.asarray(guess.z[-1], dtype=float)
    turns = np.round(z_end[:2] / (2.0 * math.pi))
    center = np.zeros(nx)
    center[:2] = 2.0 * math.pi * turns
    how = (
        f"angles (z1, z2) = 2 pi * ({int(turns[0])}, {int(turns[1])}): the multiples of 2 pi "
        f"nearest to the end of the energy-law start guess (t = {guess.tf:.6g} s, "
        f"z1 = {z_end[0]:.6g}, z2 = {z_end[1]:.6g})"
    )
    return center, how


def resolve_target(problem: Problem) -> Target:
    """The terminal set that ``problem.target`` names, resolved on ``problem``.

    ``"upright"`` is the point ``(2 pi k1, 2 pi k2, 0, 0)`` nearest to the end of the
    energy-law start guess (the origin for a model without angles); ``"catch"`` is the
    ellipsoid ``V(w) = w^T P w = rho`` about that point, ``P`` from the LQR designed with the
    ``[feedback]`` weights ``Q``, ``R`` and ``rho`` the estimated region of attraction of the
    saturated LQR (:func:`acrobot_ocp.roa.catch_level`, cached per model, ``beta`` and
    weights). A :class:`~acrobot_ocp.terminal.Target` is returned as given.
    """
    if isinstance(problem.target, Target):
        return problem.target
    kind = check_target_name(problem.target)
    if kind == "energy":
        return Target()
    center, how = _upright_turns(problem)
    if kind == "upright":
        return Target.point(center, how=f"upright point at {how}")
    if not isinstance(problem.model, Acrobot):
        raise ValueError(
            "target 'catch' needs an acrobot (the LQR design); give a "
            "Target.ellipsoid(P, rho, center) for another model"
        )
    from .roa import catch_level  # late: the estimate simulates the closed loop

    opts = problem.options("feedback")
    est = catch_level(problem.model, problem.beta, opts.Q, opts.R)
    return Target.ellipsoid(est.P, est.rho, center, how=f"{est.how}; centre at {how}")


def _problem_from_table(
    table: Mapping[str, Any], *, origin: str, base: Path, default_name: str
) -> Problem:
    unknown = sorted(set(table) - PROBLEM_KEYS)
    if unknown:
        raise ValueError(f"{origin}: unknown key(s) {unknown}; allowed: {sorted(PROBLEM_KEYS)}")
    for key in ("z0", "beta"):
        if key not in table:
            raise ValueError(f"{origin}: missing required key {key!r}")
    model_ref = table.get("model", DEFAULT_MODEL)
    if not isinstance(model_ref, str):
        raise ValueError(f"{origin}: 'model' must be a preset name or a path, got {model_ref!r}")
    if model_ref.endswith(".toml") and not Path(model_ref).is_absolute():
        model_ref = str(base / model_ref)
    z0_raw = table["z0"]
    if not isinstance(z0_raw, list):
        raise ValueError(f"{origin}: 'z0' must be a list of 4 numbers, got {z0_raw!r}")
    settings = {k: table[k] for k in SETTINGS_KEYS if k in table}
    for k, v in settings.items():
        if not isinstance(v, Mapping):
            raise ValueError(f"{origin}: [{k}] must be a table")
    try:
        z0 = [parse_number(v, what=f"z0[{i}]") for i, v in enumerate(z0_raw)]
        for i, v in enumerate(z0):
            if not math.isfinite(v):
                raise ValueError(f"z0[{i}] is non-finite (NaN or inf), got {z0_raw[i]!r}")
        params = load_model(model_ref)
        beta, eps = table["beta"], table.get("eps", 0.1)
        # Absent: the default, which follows beta (a delta nobody wrote is never blamed).
        delta = table.get("delta", _DefaultDelta(DEFAULT_DELTA))
        # Everything that needs no model is checked before the model is built (seconds of
        # symbolic work on a first run), so that a bad file is answered at once.
        _checked_values(np.array(z0), Acrobot.nx, beta, eps, delta)
        _checked_settings(settings)
        check_target_name(table.get("target", "energy"))
        return Problem(
            model=make_acrobot(params),
            z0=np.array(z0),
            beta=beta,
            eps=eps,
            delta=delta,
            name=str(table.get("name", default_name)),
            settings=settings,
            description=str(table.get("description", "")),
            target=check_target_name(table.get("target", "energy")),
        )
    except ValueError as exc:
        raise ValueError(f"{origin}: {exc}") from None


def _resolve(path: str | Path) -> Path:
    """A path as given, or a file name of the shipped ``problems/`` folder."""
    p = Path(path)
    if p.exists():
        return p
    # "table1.toml" and "problems/table1.toml" also name the shipped files, so the examples of
    # the README work from any directory.
    shipped = data_dir("problems") / p.name
    if p.parent in (Path(), Path("problems")) and shipped.exists():
        return shipped
    raise FileNotFoundError(f"{p}: no such problem file")


def load_problem(path: str | Path) -> Problem:
    """Read one problem file (``problems/*.toml``).

    Raises
    ------
    ValueError
        Malformed TOML, unknown or missing keys, invalid values; the message names the file
        and the key. A suite file is rejected here (use :func:`load_suite`).
    """
    path = _resolve(path)
    table = read_toml(path)
    if "cases" in table or "case" in table:
        raise ValueError(f"{path}: is a suite file (has 'cases'); use load_suite / load_problems")
    return _problem_from_table(table, origin=str(path), base=path.parent, default_name=path.stem)


def load_suite(path: str | Path) -> list[Problem]:
    """Read a suite file: ``cases = [paths]`` and/or inline ``[[case]]`` tables.

    An optional ``[defaults]`` table gives keys shared by the inline cases.
    """
    path = _resolve(path)
    table = read_toml(path)
    unknown = sorted(set(table) - {"cases", "case", "defaults", "name", "description"})
    if unknown:
        raise ValueError(
            f"{path}: unknown suite key(s) {unknown}; "
            "allowed: cases, case, defaults, name, description"
        )
    if "cases" not in table and "case" not in table:
        raise ValueError(f"{path}: a suite needs 'cases = [...]' or [[case]] tables")
    problems: list[Problem] = []
    for ref in table.get("cases", []):
        if not isinstance(ref, str):
            raise ValueError(f"{path}: entries of 'cases' must be file paths, got {ref!r}")
        problems.append(load_problem(path.parent / ref))
    defaults = table.get("defaults", {})
    for i, case in enumerate(table.get("case", [])):
        merged = {**defaults, **case}
        problems.append(
            _problem_from_table(
                merged,
                origin=f"{path} [[case]] #{i + 1}",
                base=path.parent,
                default_name=f"{path.stem}_{i + 1:02d}",
            )
        )
    return problems


def load_problems(paths: Iterable[str | Path]) -> list[Problem]:
    """Read problem and suite files alike, in order."""
    out: list[Problem] = []
    for p in paths:
        resolved = _resolve(p)
        table = read_toml(resolved)
        out.extend(
            load_suite(resolved)
            if ("cases" in table or "case" in table)
            else [load_problem(resolved)]
        )
    return out
