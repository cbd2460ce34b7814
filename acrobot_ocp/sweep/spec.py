"""The sweep spec: a validated TOML table and the deterministic list of points it describes.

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
    # mass_ratio = [1.0, 2.0, 3.0]        # ... model parameters too (see MODEL_AXES)
    # [random]                            # ... or a random sample
    # n = 20
    # seed = 0
    # z1 = {low = "pi - 0.5", high = "pi + 0.5"}
    [direct]                              # optional per-method settings (see SETTINGS_KEYS)
    N = 100

A spec needs a ``[grid]`` or a ``[random]`` table: without one it would describe a single
point, which is a problem file's job. A ``beta`` list at the top level is crossed with the
grid or the sample.

Model parameters (:data:`~acrobot_ocp.sweep.points.MODEL_AXES`: ``m1 .. I2``, ``g`` and
``mass_ratio = m2 / m1``) are axes like the state components; they vary slowest, so that
consecutive points share a model. Each such point carries its model as a parameter table.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from ..options import OPTIONS
from ..params import data_dir, load_model, read_toml
from ..problem import SETTINGS_KEYS
from .points import AXES, COMPONENTS, MODEL_AXES, POINT_FUNCTIONS, point_model, point_problem
from .ranges import axis_values, bounds, check_beta, integer, number

__all__ = ["SweepSpec", "load_sweep_spec", "spec_table", "sweep_spec_from_dict"]

#: The order in which points enumerate the axes: the model slowest, ``beta`` fastest.
_ORDER = (*MODEL_AXES, *COMPONENTS, "beta")

_SPEC_KEYS = frozenset(
    {"name", "description", "model", "eps", "delta", "beta", "z0", "evaluate", "grid", "random"}
) | frozenset(SETTINGS_KEYS)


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
        ``"grid"`` or ``"random"``.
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
        """The quantities that change from point to point (``z1..z4``, ``beta``, model
        parameters)."""
        names = set(self.ranges) | {k for k, v in self.axes.items() if len(v) > 1}
        return tuple(k for k in AXES if k in names)

    @property
    def model_axes(self) -> tuple[str, ...]:
        """The model parameters the spec sets per point (the table's extra input columns)."""
        return tuple(k for k in MODEL_AXES if k in self.axes or k in self.ranges)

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


# ---------------------------------------------------------------------------- the sections
def _check_keys(table: Mapping[str, Any], origin: str) -> None:
    """The top level: known keys, the required ones, exactly one of [grid] and [random]."""
    unknown = sorted(set(table) - _SPEC_KEYS)
    if unknown:
        raise ValueError(f"{origin}: unknown key(s) {unknown}; allowed: {sorted(_SPEC_KEYS)}")
    if "z0" not in table:
        raise ValueError(f"{origin}: missing required key 'z0' (the base state)")
    if "beta" not in table:
        raise ValueError(f"{origin}: missing required key 'beta'")
    if "grid" in table and "random" in table:
        raise ValueError(f"{origin}: give either [grid] or [random], not both")
    if "grid" not in table and "random" not in table:
        raise ValueError(
            f"{origin}: no [grid] or [random] table: a sweep needs one to say what varies "
            f"(any of {', '.join(AXES)}; a list of beta alone goes in [grid])"
        )


def _model(table: Mapping[str, Any], origin: str, base: Path | None) -> tuple[str, Any]:
    """The model reference as workers pass it on (a relative path made absolute) and its
    parameters."""
    model = table.get("model", "banavar_mahindrakar")
    if not isinstance(model, str):
        raise ValueError(f"{origin}: model must be a preset name or a path, got {model!r}")
    if model.endswith(".toml") and not Path(model).is_absolute() and base is not None:
        model = str((base / model).resolve())
    try:
        params = load_model(model)
    except (ValueError, FileNotFoundError) as exc:
        raise ValueError(f"{origin}: model: {exc}") from None
    return model, params


def _base_state(table: Mapping[str, Any], origin: str) -> tuple[tuple[float, ...], float, float]:
    """``z0``, ``eps`` and ``delta`` of every point (before the swept components)."""
    z0_raw = table["z0"]
    if not isinstance(z0_raw, list) or len(z0_raw) != 4:
        raise ValueError(f"{origin}: z0 must be a list of 4 numbers, got {z0_raw!r}")
    z0 = tuple(number(v, f"z0[{i}]", origin) for i, v in enumerate(z0_raw))
    eps = number(table.get("eps", 0.1), "eps", origin)
    if eps <= 0.0:
        raise ValueError(f"{origin}: eps must be positive, got {eps}")
    delta = number(table.get("delta", 0.01), "delta", origin)
    return z0, eps, delta


def _settings(table: Mapping[str, Any], origin: str) -> dict[str, dict[str, Any]]:
    """The per-method tables, each checked by its options class (keys, types, ranges)."""
    settings: dict[str, dict[str, Any]] = {}
    for section, options in OPTIONS.items():
        if section not in table:
            continue
        sub = table[section]
        if not isinstance(sub, Mapping):
            raise ValueError(f"{origin}: [{section}] must be a table")
        options.from_table(sub, source=origin)
        settings[section] = dict(sub)
    return settings


def _grid_axes(
    grid: object, beta_values: tuple[float, ...], origin: str
) -> dict[str, tuple[float, ...]]:
    """The axes of a ``[grid]`` table, in the canonical order."""
    if not isinstance(grid, Mapping):
        raise ValueError(f"{origin}: [grid] must be a table")
    bad = sorted(set(grid) - set(AXES))
    if bad:
        raise ValueError(f"{origin}: unknown key(s) {bad} in [grid]; allowed: {', '.join(AXES)}")
    if not grid:
        raise ValueError(f"{origin}: [grid] is empty; give at least one of {', '.join(AXES)}")
    if "beta" in grid and len(beta_values) > 1:
        raise ValueError(f"{origin}: beta is a range both at the top level and in [grid]")
    axes = {key: axis_values(grid[key], f"grid.{key}", origin) for key in AXES if key in grid}
    if "beta" in axes:
        check_beta(axes["beta"], "grid.beta", origin)
    return axes


def _random_ranges(
    rnd: object, beta_values: tuple[float, ...], origin: str
) -> tuple[dict[str, tuple[float, float]], int, int]:
    """The ranges, sample size and seed of a ``[random]`` table."""
    if not isinstance(rnd, Mapping):
        raise ValueError(f"{origin}: [random] must be a table")
    allowed = {"n", "seed", *AXES}
    bad = sorted(set(rnd) - allowed)
    if bad:
        raise ValueError(f"{origin}: unknown key(s) {bad} in [random]; allowed: {sorted(allowed)}")
    n = integer(rnd.get("n"), "random.n", origin)
    if n < 1:
        raise ValueError(f"{origin}: random.n = {n}: empty sample (need n >= 1)")
    seed = rnd.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"{origin}: random.seed must be a non-negative integer, got {seed!r}")
    ranges = {key: bounds(rnd[key], f"random.{key}", origin) for key in AXES if key in rnd}
    if not ranges:
        raise ValueError(f"{origin}: [random] names no component to sample ({AXES})")
    if "beta" in ranges:
        if len(beta_values) > 1:
            raise ValueError(f"{origin}: beta is a range both at the top level and in [random]")
        if ranges["beta"][0] <= 0.0:
            raise ValueError(
                f"{origin}: random.beta: beta must be positive, got low = {ranges['beta'][0]}"
            )
    return ranges, n, seed


# ------------------------------------------------------------------------------- the points
def _point_hash(data: Mapping[str, Any]) -> str:
    # JSON writes floats with repr(), so the hash sees every bit of every number.
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def _swept_values(
    axes: Mapping[str, tuple[float, ...]],
    ranges: Mapping[str, tuple[float, float]],
    n: int,
    seed: int,
) -> list[dict[str, float]]:
    """The swept values of every point, in order.

    Grid axes in the canonical order (the model slowest, then z1, beta fastest); a random
    sample is drawn once as an ``(n, k)`` array and each of its rows crossed with the axes
    (a beta list).
    """
    grid_keys = [k for k in _ORDER if k in axes]
    combos = list(itertools.product(*(axes[k] for k in grid_keys)))
    if not ranges:
        return [dict(zip(grid_keys, combo, strict=True)) for combo in combos]
    keys = [k for k in _ORDER if k in ranges]
    lows = np.array([ranges[k][0] for k in keys])
    highs = np.array([ranges[k][1] for k in keys])
    sample = np.random.default_rng(seed).uniform(lows, highs, size=(n, len(keys)))
    return [
        {
            **dict(zip(keys, map(float, row), strict=True)),
            **dict(zip(grid_keys, combo, strict=True)),
        }
        for row in sample
        for combo in combos
    ]


def _numeric(model: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in model.items() if k not in ("name", "source")}


def _points(
    values: list[dict[str, float]], common: Mapping[str, Any], base_model: Mapping[str, Any]
) -> tuple[dict[str, Any], ...]:
    """One plain-data dict per point; the id hashes every input the point's result depends on.

    ``common`` holds ``name``, ``model``, ``z0``, ``beta`` (the base value), ``eps``,
    ``delta``, ``settings`` and ``evaluate``; ``base_model`` the fields of the sweep's model.
    A point that sets model parameters carries its model as a table (:func:`point_model`)
    and the swept values under ``model_axes``.
    """
    name, z0 = common["name"], common["z0"]
    points = []
    for index, swept in enumerate(values):
        z = [swept.get(k, z0[i]) for i, k in enumerate(COMPONENTS)]
        beta = swept.get("beta", common["beta"])
        same = {"eps": common["eps"], "delta": common["delta"], "settings": common["settings"]}
        model_axes = {k: swept[k] for k in MODEL_AXES if k in swept}
        model = point_model(base_model, model_axes) if model_axes else common["model"]
        params = _numeric(model if model_axes else base_model)
        inputs = {"model": params, "z0": z, "beta": beta, **same}
        inputs["evaluate"] = common["evaluate"]
        point = {
            "id": f"{index:05d}-{_point_hash(inputs)}",
            "index": index,
            "name": f"{name}_{index:04d}",
            "model": model,
            "z0": z,
            "beta": beta,
            **same,
        }
        if model_axes:
            point["model_axes"] = model_axes
        points.append(point)
    return tuple(points)


def _validate_points(spec: SweepSpec) -> None:
    """Build every point's Problem once (cheap): bad eps/delta/z0 fail here, not in a worker."""
    for point in spec.points:
        try:
            point_problem(point)
        except ValueError as exc:
            raise ValueError(
                f"{spec.source}: point {point['index']} {point['z0']}: {exc}"
            ) from None


# ------------------------------------------------------------------------------------ public
def sweep_spec_from_dict(
    table: Mapping[str, Any], *, origin: str = "<dict>", base: Path | None = None
) -> SweepSpec:
    """Validate a sweep spec given as a mapping (the parsed TOML) and enumerate its points.

    Parameters
    ----------
    table : mapping
        The spec's keys (see the module docstring).
    origin : str
        Where the table came from, for the messages (a file path).
    base : Path, optional
        The folder a relative model path is relative to.

    Raises
    ------
    ValueError
        Unknown keys, empty ranges (``num < 1``, ``start > stop``, ``low > high``, empty
        lists), non-positive ``beta``, invalid numbers or settings, both or neither of
        ``[grid]`` and ``[random]``; one line naming the key. Every point's :class:`Problem`
        is built once here, so that nothing invalid reaches a worker.
    """
    _check_keys(table, origin)
    name = str(table.get("name", Path(origin).stem if origin != "<dict>" else "sweep"))
    evaluate = table.get("evaluate", "compare")
    if evaluate not in POINT_FUNCTIONS:
        raise ValueError(
            f"{origin}: evaluate = {evaluate!r} is not one of {sorted(POINT_FUNCTIONS)}"
        )
    model, params = _model(table, origin, base)
    z0, eps, delta = _base_state(table, origin)
    settings = _settings(table, origin)
    beta_values = axis_values(table["beta"], "beta", origin)
    check_beta(beta_values, "beta", origin)

    axes: dict[str, tuple[float, ...]] = {}
    ranges: dict[str, tuple[float, float]] = {}
    n = seed = 0
    if "grid" in table:
        kind = "grid"
        axes = _grid_axes(table["grid"], beta_values, origin)
    else:
        kind = "random"
        ranges, n, seed = _random_ranges(table["random"], beta_values, origin)
    if "beta" not in axes and "beta" not in ranges:
        axes["beta"] = beta_values

    common = {
        "name": name,
        "model": model,
        "z0": z0,
        "beta": beta_values[0],
        "eps": eps,
        "delta": delta,
        "settings": settings,
        "evaluate": evaluate,
    }
    points = _points(_swept_values(axes, ranges, n, seed), common, params.to_dict())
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
        points=points,
        source=origin,
    )
    _validate_points(spec)
    return spec


def _resolve(path: str | Path) -> Path:
    """A path as given, or a file name of the shipped ``sweeps/`` folder.

    ``gap_map_small.toml`` and ``sweeps/gap_map_small.toml`` also name the shipped specs, as
    problem files are found, so the README's sweep commands work from any directory.
    """
    p = Path(path)
    if p.exists():
        return p
    shipped = data_dir("sweeps") / p.name
    if p.parent in (Path(), Path("sweeps")) and shipped.exists():
        return shipped
    raise FileNotFoundError(f"{p}: no such sweep spec")


def load_sweep_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec file (``sweeps/*.toml``, or the name of a shipped one).

    Raises
    ------
    FileNotFoundError
        No such file, here or among the shipped specs.
    ValueError
        Malformed TOML or an invalid spec (see :func:`sweep_spec_from_dict`), one line naming
        the key.
    """
    path = _resolve(path)
    table = read_toml(path)
    return sweep_spec_from_dict(table, origin=str(path), base=path.parent)


def spec_table(spec: SweepSpec) -> dict[str, Any]:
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
    if spec.kind == "grid":
        table["beta"] = spec.beta
        table["grid"] = {k: list(v) for k, v in spec.axes.items()}
        return table
    beta = list(spec.axes.get("beta", (spec.beta,)))
    table["beta"] = spec.beta if "beta" in spec.ranges else (beta if len(beta) > 1 else beta[0])
    table["random"] = {
        "n": spec.n,
        "seed": spec.seed,
        **{k: list(v) for k, v in spec.ranges.items()},
    }
    return table
