"""Sweeps: many problems at once over grids or random samples of ``z0`` and ``beta``.

A sweep spec (TOML) describes a deterministic list of points; :func:`run_sweep` evaluates
them with one of three back ends (``serial``, ``processes``, ``dask``) and appends one CSV row
per finished point to ``OUT/results.csv``, flushed at once, so that an interrupted sweep
resumes where it stopped: on restart the points already in the table are skipped.

Spec file::

    name = "hanging_map"                  # optional label
    model = "banavar_mahindrakar"         # preset name or model TOML path
    eps = 0.1                             # J
    delta = 0.01                          # optional, N m
    beta = 4.0                            # N m: a number, a list, or {start, stop, num}
    z0 = ["pi", 0.0, 0.0, 0.0]            # base state; swept components replace entries
    evaluate = "compare"                  # "compare" (default) or "feedback"
    [grid]                                # either a grid ...
    z1 = {start = "pi - 0.5", stop = "pi + 0.5", num = 5}
    z3 = [-0.5, 0.0, 0.5]
    # [random]                            # ... or a random sample
    # n = 20
    # seed = 0
    # z1 = {low = "pi - 0.5", high = "pi + 0.5"}
    [direct]                              # optional per-method settings (see SETTINGS_KEYS)
    N = 100

What crosses process boundaries is plain data (a point is a dict of the model name, ``z0``,
``beta``, ``eps``, ``delta`` and settings): each worker rebuilds its :class:`Problem`, because
CasADi objects do not pickle; models are cached per worker, so the rebuild is cheap after the
first point.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from .compare import SUMMARY_COLUMNS
from .params import load_model, read_toml
from .problem import SETTINGS_KEYS, Problem, parse_number

__all__ = [
    "BACKENDS",
    "COMPARE_COLUMNS",
    "FEEDBACK_COLUMNS",
    "POINT_FUNCTIONS",
    "SweepResult",
    "SweepSpec",
    "evaluate_point",
    "feedback_point",
    "load_results",
    "load_sweep_spec",
    "point_problem",
    "run_sweep",
    "sweep_spec_from_dict",
]

BACKENDS = ("serial", "processes", "dask")

#: Columns of :func:`evaluate_point`: the flat record of ``CaseComparison.summary()``.
COMPARE_COLUMNS: tuple[str, ...] = SUMMARY_COLUMNS

#: Columns of :func:`feedback_point` (the energy law only: cheap maps of the feedback time):
#: the comparison's inputs and feedback columns, then the simulation's outcome.
FEEDBACK_COLUMNS: tuple[str, ...] = (
    *SUMMARY_COLUMNS[: SUMMARY_COLUMNS.index("switches_feedback") + 1],
    "success",
    "status",
    "message",
)

#: Columns the engine writes before the point function's own.
ID_COLUMNS = ("point_id", "index")

_COMPONENTS = ("z1", "z2", "z3", "z4")
_AXES = (*_COMPONENTS, "beta")
_SPEC_KEYS = frozenset(
    {"name", "description", "model", "eps", "delta", "beta", "z0", "evaluate", "grid", "random"}
) | frozenset(SETTINGS_KEYS)
_RESULTS_FILE = "results.csv"
_SPEC_FILE = "sweep.json"


# ------------------------------------------------------------------------------ point functions
def point_problem(point: Mapping[str, Any]) -> Problem:
    """Rebuild the :class:`Problem` of one sweep point (plain data -> model objects).

    Parameters
    ----------
    point : mapping
        A point of :attr:`SweepSpec.points`: ``model``, ``z0`` (4 floats), ``beta``, ``eps``,
        ``delta``, ``settings`` and ``name``.
    """
    from .dynamics import make_acrobot

    return Problem(
        model=make_acrobot(point["model"]),
        z0=np.asarray(point["z0"], dtype=float),
        beta=point["beta"],
        eps=point["eps"],
        delta=point["delta"],
        name=point["name"],
        settings={k: dict(v) for k, v in point["settings"].items()},
    )


def _inputs(point: Mapping[str, Any]) -> dict[str, Any]:
    z = point["z0"]
    return {
        "name": point["name"],
        "z1": z[0],
        "z2": z[1],
        "z3": z[2],
        "z4": z[3],
        "beta": point["beta"],
        "eps": point["eps"],
    }


def evaluate_point(point: Mapping[str, Any]) -> dict[str, Any]:
    """Feedback vs direct vs optimal for one point: ``compare_case(problem).summary()``.

    ``N`` is taken from the point's ``[direct]`` settings and ``seed`` from ``[optimal]``
    (defaults 100 and 0). Returns the flat record of :data:`COMPARE_COLUMNS`.
    """
    from .compare import compare_case

    problem = point_problem(point)
    settings = point["settings"]
    N = int(settings.get("direct", {}).get("N", 100))
    seed = int(settings.get("optimal", {}).get("seed", 0))
    return dict(compare_case(problem, N=N, seed=seed).summary())


def feedback_point(point: Mapping[str, Any]) -> dict[str, Any]:
    """The energy law only: feedback time and switch count (:data:`FEEDBACK_COLUMNS`)."""
    from .simulate import simulate

    traj = simulate(point_problem(point))
    return {
        **_inputs(point),
        "tf_feedback": float(traj.tf),
        "switches_feedback": len(traj.switch_times),
        "success": bool(traj.success),
        "status": str(traj.reason),
        "message": str(traj.message),
    }


#: The point functions a spec can name with ``evaluate = ...``, with their columns.
POINT_FUNCTIONS: Mapping[str, tuple[Callable[[Mapping[str, Any]], dict], tuple[str, ...]]] = (
    MappingProxyType(
        {
            "compare": (evaluate_point, COMPARE_COLUMNS),
            "feedback": (feedback_point, FEEDBACK_COLUMNS),
        }
    )
)


def _with_inputs(columns: Sequence[str]) -> tuple[str, ...]:
    """Columns with the point's inputs (name, z1..z4, beta, eps) first when a function omits
    them: every table says where each of its points is."""
    inputs = ("name", *_COMPONENTS, "beta", "eps")
    return (*(c for c in inputs if c not in columns), *columns)


def _run_point(
    fn: Callable[[Mapping[str, Any]], Mapping[str, Any]], point: Mapping[str, Any]
) -> tuple[str, dict[str, Any]]:
    """Evaluate one point in a worker; an exception becomes a record (failure is data).

    Only ``Exception`` is caught: ``KeyboardInterrupt``/``SystemExit`` stop the sweep.
    """
    try:
        record = dict(fn(point))
    except Exception as exc:
        text = " ".join(str(exc).split()) or type(exc).__name__
        record = {**_inputs(point), "status": "error", "message": f"{type(exc).__name__}: {text}"}
    return point["id"], record


# --------------------------------------------------------------------------------------- spec
def _where(origin: str, key: str) -> str:
    return f"{origin}: {key}" if origin else key


def _number(value: object, key: str, origin: str) -> float:
    try:
        x = parse_number(value, what=key)
    except ValueError as exc:
        raise ValueError(f"{origin}: {exc}") from None
    if not math.isfinite(x):
        raise ValueError(f"{_where(origin, key)} must be finite, got {value!r}")
    return x


def _axis_values(value: object, key: str, origin: str) -> tuple[float, ...]:
    """A grid axis: a list of numbers, or ``{start, stop, num}`` (inclusive linspace)."""
    if isinstance(value, list):
        if not value:
            raise ValueError(f"{_where(origin, key)}: empty list of values")
        return tuple(_number(v, f"{key}[{i}]", origin) for i, v in enumerate(value))
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - {"start", "stop", "num"})
        if unknown:
            raise ValueError(
                f"{_where(origin, key)}: unknown key(s) {unknown}; allowed: start, stop, num"
            )
        missing = [k for k in ("start", "stop", "num") if k not in value]
        if missing:
            raise ValueError(f"{_where(origin, key)}: missing {missing} in the range table")
        num = value["num"]
        if isinstance(num, bool) or not isinstance(num, int):
            raise ValueError(f"{_where(origin, key)}.num must be an integer, got {num!r}")
        if num < 1:
            raise ValueError(f"{_where(origin, key)}: empty range, num = {num} (need num >= 1)")
        start = _number(value["start"], f"{key}.start", origin)
        stop = _number(value["stop"], f"{key}.stop", origin)
        if start > stop:
            raise ValueError(f"{_where(origin, key)}: empty range, start = {start} > stop = {stop}")
        return tuple(float(x) for x in np.linspace(start, stop, num))
    return (_number(value, key, origin),)


def _bounds(value: object, key: str, origin: str) -> tuple[float, float]:
    """A random range: ``[low, high]`` or ``{low, high}``."""
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - {"low", "high"})
        if unknown:
            raise ValueError(f"{_where(origin, key)}: unknown key(s) {unknown}; allowed: low, high")
        if "low" not in value or "high" not in value:
            raise ValueError(f"{_where(origin, key)}: needs both low and high")
        low, high = value["low"], value["high"]
    elif isinstance(value, list) and len(value) == 2:
        low, high = value
    else:
        raise ValueError(
            f"{_where(origin, key)}: a random range is [low, high] or {{low, high}}, got {value!r}"
        )
    lo = _number(low, f"{key}.low", origin)
    hi = _number(high, f"{key}.high", origin)
    if lo > hi:
        raise ValueError(f"{_where(origin, key)}: empty range, low = {lo} > high = {hi}")
    return lo, hi


def _check_beta(values: Iterable[float], key: str, origin: str) -> None:
    for b in values:
        if b <= 0.0:
            raise ValueError(f"{_where(origin, key)}: beta must be positive, got {b}")


def _point_hash(data: Mapping[str, Any]) -> str:
    # JSON writes floats with repr(), so the hash sees every bit of every number.
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:10]


@dataclass(frozen=True, eq=False)
class SweepSpec:
    """A validated sweep: the deterministic list of points and how to evaluate them.

    Attributes
    ----------
    name : str
        Label; points are named ``<name>_<index>``.
    model : str
        Preset name or absolute model path, as each worker passes it to ``make_acrobot``.
    z0 : tuple of float
        Base state; the swept components replace its entries.
    beta, eps, delta : float
        Base torque bound (N m), surface offset (J) and kick (N m).
    kind : str
        ``"grid"``, ``"random"`` or ``"single"``.
    axes : mapping
        Swept quantity -> its values, in the order the points enumerate them (grid axes, and
        a ``beta`` list crossed with a random sample); a random sample's components map to
        their ``(low, high)`` range under :attr:`ranges` instead.
    ranges : mapping
        Random components -> ``(low, high)``.
    n, seed : int
        Random sample size and seed (0 for grids).
    settings : mapping
        Per-method settings tables (``direct``, ``optimal``, ``feedback``).
    evaluate : str
        Name of the point function (a key of :data:`POINT_FUNCTIONS`).
    points : tuple of dict
        One plain-data dict per point: ``id``, ``index``, ``name``, ``model``, ``z0``, ``beta``,
        ``eps``, ``delta``, ``settings``. The id is the index and a hash of the point's inputs
        (model parameters, state, bounds, settings), so it is stable across runs.
    source : str
        Where the spec came from (a file path or ``"<dict>"``).
    """

    name: str
    model: str
    z0: tuple[float, ...]
    beta: float
    eps: float
    delta: float
    kind: str
    axes: Mapping[str, tuple[float, ...]]
    ranges: Mapping[str, tuple[float, float]]
    n: int
    seed: int
    settings: Mapping[str, Mapping[str, Any]]
    evaluate: str
    points: tuple[Mapping[str, Any], ...] = field(repr=False)
    source: str = "<dict>"

    @property
    def varying(self) -> tuple[str, ...]:
        """The quantities that change from point to point (``z1..z4``, ``beta``)."""
        names = set(self.ranges) | {k for k, v in self.axes.items() if len(v) > 1}
        return tuple(k for k in _AXES if k in names)

    def __len__(self) -> int:
        return len(self.points)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the spec's settings, not the point list)."""
        return {
            "name": self.name,
            "model": self.model,
            "z0": list(self.z0),
            "beta": self.beta,
            "eps": self.eps,
            "delta": self.delta,
            "kind": self.kind,
            "axes": {k: list(v) for k, v in self.axes.items()},
            "ranges": {k: list(v) for k, v in self.ranges.items()},
            "n": self.n,
            "seed": self.seed,
            "settings": {k: dict(v) for k, v in self.settings.items()},
            "evaluate": self.evaluate,
            "n_points": len(self.points),
            "source": self.source,
        }


def sweep_spec_from_dict(
    table: Mapping[str, Any], *, origin: str = "<dict>", base: Path | None = None
) -> SweepSpec:
    """Validate a sweep spec given as a mapping (the parsed TOML) and enumerate its points.

    Raises
    ------
    ValueError
        Unknown keys, empty ranges (``num < 1``, ``start > stop``, ``low > high``, empty
        lists), non-positive ``beta``, invalid numbers or settings, both ``[grid]`` and
        ``[random]``; one line naming the key. Every point's :class:`Problem` is built once
        here, so that nothing invalid reaches a worker.
    """
    unknown = sorted(set(table) - _SPEC_KEYS)
    if unknown:
        raise ValueError(f"{origin}: unknown key(s) {unknown}; allowed: {sorted(_SPEC_KEYS)}")
    if "z0" not in table:
        raise ValueError(f"{origin}: missing required key 'z0' (the base state)")
    if "beta" not in table:
        raise ValueError(f"{origin}: missing required key 'beta'")
    if "grid" in table and "random" in table:
        raise ValueError(f"{origin}: give either [grid] or [random], not both")
    name = str(table.get("name", Path(origin).stem if origin != "<dict>" else "sweep"))
    evaluate = table.get("evaluate", "compare")
    if evaluate not in POINT_FUNCTIONS:
        raise ValueError(
            f"{origin}: evaluate = {evaluate!r} is not one of {sorted(POINT_FUNCTIONS)}"
        )

    model = table.get("model", "banavar_mahindrakar")
    if not isinstance(model, str):
        raise ValueError(f"{origin}: model must be a preset name or a path, got {model!r}")
    if model.endswith(".toml") and not Path(model).is_absolute() and base is not None:
        model = str((base / model).resolve())
    try:
        params = load_model(model)
    except (ValueError, FileNotFoundError) as exc:
        raise ValueError(f"{origin}: model: {exc}") from None

    z0_raw = table["z0"]
    if not isinstance(z0_raw, list) or len(z0_raw) != 4:
        raise ValueError(f"{origin}: z0 must be a list of 4 numbers, got {z0_raw!r}")
    z0 = tuple(_number(v, f"z0[{i}]", origin) for i, v in enumerate(z0_raw))
    eps = _number(table.get("eps", 0.1), "eps", origin)
    if eps <= 0.0:
        raise ValueError(f"{origin}: eps must be positive, got {eps}")
    delta = _number(table.get("delta", 0.01), "delta", origin)

    settings: dict[str, dict[str, Any]] = {}
    for section, allowed in SETTINGS_KEYS.items():
        if section not in table:
            continue
        sub = table[section]
        if not isinstance(sub, Mapping):
            raise ValueError(f"{origin}: [{section}] must be a table")
        bad = sorted(set(sub) - allowed)
        if bad:
            raise ValueError(
                f"{origin}: unknown key(s) {bad} in [{section}]; allowed: {sorted(allowed)}"
            )
        settings[section] = dict(sub)

    axes: dict[str, tuple[float, ...]] = {}
    ranges: dict[str, tuple[float, float]] = {}
    beta_values = _axis_values(table["beta"], "beta", origin)
    _check_beta(beta_values, "beta", origin)
    n, seed, kind = 0, 0, "single"

    if "grid" in table:
        kind = "grid"
        grid = table["grid"]
        if not isinstance(grid, Mapping):
            raise ValueError(f"{origin}: [grid] must be a table")
        bad = sorted(set(grid) - set(_AXES))
        if bad:
            raise ValueError(
                f"{origin}: unknown key(s) {bad} in [grid]; allowed: {', '.join(_AXES)}"
            )
        if not grid:
            raise ValueError(f"{origin}: [grid] is empty; give at least one of {', '.join(_AXES)}")
        if "beta" in grid and len(beta_values) > 1:
            raise ValueError(f"{origin}: beta is a range both at the top level and in [grid]")
        for key in _AXES:
            if key in grid:
                axes[key] = _axis_values(grid[key], f"grid.{key}", origin)
        if "beta" in axes:
            _check_beta(axes["beta"], "grid.beta", origin)
    elif "random" in table:
        kind = "random"
        rnd = table["random"]
        if not isinstance(rnd, Mapping):
            raise ValueError(f"{origin}: [random] must be a table")
        allowed_r = {"n", "seed", *_AXES}
        bad = sorted(set(rnd) - allowed_r)
        if bad:
            raise ValueError(
                f"{origin}: unknown key(s) {bad} in [random]; allowed: {sorted(allowed_r)}"
            )
        n = rnd.get("n")
        if isinstance(n, bool) or not isinstance(n, int):
            raise ValueError(f"{origin}: random.n must be an integer, got {n!r}")
        if n < 1:
            raise ValueError(f"{origin}: random.n = {n}: empty sample (need n >= 1)")
        seed = rnd.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"{origin}: random.seed must be a non-negative integer, got {seed!r}")
        for key in _AXES:
            if key in rnd:
                ranges[key] = _bounds(rnd[key], f"random.{key}", origin)
        if not ranges:
            raise ValueError(f"{origin}: [random] names no component to sample ({_AXES})")
        if "beta" in ranges:
            if len(beta_values) > 1:
                raise ValueError(f"{origin}: beta is a range both at the top level and in [random]")
            if ranges["beta"][0] <= 0.0:
                raise ValueError(
                    f"{origin}: random.beta: beta must be positive, got low = {ranges['beta'][0]}"
                )
    if "beta" not in axes and "beta" not in ranges:
        axes["beta"] = beta_values

    # The deterministic point list: grid axes in the canonical order (z1 slowest, beta
    # fastest); a random sample drawn once as an (n, k) array, crossed with a beta list.
    base_inputs: list[dict[str, float]] = []
    grid_keys = [k for k in _AXES if k in axes]
    if kind == "random":
        keys = [k for k in _AXES if k in ranges]
        lows = np.array([ranges[k][0] for k in keys])
        highs = np.array([ranges[k][1] for k in keys])
        sample = np.random.default_rng(seed).uniform(lows, highs, size=(n, len(keys)))
        for row in sample:
            for combo in itertools.product(*(axes[k] for k in grid_keys)):
                base_inputs.append(
                    {
                        **dict(zip(keys, map(float, row), strict=True)),
                        **dict(zip(grid_keys, combo, strict=True)),
                    }
                )
    else:
        for combo in itertools.product(*(axes[k] for k in grid_keys)):
            base_inputs.append(dict(zip(grid_keys, combo, strict=True)))

    model_hash = {k: v for k, v in params.numeric.items()}
    points: list[dict[str, Any]] = []
    for index, values in enumerate(base_inputs):
        z = [values.get(k, z0[i]) for i, k in enumerate(_COMPONENTS)]
        beta = values.get("beta", beta_values[0])
        inputs = {
            "model": model_hash,
            "z0": z,
            "beta": beta,
            "eps": eps,
            "delta": delta,
            "settings": settings,
            "evaluate": evaluate,
        }
        points.append(
            {
                "id": f"{index:05d}-{_point_hash(inputs)}",
                "index": index,
                "name": f"{name}_{index:04d}",
                "model": model,
                "z0": z,
                "beta": beta,
                "eps": eps,
                "delta": delta,
                "settings": settings,
            }
        )
    spec = SweepSpec(
        name=name,
        model=model,
        z0=z0,
        beta=beta_values[0],
        eps=eps,
        delta=delta,
        kind=kind,
        axes=MappingProxyType(axes),
        ranges=MappingProxyType(ranges),
        n=n,
        seed=seed,
        settings=MappingProxyType({k: MappingProxyType(v) for k, v in settings.items()}),
        evaluate=evaluate,
        points=tuple(points),
        source=origin,
    )
    _validate_points(spec)
    return spec


def _validate_points(spec: SweepSpec) -> None:
    """Build every point's Problem once (cheap): bad eps/delta/z0 fail here, not in a worker."""
    for point in spec.points:
        try:
            point_problem(point)
        except ValueError as exc:
            raise ValueError(
                f"{spec.source}: point {point['index']} {point['z0']}: {exc}"
            ) from None


def load_sweep_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec file (``sweeps/*.toml``).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Malformed TOML or an invalid spec (see :func:`sweep_spec_from_dict`), one line naming
        the key.
    """
    path = Path(path)
    table = read_toml(path)
    return sweep_spec_from_dict(table, origin=str(path), base=path.parent)


# ------------------------------------------------------------------------------------ results
def _cell(value: Any) -> Any:
    """A value as the CSV writer should see it: plain Python, one physical line."""
    if value is None:
        return ""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, str):
        return " ".join(value.splitlines())
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        return json.dumps(np.asarray(value).tolist())
    return value


def _convert_column(values: Sequence[str]) -> list[Any]:
    """Type a CSV column back: bool, int or float when every non-empty cell parses, else str.

    Empty cells (a failed point's missing values) are ``None`` in bool and text columns and
    NaN in numeric ones.
    """
    present = [v for v in values if v != ""]
    if present and all(v in ("True", "False") for v in present):
        return [None if v == "" else v == "True" for v in values]
    if len(present) == len(values):  # an int column only without gaps (else floats with NaN)
        try:
            return [int(v) for v in values]
        except ValueError:
            pass
    try:
        return [math.nan if v == "" else float(v) for v in values]
    except ValueError:
        return list(values)


def _read_table(path: Path, *, repair: bool) -> tuple[list[str] | None, list[list[str]]]:
    """Header and rows of a results file; a half-written last line (a kill) is discarded.

    With ``repair`` the file itself is truncated to its last complete line, so that appends
    continue on a clean line.
    """
    if not path.exists():
        return None, []
    raw = path.read_bytes()
    if raw and not raw.endswith(b"\n"):
        cut = raw.rfind(b"\n") + 1
        raw = raw[:cut]
        if repair:
            with path.open("r+b") as fh:
                fh.truncate(cut)
    rows = list(csv.reader(io.StringIO(raw.decode())))
    if not rows:
        return None, []
    header, body = rows[0], rows[1:]
    return header, [r for r in body if len(r) == len(header)]


def _records_from_rows(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[dict]:
    rows = sorted(rows, key=lambda r: int(r[1]))
    cols = {h: _convert_column([r[i] for r in rows]) for i, h in enumerate(header)}
    return [{h: cols[h][j] for h in header} for j in range(len(rows))]


@dataclass(frozen=True, eq=False)
class SweepResult:
    """The table of a sweep, sorted by point index.

    Attributes
    ----------
    spec : SweepSpec
        The sweep.
    path : Path
        The results file (``OUT/results.csv``).
    header : tuple of str
        Column names: ``point_id``, ``index``, then the point function's columns.
    records : tuple of dict
        One dict per finished point, sorted by ``index``.
    n_computed, n_resumed : int
        Points evaluated by this run, and points found already done in the table.
    elapsed : float
        Wall time of this run, s.
    backend : str
        Back end used.
    status : str
        ``"complete"`` (every point of the spec is in the table) or ``"incomplete"``.
    message : str
        Counts, and the number of points whose evaluation raised (``status == "error"``).
    """

    spec: SweepSpec
    path: Path
    header: tuple[str, ...]
    records: tuple[Mapping[str, Any], ...]
    n_computed: int = 0
    n_resumed: int = 0
    elapsed: float = 0.0
    backend: str = "serial"
    status: str = "complete"
    message: str = ""

    @property
    def success(self) -> bool:
        return self.status == "complete"

    @property
    def columns(self) -> dict[str, np.ndarray]:
        """Column name -> array over the points (object arrays for text columns)."""
        out = {}
        for h in self.header:
            values = [r[h] for r in self.records]
            try:
                arr = np.array(values)
                if arr.dtype.kind in "USO":
                    arr = np.array(values, dtype=object)
            except (ValueError, TypeError):
                arr = np.array(values, dtype=object)
            out[h] = arr
        return out

    def column(self, name: str) -> np.ndarray:
        """One column as an array; ``KeyError`` names the available columns."""
        if name not in self.header:
            raise KeyError(f"no column {name!r}; columns: {list(self.header)}")
        return self.columns[name]

    def to_dict(self) -> dict[str, Any]:
        """Plain data: the spec, the counts and the table as a list of records (NaN -> None)."""
        return {
            "spec": self.spec.to_dict(),
            "path": str(self.path),
            "header": list(self.header),
            "records": [{k: _json_value(v) for k, v in r.items()} for r in self.records],
            "n_points": len(self.spec.points),
            "n_computed": self.n_computed,
            "n_resumed": self.n_resumed,
            "elapsed": self.elapsed,
            "backend": self.backend,
            "status": self.status,
            "message": self.message,
        }

    def plot(self, kind: str | None = None, *, value: str = "gap_percent", ax=None, fig=None):
        """A figure of the sweep (see :mod:`acrobot_ocp.plots`).

        ``kind`` is ``"heatmap"`` (two swept state components), ``"gap_vs_beta"`` or
        ``"switches"``; by default a heatmap when two or more state components vary, the gap
        vs ``beta`` when ``beta`` varies, else the switch-count histogram. For a
        feedback-only sweep pass ``value="tf_feedback"``.
        """
        from . import plots

        varying = self.spec.varying
        states = [k for k in varying if k != "beta"]
        if kind is None:
            kind = (
                "heatmap"
                if len(states) >= 2
                else "gap_vs_beta"
                if "beta" in varying
                else ("switches")
            )
        if kind == "heatmap":
            if len(states) < 2:
                raise ValueError(f"a heatmap needs two swept state components, got {states}")
            return plots.plot_gap_heatmap(
                self, x=states[0], y=states[1], value=value, ax=ax, fig=fig
            )
        if kind == "gap_vs_beta":
            return plots.plot_gap_vs_beta(self, value=value, ax=ax, fig=fig)
        if kind == "switches":
            return plots.plot_switch_histogram(self, ax=ax, fig=fig)
        raise ValueError(f"kind must be 'heatmap', 'gap_vs_beta' or 'switches', got {kind!r}")


def _json_value(value: Any) -> Any:
    """NaN/inf (missing values of failed points) as ``None``: strict JSON has no NaN."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _summarise(
    spec: SweepSpec, path: Path, header: Sequence[str], rows: Sequence[Sequence[str]], **kw: Any
) -> SweepResult:
    wanted = {p["id"] for p in spec.points}
    rows = [r for r in rows if r[0] in wanted]
    records = _records_from_rows(header, rows)
    done = len(records)
    total = len(spec.points)
    errors = sum(1 for r in records if r.get("status") == "error")
    status = "complete" if done == total else "incomplete"
    message = f"{done}/{total} points in {path}"
    if "n_computed" in kw:
        message += f" ({kw['n_computed']} computed by this run, {kw.get('n_resumed', 0)} resumed)"
    if errors:
        message += f"; {errors} point(s) raised an error (status 'error', see 'message')"
    return SweepResult(
        spec=spec,
        path=path,
        header=tuple(header),
        records=tuple(records),
        status=status,
        message=message,
        **kw,
    )


def load_results(out: str | Path, spec: SweepSpec | str | Path | None = None) -> SweepResult:
    """Read the table of a sweep (finished or not) from ``OUT/results.csv``.

    Parameters
    ----------
    out : str or Path
        The sweep's output folder.
    spec : SweepSpec or path, optional
        The spec; by default the copy the sweep wrote to ``OUT/sweep.json``.
    """
    out = Path(out)
    if spec is None:
        meta = out / _SPEC_FILE
        if not meta.exists():
            raise FileNotFoundError(f"{meta}: no such file (pass the spec)")
        spec = sweep_spec_from_dict(json.loads(meta.read_text())["table"], origin=str(meta))
    elif not isinstance(spec, SweepSpec):
        spec = load_sweep_spec(spec)
    path = out / _RESULTS_FILE
    header, rows = _read_table(path, repair=False)
    if header is None:
        raise FileNotFoundError(f"{path}: no results yet")
    return _summarise(spec, path, header, rows)


# ------------------------------------------------------------------------------------- engine
def _iter_serial(fn, todo):
    """Evaluate the points in this process; a point during which Ctrl-C or a kill arrived is
    dropped and the sweep stops.

    CasADi checks for Ctrl-C inside long solves and turns it into a failed solve (IPOPT's
    ``User_Requested_Stop``), swallowing the ``KeyboardInterrupt``: without this watch a kill
    of a serial sweep was ignored and the interrupted point's degraded result written as a
    row. Here the signal is noted before the previous handler runs; the point's record is
    not trusted (a resume recomputes it).
    """
    import signal

    seen: list[int] = []
    previous: dict[int, Any] = {}

    def note(signum: int, frame: Any) -> None:
        seen.append(signum)
        previous[signum](signum, frame)

    for sig in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(sig)
        if callable(handler):  # only Python handlers (SIG_DFL kills at once, rows are flushed)
            try:
                signal.signal(sig, note)
            except ValueError:  # not the main thread: signals are not ours to watch
                break
            previous[sig] = handler
    try:
        for point in todo:
            result = _run_point(fn, point)
            if seen:
                raise KeyboardInterrupt
            yield result
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _process_context():
    """``fork`` when it is safe (:func:`~acrobot_ocp._fork.fork_is_safe`), else ``spawn``.

    A forked worker inherits the parent's built models (the sympy derivation and code
    generation take seconds per process); spawned workers rebuild the model once each.
    """
    import multiprocessing

    from ._fork import fork_is_safe

    return multiprocessing.get_context("fork" if fork_is_safe() else "spawn")


def _worker_init() -> None:
    """Workers die on SIGTERM: a forked worker would otherwise inherit a handler the parent
    installed (the CLI turns SIGTERM into KeyboardInterrupt), and the pool would catch that
    as the point's exception and keep the worker computing."""
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _iter_processes(fn, todo, workers):
    """Start the pool and submit every point now (before any progress-bar thread exists),
    then yield the results as they complete."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    from ._fork import terminate_workers

    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(todo)),
        mp_context=_process_context(),
        initializer=_worker_init,
    )
    try:
        futures = [pool.submit(_run_point, fn, p) for p in todo]
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise

    def results():
        done = False
        pending = set(futures)
        try:
            while pending:
                # Wake up twice a second: a signal delivered to a helper thread (a kill) is
                # only handled when the main thread runs, not while it blocks indefinitely.
                finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                for fut in finished:
                    yield fut.result()
            done = True
        finally:
            if not done:
                # Interrupted (Ctrl-C, a kill turned into KeyboardInterrupt, an error): stop the
                # running points now instead of waiting up to a point's duration for them;
                # their rows are not written and a resume recomputes them.
                terminate_workers(pool)
            pool.shutdown(wait=True, cancel_futures=True)

    return results()


def _iter_dask(fn, todo, workers, scheduler):
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise ImportError(
            "backend 'dask' needs dask.distributed: pip install 'acrobot_ocp[dask]'"
        ) from None
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,  # CasADi/IPOPT solvers are not shared between threads
            processes=True,
            dashboard_address=None,
        )
        client = Client(cluster)
    try:
        futures = [client.submit(_run_point, fn, p, pure=False) for p in todo]
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _bar_class():
    from tqdm import tqdm

    class _Bar(tqdm):
        # No monitor thread: a forked process pool must start from a single-threaded parent
        # (see _process_context), and the monitor only tunes the refresh interval.
        monitor_interval = 0

    return _Bar


def run_sweep(
    spec: SweepSpec | str | Path | Mapping[str, Any],
    out: str | Path,
    *,
    backend: str = "serial",
    workers: int | None = None,
    scheduler: str | None = None,
    point_fn: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None,
    columns: Sequence[str] | None = None,
    progress: bool = True,
) -> SweepResult:
    """Evaluate every point of a sweep not yet in ``OUT/results.csv``, appending as they finish.

    Parameters
    ----------
    spec : SweepSpec, path or mapping
        The sweep (validated before any work starts).
    out : str or Path
        Output folder: ``results.csv`` (one row per point, appended and flushed as points
        finish, in completion order) and ``sweep.json`` (the spec).
    backend : {"serial", "processes", "dask"}
        ``processes``: a :class:`concurrent.futures.ProcessPoolExecutor` (spawned workers);
        ``dask``: a ``dask.distributed`` client on ``scheduler``, or a ``LocalCluster``.
    workers : int, optional
        Worker count of ``processes`` and of a local Dask cluster (default: all cores).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); only with ``dask``.
    point_fn : callable, optional
        ``point (dict) -> record (dict)``; by default the spec's ``evaluate`` function
        (:func:`evaluate_point` or :func:`feedback_point`). For ``processes``/``dask`` it must
        be a module-level (picklable, importable) function.
    columns : sequence of str, optional
        The record keys written to the table; by default those of the spec's point function,
        or for a custom ``point_fn`` the keys of the first record finished (plus ``status``
        and ``message``); keys a record has beyond the columns are not written, missing ones
        are left empty.
    progress : bool
        Show a progress bar (tqdm: count, rate and ETA) on stderr.

    Returns
    -------
    SweepResult
        The whole table (resumed and new rows) sorted by point index.

    Raises
    ------
    ValueError
        Invalid spec, backend or worker count, or a results file in ``out`` that belongs to
        another sweep (other columns or point ids); raised before any point is evaluated.

    Notes
    -----
    Resume: the point ids already in the table are skipped; a half-written last line (from a
    kill) is discarded first. The numbers do not depend on the back end: every point is
    evaluated by the same function from the same plain data, and the table is read back
    sorted by point index.
    """
    if not isinstance(spec, SweepSpec):
        if isinstance(spec, Mapping):
            spec = sweep_spec_from_dict(spec)
        else:
            spec = load_sweep_spec(spec)
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if workers is not None and (
        isinstance(workers, bool) or int(workers) != workers or workers < 1
    ):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if scheduler and backend != "dask":
        raise ValueError(f"a scheduler address needs backend 'dask', got backend {backend!r}")
    workers = int(workers) if workers else (os.cpu_count() or 1)
    if point_fn is None:
        point_fn, default_cols = POINT_FUNCTIONS[spec.evaluate]
        columns = tuple(columns) if columns is not None else default_cols
    elif columns is not None:
        columns = tuple(columns)

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / _RESULTS_FILE
    header, rows = _read_table(path, repair=True)
    if columns is not None:
        columns = _with_inputs(columns)
    expected = (*ID_COLUMNS, *columns) if columns is not None else None
    if header is not None and expected is not None and tuple(header) != expected:
        raise ValueError(
            f"{path} has columns {header}, this sweep writes {list(expected)}: "
            "it belongs to another sweep; use another --out"
        )
    ids = {p["id"] for p in spec.points}
    foreign = sorted({r[0] for r in rows} - ids)
    if foreign:
        raise ValueError(
            f"{path} holds {len(foreign)} point(s) not in this spec (e.g. {foreign[0]}): "
            "it belongs to another sweep; use another --out"
        )
    if header is None:
        rows = []
    elif columns is None:
        columns = tuple(header[len(ID_COLUMNS) :])
    done = {r[0] for r in rows}
    todo = [p for p in spec.points if p["id"] not in done]
    (out / _SPEC_FILE).write_text(
        json.dumps({"spec": spec.to_dict(), "table": _spec_table(spec)}, indent=2) + "\n"
    )

    start = time.perf_counter()
    n_computed = 0
    fh = None
    writer = None
    if header is not None:
        fh = path.open("a", newline="")
        writer = csv.writer(fh)
    # The workers start here, before the progress bar (and its monitor thread) exists.
    if backend == "serial":
        stream = _iter_serial(point_fn, todo)
    elif backend == "processes":
        stream = _iter_processes(point_fn, todo, workers) if todo else iter(())
    else:
        stream = _iter_dask(point_fn, todo, workers, scheduler) if todo else iter(())
    bar = _bar_class()(
        total=len(spec.points),
        initial=len(done),
        desc=spec.name,
        unit="pt",
        file=sys.stderr,
        disable=not progress,
        smoothing=0.1,
    )
    point_of = {p["id"]: p for p in spec.points}
    errors = 0
    try:
        for pid, record in stream:
            if writer is None:
                if columns is None:
                    # status/message always get a column: an error record carries only them.
                    extra = tuple(c for c in ("status", "message") if c not in record)
                    columns = _with_inputs((*record, *extra))
                header = [*ID_COLUMNS, *columns]
                fh = path.open("w", newline="")
                writer = csv.writer(fh)
                writer.writerow(header)
            record = {**_inputs(point_of[pid]), **record}
            row = [pid, point_of[pid]["index"], *(_cell(record.get(c)) for c in columns)]
            writer.writerow(row)
            fh.flush()
            rows.append([str(v) for v in row])
            n_computed += 1
            if record.get("status") == "error":
                errors += 1
                bar.set_postfix(errors=errors, refresh=False)
            bar.update(1)
    finally:
        bar.close()
        if hasattr(stream, "close"):
            stream.close()
        if fh is not None:
            fh.close()
    if header is None:  # nothing to do and nothing done: an empty table with the header
        header = [*ID_COLUMNS, *(columns or ())]
        with path.open("w", newline="") as fh2:
            csv.writer(fh2).writerow(header)
    # Read back what was written (the same conversion as load_results, whatever the backend).
    header, rows = _read_table(path, repair=False)
    return _summarise(
        spec,
        path,
        header,
        rows,
        n_computed=n_computed,
        n_resumed=len(done),
        elapsed=time.perf_counter() - start,
        backend=backend,
    )


def _spec_table(spec: SweepSpec) -> dict[str, Any]:
    """The spec as a table :func:`sweep_spec_from_dict` reads back to the same points."""
    table: dict[str, Any] = {
        "name": spec.name,
        "model": spec.model,
        "eps": spec.eps,
        "delta": spec.delta,
        "z0": list(spec.z0),
        "evaluate": spec.evaluate,
        **{k: dict(v) for k, v in spec.settings.items()},
    }
    beta = list(spec.axes.get("beta", (spec.beta,)))
    if spec.kind == "grid":
        table["beta"] = spec.beta
        table["grid"] = {k: list(v) for k, v in spec.axes.items()}
    elif spec.kind == "random":
        table["beta"] = beta if len(beta) > 1 else beta[0]
        table["random"] = {
            "n": spec.n,
            "seed": spec.seed,
            **{k: list(v) for k, v in spec.ranges.items()},
        }
        if "beta" in spec.ranges:
            table["beta"] = spec.beta
    else:
        table["beta"] = beta if len(beta) > 1 else beta[0]
    return table
