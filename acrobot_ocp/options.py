"""Solver settings: one frozen, validated dataclass per settings table of a problem file.

A problem file may hold a ``[feedback]``, a ``[direct]`` and an ``[optimal]`` table (see
:mod:`acrobot_ocp.problem`). Each table is described here once, by the fields of
:class:`FeedbackOptions`, :class:`DirectOptions` and :class:`RefineOptions`: a type, a default
(the one the method uses when the key is absent), a valid range and a description with units.
The allowed keys of a problem file (:data:`acrobot_ocp.problem.SETTINGS_KEYS`) are derived from
these fields, so the list of keys cannot drift from what the methods read. A few fields are
arguments of a method only (how many processes, step bounds, which checks run): they are
validated the same way but are not keys of a table (see :class:`RefineOptions`).

Every value is checked when the options are built, and an error is one line that names the
source and the key::

    problems/x.toml: [direct] N must be an integer >= 2, got 50.7

Integer fields take integers (an integral float such as ``50.0`` too, never ``50.7``, a
string or a bool); number fields take real numbers (not strings, not bools); switches take
``true``/``false`` only.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar, TypeVar

import numpy as np

__all__ = [
    "OPTIONS",
    "DirectOptions",
    "FeedbackOptions",
    "RefineOptions",
    "Rule",
    "options_class",
    "settings_keys",
]

_O = TypeVar("_O", bound="_Options")

#: Default step-size bound of the optimal chain's accurate integration, s (tf moves < 1e-10
#: when halved).
H_FINE = 0.005
#: Step-size bound of the search phase (multi-start candidates), s; states to ~1e-6 there.
H_COARSE = 0.03


class _Invalid(Exception):
    """A value outside its rule; the caller adds the source and the key."""


def _is_bool(value: object) -> bool:
    return isinstance(value, (bool, np.bool_))


def _real(value: object) -> float:
    if _is_bool(value) or not isinstance(value, numbers.Real):
        raise _Invalid
    return float(value)


def _integer(value: object) -> int:
    if isinstance(value, numbers.Integral) and not _is_bool(value):
        return int(value)
    number = _real(value)
    if not (math.isfinite(number) and number.is_integer()):
        raise _Invalid
    return int(number)


_Weight = float | tuple[float, ...] | tuple[tuple[float, ...], ...]


def _weight(value: object) -> _Weight:
    """A state weight: a number (times the identity), a diagonal of 4, or a 4x4 matrix."""
    if isinstance(value, (str, bytes, Mapping)) or _is_bool(value):
        raise _Invalid
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise _Invalid from None
    if arr.shape not in ((), (4,), (4, 4)) or not np.all(np.isfinite(arr)):
        raise _Invalid
    matrix = arr * np.eye(4) if arr.ndim == 0 else np.diag(arr) if arr.ndim == 1 else arr
    if np.min(np.linalg.eigvalsh(0.5 * (matrix + matrix.T))) < 0.0:
        raise _Invalid
    if arr.ndim == 0:
        return float(arr)
    if arr.ndim == 1:
        return tuple(float(x) for x in arr)
    return tuple(tuple(float(x) for x in row) for row in arr)


@dataclass(frozen=True)
class Rule:
    """What one option accepts.

    Parameters
    ----------
    kind : {"int", "float", "bool", "choice", "int_list", "weight"}
        The type: an integer, a real number, ``true``/``false``, one of ``choices``, a list of
        integers, or a state weight (a number, a diagonal of 4 or a 4x4 positive semidefinite
        matrix).
    low : float, optional
        Lower bound of a number (of each entry of an ``int_list``).
    strict : bool
        ``low`` itself is excluded (``> low`` rather than ``>= low``).
    finite : bool
        Infinity is rejected (NaN always is).
    optional : bool
        ``None`` is accepted: the method then chooses (see the field's description).
    choices : tuple of str
        The accepted words of a ``"choice"``.
    fold : bool
        Words are compared case-insensitively and stored in lower case.
    """

    kind: str
    low: float | None = None
    strict: bool = False
    finite: bool = True
    optional: bool = False
    choices: tuple[str, ...] = ()
    fold: bool = False

    def describe(self) -> str:
        """The requirement in words, as the error messages state it."""
        bound = ""
        if self.low is not None:
            bound = f" {'>' if self.strict else '>='} {self.low:g}"
        positive = self.kind == "int" and self.low == 0.0 and self.strict
        text = {
            "int": "a positive integer" if positive else f"an integer{bound}",
            "float": f"a {'finite ' if self.finite else ''}number{bound}",
            "bool": "true or false",
            "choice": "one of " + ", ".join(repr(c) for c in self.choices),
            "int_list": f"a list of integers{bound}",
            "weight": "a number >= 0, a list of 4 numbers >= 0 or a 4x4 positive "
            "semidefinite matrix",
        }[self.kind]
        return text

    def _bounded(self, number: float) -> None:
        if math.isnan(number) or (self.finite and math.isinf(number)):
            raise _Invalid
        if self.low is not None and (number <= self.low if self.strict else number < self.low):
            raise _Invalid

    def check(self, value: object) -> Any:
        """The value, normalised (``int``, ``float``, ``tuple``...); ``_Invalid`` if it breaks
        the rule."""
        if value is None and self.optional:
            return None
        if self.kind == "int":
            out: Any = _integer(value)
            self._bounded(out)
        elif self.kind == "float":
            out = _real(value)
            self._bounded(out)
        elif self.kind == "bool":
            if not _is_bool(value):
                raise _Invalid
            out = bool(value)
        elif self.kind == "choice":
            if not isinstance(value, str):
                raise _Invalid
            out = value.lower() if self.fold else value
            if out not in self.choices:
                raise _Invalid
        elif self.kind == "int_list":
            if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
                raise _Invalid
            out = tuple(_integer(v) for v in value)
            for v in out:
                self._bounded(v)
        elif self.kind == "weight":
            out = _weight(value)
        else:  # pragma: no cover - a wrong Rule is a programming error
            raise AssertionError(f"unknown rule kind {self.kind!r}")
        return out


def _option(default: Any, rule: Rule) -> Any:
    """A dataclass field with its rule in the metadata: a key of the settings table."""
    return field(default=default, metadata={"rule": rule, "table": True})


def _argument(default: Any, rule: Rule) -> Any:
    """A field that only a method's argument sets (validated, but not a key of the table)."""
    return field(default=default, metadata={"rule": rule, "table": False})


def _rule(f: Any) -> Rule:
    rule: Rule = f.metadata["rule"]
    return rule


def _prefix(source: str) -> str:
    return f"{source}: " if source else ""


@dataclass(frozen=True)
class _Options:
    """Common behaviour: validation on construction, ``from_table``, ``merged``, ``to_dict``."""

    #: Name of the settings table of a problem file that these options describe.
    table: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            object.__setattr__(self, f.name, self._checked(f.name, value, f"[{self.table}] "))

    @classmethod
    def _checked(cls, key: str, value: object, label: str) -> Any:
        rule = _rule(next(f for f in fields(cls) if f.name == key))
        try:
            return rule.check(value)
        except (_Invalid, TypeError, ValueError, OverflowError):
            raise ValueError(f"{label}{key} must be {rule.describe()}, got {value!r}") from None

    @classmethod
    def keys(cls) -> frozenset[str]:
        """The keys of the table: the field names, less those only an argument sets."""
        return frozenset(f.name for f in fields(cls) if f.metadata["table"])

    @classmethod
    def from_table(cls: type[_O], table: Mapping[str, Any] | None, *, source: str = "") -> _O:
        """Validated options from a settings table (absent keys take their defaults).

        Parameters
        ----------
        table : mapping or None
            The ``[feedback]``, ``[direct]`` or ``[optimal]`` table of a problem file (``None``
            or empty: all defaults).
        source : str
            Where the table comes from (a file, a function), put in front of error messages.

        Raises
        ------
        ValueError
            One line naming the source, the table and the key: an unknown key, a value of the
            wrong type or out of range.
        """
        table = {} if table is None else table
        if not isinstance(table, Mapping):
            raise ValueError(f"{_prefix(source)}[{cls.table}] must be a table, got {table!r}")
        unknown = sorted(set(table) - cls.keys(), key=str)
        if unknown:
            raise ValueError(
                f"{_prefix(source)}unknown key(s) {unknown} in [{cls.table}]; "
                f"allowed: {sorted(cls.keys())}"
            )
        try:
            return cls(**table)
        except ValueError as exc:
            raise ValueError(f"{_prefix(source)}{exc}") from None

    def merged(self: _O, *, source: str = "", **given: Any) -> _O:
        """A copy with the keyword arguments that are not ``None`` put in, validated.

        This is how a method's explicit arguments win over the problem's table:
        ``problem.options("direct").merged(source="solve_min_time", N=N, tol=tol)``. An error
        names ``source`` and the argument (``"solve_min_time: N must be an integer >= 2, got
        2.5"``).
        """
        unknown = sorted(set(given) - {f.name for f in fields(self)})
        if unknown:
            raise ValueError(f"{_prefix(source)}unknown option(s) {unknown}")
        changes = {
            k: self._checked(k, v, _prefix(source)) for k, v in given.items() if v is not None
        }
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON data of every field: tuples as lists, an infinite bound as ``"inf"``."""

        def plain(value: Any) -> Any:
            if isinstance(value, tuple):
                return [plain(v) for v in value]
            if isinstance(value, float) and math.isinf(value):
                return "inf" if value > 0 else "-inf"
            return value

        return {f.name: plain(getattr(self, f.name)) for f in fields(self)}


_POSITIVE = Rule("float", low=0.0, strict=True)


@dataclass(frozen=True)
class FeedbackOptions(_Options):
    """The ``[feedback]`` table: the energy law and its simulation (read by
    :func:`acrobot_ocp.simulate.simulate`).

    Parameters
    ----------
    law : {"global", "reduced"}
        The energy law: with the kick ``u = delta`` on the equilibrium set ``B`` (global) or
        without (reduced).
    on_B_tol : float
        Tolerance of the "on B" test of the global law, rad and kg m^2/s; > 0.
    kick_duration : float
        How long the kick ``u = delta`` is held once the state is on ``B``, s; > 0.
    balance : bool
        Continue after the surface with the coast and the saturated LQR balance.
    Q : float, list of 4 or 4x4
        State weight of the LQR (a number times the identity, a diagonal, or a matrix);
        positive semidefinite.
    R : float
        Control weight of the LQR, 1/(N m)^2; > 0.
    catch_level : float
        The LQR takes over when ``x^T P x`` falls below this level (dimensionless); > 0.
    hold_time : float
        Simulated time of the balance phase after the catch, s; >= 0.
    max_time : float or None
        Simulated time limit, s; > 0. ``None``: 100 s, or 300 s with ``balance`` (the coast to
        the catch can take minutes), see :meth:`time_limit`.
    max_switches : int
        Largest number of sign switches of the energy law; >= 0.
    rtol, atol : float
        Relative and absolute tolerances of the DOP853 integrator; > 0.
    max_step : float
        Largest integrator step, s; > 0, may be ``inf``.
    """

    table: ClassVar[str] = "feedback"

    law: str = _option("global", Rule("choice", choices=("global", "reduced")))
    on_B_tol: float = _option(1e-6, _POSITIVE)
    kick_duration: float = _option(0.1, _POSITIVE)
    balance: bool = _option(False, Rule("bool"))
    # _option returns a dataclasses.field (ruff cannot see that through the union type).
    Q: _Weight = _option((10.0, 10.0, 1.0, 1.0), Rule("weight"))  # noqa: RUF009
    R: float = _option(1.0, _POSITIVE)
    catch_level: float = _option(10.0, _POSITIVE)
    hold_time: float = _option(5.0, Rule("float", low=0.0))
    max_time: float | None = _option(None, Rule("float", low=0.0, strict=True, optional=True))
    max_switches: int = _option(10000, Rule("int", low=0))
    rtol: float = _option(1e-12, _POSITIVE)
    atol: float = _option(1e-12, _POSITIVE)
    max_step: float = _option(math.inf, Rule("float", low=0.0, strict=True, finite=False))

    def time_limit(self, balance: bool | None = None) -> float:
        """The simulated time limit, s: ``max_time``, else 300 s with balance and 100 s without.

        ``balance`` overrides the table's switch (a method's explicit argument).
        """
        if self.max_time is not None:
            return self.max_time
        return 300.0 if (self.balance if balance is None else balance) else 100.0


@dataclass(frozen=True)
class DirectOptions(_Options):
    """The ``[direct]`` table: direct multiple shooting (read by
    :func:`acrobot_ocp.ocp.solve_min_time`).

    Parameters
    ----------
    N : int
        Number of control intervals; >= 2.
    substeps : int
        RK4 steps per control interval, at least; >= 1.
    substep_tol : float
        Largest error of the RK4 steps over one interval along the warm start, relative to the
        state scale: ``substeps`` doubles until it holds (see
        :func:`~acrobot_ocp.ocp.transcription.accurate_substeps`); > 0, ``inf`` keeps
        ``substeps``.
    integrator : {"rk4", "cvodes"}
        Integrator over one interval (case-insensitive).
    tf_max : float or None
        Upper bound on the final time, s; > 0 and finite. ``None``: the warm start's final time.
    max_iter : int
        IPOPT iteration cap per attempt; >= 1.
    intervals_per_arc : int
        A warm start of more than 10 bang arcs (a long swing-up) is solved on at least this
        many intervals per arc; >= 0, 0 keeps ``N``.
    iterations_per_arc : int
        The IPOPT iteration cap of a long swing-up is at least this many per arc; >= 1.
    tol : float
        IPOPT tolerance (``tol`` and ``constr_viol_tol``); > 0.
    warm_start : {"feedback", "constant"}
        Without an explicit guess, start from the simulated feedback law or from a constant
        guess (which needs ``tf_max``).
    fallback : bool
        Run the further strategies when the first one fails.
    align_switches : bool or None
        The grid has a node on every switch of the warm start (see
        :func:`~acrobot_ocp.ocp.warmstart.knot_grid`), or is uniform (``false``). ``None``
        (the key left out): aligned for a long swing-up, uniform for any other problem.
    """

    table: ClassVar[str] = "direct"

    N: int = _option(100, Rule("int", low=2))
    substeps: int = _option(4, Rule("int", low=1))
    substep_tol: float = _option(1e-3, Rule("float", low=0.0, strict=True, finite=False))
    integrator: str = _option("rk4", Rule("choice", choices=("rk4", "cvodes"), fold=True))
    tf_max: float | None = _option(None, Rule("float", low=0.0, strict=True, optional=True))
    max_iter: int = _option(200, Rule("int", low=1))
    intervals_per_arc: int = _option(10, Rule("int", low=0))
    iterations_per_arc: int = _option(50, Rule("int", low=1))
    tol: float = _option(1e-10, _POSITIVE)
    warm_start: str = _option("feedback", Rule("choice", choices=("feedback", "constant")))
    fallback: bool = _option(True, Rule("bool"))
    align_switches: bool | None = _option(None, Rule("bool", optional=True))


@dataclass(frozen=True)
class RefineOptions(_Options):
    """The ``[optimal]`` table: the time-optimal refinement (read by
    :func:`acrobot_ocp.optimal.refine`).

    Parameters
    ----------
    seed : int
        Seed of the perturbed starts and of the field of extremals; >= 0.
    n_starts : int
        Randomly perturbed starts around the best structure; >= 0.
    N_list : list of int
        Grids of extra direct solutions whose structures are starts (each >= 2; default none).
    tol : float
        Tolerance of the switching-time polish on the KKT residual; > 0.
    max_arcs : int
        Structures with more arcs are not tried; >= 1.
    max_rounds : int or None
        Rounds of the structure search after the starts; >= 0. ``None``: 0 when the field of
        extremals gave starts, else 3.
    explore_margin : float
        Optima with ``tf <= (1 + margin) tf_best`` are explored (dimensionless); >= 0.
    field_samples : int
        Extremals sampled from ``z0`` (0: no field); >= 0.
    field_starts : int
        The earliest distinct sampled extremals used as starts; >= 0.
    processes : int or None
        Forked processes of the search, the field and the checks; > 0. ``None``:
        :func:`~acrobot_ocp.parallel.default_processes`. An argument only.
    h_max, h_search : float
        Step bounds of the accurate and of the search integrations, s; > 0. Arguments only
        (the defaults are ``H_FINE`` and ``H_COARSE`` of :mod:`acrobot_ocp.optimal.flow`).
    check_doubling : bool
        Re-solve with halved steps and report the change of ``tf``. An argument only.
    verify_pmp : bool
        Verify the result against Pontryagin's conditions. An argument only.
    neighbours : bool
        Try the structures with one arc more or fewer and with two more. An argument only.
    """

    table: ClassVar[str] = "optimal"

    seed: int = _option(0, Rule("int", low=0))
    n_starts: int = _option(2, Rule("int", low=0))
    N_list: tuple[int, ...] = _option((), Rule("int_list", low=2))
    tol: float = _option(1e-12, _POSITIVE)
    max_arcs: int = _option(40, Rule("int", low=1))
    max_rounds: int | None = _option(None, Rule("int", low=0, optional=True))
    explore_margin: float = _option(0.0, Rule("float", low=0.0))
    field_samples: int = _option(2048, Rule("int", low=0))
    field_starts: int = _option(4, Rule("int", low=0))
    # Arguments of refine only: the defaults of its signature.
    processes: int | None = _argument(None, Rule("int", low=0, strict=True, optional=True))
    h_max: float = _argument(H_FINE, _POSITIVE)
    h_search: float = _argument(H_COARSE, _POSITIVE)
    check_doubling: bool = _argument(True, Rule("bool"))
    verify_pmp: bool = _argument(True, Rule("bool"))
    neighbours: bool = _argument(True, Rule("bool"))


#: The options class of each settings table, keyed by the table's name.
OPTIONS: Mapping[str, type[_Options]] = {
    cls.table: cls for cls in (FeedbackOptions, DirectOptions, RefineOptions)
}


def settings_keys() -> dict[str, frozenset[str]]:
    """The allowed keys of each settings table: the fields of its options class."""
    return {name: cls.keys() for name, cls in OPTIONS.items()}


def options_class(table: str) -> type[_Options]:
    """The options class of a settings table (``"feedback"``, ``"direct"``, ``"optimal"``)."""
    try:
        return OPTIONS[table]
    except KeyError:
        raise ValueError(f"unknown settings table {table!r}; allowed: {sorted(OPTIONS)}") from None
