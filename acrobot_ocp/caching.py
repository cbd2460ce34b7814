"""Bounded caches keyed by what a model *is* (its parameters), clearable in one call.

The numeric model is a pure function of its parameters, so two models built from equal
parameters share every compiled solver, integrator and sampler. ``functools.lru_cache`` would
key them by identity instead: a sweep that builds a model per point would then hold one copy
of every solver per point. :func:`model_cache` replaces each model argument by its
``cache_key`` before the lookup; :func:`clear_caches` empties every cache of the package.
"""

from __future__ import annotations

import functools
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any, ParamSpec, TypeVar

__all__ = ["cache_info", "clear_caches", "model_cache"]

P = ParamSpec("P")
R = TypeVar("R")

_CACHES: list[_BoundedCache] = []


def _key_of(value: object) -> Hashable:
    key = getattr(value, "cache_key", None)
    return value if key is None else (type(value).__qualname__, key)


class _BoundedCache:
    """A least-recently-used map from normalised call arguments to results."""

    def __init__(self, name: str, maxsize: int) -> None:
        self.name, self.maxsize = name, maxsize
        self.entries: OrderedDict[Hashable, Any] = OrderedDict()
        self.hits = self.misses = 0
        self.lock = threading.Lock()

    def clear(self) -> None:
        with self.lock:
            self.entries.clear()
            self.hits = self.misses = 0


def model_cache(maxsize: int) -> Callable[[Callable[P, R]], Callable[P, R]]:
    """Memoise a function of models and hashable values, keeping at most ``maxsize`` results.

    Parameters
    ----------
    maxsize : int
        Entries kept; the least recently used one is dropped first.

    Returns
    -------
    callable
        A decorator. Arguments with a ``cache_key`` attribute (the models) are keyed by it,
        every other argument by itself, so all arguments must be hashable.
    """
    if maxsize < 1:
        raise ValueError(f"maxsize must be >= 1, got {maxsize}")

    def decorate(fn: Callable[P, R]) -> Callable[P, R]:
        store = _BoundedCache(f"{fn.__module__}.{fn.__qualname__}", maxsize)
        _CACHES.append(store)

        @functools.wraps(fn)
        def cached(*args: P.args, **kwargs: P.kwargs) -> R:
            key = (
                tuple(_key_of(a) for a in args),
                tuple(sorted((k, _key_of(v)) for k, v in kwargs.items())),
            )
            with store.lock:
                if key in store.entries:
                    store.hits += 1
                    store.entries.move_to_end(key)
                    return store.entries[key]
                store.misses += 1
            value = fn(*args, **kwargs)
            with store.lock:
                store.entries[key] = value
                store.entries.move_to_end(key)
                while len(store.entries) > store.maxsize:
                    store.entries.popitem(last=False)
            return value

        cached.cache_clear = store.clear  # type: ignore[attr-defined]
        return cached

    return decorate


def clear_caches() -> None:
    """Empty every model cache of the package (compiled solvers, integrators, samplers)."""
    for store in _CACHES:
        store.clear()


def cache_info() -> dict[str, dict[str, int]]:
    """Entries, hits and misses of every model cache, by qualified function name."""
    return {
        s.name: {
            "entries": len(s.entries),
            "maxsize": s.maxsize,
            "hits": s.hits,
            "misses": s.misses,
        }
        for s in _CACHES
    }
