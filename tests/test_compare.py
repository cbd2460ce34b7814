"""The main job: feedback vs direct vs optimal, on Table I case 3 (one switch, the quickest)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from acrobot_ocp import io
from acrobot_ocp.compare import SUMMARY_COLUMNS, Comparison, compare_case, compare_cases
from acrobot_ocp.problem import load_problem


@pytest.fixture(scope="module")
def case3(table1_chain):
    # compare_case(load_problem("problems/table1_case3.toml")), shared with the other modules
    # that compare Table I (tests/conftest.py).
    return table1_chain.comparison("table1_case3")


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
    meta = data["meta"]
    assert meta["settings"] == {"direct": {"N": 100}, "optimal": {"seed": 0}}  # as used
    assert meta["status"] == "complete" and meta["seed"] == 0
    assert {"acrobot_ocp", "casadi", "ipopt", "numpy", "python", "created"} <= set(meta)
    assert meta["command"].startswith("acrobot-ocp compare")
    assert data["units"]["time"] == "s" and data["success"] is True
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
    # On a grid with a node on the optimal switch: above the exact 2.3948819011 s by RK4's
    # error only, below the uniform grid's optimum (README: 2.394985 s), whose switch falls
    # inside an interval.
    switch = case.optimal.switch_times[0] / case.optimal.tf
    assert np.min(np.abs(case.direct.t_nodes / case.direct.tf - switch)) < 1e-14
    assert case.optimal.tf < case.direct.tf < 2.3949


@pytest.mark.parametrize("finer_solves", [True, False])
def test_a_failed_retry_runs_once_more_on_twice_its_grid(monkeypatch, finer_solves):
    """The feedback start and the retry from the optimal solution fail (one IPOPT iteration);
    the retry then runs on twice its grid. When that solves, it is the direct answer; when it
    fails too, the message names both retries and the case is not ``ok``."""
    import acrobot_ocp.compare as compare

    original = compare.solve_min_time
    grids = []

    def only_the_finer_retry_solves(problem, *, guess, N, **kwargs):
        grids.append((type(guess).__name__, N))
        if len(grids) < 3 or not finer_solves:
            kwargs.update(max_iter=1, fallback=False)
        return original(problem, guess=guess, N=N, **kwargs)

    monkeypatch.setattr(compare, "solve_min_time", only_the_finer_retry_solves)
    case = compare_case(load_problem("table1_case3.toml"))
    assert grids == [("Trajectory", 100), ("OptimalTrajectory", 100), ("OptimalTrajectory", 200)]
    if finer_solves:
        assert case.status == "ok" and case.direct.success and case.direct.N == 200
        assert "direct: solved from the optimal solution" in case.message
        # The finer grid's optimum lies closer to the exact 2.3948819011 s than N = 100's.
        assert case.optimal.tf < case.direct.tf < 2.394985
    else:
        assert case.status != "ok" and not case.direct.success
        assert "direct retry from the optimal solution failed too: N=100: " in case.message
        assert "; N=200: " in case.message
        assert case.summary()["tf_optimal"] == pytest.approx(2.3948819011, abs=1e-8)


@pytest.mark.parametrize("again_faster", [True, False])
def test_a_retried_direct_solution_faster_than_the_optimum_seeds_the_chain_again(
    monkeypatch, again_faster
):
    """The first optimum is made 0.1 s slower than it is (a worse local optimum, as on weak
    map point 42, 17.619 s against a grid optimum of 17.473 s); the direct retry from it then
    finds the faster grid optimum, and the chain runs again from that solution. When the
    second chain finds a faster optimum it is the answer; when not, the first stays and the
    case is not ``ok``."""
    import dataclasses

    import acrobot_ocp.compare as compare

    original_solve, original_refine = compare.solve_min_time, compare.refine
    seeds = []

    def feedback_start_fails(problem, *, guess, N, **kwargs):
        if type(guess).__name__ == "Trajectory":
            kwargs.update(max_iter=1, fallback=False)
        return original_solve(problem, guess=guess, N=N, **kwargs)

    def worse_first(problem, direct, **kwargs):
        seeds.append(direct.success)
        result = original_refine(problem, direct, **kwargs)
        if len(seeds) == 1 or not again_faster:
            return dataclasses.replace(result, tf=result.tf + 0.1)
        return result

    monkeypatch.setattr(compare, "solve_min_time", feedback_start_fails)
    monkeypatch.setattr(compare, "refine", worse_first)
    case = compare_case(load_problem("table1_case3.toml"))
    assert seeds == [False, True]  # the failed direct first, then the retried one
    # The grid of the retry has a node on the first optimum's switch (its times are right).
    assert case.direct.success and 2.3948819011 < case.direct.tf < 2.3949
    if again_faster:
        assert case.status == "ok"
        assert case.optimal.tf == pytest.approx(2.3948819011, abs=1e-8)
        assert case.optimal.tf <= case.direct.tf
        assert "optimal: refined again from the retried direct solution" in case.message
    else:
        assert case.optimal.tf == pytest.approx(2.4948819011, abs=1e-8)
        assert case.status == "partial"
        assert "the chain from it found no faster one" in case.message


def test_a_stage_that_raises_is_recorded_not_raised(monkeypatch):
    """``compare_case`` promises failures as data: a stage's exception ends in the message."""
    import acrobot_ocp.compare as compare

    def broken_refine(*args, **kwargs):
        raise RuntimeError("Ill-posed problem detected")

    monkeypatch.setattr(compare, "refine", broken_refine)
    case = compare_case(load_problem("table1_case3.toml"), N=30)
    assert case.status == "partial" and case.optimal is None
    assert "optimal raised RuntimeError: Ill-posed problem detected" in case.message
    assert case.direct is not None and case.feedback.success  # the stages before it are kept
    s = case.summary()
    assert np.isnan(s["tf_optimal"]) and np.isnan(s["gap_percent"])
    table = Comparison((case,)).table()
    assert "table1_case3" in table
    doc = json.loads(json.dumps(Comparison((case,)).to_dict()))
    assert doc["cases"][0]["optimal"] is None
    assert doc["cases"][0]["feedback"]["pmp"]["checks"] == "complete"
    assert doc["cases"][0]["gap_percent"] is None or np.isnan(doc["cases"][0]["gap_percent"])


def test_the_feedback_check_beside_the_direct_solve_records_its_failure(monkeypatch):
    """The energy law's PMP check runs in a forked child beside the direct solve: its
    exception still ends in the message, in stage order, and the direct solution is kept."""
    import os

    import acrobot_ocp.compare as compare
    from acrobot_ocp.parallel import default_processes

    checked_in: list[int] = []

    def broken_verify(*args, **kwargs):
        checked_in.append(os.getpid())  # seen here only when the check ran here
        raise RuntimeError("no costate")

    monkeypatch.setattr(compare, "verify", broken_verify)
    case = compare_case(load_problem("table1_case3.toml"), N=30)
    # In a child wherever forking is safe (this process never ran it), else here.
    assert checked_in == ([] if default_processes() > 1 else [os.getpid()])
    assert case.feedback_pmp is None and case.direct is not None and case.direct.success
    assert case.message.startswith("feedback_pmp raised RuntimeError: no costate")
    assert list(case.stage_times) == ["feedback", "feedback_pmp", "direct", "optimal"]


def test_the_feedback_check_pickles_back_unchanged():
    """The forked child sends the report back pickled (else the check is made again here,
    after the direct solve): it arrives whole, with this process's model."""
    import pickle

    import acrobot_ocp.compare as compare

    problem = load_problem("table1_case3.toml")
    feedback = compare.simulate(problem).energy_phase()
    here = compare.verify(problem, feedback)
    there = pickle.loads(pickle.dumps(here))
    assert there.problem.model is problem.model
    assert there.max_residual == here.max_residual and there.satisfied == here.satisfied
    np.testing.assert_array_equal(there.lam_tf, here.lam_tf)


@pytest.mark.heavy
def test_the_pipelined_cases_are_the_cases_one_after_the_other(table1_chain):
    """compare_cases runs a case's first stages in a forked child during the previous case's
    optimal chain: every number is that of compare_case on each problem in turn."""
    problems = [table1_chain.problem(name) for name in table1_chain.NAMES]
    cases = list(compare_cases(problems))
    assert [c.problem.name for c in cases] == list(table1_chain.NAMES)
    for case in cases:
        alone = table1_chain.comparison(case.problem.name)
        assert (case.status, case.message) == (alone.status, alone.message)
        assert case.feedback.tf == alone.feedback.tf
        assert case.feedback_pmp.max_residual == alone.feedback_pmp.max_residual
        assert case.direct.tf == alone.direct.tf
        np.testing.assert_array_equal(case.direct.u, alone.direct.u)
        assert case.optimal.tf == alone.optimal.tf and case.optimal.status == "optimal"
        np.testing.assert_array_equal(case.optimal.switch_times, alone.optimal.switch_times)
        assert list(case.stage_times) == list(alone.stage_times)


#: A case the energy law cannot finish: at the hanging rest with no kick (delta = 0) it stays
#: there. Its direct and optimal problems are well posed; the settings keep them short.
NO_KICK = """name = "rest_no_kick"
z0 = ["pi", 0.0, 0.0, 0.0]
beta = 4.0
delta = 0.0
[direct]
N = 30
max_iter = 100
[optimal]
n_starts = 0
max_rounds = 0
"""


@pytest.mark.heavy
def test_mixed_suite_completes_the_other_cases(tmp_path):
    """(case 3, a case the feedback law cannot finish, case 2): the other two are computed,
    every row printed, every case in the JSON, exit 1 naming the failed case."""
    (tmp_path / "no_kick.toml").write_text(NO_KICK)
    problems = Path(__file__).resolve().parents[1] / "problems"
    for name in ("table1_case3.toml", "table1_case2.toml"):
        (tmp_path / name).write_text((problems / name).read_text())
    (tmp_path / "suite.toml").write_text(
        'cases = ["table1_case3.toml", "no_kick.toml", "table1_case2.toml"]\n'
    )
    js = tmp_path / "mixed.json"
    proc = subprocess.run(
        [sys.executable, "-m", "acrobot_ocp.cli", "compare", "suite.toml", "--json", str(js)],
        capture_output=True,
        text=True,
        timeout=1800,
        check=False,
        cwd=tmp_path,
    )
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    rows = [line for line in proc.stdout.splitlines() if line.startswith("| ")][1:]
    assert [r.split("|")[1].strip() for r in rows] == ["case", "table1_case3", "rest_no_kick",
                                                       "table1_case2"][1:]  # fmt: skip
    assert "2.3948819011" in proc.stdout  # case 3's optimum, as computed alone
    assert proc.stderr.strip().splitlines()[-1].endswith("1 of 3 case(s) failed: rest_no_kick")
    doc = json.loads(js.read_text())
    assert doc["meta"]["status"] == "complete" and doc["success"] is False
    cases = {c["problem"]["name"]: c for c in doc["cases"]}
    assert set(cases) == {"table1_case3", "rest_no_kick", "table1_case2"}
    assert cases["table1_case3"]["status"] == "ok" and cases["table1_case2"]["status"] == "ok"
    failed = cases["rest_no_kick"]
    assert failed["status"] == "partial" and failed["message"].startswith("feedback:")
    assert failed["direct"] is not None  # attempted from a constant start
    assert "optimal" in failed  # attempted, recorded whatever its outcome
