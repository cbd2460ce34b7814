"""The true time-optimal solution: switching times, indirect shooting, second order, search."""

from __future__ import annotations

import itertools
import json
import math
import os
import re
from contextlib import contextmanager

import numpy as np
import pytest

from acrobot_ocp import (
    DoubleIntegrator,
    Problem,
    double_integrator_optimum,
    load_problem,
    load_problems,
)
from acrobot_ocp.optimal import (
    costate_from_multiplier,
    dense_trajectory,
    refine,
    second_order_check,
    shoot_indirect,
    solve_switching_times,
)
from acrobot_ocp.optimal.answer import Polished
from acrobot_ocp.optimal.chain import read_settings
from acrobot_ocp.optimal.search import SearchSettings, explore, neighbours
from acrobot_ocp.optimal.starts import collect_starts
from acrobot_ocp.optimal.timing import Stopwatch
from acrobot_ocp.parallel import ForkedProcesses, Serial


def _di(z0=(1.0, 0.0), beta=1.0) -> Problem:
    return Problem(DoubleIntegrator(), np.array(z0, dtype=float), beta=beta)


# ----------------------------------------------------------------------- double integrator
def test_double_integrator_chain_exact():
    result = refine(_di())
    assert result.status == "optimal" and result.success
    assert result.tf == pytest.approx(2.0, abs=1e-10)
    assert result.switch_times == pytest.approx([1.0], abs=1e-10)
    assert result.arc_controls == (-1.0, 1.0)
    # H = -1 normalisation: lam = (1, 1 - t).
    assert result.lam0 == pytest.approx([1.0, 1.0], abs=1e-9)
    assert result.tf_switching_time == pytest.approx(result.tf_indirect, abs=1e-10)
    # The accurate solve starts Newton from the search optimum: no IPOPT iteration (the
    # double integrator is integrated exactly, so Newton has nothing left to do).
    assert result.sto.iterations == 0, result.sto.message
    assert result.tf_doubling_change <= 1e-10
    assert result.second_order["verdict"] == "strict_local_minimum"
    assert result.second_order["tangent_dim"] == 0
    assert result.pmp is not None and result.pmp.max_residual <= 1e-8
    assert np.max(np.abs(result.trajectory.H + 1.0)) <= 1e-8
    json.dumps(result.to_dict(samples=True))
    assert result.plot() is not None


@pytest.mark.parametrize("z0, beta", [((-0.5, 1.0), 2.0), ((2.0, -1.0), 0.5)])
def test_double_integrator_matches_closed_form(z0, beta):
    exact = double_integrator_optimum(z0, beta)
    result = refine(_di(z0, beta))
    assert result.tf == pytest.approx(exact.tf, abs=1e-10)
    assert result.switch_times == pytest.approx([exact.switch_time], abs=1e-10)
    assert result.arc_controls == exact.arc_controls
    assert result.lam0 == pytest.approx(exact.lam0, rel=1e-8)


def test_switching_time_collapses_and_merges_arcs():
    sol = solve_switching_times(_di(), [-1.0, 1.0, -1.0, 1.0], [0.5, 0.3, 0.3, 1.0])
    assert sol.success
    assert sol.arc_controls == (-1.0, 1.0)
    assert sol.removed >= 2
    assert sol.tf == pytest.approx(2.0, abs=1e-10)
    assert sol.nu == pytest.approx([1.0, -1.0], abs=1e-8)


def test_fewer_arcs_than_terminal_conditions_are_not_solved():
    """The double integrator's target z = 0 is two conditions: a one-arc start cannot meet
    them, and is reported as such instead of being handed to IPOPT."""
    sol = solve_switching_times(_di(), [-1.0], [2.0])
    assert not sol.success
    assert sol.status == "too_few_arcs"
    assert sol.iterations == 0
    assert "1 arc(s) cannot meet 2 terminal conditions" in sol.message


def test_the_energy_law_bounds_only_a_problem_whose_target_it_reaches():
    """The energy law ends on S = 0: its time bounds the optimum to the energy surface, not to
    the upright point, where its arcs are a start and nothing more."""
    energy = load_problem("table1_case3.toml")
    upright = energy.replace(target="upright")
    settings = read_settings(energy, processes=1, field_samples=0)
    to_surface = collect_starts(energy, None, None, settings, Serial(), Stopwatch())
    to_point = collect_starts(upright, None, None, settings, Serial(), Stopwatch())
    assert to_surface.tf_feedback == pytest.approx(2.4084375898, abs=1e-9)
    assert math.isnan(to_point.tf_feedback)
    assert [s[0] for s in to_point.starts][:1] == ["feedback"]  # still a start


def test_indirect_from_switching_time_solution():
    problem = _di()
    sto = solve_switching_times(problem, [-1.0, 1.0], [0.7, 1.5])
    lam0, lamf = costate_from_multiplier(problem, sto)
    assert lamf == pytest.approx(sto.nu, abs=1e-12)  # g(z) = z: lam(tf) = nu
    # Start Newton away from the solution: it must come back.
    ind = shoot_indirect(problem, sto.arc_controls, [0.9], 2.2, lam0 * 1.3, sto.nu * 0.7)
    assert ind.success
    assert ind.tf == pytest.approx(2.0, abs=1e-11)
    assert ind.switch_times == pytest.approx([1.0], abs=1e-11)
    assert ind.residual_history[0] > 1e-2 > ind.residual


def test_second_order_detects_a_wrong_sign():
    problem = _di()
    sto = solve_switching_times(problem, [-1.0, 1.0], [1.0, 1.0])
    traj = dense_trajectory(problem, sto.arc_controls, sto.durations, [-1.0, -1.0])
    assert second_order_check(problem, sto, traj)["verdict"] == "not_extremal"


def test_refine_is_deterministic_for_a_seed():
    a = refine(_di((0.3, 0.4)), seed=3)
    b = refine(_di((0.3, 0.4)), seed=3)
    assert a.tf == b.tf
    assert np.array_equal(a.switch_times, b.switch_times)
    assert [o["tf"] for o in a.local_optima] == [o["tf"] for o in b.local_optima]


class _CountingForks(ForkedProcesses):
    """Forked workers that record the size of every batch they are given."""

    def __init__(self, processes):
        super().__init__(processes)
        self.batches = []

    @contextmanager
    def pool(self, task, width):
        with super().pool(task, width) as run:
            outer = self

            class Counted:
                @property
                def lost(self):
                    return run.lost

                def __call__(self, jobs, on_drain=None):
                    outer.batches.append(len(jobs))
                    return run(jobs, on_drain)

            yield Counted()


class _DyingForks(ForkedProcesses):
    """Forked workers that die at their first job (out of memory, a signal): no result."""

    @contextmanager
    def pool(self, task, width):
        parent = os.getpid()

        def dies_in_a_worker(job):
            if os.getpid() != parent:
                os._exit(3)
            return task(job)

        with super().pool(dies_in_a_worker, width) as run:
            yield run


@pytest.mark.parametrize("name", ["table1_case3.toml", "table1_case2.toml"])
def test_forked_search_gives_the_serial_result(name):
    """The rounds' starts run in forked workers and are recorded in their order: every local
    optimum and where it came from is the serial one to the last bit."""
    problem = load_problem(name)
    settings = read_settings(problem, processes=1)
    starts = collect_starts(problem, None, None, settings, Serial(), Stopwatch()).starts
    # One round of moves and perturbations after the starts: both go to the workers.
    search = SearchSettings(max_rounds=1)
    serial, _ = explore(problem, starts, search, Serial())
    forks = _CountingForks(2)
    forked, notes = explore(problem, starts, search, forks)
    assert len(forks.batches) == 2 and forks.batches[1] >= 6, forks.batches
    assert not notes
    assert forked.optima == serial.optima and serial.best() is not None


def test_forked_checks_give_the_serial_result(monkeypatch):
    """With the search forked, half of the field runs in a forked child, the second-order
    Hessian beside the indirect shooting and the doubling check beside the PMP verification:
    the same numbers."""
    problem = load_problem("table1_case3.toml")
    serial = refine(problem, processes=1)
    forks = []
    original = ForkedProcesses.side_by_side

    def spy(self, here, there, **kwargs):
        forks.append(self.processes)
        return original(self, here, there, **kwargs)

    monkeypatch.setattr(ForkedProcesses, "side_by_side", spy)
    forked = refine(problem, processes=2)
    assert forks == [2, 2, 2]  # the field, the indirect shooting, the PMP verification
    assert forked.status == serial.status == "optimal"
    assert forked.tf == serial.tf and np.array_equal(forked.switch_times, serial.switch_times)
    assert forked.local_optima == serial.local_optima
    assert forked.second_order == serial.second_order
    assert forked.tf_doubling_change == serial.tf_doubling_change < 1e-10
    assert forked.pmp.max_residual == serial.pmp.max_residual <= 1e-8
    assert set(forked.stage_times) == set(serial.stage_times)


@pytest.mark.heavy
def test_forked_checks_give_the_serial_result_by_multiple_shooting(monkeypatch):
    """A long swing-up's polish shoots multiply: its second-order Hessian (that of the
    multiple-shooting problem) runs beside the indirect shooting, with the same numbers."""
    problem = {p.name: p for p in load_problems(["long_swingups.toml"])}["bm_b3_rest"]
    serial = refine(problem, processes=1)
    forks = []
    original = ForkedProcesses.side_by_side

    def spy(self, here, there, **kwargs):
        forks.append(getattr(there, "func", there).__name__)
        return original(self, here, there, **kwargs)

    monkeypatch.setattr(ForkedProcesses, "side_by_side", spy)
    forked = refine(problem, processes=2)
    assert "ms_reduced_hessian" in forks, forks
    assert forked.status == serial.status == "optimal"
    assert forked.tf == serial.tf and np.array_equal(forked.switch_times, serial.switch_times)
    assert forked.second_order == serial.second_order
    assert forked.second_order["verdict"] == "strict_local_minimum"
    assert forked.pmp.max_residual == serial.pmp.max_residual <= 1e-8


def test_the_early_polish_is_kept_only_for_the_final_best():
    """The polish made while the search's last starts run is the answer's polish only when
    the search ends with the same best entry; its stage times then replace that wait."""
    from acrobot_ocp.optimal.chain import _EarlyPolish
    from acrobot_ocp.optimal.search import Archive

    def entry(tf: float) -> dict:
        return {"tf": tf, "signature": "+-", "arc_controls": [1.0, -1.0],
                "switch_times": [tf / 2], "durations": [tf / 2, tf / 2], "nu": [0.5],
                "sources": ["a"]}  # fmt: skip

    def polish(archive, clock, notes):
        clock.add("switching_time", 0.25)
        notes.append("polished")
        return Polished(best=archive.best())

    provisional = Archive(optima={("+-", 2000000): entry(2.0)})
    early = _EarlyPolish(polish)
    early(provisional)
    same = Archive(optima={("+-", 2000000): entry(2.0), ("+-+", 2100000): entry(2.1)})
    better = Archive(optima={("+-", 2000000): entry(2.0), ("+-", 1900000): entry(1.9)})
    clock, notes = Stopwatch(), []
    clock.add("search", 1.0)
    assert early.take(better, clock, notes) is None and notes == []
    kept = early.take(same, clock, notes)
    assert kept is not None and kept.best is same.best() and notes == ["polished"]
    assert clock.times["switching_time"] == 0.25
    assert clock.times["search"] == pytest.approx(1.0 - early.seconds)


def test_the_polish_memo_computes_each_attempt_and_repair_once():
    """A polish repeated on the same entry and nodes (the early polish dropped after its
    repair, then the final one) gets the first computation's fields and notes, and its stage
    times move out of the search's wait; a new entry or new nodes compute again."""
    from acrobot_ocp.optimal.polish import PolishMemo

    entry = {"tf": 2.0, "signature": "+-", "arc_controls": [1.0, -1.0], "switch_times": [1.0],
             "durations": [1.0, 1.0], "nu": [0.5], "sources": ["a"]}  # fmt: skip
    nodes = (np.array([0.5]), np.array([[0.0, 1.0, 2.0, 3.0]]))
    calls = []

    def work(clock, notes):
        calls.append(1)
        clock.add("switching_time", 0.25)
        notes.append("polished")
        return {"sto": len(calls)}

    memo, clock, notes = PolishMemo(), Stopwatch(), []
    clock.add("search", 1.0)
    assert memo.attempt(entry, nodes, work, clock, notes) == {"sto": 1}
    assert clock.times == {"search": 1.0, "switching_time": 0.25}
    again = memo.attempt(dict(entry), (nodes[0].copy(), nodes[1].copy()), work, clock, notes)
    assert again == {"sto": 1} and len(calls) == 1 and notes == ["polished", "polished"]
    assert clock.times == {"search": 0.75, "switching_time": 0.5}
    moved = (nodes[0], nodes[1] + 1e-15)
    assert memo.attempt(entry, moved, work, clock, notes) == {"sto": 2}
    assert memo.attempt({**entry, "tf": 2.1}, nodes, work, clock, notes) == {"sto": 3}

    solved = []

    class Run:
        lost = None

        def __call__(self, jobs, on_drain=None):
            solved.extend(jobs)
            return [sum(job[1]) for job in jobs]

    run = memo.remembered(Run())
    jobs = [([1.0, -1.0], [0.5, 0.7], None), ([1.0, -1.0, 1.0], [0.2, 0.3, 0.4], None)]
    assert run(jobs) == [1.2, pytest.approx(0.9)]
    assert run([jobs[1], ([-1.0], [2.0], None), jobs[0]]) == [pytest.approx(0.9), 2.0, 1.2]
    assert [job[1] for job in solved] == [[0.5, 0.7], [0.2, 0.3, 0.4], [2.0]]
    assert run.lost is None


class _DrainingSerial(Serial):
    """Serial, with a search map that reports the drain before its last job: the early
    polish then always runs, on the optimum of every start but the last."""

    @contextmanager
    def pool(self, task, width):
        class Draining:
            lost = None

            def __call__(self, jobs, on_drain=None):
                done = {i: task(job) for i, job in enumerate(jobs[:-1])}
                if on_drain is not None and jobs:
                    on_drain(dict(done))
                return [*done.values(), *(task(job) for job in jobs[-1:])]

        yield Draining()


def test_the_early_polish_when_kept_gives_the_serial_result(monkeypatch):
    """Table I case 3 (every start reaches its one optimum, first from the first start): the
    early polish is the one kept, and every number is the chain's without it."""
    import acrobot_ocp.optimal.chain as chain

    problem = load_problem("table1_case3.toml")
    serial = refine(problem, processes=1)
    kept = []
    take = chain._EarlyPolish.take

    def spy(self, archive, clock, notes):
        out = take(self, archive, clock, notes)
        kept.append(out is not None)
        return out

    monkeypatch.setattr(chain._EarlyPolish, "take", spy)
    monkeypatch.setattr(chain, "executor_for", lambda processes: _DrainingSerial())
    early = refine(problem, processes=1)
    assert kept == [True]
    assert early.status == serial.status == "optimal"
    assert early.tf == serial.tf and np.array_equal(early.switch_times, serial.switch_times)
    np.testing.assert_array_equal(early.lam0, serial.lam0)
    assert early.local_optima == serial.local_optima and early.message == serial.message
    assert early.second_order == serial.second_order
    assert early.pmp.max_residual == serial.pmp.max_residual
    assert list(early.stage_times) == list(serial.stage_times)


@pytest.mark.parametrize("name", ["table1_case2.toml"])
def test_the_early_polish_gives_the_serial_result(name):
    """Table I case 2: one start runs long after the others, which is when the early polish
    runs; whether it is kept or not, every number is the serial chain's."""
    problem = load_problem(name)
    serial, forked = (refine(problem, processes=n) for n in (1, 2))
    assert forked.status == serial.status == "optimal"
    assert forked.tf == serial.tf and np.array_equal(forked.switch_times, serial.switch_times)
    np.testing.assert_array_equal(forked.lam0, serial.lam0)
    assert forked.local_optima == serial.local_optima
    assert forked.second_order == serial.second_order
    assert forked.pmp.max_residual == serial.pmp.max_residual
    assert forked.message == serial.message
    assert list(forked.stage_times) == list(serial.stage_times)


def test_a_dead_search_worker_costs_time_not_the_result():
    problem = _di((0.3, 0.4))
    beta = float(problem.beta)
    starts = [("default +-", [beta, -beta], [1.0, 1.0]), ("default -+", [-beta, beta], [1.0, 1.0])]
    serial, _ = explore(problem, starts, SearchSettings(), Serial())
    archive, notes = explore(problem, starts, SearchSettings(), _DyingForks(2))
    assert len(notes) == 1 and "search workers lost" in notes[0], notes
    assert archive.optima == serial.optima and serial.best() is not None


def test_neighbour_structures():
    nb = neighbours([1.0, -1.0, 1.0], [1.0, 2.0, 1.0])
    labels = [n[0] for n in nb]
    assert labels == ["+1 end", "+1 start", "-1 end", "-1 start", "+2 split"]
    for _, u, d in nb:
        assert len(u) == len(d)
        assert sum(d) == pytest.approx(4.0)
    assert nb[4][1] == [1.0, -1.0, 1.0, -1.0, 1.0]


def test_invalid_input():
    with pytest.raises(ValueError, match="one duration per arc"):
        solve_switching_times(_di(), [1.0, -1.0], [1.0])
    with pytest.raises(ValueError, match="n_starts"):
        refine(_di(), n_starts=-1)
    with pytest.raises(ValueError, match="explore_margin"):
        refine(_di(), explore_margin=float("nan"))
    with pytest.raises(ValueError, match="max_rounds"):
        refine(_di(), max_rounds=-1)
    with pytest.raises(ValueError, match="processes must be a positive integer"):
        refine(_di(), processes=0)


# ---------------------------------------------------------------------------- the acrobot
def test_acrobot_two_arc_case_switching_time_vs_indirect():
    """Table I case 3 (two arcs): both solutions agree, and halving the steps moves tf < 1e-10."""
    from acrobot_ocp.simulate import simulate
    from acrobot_ocp.structure import structure_from_trajectory

    problem = load_problem("table1_case3.toml")
    fb = structure_from_trajectory(simulate(problem))
    sto = solve_switching_times(problem, fb.arc_controls, fb.durations)
    assert sto.success and sto.status == "converged"
    assert sto.tf < fb.tf
    lam0, _ = costate_from_multiplier(problem, sto)
    ind = shoot_indirect(problem, sto.arc_controls, sto.switch_times, sto.tf, lam0, sto.nu)
    assert ind.success
    assert abs(ind.tf - sto.tf) <= 1e-9 * sto.tf
    assert np.max(np.abs(ind.switch_times - sto.switch_times)) <= 1e-8
    half = solve_switching_times(problem, sto.arc_controls, sto.durations, h_max=sto.h_max / 2)
    assert abs(half.tf - sto.tf) <= 1e-10
    # Warm from the accurate solution (as refine's doubling check): Newton only, same answer.
    warm = solve_switching_times(
        problem, sto.arc_controls, sto.durations, h_max=sto.h_max / 2, nu=sto.nu
    )
    assert warm.status == "converged" and warm.iterations <= 3, warm.message
    # Both stop at |g| ~ 1e-11 (round-off of g ~ 1e2): agreement to 1e-10 is all there is.
    assert abs(warm.tf - half.tf) <= 1e-10
    assert np.max(np.abs(warm.durations - half.durations)) <= 1e-10
    traj = dense_trajectory(problem, sto.arc_controls, sto.durations, ind.lam0)
    assert np.max(np.abs(traj.H + 1.0)) <= 1e-8
    so = second_order_check(problem, sto, traj)
    assert so["verdict"] == "strict_local_minimum" and so["min_eigenvalue"] > 0


def test_coarse_search_grid_still_gives_the_accurate_optimum():
    """Table I case 2 from durations near its optimum, with a coarse search grid (0.05 s).

    The search grid's optimum sits 1.8e-4 s below the accurate one, too far for Newton with
    the search grid's Hessian. The solver must re-solve on the accurate grid and return the
    accurate optimum (4.4107167842 s), never the search grid's tf flagged as a success.
    """
    problem = load_problem("table1_case2.toml")
    controls = [4.0, -4.0, 4.0, -4.0, 4.0, -4.0]
    durations = [0.3064, 0.8178, 1.0413, 0.936, 0.9216, 0.3874]
    sto = solve_switching_times(problem, controls, durations, h_search=0.05)
    assert sto.success and sto.status == "converged", sto.message
    assert sto.tf == pytest.approx(4.4107167842, abs=1e-9)
    assert sto.kkt_residual <= 1e-10 and sto.terminal_residual <= 1e-10
    coarse = solve_switching_times(problem, controls, durations, h_search=0.05, polish=False)
    assert abs(coarse.tf - sto.tf) > 1e-5  # the situation the test is about


def test_search_gives_up_after_unsolved_rounds():
    """Table I case 2 with two bang arcs (the optimum has six): too few pumps to reach the
    energy surface, so every round of the solve ends far from ``S = 0``. Unbounded
    (``max_failures=99``) the solve fails; by default it stops no later, and says why: either
    it gave up after the third unsolved round that did not halve the constraint violation, or
    IPOPT declared the problem infeasible first. Which of the two, and after how many
    iterations, depends on the CPU's floating-point path, so only the properties are asserted.
    (The double-integrator tests cover the other side: from ``d = (1, 1)`` the box must move
    through infeasible rounds that do halve it.)"""
    problem = load_problem("table1_case2.toml")
    controls, durations = [4.0, -4.0], [2.2, 2.2]
    free = solve_switching_times(problem, controls, durations, polish=False, max_failures=99)
    assert not free.success
    given_up = solve_switching_times(problem, controls, durations, polish=False)
    assert not given_up.success and given_up.status != "converged"
    assert given_up.iterations <= free.iterations
    reason = re.search(r"gave up: (\d+) unsolved round\(s\) without halving", given_up.message)
    if reason is not None:
        assert int(reason.group(1)) == 3
    else:
        assert given_up.message.split(":")[0] in {
            "Infeasible_Problem_Detected",
            "Maximum_Iterations_Exceeded",
            "Restoration_Failed",
            "Not_Enough_Degrees_Of_Freedom",
            "Invalid_Number_Detected",
            "Error_In_Step_Computation",
        }, given_up.message
    with pytest.raises(ValueError, match="max_failures"):
        solve_switching_times(problem, controls, durations, max_failures=0)


def test_search_explores_the_starts_when_none_reaches_an_optimum(monkeypatch):
    """On 1 point of the 400-point gap map both starts failed; the search must then explore
    around the starts instead of falling back to the feedback law. Here: the double
    integrator with its two default starts made to fail."""
    import acrobot_ocp.optimal.search as search

    original = search.solve_switching_times
    calls = []

    def first_two_fail(problem, controls, durations, **kwargs):
        calls.append(len(controls))
        if len(calls) <= 2:
            kwargs.update(max_iter=1, max_failures=1)
        return original(problem, controls, durations, **kwargs)

    monkeypatch.setattr(search, "solve_switching_times", first_two_fail)
    result = refine(_di(), processes=1)  # the calls are counted in this process
    assert len(calls) > 2
    assert result.status == "optimal", result.message
    assert result.tf == pytest.approx(2.0, abs=1e-10)
    sources = [src for e in result.local_optima for src in e["sources"]]
    assert any(src.endswith("of the default +- start") for src in sources), sources


def test_a_structure_changed_in_the_last_round_is_reported_unsolved():
    """From three arcs the double integrator's search collapses one; when that happens in
    the last allowed round, the result describes the new structure, unsolved (it raised an
    IndexError: the polish ran on the old durations with the new controls)."""
    outcomes = set()
    for rounds in range(1, 7):
        sol = solve_switching_times(_di(), [1.0, -1.0, 1.0], [0.5, 1.0, 0.3], max_rounds=rounds)
        assert len(sol.durations) == len(sol.arc_controls) == len(sol.steps)
        if sol.status == "not_solved":
            assert not sol.success and "collapsed" in sol.message, sol.message
        outcomes.add(sol.status)
    assert {"not_solved", "converged"} <= outcomes, outcomes


def test_warm_start_rejects_a_wrong_multiplier():
    problem = load_problem("table1_case3.toml")
    with pytest.raises(ValueError, match="nu must be finite"):
        solve_switching_times(problem, [4.0, -4.0], [1.2, 1.2], nu=[1.0, 2.0])
    with pytest.raises(ValueError, match="positive durations and alternating controls"):
        solve_switching_times(problem, [4.0, -4.0], [1.2, 0.0], nu=[1.0])
    with pytest.raises(ValueError, match="alternating controls"):
        solve_switching_times(problem, [4.0, 4.0, -4.0], [0.6, 0.6, 1.2], nu=[1.0])
    unpolished = solve_switching_times(problem, [4.0, -4.0], [1.24, 1.15], nu=[1.0], polish=False)
    assert unpolished.status == "warm_start" and not unpolished.success


def test_failed_polish_is_not_a_success(monkeypatch):
    import acrobot_ocp.optimal.switching as switching

    def stalled(problem, controls, d0, nu0, steps, stages, **kwargs):
        d = np.asarray(d0, dtype=float)
        return d, np.asarray(nu0, dtype=float), np.eye(d.size), 1, 1.0, 1.0, "stalled"

    monkeypatch.setattr(switching, "kkt_newton", stalled)
    problem = load_problem("table1_case3.toml")
    sto = solve_switching_times(problem, [4.0, -4.0], [1.24, 1.15])
    assert sto.status == "polish_stalled" and not sto.success
    assert sto.hessian is None and "re-solved on the accurate grid" in sto.message


@pytest.fixture(scope="module")
def table1(table1_chain):
    # simulate, solve_min_time(guess=fb, N=100) and refine(problem, direct, feedback=fb) on
    # each case, shared with the other modules that solve Table I (tests/conftest.py).
    c = table1_chain
    return [
        (c.problem(name), c.feedback(name), c.direct(name), c.optimum(name)) for name in c.NAMES
    ]


@pytest.mark.heavy
def test_table1_optimal_chain(table1):
    for problem, fb, direct, res in table1:
        name = problem.name
        assert res.success, (name, res.message)
        assert res.tf <= direct.tf + 1e-12, name
        assert res.tf <= fb.tf + 1e-12, name
        assert abs(res.tf_switching_time - res.tf_indirect) <= 1e-9 * res.tf, name
        assert np.max(np.abs(res.sto.switch_times - res.indirect.switch_times)) <= 1e-8, name
        assert res.tf_doubling_change <= 1e-10, name
        assert res.pmp.max_residual <= 1e-8, (name, res.pmp.residuals)
        H = res.trajectory.H
        for k in range(len(res.arc_controls)):
            assert np.max(np.abs(H[res.trajectory.arc_index == k] + 1.0)) <= 1e-8, (name, k)
        assert res.second_order["verdict"] in (
            "strict_local_minimum",
            "saddle",
            "inconclusive",
            "not_strict_bang_bang",
        ), name
        assert res.local_optima and min(o["tf"] for o in res.local_optima) <= res.tf + 1e-6
        json.dumps(res.to_dict())


@pytest.mark.heavy
def test_direct_tf_converges_to_the_optimum(table1_chain):
    """Table I case 3: tf_direct(N) - tf_opt shrinks as N = 50, 100, 200, 400.

    Measured: 5.0e-4, 1.0e-4, 9.03e-5, 8.99e-5 s. The direct solutions are fully saturated
    with the switch on a grid node, at the fraction j/N of tf: 104/200 = 208/400 = 0.52 against
    the optimal t_1/tf = 0.518797, so N = 200 and 400 misplace the switch alike and their gaps
    (the square of the misplacement) agree; N = 800 (415/800) would drop it again.
    """
    # simulate(problem) and solve_min_time(problem, guess=fb, N=N), shared with the modules
    # that solve the same case on the same grids (tests/conftest.py).
    problem = table1_chain.problem("table1_case3")
    fb = table1_chain.feedback("table1_case3")
    opt = refine(problem, feedback=fb, neighbours=False, n_starts=0, verify_pmp=False)
    gaps = []
    for N in (50, 100, 200, 400):
        direct = table1_chain.direct("table1_case3", N)
        assert direct.success
        gaps.append(direct.tf - opt.tf)
    assert all(g >= -1e-9 for g in gaps), gaps  # the direct tf is an upper bound
    assert all(b <= a + 1e-6 for a, b in itertools.pairwise(gaps)), gaps
    assert gaps[-1] < 0.25 * gaps[0], gaps


@pytest.mark.heavy
def test_random20_every_case_completes():
    from acrobot_ocp.simulate import simulate

    for problem in load_problems(["random20.toml"]):
        fb = simulate(problem)
        # The feedback structure only (no direct solve, no neighbours): what is tested here is
        # that every case ends with a status and never worse than the feedback law.
        res = refine(problem, feedback=fb, n_starts=0, neighbours=False, check_doubling=False)
        assert res.status in ("optimal", "extremal", "unverified", "fallback_feedback", "failed")
        assert res.message
        if math.isfinite(fb.tf) and res.status != "failed":
            assert res.tf <= fb.tf + 1e-9, (problem.name, res.message)


def test_repairs_fill_the_first_wrong_run_and_put_needles_in_every_wrong_arc():
    """Three arcs ``+ - +`` over 3 s; ``lam4`` has the control's own sign (wrong) on
    [0.2, 0.4] in arc 0 and on [2.5, 2.7] in arc 2. The filled repair turns the first run into
    an opposite arc; the needles put a 1 ms opposite arc at the largest ``|lam4|`` of each
    wrong run. Both keep the horizon; an extremal gets no repair."""
    from types import SimpleNamespace

    from acrobot_ocp.optimal.search import NEEDLE, repairs

    t = np.linspace(0.0, 3.0, 3001)
    arc_index = np.minimum((t // 1.0).astype(int), 2)
    u = np.where(arc_index == 1, -1.0, 1.0)
    s_a = -u * 1.0  # the extremal's sign: u = -sign(s_a)
    wrong0 = (t >= 0.2) & (t <= 0.4)
    wrong2 = (t >= 2.5) & (t <= 2.7)
    s_a = np.where(wrong0, 0.5 - np.abs(t - 0.3), s_a)
    s_a = np.where(wrong2, 0.5 - np.abs(t - 2.65), s_a)
    arcs = ((0.0, 1.0, 1.0), (1.0, 2.0, -1.0), (2.0, 3.0, 1.0))
    traj = SimpleNamespace(t=t, u=u, s_a=s_a, arc_index=arc_index, arcs=arcs)
    (name_a, u_a, d_a), (name_b, u_b, d_b) = repairs(traj)
    assert (name_a, name_b) == ("repair", "needles")
    assert u_a == [1.0, -1.0, 1.0, -1.0, 1.0]
    np.testing.assert_allclose(d_a[:3], [0.2, 0.2, 0.6], atol=1e-9)
    assert u_b == [1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0]
    half = NEEDLE / 2
    expected = [0.3 - half, NEEDLE, 0.7 - half, 1.0, 0.65 - half, NEEDLE, 0.35 - half]
    np.testing.assert_allclose(d_b, expected, atol=1e-9)
    assert sum(d_a) == pytest.approx(3.0) and sum(d_b) == pytest.approx(3.0)
    assert repairs(SimpleNamespace(t=t, u=u, s_a=-u, arc_index=arc_index, arcs=arcs)) == []
