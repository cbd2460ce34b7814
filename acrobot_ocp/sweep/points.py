"""One sweep point: plain data in, a flat record out.

A point is a dict of the model reference, ``z0``, ``beta``, ``eps``, ``delta``, the settings
tables and a name; it crosses process boundaries as it is, and each worker rebuilds its
:class:`~acrobot_ocp.problem.Problem` (CasADi objects do not pickle; models are cached per
worker, so the rebuild is cheap after the first point). A point function turns a point into a
record whose keys are the table's columns.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ..compare import SUMMARY_COLUMNS
from ..problem import Problem

if TYPE_CHECKING:
    from ..dynamics import ControlAffineModel

__all__ = [
    "AXES",
    "COMPARE_COLUMNS",
    "COMPONENTS",
    "FEEDBACK_COLUMNS",
    "ID_COLUMNS",
    "POINT_FUNCTIONS",
    "PointFunction",
    "evaluate_point",
    "feedback_point",
    "point_inputs",
    "point_problem",
    "run_point",
    "with_inputs",
]

#: A point function: ``point (dict) -> record (dict)``.
PointFunction = Callable[[Mapping[str, Any]], Mapping[str, Any]]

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

#: The state components and every quantity a sweep can vary, in enumeration order.
COMPONENTS = ("z1", "z2", "z3", "z4")
AXES = (*COMPONENTS, "beta")


def point_problem(point: Mapping[str, Any]) -> Problem:
    """Rebuild the :class:`Problem` of one sweep point (plain data -> model objects).

    Parameters
    ----------
    point : mapping
        A point of :attr:`SweepSpec.points`: ``model``, ``z0`` (4 floats), ``beta``, ``eps``,
        ``delta``, ``settings`` and ``name``.
    """
    from ..dynamics import make_acrobot

    # The Acrobot satisfies ControlAffineModel at run time; its members are read-only
    # properties, which mypy does not match against the protocol's plain attributes.
    model = cast("ControlAffineModel", make_acrobot(point["model"]))
    return Problem(
        model=model,
        z0=np.asarray(point["z0"], dtype=float),
        beta=point["beta"],
        eps=point["eps"],
        delta=point["delta"],
        name=point["name"],
        settings={k: dict(v) for k, v in point["settings"].items()},
    )


def point_inputs(point: Mapping[str, Any]) -> dict[str, Any]:
    """Where a point is: ``name``, ``z1..z4``, ``beta``, ``eps`` (the first columns of a row)."""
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
    from ..compare import compare_case

    problem = point_problem(point)
    settings = point["settings"]
    N = int(settings.get("direct", {}).get("N", 100))
    seed = int(settings.get("optimal", {}).get("seed", 0))
    return dict(compare_case(problem, N=N, seed=seed).summary())


def feedback_point(point: Mapping[str, Any]) -> dict[str, Any]:
    """The energy law only: feedback time and switch count (:data:`FEEDBACK_COLUMNS`)."""
    from ..simulation import simulate

    traj = simulate(point_problem(point))
    return {
        **point_inputs(point),
        "tf_feedback": float(traj.tf),
        "switches_feedback": len(traj.switch_times),
        "success": bool(traj.success),
        "status": str(traj.reason),
        "message": str(traj.message),
    }


#: The point functions a spec can name with ``evaluate = ...``, with their columns.
POINT_FUNCTIONS: Mapping[str, tuple[PointFunction, tuple[str, ...]]] = MappingProxyType(
    {
        "compare": (evaluate_point, COMPARE_COLUMNS),
        "feedback": (feedback_point, FEEDBACK_COLUMNS),
    }
)


def with_inputs(columns: Sequence[str]) -> tuple[str, ...]:
    """Columns with the point's inputs (name, z1..z4, beta, eps) first when a function omits
    them: every table says where each of its points is."""
    inputs = ("name", *COMPONENTS, "beta", "eps")
    return (*(c for c in inputs if c not in columns), *columns)


def run_point(fn: PointFunction, point: Mapping[str, Any]) -> tuple[str, dict[str, Any]]:
    """Evaluate one point in a worker; an exception becomes a record (failure is data).

    Only ``Exception`` is caught: ``KeyboardInterrupt``/``SystemExit`` stop the sweep.
    """
    try:
        record = dict(fn(point))
    except Exception as exc:
        text = " ".join(str(exc).split()) or type(exc).__name__
        record = {
            **point_inputs(point),
            "status": "error",
            "message": f"{type(exc).__name__}: {text}",
        }
    return point["id"], record
