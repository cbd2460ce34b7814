"""``acrobot-ocp solve``: prints the numbers, writes JSON and the figure, rejects bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from acrobot_ocp.cli import main


def test_solve_writes_json_and_figure(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out_json = tmp_path / "case3.json"
    code = main(
        ["solve", "table1_case3.toml", "--N", "50", "--json", str(out_json), "--out", str(tmp_path)]
    )
    text = capsys.readouterr().out
    assert code == 0, text
    # Which IPOPT status and strategy end a successful solve depends on the machine: only
    # success is asserted.
    for word in ("tf =", "success: True", "iterations:", "switches:", "gap"):
        assert word in text
    doc = json.loads(out_json.read_text())
    assert doc["meta"]["settings"] == {"direct": {"N": 50}}
    data = doc["cases"][0]
    assert set(data) >= {"problem", "feedback", "direct", "gap_percent"}
    assert data["problem"]["settings"]["direct"]["N"] == 50  # the settings actually used
    direct = data["direct"]
    assert direct["success"] is True and direct["N"] == 50
    assert len(direct["u"]) == 50 and len(direct["z_nodes"]) == 51
    # The direct time is at most the feedback time and the gap is reported in percent.
    assert direct["tf"] <= data["feedback"]["tf"]
    gap = 100 * (data["feedback"]["tf"] - direct["tf"]) / data["feedback"]["tf"]
    assert abs(data["gap_percent"] - gap) < 1e-9
    assert (tmp_path / "table1_case3_direct.png").stat().st_size > 10_000


def test_solve_bad_file_is_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('z0 = ["pi", 0.0, "nan", 0.0]\nbeta = 4.0\n')
    assert main(["solve", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("acrobot-ocp solve: error:") and "\n" not in err
    assert main(["solve", str(tmp_path / "missing.toml")]) == 2


def test_solve_writes_no_figure_unless_asked(tmp_path: Path, monkeypatch, capsys) -> None:
    """No --out: nothing lands in the current folder; --format svg gives an SVG."""
    monkeypatch.chdir(tmp_path)
    assert main(["solve", "table1_case3.toml", "--N", "30"]) in (0, 1)
    assert list(tmp_path.iterdir()) == []
    assert "figure:" not in capsys.readouterr().out
    assert main(["solve", "table1_case3.toml", "--N", "30", "--out", "f", "--format", "svg"]) in (
        0,
        1,
    )
    svg = tmp_path / "f" / "table1_case3_direct.svg"
    assert svg.read_text().lstrip().startswith("<?xml")
