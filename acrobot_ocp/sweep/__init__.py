"""Sweeps: many problems at once over grids or random samples of ``z0`` and ``beta``.

A sweep spec (TOML, :mod:`~acrobot_ocp.sweep.spec`) describes a deterministic list of
points; :func:`run_sweep` evaluates them with a back end (:mod:`~acrobot_ocp.sweep.backends`:
``serial``, ``processes``, ``dask``) and appends one CSV row per finished point to
``OUT/results.csv`` (:mod:`~acrobot_ocp.sweep.table`), flushed at once, so that an
interrupted sweep resumes where it stopped: on restart the points already in the table are
skipped. What crosses process boundaries is plain data (:mod:`~acrobot_ocp.sweep.points`).

The modules, in the order of a run:

- ``spec``: :class:`SweepSpec`, :func:`load_sweep_spec`, :func:`sweep_spec_from_dict`;
- ``ranges``: the numbers, grid axes and random ranges of a spec, checked;
- ``points``: a point as plain data, the point functions and their columns;
- ``backends``: the registry of back ends (strategy objects);
- ``table``: the resumable results file;
- ``result``: :class:`SweepResult`, :func:`load_results`;
- ``run``: :func:`run_sweep`, the engine's stages.
"""

from __future__ import annotations

from .backends import BACKENDS, REGISTRY, Backend, SchedulerUnreachableError, make_backend
from .points import (
    COMPARE_COLUMNS,
    DIRECT_COLUMNS,
    FEEDBACK_COLUMNS,
    ID_COLUMNS,
    MODEL_AXES,
    POINT_FUNCTIONS,
    direct_point,
    evaluate_point,
    feedback_point,
    point_model,
    point_problem,
)
from .result import SweepResult, load_results
from .run import run_sweep
from .spec import SweepSpec, load_sweep_spec, sweep_spec_from_dict

__all__ = [
    "BACKENDS",
    "COMPARE_COLUMNS",
    "DIRECT_COLUMNS",
    "FEEDBACK_COLUMNS",
    "ID_COLUMNS",
    "MODEL_AXES",
    "POINT_FUNCTIONS",
    "REGISTRY",
    "Backend",
    "SchedulerUnreachableError",
    "SweepResult",
    "SweepSpec",
    "direct_point",
    "evaluate_point",
    "feedback_point",
    "load_results",
    "load_sweep_spec",
    "make_backend",
    "point_model",
    "point_problem",
    "run_sweep",
    "sweep_spec_from_dict",
]
