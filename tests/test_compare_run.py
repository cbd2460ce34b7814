"""compare.run: the cases side by side in worker processes give the serial run's numbers, and
every result crosses a process boundary intact (problems and models pickle as their data)."""

from __future__ import annotations

import os
import pickle

import numpy as np

from acrobot_ocp.compare import run
from acrobot_ocp.parallel import ForkedProcesses, Serial
from acrobot_ocp.problem import Problem, load_problem, load_suite


def _two_short_cases() -> list[Problem]:
    case3 = load_problem("table1_case3.toml")
    other = case3.replace(name="case3_beta5", beta=5.0)
    return [case3, other]


def test_problem_and_model_pickle_as_their_data():
    problem = load_suite("balance.toml")[0]
    again = pickle.loads(pickle.dumps(problem))
    assert again.model is problem.model or again.model.cache_key == problem.model.cache_key
    assert again.terminal_set == problem.terminal_set
    np.testing.assert_array_equal(again.z0, problem.z0)
    assert (again.beta, again.eps, again.delta, again.name) == (
        problem.beta,
        problem.eps,
        problem.delta,
        problem.name,
    )
    assert {k: dict(v) for k, v in again.settings.items()} == {
        k: dict(v) for k, v in problem.settings.items()
    }


def test_cases_in_workers_give_the_serial_numbers_in_problem_order():
    problems = _two_short_cases()
    seen: list[tuple[str, int]] = []
    forked = run(problems, executor=ForkedProcesses(2), on_case=lambda c: seen.append(
        (c.problem.name, os.getpid())))  # fmt: skip
    serial = run(problems, executor=Serial())
    assert [c.problem.name for c in forked.cases] == [p.name for p in problems]
    assert sorted(name for name, _ in seen) == sorted(p.name for p in problems)
    assert all(pid == os.getpid() for _, pid in seen)  # reported here, as each finished
    for a, b in zip(forked.cases, serial.cases, strict=True):
        assert a.status == b.status == "ok"
        assert a.optimal.status == b.optimal.status == "optimal"
        assert a.optimal.tf == b.optimal.tf  # bit for bit: a job's result is the job's alone
        assert a.direct.tf == b.direct.tf
        assert a.feedback.tf == b.feedback.tf
        np.testing.assert_array_equal(a.optimal.switch_times, b.optimal.switch_times)
        assert a.problem.model.cache_key == b.problem.model.cache_key
