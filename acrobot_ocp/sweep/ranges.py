"""The values a spec sweeps: numbers, grid axes and random ranges, checked with one-line
messages that name the file and the key."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

from ..problem import parse_number

__all__ = ["axis_values", "bounds", "check_beta", "integer", "number"]


def _where(origin: str, key: str) -> str:
    return f"{origin}: {key}" if origin else key


def number(value: object, key: str, origin: str) -> float:
    """A finite number, or an expression such as ``"pi - 0.5"``."""
    try:
        x = parse_number(value, what=key)
    except ValueError as exc:
        raise ValueError(f"{origin}: {exc}") from None
    if not math.isfinite(x):
        raise ValueError(f"{_where(origin, key)} must be finite, got {value!r}")
    return x


def integer(value: object, key: str, origin: str) -> int:
    """An integer (TOML's, not a bool or a float)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{_where(origin, key)} must be an integer, got {value!r}")
    return value


def axis_values(value: object, key: str, origin: str) -> tuple[float, ...]:
    """A grid axis: a list of numbers, or ``{start, stop, num}`` (inclusive linspace); a
    single number is an axis of one value."""
    if isinstance(value, list):
        if not value:
            raise ValueError(f"{_where(origin, key)}: empty list of values")
        return tuple(number(v, f"{key}[{i}]", origin) for i, v in enumerate(value))
    if not isinstance(value, Mapping):
        return (number(value, key, origin),)
    unknown = sorted(set(value) - {"start", "stop", "num"})
    if unknown:
        raise ValueError(
            f"{_where(origin, key)}: unknown key(s) {unknown}; allowed: start, stop, num"
        )
    missing = [k for k in ("start", "stop", "num") if k not in value]
    if missing:
        raise ValueError(f"{_where(origin, key)}: missing {missing} in the range table")
    num = integer(value["num"], f"{key}.num", origin)
    if num < 1:
        raise ValueError(f"{_where(origin, key)}: empty range, num = {num} (need num >= 1)")
    start = number(value["start"], f"{key}.start", origin)
    stop = number(value["stop"], f"{key}.stop", origin)
    if start > stop:
        raise ValueError(f"{_where(origin, key)}: empty range, start = {start} > stop = {stop}")
    return tuple(float(x) for x in np.linspace(start, stop, num))


def bounds(value: object, key: str, origin: str) -> tuple[float, float]:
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
    lo = number(low, f"{key}.low", origin)
    hi = number(high, f"{key}.high", origin)
    if lo > hi:
        raise ValueError(f"{_where(origin, key)}: empty range, low = {lo} > high = {hi}")
    return lo, hi


def check_beta(values: Iterable[float], key: str, origin: str) -> None:
    """Every torque bound positive."""
    for b in values:
        if b <= 0.0:
            raise ValueError(f"{_where(origin, key)}: beta must be positive, got {b}")
