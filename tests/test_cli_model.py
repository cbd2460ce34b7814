"""The ``acrobot-ocp model`` verb, run as a subprocess (as a user would) and in-process once."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from acrobot_ocp.cli import main
from acrobot_ocp.dynamics import make_acrobot
from acrobot_ocp.params import load_model


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "acrobot_ocp.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def _check_numbers(out: str, name: str) -> None:
    params = load_model(name)
    assert f"model: {name}" in out
    for key, value in params.constants.items():
        assert f"{key} = {value:.6g}" in out, key
    for key, value in make_acrobot(params).equilibrium_energies().items():
        assert f"{key} = {value:.6g}" in out, key


def test_model_default_preset():
    proc = _run("model")
    assert proc.returncode == 0, proc.stderr
    _check_numbers(proc.stdout, "banavar_mahindrakar")
    # The paper's numbers, spelled out: c1 = 7/3, c2 = 8/3, E = (+-2.5 +- 2) 9.81.
    for text in ("c1 = 2.33333", "c2 = 2.66667", "c3 = 2", "c4 = 2.5", "c5 = 2"):
        assert text in proc.stdout
    for text in ("E_dd = -44.145", "E_du = -4.905", "E_ud = 4.905", "E_uu = 44.145"):
        assert text in proc.stdout
    assert "m2 = 2" in proc.stdout and "kg m^2" in proc.stdout
    for i in range(1, 5):
        assert f"f{i} =" in proc.stdout
    assert "cos(z2)" in proc.stdout


def test_model_latex():
    proc = _run("model", "spong1995", "--latex")
    assert proc.returncode == 0, proc.stderr
    _check_numbers(proc.stdout, "spong1995")
    assert "E_uu = 24.5" in proc.stdout  # (c4 + c5) g = (1.5 + 1) 9.8
    assert r"\frac{" in proc.stdout and r"\cos{\left(z_{2} \right)}" in proc.stdout
    assert "c_{3}" in proc.stdout


def test_help():
    proc = _run("--help")
    assert proc.returncode == 0
    assert "usage: acrobot-ocp" in proc.stdout and "model" in proc.stdout
    sub = _run("model", "--help")
    assert sub.returncode == 0 and "--latex" in sub.stdout


def test_unknown_preset_is_one_line_error():
    proc = _run("model", "no_such_model")
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("acrobot-ocp model: error: unknown model preset 'no_such_model'")
    assert "Traceback" not in proc.stderr


def test_malformed_model_file_is_one_line_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("m1 = = 1\n")
    proc = _run("model", str(bad))
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "malformed TOML" in proc.stderr and "Traceback" not in proc.stderr


def test_directory_argument_is_one_line_error(tmp_path):
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    proc = _run("model", str(folder))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().endswith("is a directory, not a TOML file")


def test_main_in_process(tmp_path, capsys):
    out_json = tmp_path / "sub" / "model.json"
    assert main(["model", "gymnasium_book", "--json", str(out_json)]) == 0
    out = capsys.readouterr().out
    _check_numbers(out, "gymnasium_book")
    data = json.loads(out_json.read_text())
    assert data["params"]["I1"] == 1.0 and data["constants"]["c5"] == pytest.approx(0.5)
    assert data["equilibrium_energies"]["E_uu"] == pytest.approx(2.0 * 9.8, rel=1e-14)
    assert main([]) == 0  # no verb: help
    assert "usage: acrobot-ocp" in capsys.readouterr().out
    assert main(["model", "nope"]) == 2
    assert "unknown model preset 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["no_such_verb"])
    assert info.value.code == 2
