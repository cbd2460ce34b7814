"""The main job: feedback vs direct vs optimal, on Table I case 3 (one switch, the quickest)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure

from acrobot_ocp import io
from acrobot_ocp.compare import SUMMARY_COLUMNS, Comparison, compare_case
from acrobot_ocp.problem import load_problem


@pytest.fixture(scope="module")
def case3():
    return compare_case(load_problem("problems/table1_case3.toml"))


def test_case3_answers_the_research_question(case3):
    s = case3.summary()
    assert tuple(s) == SUMMARY_COLUMNS  # the sweep's CSV header is this tuple
    assert case3.success, case3.message
    # The feedback time is feasible, the direct one is bounded by it, the optimum beats both.
    assert s["tf_direct"] <= s["tf_feedback"] + 1e-12
    assert s["tf_optimal"] <= s["tf_direct"] + 1e-9
    assert s["switches_feedback"] == 1 and s["switches_optimal"] == 1
    assert s["gap_percent"] == pytest.approx(
        100 * (s["tf_feedback"] - s["tf_optimal"]) / s["tf_optimal"], rel=1e-12
    )
    # Measured: feedback 2.4084376 s, optimum 2.3948819 s (gap 0.566 %), one switch at 1.24247.
    assert s["tf_optimal"] == pytest.approx(2.3948819011, abs=1e-8)
    assert case3.optimal.switch_times[0] == pytest.approx(1.2424733, abs=1e-6)
    assert s["gap_percent"] == pytest.approx(0.566, abs=1e-3)
    # The energy law's switch is not where lam4 vanishes; the optimum satisfies PMP.
    assert not s["pmp_feedback_satisfied"]
    assert s["pmp_optimal_residual"] <= 1e-8
    assert s["second_order"] == "strict_local_minimum"


def test_json_follows_the_design_schema(case3, tmp_path):
    data = json.loads(json.dumps(Comparison((case3,)).to_dict()))
    case = data["cases"][0]
    assert {"problem", "feedback", "direct", "optimal", "gap_percent"} <= set(case)
    assert {"tf", "switch_times", "pmp"} <= set(case["feedback"])
    assert case["optimal"]["tf"] == case3.optimal.tf
    assert np.allclose(case["feedback"]["switch_times"], case3.feedback.switch_times, rtol=0)
    back = io.load(io.save(case3.optimal, tmp_path / "optimal.npz"))
    assert back.tf == case3.optimal.tf
    assert np.array_equal(back.switch_times, case3.optimal.switch_times)


def test_table_and_figure(case3, tmp_path):
    comparison = Comparison((case3,))
    table = comparison.table()
    assert "table1_case3" in table and "2.3948819011" in table and "0.566" in table
    assert isinstance(case3.plot(), Figure)
    paths = comparison.save_figures(tmp_path)
    assert paths[0].exists() and paths[0].stat().st_size > 10_000


@pytest.mark.heavy
def test_cli_compare_writes_json_and_figures(tmp_path):
    out = tmp_path / "figs"
    js = tmp_path / "cmp.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "acrobot_ocp.cli",
            "compare",
            "problems/table1_case3.toml",
            "--json",
            str(js),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "2.3948819011" in proc.stdout
    data = json.loads(js.read_text())
    assert data["cases"][0]["gap_percent"] == pytest.approx(0.566, abs=1e-3)
    assert (out / "table1_case3_compare.png").exists()


def test_cli_compare_bad_input_is_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("z0 = [1, 2, 3, 4]\nbeta = -1\n")
    proc = subprocess.run(
        [sys.executable, "-m", "acrobot_ocp.cli", "compare", str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2
    assert "beta" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_failed_direct_start_is_retried_from_the_optimal_solution(monkeypatch):
    """On 19 of the 20 gap-map points where the direct solve from the feedback failed, the
    optimal solution was found; the comparison then re-solves the direct NLP from it."""
    import acrobot_ocp.compare as compare

    original = compare.solve_min_time
    guesses = []

    def feedback_start_fails(problem, *, guess, N, **kwargs):
        guesses.append(type(guess).__name__)
        if len(guesses) == 1:
            kwargs.update(max_iter=1, fallback=False)
        return original(problem, guess=guess, N=N, **kwargs)

    monkeypatch.setattr(compare, "solve_min_time", feedback_start_fails)
    case = compare_case(load_problem("table1_case3.toml"))
    assert guesses == ["Trajectory", "OptimalTrajectory"]
    assert case.status == "ok" and case.direct.success
    assert "direct: solved from the optimal solution (from the feedback:" in case.message
    # The same grid optimum as from the feedback start (README: 2.394985 s), above the exact
    # 2.3948819011 s by the switch falling inside an interval.
    assert case.direct.tf == pytest.approx(2.394985, abs=1e-6)
    assert case.optimal.tf < case.direct.tf
