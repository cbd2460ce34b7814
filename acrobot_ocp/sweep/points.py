"""One sweep point: plain data in, a flat record out.

A point is a dict of the model (a preset reference, or its parameters as a table when the
sweep varies them), ``z0``, ``beta``, ``eps``, ``delta``, the settings tables and a name; it
crosses process boundaries as it is, and each worker rebuilds its
:class:`~acrobot_ocp.problem.Problem` (CasADi objects do not pickle; models are cached per
worker, so the rebuild is cheap after the first point, and the compiled code takes the model
parameters as an input, so a point with new parameters compiles nothing). A point function
turns a point into a record whose keys are the table's columns.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ..comparison import SUMMARY_COLUMNS
from ..problem import Problem

if TYPE_CHECKING:
    from ..dynamics import ControlAffineModel

__all__ = [
    "AXES",
    "COMPARE_COLUMNS",
    "COMPONENTS",
    "DIRECT_COLUMNS",
    "FEEDBACK_COLUMNS",
    "ID_COLUMNS",
    "MODEL_AXES",
    "POINT_FUNCTIONS",
    "PointFunction",
    "direct_point",
    "evaluate_point",
    "feedback_point",
    "point_inputs",
    "point_model",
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

#: Columns of :func:`direct_point` (the energy law and the direct solution, no refinement).
DIRECT_COLUMNS: tuple[str, ...] = (
    *FEEDBACK_COLUMNS[:-3],
    "tf_direct",
    "direct_success",
    "status",
    "message",
)

#: Columns the engine writes before the point function's own.
ID_COLUMNS = ("point_id", "index")

#: The state components.
COMPONENTS = ("z1", "z2", "z3", "z4")

#: The model parameters a sweep can vary: fields of
#: :class:`~acrobot_ocp.params.AcrobotParams`, and ``mass_ratio`` = ``m2 / m1`` (it sets
#: ``m2`` to ``mass_ratio * m1``, every other parameter kept).
MODEL_AXES = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g", "mass_ratio")

#: Every quantity a sweep can vary.
AXES = (*COMPONENTS, "beta", *MODEL_AXES)


def point_model(base: Mapping[str, Any], swept: Mapping[str, float]) -> dict[str, Any]:
    """The parameter table of a point's model: ``base`` with the swept parameters replaced.

    Parameters
    ----------
    base : mapping
        The fields of the sweep's :class:`~acrobot_ocp.params.AcrobotParams` (``to_dict()``).
    swept : mapping
        The point's values of :data:`MODEL_AXES` (other keys are ignored); ``mass_ratio`` is
        applied last, to the point's ``m1``.

    Returns
    -------
    dict
        Plain data for :meth:`AcrobotParams.from_dict`, named after the base model and the
        swept values (so that the model caches tell the points apart in their reports).
    """
    model = dict(base)
    changed = {k: float(v) for k, v in swept.items() if k in MODEL_AXES}
    model.update({k: v for k, v in changed.items() if k != "mass_ratio"})
    if "mass_ratio" in changed:
        model["m2"] = changed["mass_ratio"] * float(model["m1"])
    if changed:
        label = ",".join(f"{k}={v:g}" for k, v in changed.items())
        model["name"] = f"{base.get('name', 'custom')}[{label}]"
    return model


def point_problem(point: Mapping[str, Any]) -> Problem:
    """Rebuild the :class:`Problem` of one sweep point (plain data -> model objects).

    Parameters
    ----------
    point : mapping
        A point of :attr:`SweepSpec.points`: ``model`` (a preset name or path, or a table of
        :class:`~acrobot_ocp.params.AcrobotParams` fields), ``z0`` (4 floats), ``beta``,
        ``eps``, ``delta``, ``settings`` and ``name``.
    """
    from ..dynamics import make_acrobot
    from ..params import AcrobotParams

    ref = point["model"]
    params = AcrobotParams.from_dict(dict(ref)) if isinstance(ref, Mapping) else ref
    # The Acrobot satisfies ControlAffineModel at run time; its members are read-only
    # properties, which mypy does not match against the protocol's plain attributes.
    model = cast("ControlAffineModel", make_acrobot(params))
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
    """Where a point is: ``name``, ``z1..z4``, ``beta``, ``eps`` (the first columns of a row),
    then the swept model parameters of a sweep over the model."""
    z = point["z0"]
    return {
        "name": point["name"],
        "z1": z[0],
        "z2": z[1],
        "z3": z[2],
        "z4": z[3],
        "beta": point["beta"],
        "eps": point["eps"],
        **point.get("model_axes", {}),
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


def direct_point(point: Mapping[str, Any]) -> dict[str, Any]:
    """The energy law and the direct solution warm-started from it (:data:`DIRECT_COLUMNS`).

    ``N`` is taken from the point's ``[direct]`` settings (default 100), as the comparison
    does; ``status`` and ``message`` are the direct solver's.
    """
    from ..ocp import solve_min_time
    from ..simulate import simulate

    problem = point_problem(point)
    N = int(point["settings"].get("direct", {}).get("N", 100))
    traj = simulate(problem).energy_phase()
    direct = solve_min_time(problem, guess=traj, N=N)
    return {
        **point_inputs(point),
        "tf_feedback": float(traj.tf),
        "switches_feedback": len(traj.switch_times),
        "tf_direct": float(direct.tf),
        "direct_success": bool(direct.success),
        "status": str(direct.status),
        "message": str(direct.message),
    }


#: The point functions a spec can name with ``evaluate = ...``, with their columns.
POINT_FUNCTIONS: Mapping[str, tuple[PointFunction, tuple[str, ...]]] = MappingProxyType(
    {
        "compare": (evaluate_point, COMPARE_COLUMNS),
        "feedback": (feedback_point, FEEDBACK_COLUMNS),
        "direct": (direct_point, DIRECT_COLUMNS),
    }
)


def with_inputs(columns: Sequence[str], model_axes: Sequence[str] = ()) -> tuple[str, ...]:
    """Columns with the point's inputs (name, z1..z4, beta, eps, then the swept model
    parameters ``model_axes``, see :attr:`SweepSpec.model_axes`) first when a function omits
    them: every table says where each of its points is."""
    inputs = ("name", *COMPONENTS, "beta", "eps")
    cols = (*(c for c in inputs if c not in columns), *columns)
    after_eps = cols.index("eps") + 1
    extra = tuple(a for a in model_axes if a not in cols)
    return (*cols[:after_eps], *extra, *cols[after_eps:])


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
