"""Parameters and presets: the numbers of the issue, the constants c1..c5, validation."""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError

import pytest

from acrobot_ocp.params import (
    DEFAULT_MODEL,
    AcrobotParams,
    available_models,
    data_dir,
    load_model,
    read_toml,
)

PRESETS = ["banavar_mahindrakar", "spong1995", "gymnasium_book"]

#: The parameter values the issue prescribes for each preset.
EXPECTED = {
    "banavar_mahindrakar": dict(
        m1=1.0, m2=2.0, l1=1.0, l2=2.0, lc1=0.5, lc2=1.0, I1=1 / 12, I2=2 / 3, g=9.81
    ),
    "spong1995": dict(m1=1.0, m2=1.0, l1=1.0, l2=2.0, lc1=0.5, lc2=1.0, I1=0.083, I2=0.33, g=9.8),
    "gymnasium_book": dict(m1=1.0, m2=1.0, l1=1.0, l2=1.0, lc1=0.5, lc2=0.5, I1=1.0, I2=1.0, g=9.8),
}

GOOD = dict(m1=1.0, m2=2.0, l1=1.0, l2=2.0, lc1=0.5, lc2=1.0, I1=1 / 12, I2=2 / 3, g=9.81)


def test_available_models_lists_the_three_presets():
    assert sorted(PRESETS) == available_models()
    assert DEFAULT_MODEL == "banavar_mahindrakar"


@pytest.mark.parametrize("name", PRESETS)
def test_preset_values(name):
    p = load_model(name)
    assert p.name == name
    assert p.source  # every preset says where its numbers come from
    for key, value in EXPECTED[name].items():
        assert getattr(p, key) == pytest.approx(value, rel=1e-15), key
    assert p.b1 == 0.0 and p.b2 == 0.0 and not p.damped


@pytest.mark.parametrize("name", PRESETS)
def test_constants_follow_their_definitions(name):
    p = load_model(name)
    e = EXPECTED[name]
    want = {
        "c1": e["m1"] * e["lc1"] ** 2 + e["m2"] * e["l1"] ** 2 + e["I1"],
        "c2": e["m2"] * e["lc2"] ** 2 + e["I2"],
        "c3": e["m2"] * e["l1"] * e["lc2"],
        "c4": e["m1"] * e["lc1"] + e["m2"] * e["l1"],
        "c5": e["m2"] * e["lc2"],
    }
    assert p.constants.keys() == want.keys()
    for key, value in want.items():
        assert p.constants[key] == pytest.approx(value, rel=1e-15), key


def test_paper_constants_exact_values():
    p = load_model()
    # c1 = 0.25 + 2 + 1/12, c2 = 2 + 2/3, c3 = 2, c4 = 2.5, c5 = 2.
    assert p.c1 == pytest.approx(2.25 + 1 / 12, rel=1e-15)
    assert p.c2 == pytest.approx(2 + 2 / 3, rel=1e-15)
    assert (p.c3, p.c4, p.c5) == (2.0, 2.5, 2.0)


def test_load_by_path_and_round_trip(tmp_path):
    path = data_dir("models") / "spong1995.toml"
    by_path = load_model(path)
    assert by_path == load_model("spong1995")
    assert AcrobotParams.from_dict(by_path.to_dict()) == by_path
    # A user file in another folder, with damping.
    custom = tmp_path / "mine.toml"
    custom.write_text(
        'source = "test"\nm1 = 1\nm2 = 1\nl1 = 1\nl2 = 1\nlc1 = 0.5\nlc2 = 0.5\n'
        "I1 = 0.1\nI2 = 0.1\nb1 = 0.05\nb2 = 0.02\n"
    )
    p = load_model(custom)
    assert p.name == "mine" and p.damped and p.b1 == 0.05 and p.b2 == 0.02
    assert p.g == 9.81  # default
    assert isinstance(p.m1, float)  # integers in TOML become floats


def test_params_are_frozen_and_hashable():
    p = load_model()
    with pytest.raises(FrozenInstanceError):
        p.m1 = 3.0  # type: ignore[misc]
    assert hash(p) == hash(load_model())


@pytest.mark.parametrize("key", ["m1", "m2", "l1", "l2", "I1", "I2", "g"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_nonpositive_values_are_rejected_by_name(key, value):
    with pytest.raises(ValueError, match=rf"'{key}' must be positive"):
        AcrobotParams(**{**GOOD, key: value})


@pytest.mark.parametrize("key", ["b1", "b2"])
def test_negative_damping_is_rejected(key):
    with pytest.raises(ValueError, match=rf"'{key}' \(damping\) must be >= 0"):
        AcrobotParams(**{**GOOD, key: -0.1})


@pytest.mark.parametrize(
    ("lc", "value"), [("lc1", -0.1), ("lc1", 1.5), ("lc2", -0.5), ("lc2", 2.01)]
)
def test_lc_outside_link_is_rejected(lc, value):
    with pytest.raises(ValueError, match=rf"'{lc}' = {value!r} must lie in \[0, l"):
        AcrobotParams(**{**GOOD, lc: value})


def test_lc_at_the_ends_of_the_link():
    assert AcrobotParams(**{**GOOD, "lc1": 0.0}).c4 == pytest.approx(2.0)
    assert AcrobotParams(**{**GOOD, "lc1": 1.0, "lc2": 2.0}).lc2 == 2.0
    # lc2 = 0 would make the elbow torque act on nothing: rejected with its name.
    with pytest.raises(ValueError, match="'lc2' must be positive"):
        AcrobotParams(**{**GOOD, "lc2": 0.0})


@pytest.mark.parametrize("key", ["m1", "l2", "lc1", "I2", "g", "b1"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_rejected_by_name(key, value):
    with pytest.raises(ValueError, match=rf"'{key}' must be finite"):
        AcrobotParams(**{**GOOD, key: value})


@pytest.mark.parametrize("value", ["1.0", None, True, [1.0]])
def test_non_numbers_are_rejected_by_name(value):
    with pytest.raises(ValueError, match=r"'m2' must be a number"):
        AcrobotParams(**{**GOOD, "m2": value})


def test_name_must_be_a_string():
    with pytest.raises(ValueError, match="'name' must be a string"):
        AcrobotParams(**GOOD, name=3)  # type: ignore[arg-type]


def test_unknown_preset_names_the_preset_and_lists_the_available():
    with pytest.raises(ValueError, match=r"unknown model preset 'no_such_acrobot'.*spong1995"):
        load_model("no_such_acrobot")


def test_missing_model_file():
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_model("/nonexistent/folder/model.toml")


def test_malformed_toml(tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text("m1 = 1.0\nm2 = = 2\n[unclosed\n")
    with pytest.raises(ValueError, match=r"broken\.toml: malformed TOML"):
        load_model(bad)
    with pytest.raises(ValueError, match="malformed TOML"):
        read_toml(bad)


def test_unknown_key_in_model_file(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text("m1 = 1\nm2 = 1\nl1 = 1\nl2 = 1\nlc1 = 0.5\nlc2 = 0.5\nI1 = 0.1\nI2 = 0.1\n")
    assert load_model(path).m1 == 1.0
    path.write_text(path.read_text() + "mass3 = 2.0\n")
    with pytest.raises(ValueError, match=r"typo\.toml: unknown model key\(s\) \['mass3'\]"):
        load_model(path)


def test_missing_key_in_model_file(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text("m1 = 1\nm2 = 1\nl1 = 1\nl2 = 1\nlc1 = 0.5\nlc2 = 0.5\nI1 = 0.1\n")
    with pytest.raises(ValueError, match=r"missing model key\(s\) \['I2'\]"):
        load_model(path)


def test_invalid_value_in_file_names_file_and_field(tmp_path):
    path = tmp_path / "neg.toml"
    path.write_text("m1 = -1\nm2 = 1\nl1 = 1\nl2 = 1\nlc1 = 0.5\nlc2 = 0.5\nI1 = 0.1\nI2 = 0.1\n")
    with pytest.raises(ValueError, match=r"neg\.toml: model parameter 'm1' must be positive"):
        load_model(path)


@pytest.mark.parametrize(
    ("key", "value", "pattern"),
    [
        ("m1", "0.0", "must be positive"),
        ("m2", "-2.0", "must be positive"),
        ("l1", "0", "must be positive"),
        ("l2", "-1.0", "must be positive"),
        ("m1", "nan", "must be finite"),
        ("l2", "nan", "must be finite"),
        ("lc1", "nan", "must be finite"),
        ("I2", "inf", "must be finite"),
        ("m2", '"2.0"', "must be a number"),
    ],
)
def test_toml_masses_and_lengths_are_checked_by_name(tmp_path, key, value, pattern):
    """Zero, negative, NaN or non-number masses and lengths in a file: one line, file and key."""
    good = {"m1": "1", "m2": "1", "l1": "1", "l2": "1", "lc1": "0.5", "lc2": "0.5"}
    good.update({"I1": "0.1", "I2": "0.1", key: value})
    path = tmp_path / "bad.toml"
    path.write_text("".join(f"{k} = {v}\n" for k, v in good.items()))
    with pytest.raises(ValueError, match=rf"bad\.toml: model parameter '{key}' {pattern}") as info:
        load_model(path)
    assert "\n" not in str(info.value)


def test_directories_are_not_model_files(tmp_path, monkeypatch):
    # A folder named like a preset in the working directory must not shadow the preset.
    monkeypatch.chdir(tmp_path)
    (tmp_path / "spong1995").mkdir()
    assert load_model("spong1995").I2 == 0.33
    (tmp_path / "models").mkdir()
    with pytest.raises(ValueError, match="unknown model preset 'models'"):
        load_model("models")
    (tmp_path / "odd.toml").mkdir()
    with pytest.raises(ValueError, match=r"odd\.toml: is a directory, not a TOML file"):
        load_model("odd.toml")
