"""Save and load every result type as JSON or NPZ, exactly.

The result objects are frozen dataclasses of arrays, numbers, strings and nested results. They
are written as a tree in which each dataclass carries its type name, each array its dtype and
shape, and the :class:`~acrobot_ocp.problem.Problem` its plain description; loading rebuilds
the same types with bit-identical arrays (JSON floats are written with ``repr`` precision, NPZ
stores the arrays themselves). Dense ODE outputs (``Arc.sol``) and other callables cannot be
written: they are stored as a marker and loaded as ``None``; the sampled arrays are kept.

Types are written by a short stable name (the class name, listed in :data:`TYPE_NAMES`), not
by their module, so files stay readable when a class moves between modules; files that name a
class by its old ``acrobot_ocp.<module>.<Class>`` path are read through the same table. Only
the classes of this table are rebuilt, so a result file cannot make the loader import or run
anything else.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import pkgutil
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from .dynamics import make_acrobot
from .params import AcrobotParams
from .problem import Problem

__all__ = ["TYPE_NAMES", "from_data", "load", "register_type", "save", "to_data", "to_plain"]

_PACKAGE = __name__.rsplit(".", 1)[0]

#: Version of the file layout: 1 named types by module path, 2 by their stable name.
_FORMAT = 2

#: The stable names of the types a result file may hold. A name is the class's own name; the
#: class is found by that name in the package (its public namespace first, then its modules),
#: so moving a class to another module does not change its files.
TYPE_NAMES: frozenset[str] = frozenset(
    {
        "Arc",
        "CaseComparison",
        "Comparison",
        "ControlArcs",
        "ControlVerification",
        "DoubleIntegratorOptimum",
        "Event",
        "ExtremalField",
        "GlobalEnergyLaw",
        "IndirectSolution",
        "LQRBalance",
        "LQRDesign",
        "OCPResult",
        "OptimalResult",
        "OptimalTrajectory",
        "PMPReport",
        "ReducedEnergyLaw",
        "SwitchingStructure",
        "SwitchingTimeSolution",
        "Trajectory",
    }
)

#: Classes resolved so far (and any registered with :func:`register_type`), by stable name.
_REGISTRY: dict[str, type] = {}


def to_plain(value: Any) -> Any:
    """JSON-ready plain data for ``to_dict()``: arrays to lists, NumPy scalars to Python
    numbers, mappings to ``str``-keyed dicts, non-finite floats to ``None`` (strict JSON)."""
    if isinstance(value, np.ndarray):
        return [to_plain(v) for v in value.tolist()] if value.ndim else to_plain(value.item())
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): to_plain(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return to_plain(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _model_from_description(desc: Mapping[str, Any]) -> Any:
    if desc.get("model_params") is not None:
        return make_acrobot(AcrobotParams(**desc["model_params"]))
    from .reference import DoubleIntegrator

    if desc.get("model") == DoubleIntegrator().name:
        return DoubleIntegrator()
    raise ValueError(f"cannot rebuild model {desc.get('model')!r} from a result file")


def _problem_from_description(desc: Mapping[str, Any]) -> Problem:
    return Problem(
        model=_model_from_description(desc),
        z0=np.array(desc["z0"], dtype=float),
        beta=desc["beta"],
        eps=desc["eps"],
        delta=desc["delta"],
        name=desc["name"],
        settings=desc.get("settings", {}),
        target=desc.get("target", "energy"),
    )


def to_data(obj: Any, arrays: list[np.ndarray] | None = None) -> Any:
    """Turn a result into a JSON-able tree.

    Parameters
    ----------
    obj : object
        A result dataclass (or anything built of dataclasses, arrays, numbers, strings,
        sequences and mappings).
    arrays : list, optional
        When given, arrays are appended to it and referenced by index (for NPZ); otherwise they
        are written inline as nested lists.
    """
    if isinstance(obj, Problem):
        return {"__problem__": obj.to_dict()}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        cls = type(obj)
        fields = {}
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            fields[f.name] = (
                {"__omitted__": type(value).__name__}
                if callable(value) and not dataclasses.is_dataclass(value)
                else to_data(value, arrays)
            )
        return {"__dataclass__": _type_name(cls), "fields": fields}
    if isinstance(obj, np.ndarray):
        if arrays is not None:
            arrays.append(obj)
            return {"__array__": len(arrays) - 1}
        return {"__ndarray__": obj.tolist(), "dtype": obj.dtype.str, "shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, tuple) and hasattr(obj, "_fields"):
        items = [to_data(v, arrays) for v in obj]
        return {"__namedtuple__": _type_name(type(obj)), "items": items}
    if isinstance(obj, tuple):
        return {"__tuple__": [to_data(v, arrays) for v in obj]}
    if isinstance(obj, list):
        return [to_data(v, arrays) for v in obj]
    if isinstance(obj, (dict, MappingProxyType)):
        if all(isinstance(k, str) for k in obj):
            return {"__dict__": {k: to_data(v, arrays) for k, v in obj.items()}}
        return {"__items__": [[to_data(k, arrays), to_data(v, arrays)] for k, v in obj.items()]}
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    if callable(obj):
        return {"__omitted__": type(obj).__name__}
    raise TypeError(f"cannot save an object of type {type(obj).__name__}")


def register_type(cls: type, name: str | None = None) -> type:
    """Make ``cls`` savable and loadable under ``name`` (default: its class name).

    The package's own result types need no registration (see :data:`TYPE_NAMES`); this is
    for types defined elsewhere, e.g. by an extension or a test. Returns ``cls``, so it can
    be used as a class decorator.
    """
    _REGISTRY[name or cls.__name__] = cls
    return cls


def _type_name(cls: type) -> str:
    """The stable name written for ``cls``; a type without one cannot be saved."""
    name = cls.__name__
    if name in TYPE_NAMES and cls.__module__.startswith(_PACKAGE):
        return name
    for registered, known in _REGISTRY.items():
        if known is cls:
            return registered
    raise TypeError(
        f"cannot save an object of type {cls.__module__}.{cls.__qualname__}: not a registered "
        "result type (acrobot_ocp.io.TYPE_NAMES, register_type)"
    )


def _find_in_package(name: str) -> type | None:
    """The package class called ``name``: from the public namespace, else from any module."""
    package = importlib.import_module(_PACKAGE)
    candidate = getattr(package, name, None)
    if isinstance(candidate, type):
        return candidate
    for info in pkgutil.walk_packages(package.__path__, _PACKAGE + "."):
        if info.name.rsplit(".", 1)[-1] in ("cli", "__main__"):
            continue
        try:
            module = importlib.import_module(info.name)
        except ImportError:  # an optional dependency of a module that cannot hold the class
            continue
        candidate = getattr(module, name, None)
        if isinstance(candidate, type) and candidate.__module__ == module.__name__:
            return candidate
    return None


def _package_class(stored: str) -> type:
    """The class a file names, by stable name or by a v1 ``acrobot_ocp.<module>.<Class>``."""
    module_name, _, name = stored.rpartition(".")
    if stored in _REGISTRY:
        return _REGISTRY[stored]
    if module_name and module_name != _PACKAGE and not module_name.startswith(_PACKAGE + "."):
        raise ValueError(f"result file names a class outside {_PACKAGE}: {stored!r}")
    if name not in TYPE_NAMES:
        raise ValueError(f"result file names an unknown type {stored!r}")
    cls = _find_in_package(name)
    if cls is None:
        raise ValueError(f"result file names type {name!r}, which {_PACKAGE} no longer defines")
    _REGISTRY[name] = cls
    return cls


def from_data(data: Any, arrays: Mapping[str, np.ndarray] | None = None) -> Any:
    """Inverse of :func:`to_data`."""
    if isinstance(data, list):
        return [from_data(v, arrays) for v in data]
    if not isinstance(data, dict):
        return data
    if "__problem__" in data:
        return _problem_from_description(data["__problem__"])
    if "__dataclass__" in data:
        cls = _package_class(data["__dataclass__"])
        obj: Any = object.__new__(cls)
        # Restored as saved: the values were validated when the result was made, and a
        # frozen dataclass is filled the same way its own __post_init__ would.
        for name, value in data["fields"].items():
            object.__setattr__(obj, name, from_data(value, arrays))
        return obj
    if "__array__" in data:
        if arrays is None:
            raise ValueError("array reference in a JSON tree without arrays")
        return arrays[f"a{data['__array__']}"]
    if "__ndarray__" in data:
        return np.array(data["__ndarray__"], dtype=np.dtype(data["dtype"])).reshape(data["shape"])
    if "__namedtuple__" in data:
        cls = _package_class(data["__namedtuple__"])
        return cls(*[from_data(v, arrays) for v in data["items"]])
    if "__tuple__" in data:
        return tuple(from_data(v, arrays) for v in data["__tuple__"])
    if "__dict__" in data:
        return {k: from_data(v, arrays) for k, v in data["__dict__"].items()}
    if "__items__" in data:
        return {from_data(k, arrays): from_data(v, arrays) for k, v in data["__items__"]}
    if "__omitted__" in data:
        return None
    raise ValueError(f"unrecognised entry in a result file: keys {sorted(data)}")


def save(result: Any, path: str | Path) -> Path:
    """Write a result to ``.json`` or ``.npz`` (chosen by the suffix); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".json":
        path.write_text(json.dumps({"acrobot_ocp": _FORMAT, "result": to_data(result)}) + "\n")
    elif path.suffix == ".npz":
        arrays: list[np.ndarray] = []
        tree = to_data(result, arrays)
        payload: dict[str, Any] = {f"a{i}": a for i, a in enumerate(arrays)}
        payload["__tree__"] = np.array(json.dumps({"acrobot_ocp": _FORMAT, "result": tree}))
        np.savez(path, **payload)
    else:
        raise ValueError(f"{path}: result files end in .json or .npz")
    return path


def load(path: str | Path) -> Any:
    """Read a result written by :func:`save`."""
    path = Path(path)
    if path.suffix == ".json":
        try:
            doc = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: malformed JSON: {exc}") from None
        return from_data(doc["result"])
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files if k != "__tree__"}
            doc = json.loads(str(npz["__tree__"]))
        return from_data(doc["result"], arrays)
    raise ValueError(f"{path}: result files end in .json or .npz")
