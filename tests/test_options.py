"""Solver options: types, ranges and defaults of every settings key, checked where they are read."""

from __future__ import annotations

import json
import math
import re
from dataclasses import FrozenInstanceError, fields

import numpy as np
import pytest

from acrobot_ocp.dynamics import make_acrobot
from acrobot_ocp.feedback import GlobalEnergyLaw, LQRBalance
from acrobot_ocp.ocp import RK4, solve_min_time
from acrobot_ocp.optimal import refine
from acrobot_ocp.options import (
    OPTIONS,
    DirectOptions,
    FeedbackOptions,
    RefineOptions,
    options_class,
    settings_keys,
)
from acrobot_ocp.problem import SETTINGS_KEYS, Problem, load_problem
from acrobot_ocp.reference import DoubleIntegrator
from acrobot_ocp.simulate import simulate

CLASSES = [FeedbackOptions, DirectOptions, RefineOptions]

#: A valid value other than the default for every key (all keys must appear: see the test).
GOOD = {
    "feedback": {
        "law": "reduced",
        "on_B_tol": 1e-8,
        "kick_duration": 0.2,
        "balance": True,
        "Q": [[2.0, 0.5, 0.0, 0.0], [0.5, 2.0, 0.0, 0.0], [0, 0, 1, 0], [0, 0, 0, 1]],
        "R": 2,
        "catch_level": 5.0,
        "hold_time": 0,
        "max_time": 20.0,
        "max_switches": 0,
        "rtol": 1e-10,
        "atol": 1e-10,
        "max_step": 0.05,
    },
    "direct": {
        "N": 50,
        "substeps": 1,
        "substep_tol": float("inf"),
        "integrator": "CVODES",
        "tf_max": 12.5,
        "max_iter": 1,
        "intervals_per_arc": 0,
        "iterations_per_arc": 1,
        "tol": 1e-8,
        "warm_start": "constant",
        "fallback": False,
        "align_switches": False,
    },
    "optimal": {
        "seed": 7,
        "n_starts": 0,
        "N_list": [50, 200],
        "tol": 1e-10,
        "max_arcs": 1,
        "max_rounds": 0,
        "explore_margin": 0.05,
        "field_samples": 0,
        "field_starts": 0,
    },
}

#: The fields of RefineOptions that only an argument of refine sets, with a valid value.
ARGUMENTS = {
    "processes": 1,
    "h_max": 0.01,
    "h_search": 0.05,
    "check_doubling": False,
    "verify_pmp": False,
    "neighbours": False,
}

#: Bad values of each key: wrong type, not an integer, out of range, non-finite.
BAD = [
    ("direct", "N", 50.7),
    ("direct", "N", 2.5),
    ("direct", "N", "abc"),
    ("direct", "N", "50"),
    ("direct", "N", True),
    ("direct", "N", 1),
    ("direct", "N", math.nan),
    ("direct", "substeps", 0),
    ("direct", "substeps", 4.5),
    ("direct", "substep_tol", 0.0),
    ("direct", "substep_tol", -1e-3),
    ("direct", "substep_tol", "1e-3"),
    ("direct", "intervals_per_arc", -1),
    ("direct", "intervals_per_arc", 2.5),
    ("direct", "iterations_per_arc", 0),
    ("direct", "integrator", "euler"),
    ("direct", "integrator", 4),
    ("direct", "tf_max", 0.0),
    ("direct", "tf_max", -3.0),
    ("direct", "tf_max", math.inf),
    ("direct", "tf_max", "10"),
    ("direct", "max_iter", 0),
    ("direct", "max_iter", 1e9 + 0.5),
    ("direct", "tol", -1),
    ("direct", "tol", 0.0),
    ("direct", "tol", math.nan),
    ("direct", "tol", "1e-8"),
    ("direct", "warm_start", "none"),
    ("direct", "fallback", "yes"),
    ("direct", "fallback", 1),
    ("feedback", "law", "Global"),
    ("feedback", "law", True),
    ("feedback", "on_B_tol", 0.0),
    ("feedback", "kick_duration", -0.1),
    ("feedback", "balance", "true"),
    ("feedback", "balance", 0),
    ("feedback", "Q", -1.0),
    ("feedback", "Q", [1.0, 1.0, 1.0]),
    ("feedback", "Q", [1.0, -1.0, 1.0, 1.0]),
    ("feedback", "Q", [[1.0, 2.0, 0, 0], [2.0, 1.0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
    ("feedback", "Q", "diag"),
    ("feedback", "Q", [1.0, math.nan, 1.0, 1.0]),
    ("feedback", "R", 0.0),
    ("feedback", "R", [1.0]),
    ("feedback", "catch_level", -1.0),
    ("feedback", "catch_level", math.inf),
    ("feedback", "hold_time", -1.0),
    ("feedback", "max_time", 0.0),
    ("feedback", "max_time", math.inf),
    ("feedback", "max_switches", -1),
    ("feedback", "max_switches", 10.5),
    ("feedback", "rtol", 0.0),
    ("feedback", "atol", -1e-12),
    ("feedback", "max_step", 0.0),
    ("feedback", "max_step", math.nan),
    ("optimal", "seed", -1),
    ("optimal", "seed", 0.5),
    ("optimal", "n_starts", -1),
    ("optimal", "N_list", 50),
    ("optimal", "N_list", [50, 1]),
    ("optimal", "N_list", [50.5]),
    ("optimal", "N_list", "50"),
    ("optimal", "tol", 0.0),
    ("optimal", "max_arcs", 0),
    ("optimal", "max_rounds", -1),
    ("optimal", "max_rounds", 2.5),
    ("optimal", "explore_margin", -0.1),
    ("optimal", "explore_margin", math.inf),
    ("optimal", "field_samples", -1),
    ("optimal", "field_samples", 2048.5),
    ("optimal", "field_starts", False),
]


def _one_line_naming(exc: pytest.ExceptionInfo, *words: str) -> None:
    text = str(exc.value)
    assert "\n" not in text
    for word in words:
        assert word in text, (word, text)


# ------------------------------------------------------------------------------ bad values
@pytest.mark.parametrize(("table", "key", "value"), BAD)
def test_bad_value_is_a_one_line_error_naming_source_table_and_key(table, key, value):
    with pytest.raises(ValueError, match=rf"^src\.toml: \[{table}\] {key} must be ") as info:
        options_class(table).from_table({key: value}, source="src.toml")
    _one_line_naming(info, f"got {value!r}")


@pytest.mark.parametrize(("table", "key", "value"), BAD)
def test_problem_rejects_bad_settings_when_built(table, key, value):
    with pytest.raises(ValueError, match=rf"^\[{table}\] {key} must be ") as info:
        Problem(make_acrobot(), [math.pi, 0, 0, 0], beta=4.0, settings={table: {key: value}})
    _one_line_naming(info)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("[direct]\nN = 50.7\n", r"\[direct\] N must be an integer >= 2, got 50\.7"),
        ('[direct]\nN = "abc"\n', r"\[direct\] N must be an integer >= 2, got 'abc'"),
        ("[direct]\ntol = -1\n", r"\[direct\] tol must be a finite number > 0, got -1"),
        ("[feedback]\nmax_time = nan\n", r"\[feedback\] max_time must be .*, got nan"),
        ("[optimal]\nN_list = [50, 1]\n", r"\[optimal\] N_list must be a list of integers"),
        ("[optimal]\nfield_samples = -1\n", r"\[optimal\] field_samples must be an integer"),
    ],
)
def test_problem_file_names_the_file_the_table_and_the_key(tmp_path, text, pattern):
    path = tmp_path / "x.toml"
    path.write_text('z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\n' + text)
    with pytest.raises(ValueError, match=rf"^{re.escape(str(path))}: {pattern}") as info:
        load_problem(path)
    _one_line_naming(info)


@pytest.mark.parametrize("cls", CLASSES)
def test_unknown_key_and_non_table(cls):
    with pytest.raises(ValueError, match=rf"^f: unknown key\(s\) \['nope'\] in \[{cls.table}\]"):
        cls.from_table({"nope": 1}, source="f")
    with pytest.raises(ValueError, match=rf"^f: \[{cls.table}\] must be a table"):
        cls.from_table([1, 2], source="f")  # type: ignore[arg-type]


def test_options_are_validated_on_construction_and_frozen():
    with pytest.raises(ValueError, match=r"^\[direct\] N must be an integer >= 2, got 2\.5$"):
        DirectOptions(N=2.5)  # type: ignore[arg-type]
    opts = DirectOptions()
    with pytest.raises(FrozenInstanceError):
        opts.N = 10  # type: ignore[misc]


# ------------------------------------------------------------------------- the API entries
@pytest.mark.parametrize("value", [2.5, "50", True, 1, None])
def test_merged_names_the_function_and_the_argument(value):
    """What ``solve_min_time(N=...)`` and the other entries use for their arguments."""
    base = DirectOptions.from_table({"N": 80})
    if value is None:  # not given: the table's value stays
        assert base.merged(source="solve_min_time", N=None).N == 80
        return
    with pytest.raises(ValueError, match=r"^solve_min_time: N must be an integer >= 2, got "):
        base.merged(source="solve_min_time", N=value)


def test_merged_puts_explicit_values_over_the_table():
    base = DirectOptions.from_table({"N": 80, "tol": 1e-9})
    out = base.merged(source="solve_min_time", N=np.int64(120), tol=None, fallback=False)
    assert (out.N, out.tol, out.fallback) == (120, 1e-9, False)
    assert type(out.N) is int
    with pytest.raises(ValueError, match=r"^solve_min_time: unknown option\(s\) \['n'\]"):
        base.merged(source="solve_min_time", n=3)


# ----------------------------------------------------------------------- accepted values
@pytest.mark.parametrize("cls", CLASSES)
def test_every_key_is_accepted_with_a_valid_value(cls):
    good = GOOD[cls.table]
    assert set(good) == cls.keys()
    for key, value in good.items():
        opts = cls.from_table({key: value}, source="f")
        assert getattr(opts, key) != getattr(cls(), key), key
    every = cls.from_table(good)
    problem = Problem(make_acrobot(), [math.pi, 0, 0, 0], beta=4.0, settings={cls.table: good})
    assert problem.options(cls.table) == every
    assert dict(problem.section(cls.table)) == good  # the table itself is kept as given


def test_values_are_normalised():
    d = DirectOptions.from_table({"N": 50.0, "integrator": "CVODES", "tol": 1})
    assert (d.N, d.integrator, d.tol) == (50, "cvodes", 1.0)
    assert type(d.N) is int and type(d.tol) is float
    r = RefineOptions.from_table({"N_list": [50, 100.0]})
    assert r.N_list == (50, 100)
    f = FeedbackOptions.from_table({"Q": 2, "max_step": math.inf})
    assert f.Q == 2.0 and f.max_step == math.inf


def test_field_options_of_refine_are_settings_keys():
    """refine documents field_samples and field_starts in [optimal]: a problem accepts them."""
    p = Problem(
        make_acrobot(),
        [math.pi, 0, 0, 0],
        beta=4.0,
        settings={"optimal": {"field_samples": 0, "field_starts": 2}},
    )
    assert p.options("optimal").field_samples == 0 and p.options("optimal").field_starts == 2


def _documented_keys(doc: str, table: str) -> set[str]:
    """Keys a solver's docstring lists after "``[table]`` table" (up to "explicit" or a break)."""
    start = doc.find(f"``[{table}]`` table")
    # A solver that stops documenting its table's keys fails here, rather than skipping.
    assert start >= 0, f"the docstring no longer lists its [{table}] keys"
    text = doc[start:]
    ends = [i for i in (text.lower().find("explicit"), text.find("\n\n")) if i > 0]
    return set(re.findall(r"``([A-Za-z_]\w*)``", text[: min(ends)]))


@pytest.mark.parametrize(
    ("solver", "table"), [(simulate, "feedback"), (solve_min_time, "direct"), (refine, "optimal")]
)
def test_keys_documented_by_the_solvers_are_accepted(solver, table):
    documented = _documented_keys(solver.__doc__ or "", table)
    assert documented, solver.__name__
    assert documented <= SETTINGS_KEYS[table], sorted(documented - SETTINGS_KEYS[table])


@pytest.mark.parametrize("cls", CLASSES)
def test_every_field_is_documented_with_its_range(cls):
    doc = cls.__doc__ or ""
    for f in fields(cls):
        line = re.search(rf"^    (?:\w+, )*{f.name}(?:, \w+)* : .+$", doc, re.MULTILINE)
        assert line, f"{cls.__name__}.{f.name} is not in the Parameters section"


# ---------------------------------------------------------------------------- derived keys
def test_settings_keys_are_the_dataclass_fields():
    """The keys of a table are the fields of its class, less those only an argument sets."""
    assert set(SETTINGS_KEYS) == set(OPTIONS) == {"feedback", "direct", "optimal"}
    for table, cls in OPTIONS.items():
        assert cls.table == table
        only_arguments = set(ARGUMENTS) if cls is RefineOptions else set()
        assert SETTINGS_KEYS[table] == frozenset(GOOD[table]) == cls.keys()
        assert {f.name for f in fields(cls)} == set(GOOD[table]) | only_arguments
    assert settings_keys() == SETTINGS_KEYS
    with pytest.raises(ValueError, match=r"unknown settings table 'ipopt'"):
        options_class("ipopt")


@pytest.mark.parametrize("cls", CLASSES)
def test_to_dict_is_strict_json(cls):
    data = cls.from_table(GOOD[cls.table]).to_dict()
    assert set(data) == {f.name for f in fields(cls)}
    assert json.loads(json.dumps(data, allow_nan=False)) == data
    assert json.dumps(cls().to_dict(), allow_nan=False)


def test_problem_options_defaults_and_unknown_table():
    p = Problem(make_acrobot(), [math.pi, 0, 0, 0], beta=4.0, settings={"direct": {"N": 60}})
    assert p.options("direct") == DirectOptions(N=60)
    assert p.options("feedback") == FeedbackOptions()
    with pytest.raises(ValueError, match="unknown settings table 'solver'"):
        p.options("solver")


# ------------------------------------------------- defaults equal what the solvers do today
def test_feedback_defaults_are_the_simulators():
    d = FeedbackOptions()
    law = GlobalEnergyLaw()
    assert (d.on_B_tol, d.kick_duration) == (law.on_B_tol, law.kick_duration)
    lqr = LQRBalance()
    assert (d.Q, d.R, d.catch_level, d.hold_time) == (lqr.Q, lqr.R, lqr.catch_level, lqr.hold_time)
    traj = simulate(load_problem("table1_case1.toml"))
    assert traj.law == d.law and d.balance is False
    used = traj.options
    assert (used["rtol"], used["atol"], used["max_step"]) == (d.rtol, d.atol, d.max_step)
    assert used["max_time"] == d.time_limit() == 100.0
    assert used["max_switches"] == d.max_switches
    assert d.time_limit(balance=True) == 300.0
    assert FeedbackOptions(max_time=7.0).time_limit(balance=True) == 7.0


def test_direct_defaults_are_the_solvers():
    d = DirectOptions()
    assert RK4().substeps == d.substeps and d.integrator == "rk4"
    problem = Problem(DoubleIntegrator(), np.array([1.0, 0.0]), beta=1.0)
    res = solve_min_time(problem, tf_max=4.0)
    assert res.success
    assert res.N == d.N
    assert res.stats["method"] == repr(RK4(substeps=d.substeps))
    assert res.stats["tf_max"] == 4.0 and d.tf_max is None


# ------------------------------------------------- the options of refine and solve_min_time
def _below() -> Problem:
    return Problem(make_acrobot(), [math.pi, 0, 0, 0], beta=4.0)


def test_argument_only_options_are_not_table_keys():
    """refine's processes, step bounds and switches are validated but not problem-file keys."""
    opts = RefineOptions().merged(source="refine", **ARGUMENTS)
    assert all(getattr(opts, k) == v for k, v in ARGUMENTS.items())
    for key, value in ARGUMENTS.items():
        assert getattr(RefineOptions(), key) != value, key
        with pytest.raises(ValueError, match=rf"^f: unknown key\(s\) \['{key}'\] in \[optimal\]"):
            RefineOptions.from_table({key: value}, source="f")


def test_refine_step_defaults_are_its_signature():
    import inspect

    from acrobot_ocp.optimal.flow import H_COARSE, H_FINE

    d = RefineOptions()
    assert (d.h_max, d.h_search) == (H_FINE, H_COARSE)
    params = inspect.signature(refine).parameters
    for key in ("h_max", "h_search", "check_doubling", "verify_pmp", "neighbours"):
        assert params[key].default == getattr(d, key), key


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"n_starts": -1}, r"n_starts must be an integer >= 0, got -1"),
        ({"seed": 1.5}, r"seed must be an integer >= 0, got 1\.5"),
        ({"N_list": [100, 1]}, r"N_list must be a list of integers >= 2"),
        ({"tol": "1e-9"}, r"tol must be a finite number > 0, got '1e-9'"),
        ({"max_rounds": 2.5}, r"max_rounds must be an integer >= 0"),
        ({"processes": 0}, r"processes must be a positive integer, got 0"),
        ({"processes": True}, r"processes must be a positive integer, got True"),
        ({"h_max": 0.0}, r"h_max must be a finite number > 0, got 0\.0"),
        ({"check_doubling": 1}, r"check_doubling must be true or false, got 1"),
        ({"field_starts": -2}, r"field_starts must be an integer >= 0, got -2"),
    ],
)
def test_refine_arguments_are_one_line_errors_naming_them(kwargs, pattern):
    with pytest.raises(ValueError, match=rf"^refine: {pattern}") as info:
        refine(_below(), **kwargs)
    _one_line_naming(info)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"N": 2.5}, r"N must be an integer >= 2, got 2\.5"),
        ({"N": "100"}, r"N must be an integer >= 2, got '100'"),
        ({"tol": 0.0}, r"tol must be a finite number > 0, got 0\.0"),
        ({"max_iter": 0}, r"max_iter must be an integer >= 1, got 0"),
        ({"tf_max": math.inf}, r"tf_max must be a finite number > 0, got inf"),
        ({"fallback": "no"}, r"fallback must be true or false, got 'no'"),
    ],
)
def test_solve_min_time_arguments_are_one_line_errors_naming_them(kwargs, pattern):
    problem = Problem(DoubleIntegrator(), np.array([1.0, 0.0]), beta=1.0)
    with pytest.raises(ValueError, match=rf"^solve_min_time: {pattern}") as info:
        solve_min_time(problem, tf_max=kwargs.pop("tf_max", 4.0), **kwargs)
    _one_line_naming(info)


def test_refine_settings_are_the_arguments_over_the_table():
    from acrobot_ocp.optimal.chain import read_settings

    problem = _below().replace(settings={"optimal": {"n_starts": 5, "N_list": [80]}})
    s = read_settings(problem, n_starts=None, tol=1e-9, processes=1, verify_pmp=False)
    assert (s.n_starts, s.N_list, s.tol, s.processes, s.verify_pmp) == (5, (80,), 1e-9, 1, False)
    assert read_settings(problem).processes >= 1  # the default is resolved


@pytest.mark.parametrize(
    "problem",
    [
        Problem(make_acrobot(), [0.0, 0.0, 0.0, 0.0], beta=4.0, name="upright"),
        Problem(DoubleIntegrator(), np.zeros(2), beta=1.0, name="origin"),
    ],
    ids=["surface", "point"],
)
@pytest.mark.parametrize("solver", ["solve_min_time", "refine"])
def test_solvers_refuse_a_start_already_on_the_target(problem, solver):
    run = {
        "solve_min_time": lambda: solve_min_time(problem, tf_max=3.0),
        "refine": lambda: refine(problem),
    }
    with pytest.raises(ValueError, match=rf"^{solver}: {problem.name}: z0 is already ") as info:
        run[solver]()
    _one_line_naming(info, "the target is reached at tf = 0")


def test_simulate_keeps_its_above_surface_answer():
    problem = Problem(make_acrobot(), [0.0, 0.0, 0.0, 0.0], beta=4.0)
    assert problem.already_reached
    traj = simulate(problem)
    assert traj.reason == "above_surface" and traj.tf == 0.0


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"max_switches": 10.5}, r"max_switches must be an integer >= 0, got 10\.5"),
        ({"max_time": -1.0}, r"max_time must be a finite number > 0, got -1\.0"),
        ({"balance": 1}, r"balance must be true or false, got 1"),
        ({"max_step": math.nan}, r"max_step must be a number > 0, got nan"),
    ],
)
def test_simulate_arguments_are_one_line_errors_naming_them(kwargs, pattern):
    with pytest.raises(ValueError, match=rf"^simulate: {pattern}") as info:
        simulate(_below(), **kwargs)
    _one_line_naming(info)
