"""Never worse than what it holds, and no finding from a failure.

When the refinement gives no successful answer faster than the feedback law, the optimal
chain returns the fastest feasible candidate of the run (the direct solution re-integrated
and verified on the target, else the feedback arcs), and a result that is not a verified
optimum has no gap: NaN in Python, ``null`` in JSON, an empty cell in the sweep table, grey
in the maps, and counted apart in the summaries.
"""

from __future__ import annotations

import csv
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from acrobot_ocp import ExternalControl, verify_control
from acrobot_ocp.compare import SUMMARY_COLUMNS, CaseComparison, Comparison, gap_census
from acrobot_ocp.ocp import solve_min_time
from acrobot_ocp.optimal import OptimalResult, SwitchingTimeSolution, refine
from acrobot_ocp.optimal.answer import DIRECT_MARGIN, Polished, choose_answer
from acrobot_ocp.optimal.starts import Starts
from acrobot_ocp.problem import Problem, load_problem
from acrobot_ocp.reference import DoubleIntegrator
from acrobot_ocp.simulate import simulate
from acrobot_ocp.structure import structure_from_trajectory
from acrobot_ocp.sweep import run_sweep

#: Table I case 3: the optimum is +beta until 1.2424733 s, -beta until 2.3948819011 s.
T_SWITCH, TF_OPT = 1.2424733, 2.3948819011


@pytest.fixture(scope="module")
def case3():
    problem = load_problem("table1_case3.toml")
    fb = simulate(problem)
    starts = Starts(feedback=structure_from_trajectory(fb, problem), tf_feedback=float(fb.tf))
    return problem, fb, starts


def grid_direct(t_nodes, u, tf=None):
    """A direct solution as the chain reads it: a zero-order hold on a grid, and its tf."""
    t_nodes = np.asarray(t_nodes, dtype=float)
    return SimpleNamespace(t_nodes=t_nodes, u=np.asarray(u, dtype=float),
                           tf=float(t_nodes[-1] if tf is None else tf))  # fmt: skip


#: The optimal switch, on a grid whose tf (2.39 s) is short of the arrival on S = 0; the
#: controls sit on their bounds to a solver's tolerance only.
NEAR_OPTIMAL = grid_direct([0.0, 0.6, T_SWITCH, 1.8, 2.39], [4.0 - 1e-9, 4.0, -4.0, -4.0 + 2e-9])


def _unverified(tf: float) -> Polished:
    """A switching-time solution whose indirect check did not run (status ``unverified``)."""
    durations = np.array([T_SWITCH, tf - T_SWITCH])
    sto = SwitchingTimeSolution(
        arc_controls=(4.0, -4.0), durations=durations, tf=tf, switch_times=durations[:1],
        nu=np.array([-0.1]), z_tf=np.zeros(4), terminal_residual=0.0, kkt_residual=0.0,
        steps=(8, 8), h_max=0.2, iterations=1, removed=0, status="converged", success=True,
        message="constructed",
    )  # fmt: skip
    return Polished(sto=sto)


def test_a_verified_direct_faster_than_the_feedback_is_the_answer(case3):
    problem, fb, starts = case3
    notes: list[str] = []
    a = choose_answer(problem, Polished(), starts, notes, NEAR_OPTIMAL)
    # The control verified is the direct's, set on its bounds, arcs merged, held a margin on.
    control = ExternalControl("arcs", [0.0, T_SWITCH, 2.39 * (1 + DIRECT_MARGIN)], [4.0, -4.0])
    arrival = verify_control(problem, control)
    assert arrival.verified
    assert a.status == "fallback_direct" and not a.success
    assert a.tf == pytest.approx(arrival.tf_verified, abs=1e-12)
    assert a.tf > 2.39  # the accurate arrival, not the grid's tf
    assert TF_OPT - 1e-9 <= a.tf <= TF_OPT + 1e-5 < fb.tf  # the switch is the optimal one
    assert a.controls == (4.0, -4.0) and np.array_equal(a.switches, [T_SWITCH])
    assert a.traj is None and np.all(np.isnan(a.lam0))
    assert notes[-1].startswith("refinement failed: no switching-time solution; returning "
                                "the direct solution re-integrated: tf = 2.3948")  # fmt: skip


def test_without_a_feasible_direct_the_feedback_arcs_are_the_answer(case3):
    problem, fb, starts = case3
    for direct, why in (
        (None, "no direct solution to fall back on"),
        # Never switching, it pumps no energy in time: infeasible by its horizon.
        (grid_direct([0.0, 1.0, 2.3], [4.0, 4.0]), "re-integrated: infeasible"),
    ):
        notes: list[str] = []
        a = choose_answer(problem, Polished(), starts, notes, direct)
        assert a.status == "fallback_feedback" and not a.success
        assert a.tf == fb.tf and a.controls == starts.feedback.arc_controls
        assert "returning the feedback arcs" in notes[-1] and why in notes[-1]


def test_an_unverified_answer_slower_than_a_verified_direct_is_replaced(case3):
    problem, _, starts = case3
    notes: list[str] = []
    a = choose_answer(problem, _unverified(2.40), starts, notes, NEAR_OPTIMAL)
    assert 2.394 < a.tf < 2.40 and a.status == "fallback_direct"
    assert "indirect shooting did not converge (switching-time tf = 2.4 s)" in notes[-1]
    # Faster than the verified direct, it stays (its status says it is unverified).
    a = choose_answer(problem, _unverified(2.39), starts, [], NEAR_OPTIMAL)
    assert a.status == "unverified" and a.tf == 2.39


def test_refine_returns_the_direct_when_no_structure_is_solved():
    """Double integrator: ``max_arcs = 1`` leaves the two-arc optimum untried; the direct
    solution (which hits ``z = 0`` at ``tf = 2``) is returned, re-integrated."""
    problem = Problem(model=DoubleIntegrator(), z0=np.array([1.0, 0.0]), beta=1.0, name="di")
    direct = solve_min_time(problem, None, N=20, tf_max=5.0)
    res = refine(problem, direct, max_arcs=1, processes=1)
    assert res.status == "fallback_direct" and not res.success
    assert res.tf == pytest.approx(2.0, abs=1e-6) and res.arc_controls == (-1.0, 1.0)
    assert res.switch_times == pytest.approx([1.0], abs=1e-9)
    assert "returning the direct solution re-integrated" in res.message
    assert math.isnan(res.gap_percent) and res.to_dict()["gap_percent"] is None


# ------------------------------------------------------------------------------------- gaps
def _optimal(status: str, tf: float, tf_feedback: float) -> OptimalResult:
    return OptimalResult(
        tf=tf, arc_controls=(4.0, -4.0), switch_times=np.array([T_SWITCH]), lam0=np.zeros(4),
        nu=np.zeros(1), trajectory=None, pmp=None, second_order={"verdict": "not_run"},
        local_optima=(), stage_times={}, status=status, success=status == "optimal",
        message=status, tf_feedback=tf_feedback,
    )  # fmt: skip


def _case(problem, fb, status: str, tf: float) -> CaseComparison:
    opt = _optimal(status, tf, float(fb.tf))
    return CaseComparison(problem, fb, None, None, opt, status="ok" if opt.success else "partial")


def test_no_gap_without_an_optimum(case3, tmp_path):
    problem, fb, _ = case3
    good = _case(problem, fb, "optimal", TF_OPT)
    assert good.gap_percent == pytest.approx(100 * (fb.tf - TF_OPT) / TF_OPT, rel=1e-12)
    assert good.optimal.gap_percent == pytest.approx(good.gap_percent, rel=1e-12)
    for status in ("fallback_direct", "fallback_feedback", "unverified", "extremal", "failed"):
        case = _case(problem, fb, status, 2.3949722)
        assert math.isnan(case.gap_percent) and math.isnan(case.optimal.gap_percent)
        doc = json.loads(json.dumps(case.to_dict(), allow_nan=False))  # strict JSON
        assert doc["gap_percent"] is None and doc["optimal"]["gap_percent"] is None
        s = case.summary()
        assert tuple(s) == SUMMARY_COLUMNS and s["optimal_status"] == status
        assert math.isnan(s["gap_percent"])
    cases = (good, _case(problem, fb, "fallback_direct", 2.3949722),
             _case(problem, fb, "failed", math.nan))  # fmt: skip
    comparison = Comparison(cases)
    assert comparison.gap_summary() == (
        "gap: 1 of 3 cases; 2 without a gap (failed 1, fallback_direct 1)"
    )
    table = comparison.table()
    assert "- (fallback_direct)" in table and "- (failed)" in table and "0.566" in table
    fig = cases[1].plot()  # a fallback has no dense trajectory: its arcs are drawn
    assert "no gap: optimal status fallback_direct" in fig.axes[2].get_title()


def test_gap_census_counts_points_apart():
    statuses = ["optimal"] * 14 + ["fallback_direct", "failed", "optimal", None]
    gaps = [1.0] * 14 + [math.nan] * 4
    assert gap_census(statuses, gaps) == (
        "gap: 14 of 18 points; 4 without a gap (failed 1, fallback_direct 1, no result 1, "
        "optimal, no feedback time 1)"
    )
    assert gap_census(["optimal"], [0.0]) == "gap: 1 of 1 points"


# ------------------------------------------------------------------------------------ sweeps
SPEC = {
    "name": "gaps16",
    "model": "banavar_mahindrakar",
    "beta": 4.0,
    "z0": ["pi", 0.0, 0.0, 0.5],
    "evaluate": "compare",
    "grid": {
        "z1": {"start": "pi - 0.4", "stop": "pi + 0.4", "num": 4},
        "z3": [-0.6, -0.2, 0.2, 0.6],
    },
}


def constructed_point(point):
    """A compare record without solving: points 5 and 9 found no optimum."""
    status = {5: "fallback_direct", 9: "failed"}.get(point["index"], "optimal")
    gap = 0.5 + point["index"] if status == "optimal" else math.nan
    z = point["z0"]
    return {
        "name": point["name"], "z1": z[0], "z2": z[1], "z3": z[2], "z4": z[3],
        "beta": point["beta"], "eps": point["eps"], "tf_feedback": 3.0,
        "tf_optimal": 2.5 if status != "failed" else math.nan, "gap_percent": gap,
        "optimal_status": status, "status": "ok" if status == "optimal" else "partial",
    }  # fmt: skip


def test_sweep_writes_empty_cells_and_counts_points_apart(tmp_path):
    res = run_sweep(SPEC, tmp_path, point_fn=constructed_point, columns=SUMMARY_COLUMNS,
                    progress=False)  # fmt: skip
    assert res.status == "complete"
    assert res.gap_summary == "gap: 14 of 16 points; 2 without a gap (failed 1, fallback_direct 1)"
    assert res.gap_summary in res.message
    with (tmp_path / "results.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    by_index = {int(r["index"]): r for r in rows}
    assert by_index[5]["gap_percent"] == "" and by_index[9]["tf_optimal"] == ""
    assert by_index[5]["optimal_status"] == "fallback_direct"
    assert float(by_index[0]["gap_percent"]) == 0.5
    gap = res.column("gap_percent")
    assert gap.dtype == float and np.isnan(gap[[5, 9]]).all() and np.isfinite(gap).sum() == 14
    records = json.loads(json.dumps(res.to_dict(), allow_nan=False))["records"]
    assert records[5]["gap_percent"] is None
    # The maps: the two points are grey, hatched, and the colorbar label says why.
    fig = res.plot("heatmap")
    ax, bar = fig.axes
    grey = [p for p in ax.patches if p.get_hatch() == "///"]
    assert len(grey) == 2
    assert "grey: no verified optimum" in bar.get_ylabel()
    assert "no verified optimum (2 cell(s))" in [t.get_text() for t in ax.get_legend().texts]


def test_gap_vs_beta_marks_points_without_an_optimum():
    from acrobot_ocp.plots import plot_gap_vs_beta

    rows = [{"beta": b, "gap_percent": 1.0 + b, "optimal_status": "optimal"} for b in (2, 3, 4)]
    # An old table's gap of a fallback (a number) is withheld by its status.
    rows += [{"beta": 3.0, "gap_percent": 0.0, "optimal_status": "fallback_feedback"}]
    ax = plot_gap_vs_beta(rows).axes[0]
    points, crosses = ax.lines[0], ax.lines[-1]
    assert len(points.get_xdata()) == 3 and list(crosses.get_xdata()) == [3.0]
    assert "no verified optimum (1 points)" in [t.get_text() for t in ax.get_legend().texts]


def test_cli_json_is_strict(tmp_path):
    """The command line writes ``null`` for a number that is not one, never ``NaN``."""
    from acrobot_ocp.cli.common import write_json_atomic

    path = tmp_path / "doc.json"
    write_json_atomic(path, {"gap_percent": math.nan, "z": np.array([1.0, np.inf]), "n": 3})
    assert "NaN" not in path.read_text() and "Infinity" not in path.read_text()
    assert json.loads(path.read_text()) == {"gap_percent": None, "z": [1.0, None], "n": 3}
