"""Problems and problem files: shipped Table I cases, validation naming the key, parse_number."""

from __future__ import annotations

import math

import numpy as np
import pytest

from acrobot_ocp.dynamics import make_acrobot
from acrobot_ocp.params import data_dir
from acrobot_ocp.problem import (
    PROBLEM_KEYS,
    SETTINGS_KEYS,
    Problem,
    load_problem,
    load_problems,
    load_suite,
    parse_number,
)

GOOD = 'model = "banavar_mahindrakar"\nz0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\neps = 0.1\n'


def _write(tmp_path, text: str, name: str = "p.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --------------------------------------------------------------------------------- parse_number
@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("pi", math.pi),
        ("-pi/2", -math.pi / 2),
        ("3*pi/4", 3 * math.pi / 4),
        (" 2*pi ", 2 * math.pi),
        ("1.5e-3", 1.5e-3),
        ("-(pi - 1)", 1 - math.pi),
        ("2**-1", 0.5),
        ("tau", 2 * math.pi),
        (0.25, 0.25),
        (3, 3.0),
    ],
)
def test_parse_number_accepts(text, value):
    assert parse_number(text) == pytest.approx(value, rel=1e-15)
    assert isinstance(parse_number(text), float)


@pytest.mark.parametrize(
    "text",
    [
        "__import__('os')",
        "__import__('os').system('true')",
        "pi.real",
        "abs(-1)",
        "x",
        "1/0",
        "",
        "[1, 2]",
        "lambda: 1",
        "10**10**10",
        "pi if 1 else 2",
    ],
)
def test_parse_number_rejects(text):
    with pytest.raises(ValueError, match=r"z0\[1\] .* is not a number or an arithmetic expression"):
        parse_number(text, what="z0[1]")


@pytest.mark.parametrize("value", [True, None, [1.0], {"a": 1}])
def test_parse_number_rejects_non_numbers(value):
    with pytest.raises(ValueError, match="beta must be a number"):
        parse_number(value, what="beta")


# ------------------------------------------------------------------------------- shipped files
def test_shipped_table1_cases():
    problems = load_suite("table1.toml")
    assert [p.name for p in problems] == ["table1_case1", "table1_case2", "table1_case3"]
    want = [[math.pi, 0.0, 0.5, 0.5], [math.pi, 0.0, 0.0, 1.0], [math.pi, math.pi, 1.0, 1.0]]
    for p, z0 in zip(problems, want, strict=True):
        np.testing.assert_allclose(p.z0, z0, rtol=1e-15)
        assert (p.beta, p.eps, p.delta) == (4.0, 0.1, 0.01)
        assert p.model is make_acrobot("banavar_mahindrakar")
    one = load_problem("table1_case1.toml")
    np.testing.assert_array_equal(one.z0, problems[0].z0)
    assert len(load_problems(["table1.toml", data_dir("problems") / "table1_case2.toml"])) == 4


def test_problem_fields_and_helpers():
    p = load_problem("table1_case1.toml")
    assert not p.z0.flags.writeable
    assert p.section("direct") == {}
    assert p.S(p.z0) == pytest.approx(p.model.Ehat(p.z0) + 0.1, rel=1e-13)
    batch = np.vstack([p.z0, np.zeros(4)])
    np.testing.assert_allclose(p.S(batch), p.model.Ehat(batch) + 0.1, rtol=1e-13)
    d = p.to_dict()
    assert d["name"] == "table1_case1" and d["model"] == "banavar_mahindrakar"
    assert d["model_params"]["m2"] == 2.0 and d["z0"] == p.z0.tolist()
    q = p.replace(beta=2.0)
    assert q.beta == 2.0 and p.beta == 4.0
    with pytest.raises(ValueError, match="beta"):
        p.replace(beta=-1.0)


def test_settings_tables(tmp_path):
    path = _write(tmp_path, GOOD + "[direct]\nN = 50\n[feedback]\nmax_time = 20.0\n")
    p = load_problem(path)
    assert p.section("direct")["N"] == 50 and p.section("feedback")["max_time"] == 20.0
    with pytest.raises(TypeError):
        p.section("direct")["N"] = 10  # type: ignore[index]
    assert set(SETTINGS_KEYS) <= PROBLEM_KEYS


def test_inline_suite_with_defaults_and_relative_model(tmp_path):
    model = (data_dir("models") / "spong1995.toml").read_text()
    _write(tmp_path, model, "my_model.toml")
    suite = _write(
        tmp_path,
        '[defaults]\nbeta = 3.0\nmodel = "my_model.toml"\n'
        '[[case]]\nz0 = ["pi", 0, 0, 0.1]\n'
        '[[case]]\nz0 = ["pi/2", "-pi/4", 0, 0]\nbeta = 1.0\nname = "second"\n',
        "suite.toml",
    )
    a, b = load_suite(suite)
    assert a.name == "suite_01" and b.name == "second"
    assert (a.beta, b.beta) == (3.0, 1.0)
    assert a.model.params.m2 == 1.0 and a.model.params.I1 == 0.083
    assert b.z0[1] == pytest.approx(-math.pi / 4)


# ----------------------------------------------------------------------------------- bad files
@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        (GOOD + "betta = 2.0\n", r"unknown key\(s\) \['betta'\]"),
        (GOOD.replace('"pi", 0.0', '"pie", 0.0'), r"z0\[0\] 'pie' is not a number"),
        (GOOD.replace('"pi", 0.0', "\"__import__('os')\", 0.0"), r"z0\[0\] .* is not a number"),
        (GOOD.replace("beta = 4.0", "beta = 0.0"), r"beta must be a positive finite number"),
        (GOOD.replace("beta = 4.0", "beta = -4.0"), r"beta must be a positive finite number"),
        (GOOD.replace("eps = 0.1", "eps = 0.0"), r"eps must be a positive finite number"),
        (GOOD.replace("eps = 0.1", "eps = -0.1"), r"eps must be a positive finite number"),
        (GOOD.replace("eps = 0.1", "eps = 88.29"), r"eps = 88.29 must be smaller than .*E_dd"),
        (GOOD.replace("eps = 0.1", "eps = 100.0"), r"eps = 100.0 must be smaller"),
        (GOOD + "[direct]\nNN = 10\n", r"unknown key\(s\) \['NN'\] in \[direct\]"),
        (GOOD + "[feedback]\nmax_tme = 1.0\n", r"unknown key\(s\) \['max_tme'\] in \[feedback\]"),
        (GOOD + "[solver]\nN = 10\n", r"unknown key\(s\) \['solver'\]"),
        (GOOD + "direct = 3\n", r"\[direct\] must be a table"),
        (GOOD.replace("beta = 4.0\n", ""), r"missing required key 'beta'"),
        (GOOD.replace('z0 = ["pi", 0.0, 0.5, 0.5]\n', ""), r"missing required key 'z0'"),
        (GOOD.replace('["pi", 0.0, 0.5, 0.5]', '"pi"'), r"'z0' must be a list of 4 numbers"),
        (GOOD.replace('["pi", 0.0, 0.5, 0.5]', '["pi", 0.0, 0.5]'), r"z0 must have shape \(4,\)"),
        (
            GOOD.replace("0.5, 0.5]", '0.5, "1e999"]'),
            r"z0\[3\] is non-finite \(NaN or inf\), got '1e999'",
        ),
        (GOOD + "delta = 5.0\n", r"delta must lie in \[0, beta\]"),
        (GOOD.replace("banavar_mahindrakar", "nope"), r"unknown model preset 'nope'"),
        (GOOD.replace('"banavar_mahindrakar"', "3"), r"'model' must be a preset name"),
        ("z0 = [1, 2, 3, 4]\nbeta = [", r"malformed TOML"),
    ],
)
def test_bad_problem_file_names_the_key(tmp_path, text, pattern):
    path = _write(tmp_path, text)
    with pytest.raises(ValueError, match=pattern) as info:
        load_problem(path)
    assert str(path) in str(info.value)  # and the file
    assert "\n" not in str(info.value)  # one line


def test_eps_limit_is_the_energy_range():
    model = make_acrobot()
    gap = model.E_uu - model.equilibrium_energies()["E_dd"]
    assert gap == pytest.approx(88.29, rel=1e-14)
    Problem(model, [math.pi, 0, 0, 0], beta=1.0, eps=0.999 * gap)
    with pytest.raises(ValueError, match="must be smaller than the energy range"):
        Problem(model, [math.pi, 0, 0, 0], beta=1.0, eps=gap)


def test_a_problem_pickles_as_its_data(tmp_path):
    """What a forked worker sends back (a PMP report, a result) holds its problem: it
    unpickles to the same data, with this process's cached model and frozen settings."""
    import pickle

    p = load_problem(_write(tmp_path, GOOD + "[direct]\nN = 50\n")).replace(target="upright")
    q = pickle.loads(pickle.dumps(p))
    assert q.name == p.name and q.beta == p.beta and q.eps == p.eps and q.delta == p.delta
    np.testing.assert_array_equal(q.z0, p.z0)
    assert not q.z0.flags.writeable
    assert q.section("direct") == {"N": 50}
    with pytest.raises(TypeError):
        q.section("direct")["N"] = 10  # type: ignore[index]
    assert q.terminal_set.kind == "upright" and q.terminal_set.how == p.terminal_set.how
    np.testing.assert_array_equal(q.terminal_set.center, p.terminal_set.center)
    assert type(q.model) is type(p.model) and q.model.params == p.model.params
    plain = make_acrobot()
    assert pickle.loads(pickle.dumps(plain)) is plain
    np.testing.assert_array_equal(q.S(q.z0), p.S(p.z0))


def test_problem_constructor_validation():
    model = make_acrobot()
    with pytest.raises(ValueError, match=r"z0 must be one state"):
        Problem(model, np.zeros((2, 4)), beta=1.0)
    with pytest.raises(ValueError, match=r"z0 contains non-finite"):
        Problem(model, [np.nan, 0, 0, 0], beta=1.0)
    with pytest.raises(ValueError, match=r"beta must be a positive finite number"):
        Problem(model, np.zeros(4), beta=math.inf)
    with pytest.raises(ValueError, match=r"unknown settings section\(s\) \['ipopt'\]"):
        Problem(model, np.zeros(4), beta=1.0, settings={"ipopt": {}})
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['n'\] in \[direct\]"):
        Problem(model, np.zeros(4), beta=1.0, settings={"direct": {"n": 3}})
    # Scalars may be expression strings as in the files; z0 is an array (the files parse it).
    with pytest.raises(ValueError, match=r"settings \[direct\] must be a table"):
        Problem(model, np.zeros(4), beta=1.0, settings={"direct": 3})
    p = Problem(model, [math.pi, -math.pi / 2, 0, 0], beta="2*pi", eps="1/10", delta=0)
    assert p.beta == pytest.approx(2 * math.pi) and p.eps == pytest.approx(0.1)
    assert p.delta == 0.0


def test_suite_errors(tmp_path):
    single = _write(tmp_path, GOOD, "single.toml")
    with pytest.raises(
        ValueError, match=r"unknown suite key\(s\) \['beta', 'eps', 'model', 'z0'\]"
    ):
        load_suite(single)
    with pytest.raises(ValueError, match="a suite needs 'cases"):
        load_suite(_write(tmp_path, 'name = "empty"\n', "empty.toml"))
    suite = _write(tmp_path, 'cases = ["single.toml"]\n', "suite.toml")
    with pytest.raises(ValueError, match="is a suite file"):
        load_problem(suite)
    with pytest.raises(ValueError, match=r"unknown suite key\(s\) \['casse'\]"):
        load_suite(_write(tmp_path, 'casse = ["single.toml"]\n', "typo.toml"))
    with pytest.raises(ValueError, match="entries of 'cases' must be file paths"):
        load_suite(_write(tmp_path, "cases = [1]\n", "ints.toml"))
    with pytest.raises(ValueError, match=r"\[\[case\]\] #2: unknown key\(s\) \['bta'\]"):
        load_suite(
            _write(
                tmp_path, "[[case]]\nz0 = [0, 0, 0, 0]\nbeta = 1\n[[case]]\nbta = 1\n", "in.toml"
            )
        )
    with pytest.raises(FileNotFoundError, match="no such problem file"):
        load_problem(tmp_path / "missing.toml")
    with pytest.raises(FileNotFoundError, match="no such problem file"):
        load_suite("missing_suite.toml")


# ------------------------------------------------------------------- target already reached
def test_already_reached_at_or_above_the_surface():
    model = make_acrobot()
    below = Problem(model, [math.pi, 0, 0, 0], beta=4.0)
    assert not below.already_reached
    below.require_unreached("solve")  # nothing to say
    upright = Problem(model, [0, 0, 0, 0], beta=4.0, name="up")
    assert upright.S(upright.z0) == pytest.approx(0.1) and upright.already_reached
    with pytest.raises(ValueError, match=r"^solve: up: z0 is already at or above .*tf = 0") as info:
        upright.require_unreached("solve")
    assert "\n" not in str(info.value) and "tf_max" not in str(info.value)


def test_already_reached_for_a_target_point():
    from acrobot_ocp.reference import DoubleIntegrator

    assert Problem(DoubleIntegrator(), np.zeros(2), beta=1.0).already_reached
    away = Problem(DoubleIntegrator(), np.array([1.0, 0.0]), beta=1.0)
    assert not away.already_reached
    with pytest.raises(ValueError, match=r"on the target point"):
        Problem(DoubleIntegrator(), np.zeros(2), beta=1.0).require_unreached()


# ----------------------------------------------------------------- the default kick follows beta
def test_small_beta_without_delta_is_valid(tmp_path):
    model = make_acrobot()
    p = Problem(model, [math.pi, 0, 0, 0], beta=0.005)
    assert p.delta == 0.005  # the default 0.01 N m would exceed the bound |u| <= beta
    assert p.replace(beta=0.002).delta == 0.002 and p.replace(beta=4.0).delta == 0.01
    assert isinstance(p.to_dict()["delta"], float)
    path = _write(tmp_path, GOOD.replace("beta = 4.0", "beta = 0.004"))
    assert load_problem(path).delta == 0.004
    assert Problem(model, [math.pi, 0, 0, 0], beta=4.0).delta == 0.01


def test_a_delta_written_above_beta_is_still_an_error(tmp_path):
    with pytest.raises(ValueError, match=r"delta must lie in \[0, beta\]"):
        Problem(make_acrobot(), [math.pi, 0, 0, 0], beta=0.005, delta=0.01)
    path = _write(tmp_path, GOOD.replace("beta = 4.0", "beta = 0.005") + "delta = 0.01\n")
    with pytest.raises(ValueError, match=r"p\.toml: delta must lie in \[0, beta\]"):
        load_problem(path)
    explicit = Problem(make_acrobot(), [math.pi, 0, 0, 0], beta=4.0, delta=0.01)
    with pytest.raises(ValueError, match=r"delta must lie"):
        explicit.replace(beta=0.005)  # a delta that was written stays written


# ------------------------------------------------------------- non-finite and non-physical input
@pytest.mark.parametrize("entry", ["nan", "inf", "-inf", '"1e999"'])
@pytest.mark.parametrize("index", [0, 3])
def test_non_finite_z0_entry_is_named(tmp_path, entry, index):
    z0 = ['"pi"', "0.0", "0.5", "0.5"]
    z0[index] = entry
    path = _write(tmp_path, GOOD.replace('["pi", 0.0, 0.5, 0.5]', f"[{', '.join(z0)}]"))
    with pytest.raises(ValueError, match=rf"p\.toml: z0\[{index}\] is non-finite \(NaN or inf\)"):
        load_problem(path)


@pytest.mark.parametrize(
    ("key", "value", "pattern"),
    [
        ("m1", "-1.0", "'m1' must be positive"),
        ("m2", "0.0", "'m2' must be positive"),
        ("l1", "0.0", "'l1' must be positive"),
        ("l2", "-2.0", "'l2' must be positive"),
        ("m2", "nan", "'m2' must be finite"),
        ("l1", "nan", "'l1' must be finite"),
        ("lc2", "nan", "'lc2' must be finite"),
        ("I1", "-inf", "'I1' must be finite"),
    ],
)
def test_bad_model_file_of_a_problem_names_both_files_and_the_key(tmp_path, key, value, pattern):
    lines = (data_dir("models") / "spong1995.toml").read_text().splitlines()
    text = "\n".join(f"{key} = {value}" if line.startswith(f"{key} ") else line for line in lines)
    _write(tmp_path, text + "\n", "bad_model.toml")
    path = _write(tmp_path, GOOD.replace('"banavar_mahindrakar"', '"bad_model.toml"'))
    with pytest.raises(ValueError, match=rf"p\.toml: .*bad_model\.toml: .*{pattern}") as info:
        load_problem(path)
    assert "\n" not in str(info.value)


BAD_FILES = {
    "z0-length": "z0 = [0.1, 0.2, 0.3]\nbeta = 1.0\n",
    "N-fraction": 'z0 = ["pi", 0, 0.5, 0.5]\nbeta = 1.0\n[direct]\nN = 50.7\n',
    "beta-negative": 'z0 = ["pi", 0, 0.5, 0.5]\nbeta = -1.0\n',
    "eps-word": 'z0 = ["pi", 0, 0.5, 0.5]\nbeta = 1.0\neps = "abc"\n',
    "delta-above-beta": 'z0 = ["pi", 0, 0.5, 0.5]\nbeta = 0.5\ndelta = 0.6\n',
}


@pytest.mark.parametrize("text", list(BAD_FILES.values()), ids=list(BAD_FILES))
def test_bad_problem_file_is_answered_before_the_model_is_built(tmp_path, text):
    """No symbolic derivation or code generator is loaded to reject a bad value: a fresh
    process answers without importing sympy (what the model build needs)."""
    import subprocess
    import sys

    path = _write(tmp_path, text)
    script = (
        "import sys\n"
        "from acrobot_ocp.problem import load_problem\n"
        "try:\n"
        f"    load_problem({str(path)!r})\n"
        "except ValueError as exc:\n"
        "    print('error:', exc)\n"
        "print('sympy' in sys.modules, 'acrobot_ocp.codegen' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=120
    ).stdout
    assert "error: " in out and str(path) in out
    assert out.strip().splitlines()[-1] == "False False"
