"""Test configuration: headless plotting, figures closed after every test, and the Table I
chain shared by the modules that test it."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# The tests count compiles and derivations: a prebuilt cache (an installed wheel's, or one
# made in the checkout) would serve them. Tests of the prebuilt cache set their own.
os.environ.setdefault("ACROBOT_OCP_PREBUILT", "")

import matplotlib.pyplot as plt
import pytest


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


class Table1Chain:
    """The feedback, direct and optimal solutions of the Table I cases, each computed once per
    session (the slowest part of several modules was this same chain, recomputed).

    Every stage is the call the tests made themselves, with the same arguments, and gives the
    same numbers to the last bit (checked field by field: only the timings differ):
    ``simulate(problem)`` (no balance phase in these files, so it is also
    ``simulate(problem, balance=False)`` and its ``energy_phase()``), ``solve_min_time(problem,
    guess=feedback, N=N)`` (N = 100 is the files' default) and ``compare_case(problem)``, whose
    direct and optimal solutions are ``solve_min_time(problem, guess=feedback, N=100)`` and
    ``refine(problem, direct, feedback=feedback)``. Tests only read the shared objects.
    """

    NAMES = ("table1_case1", "table1_case2", "table1_case3")

    def __init__(self) -> None:
        self._problems: dict = {}
        self._feedback: dict = {}
        self._direct: dict = {}
        self._comparison: dict = {}

    def problem(self, name: str):
        if name not in self._problems:
            from acrobot_ocp.problem import load_problem

            self._problems[name] = load_problem(f"{name}.toml")
        return self._problems[name]

    def feedback(self, name: str):
        if name not in self._feedback:
            from acrobot_ocp.simulate import simulate

            self._feedback[name] = simulate(self.problem(name))
        return self._feedback[name]

    def direct(self, name: str, N: int = 100):
        key = (name, N)
        if key not in self._direct:
            if N == 100 and name in self._comparison:  # the comparison made this very solve
                self._direct[key] = self._comparison[name].direct
            else:
                from acrobot_ocp.ocp import solve_min_time

                self._direct[key] = solve_min_time(
                    self.problem(name), guess=self.feedback(name), N=N
                )
        return self._direct[key]

    def comparison(self, name: str):
        if name not in self._comparison:
            from acrobot_ocp.compare import compare_case

            self._comparison[name] = compare_case(self.problem(name))
        return self._comparison[name]

    def optimum(self, name: str):
        """``refine(problem, direct, feedback=feedback)``: the comparison's optimal stage."""
        return self.comparison(name).optimal


@pytest.fixture(scope="session")
def table1_chain() -> Table1Chain:
    return Table1Chain()


@pytest.fixture(scope="session")
def case2_switching_times():
    """Table I case 2 and its switching-time optimum from the energy law's arcs (single
    shooting, 4.41 s), shared by the multiple-shooting and segment-check tests."""
    import math

    from acrobot_ocp import load_problem
    from acrobot_ocp.optimal import solve_switching_times
    from acrobot_ocp.simulate import simulate
    from acrobot_ocp.structure import structure_from_trajectory

    problem = load_problem("table1_case2.toml")
    fb = structure_from_trajectory(simulate(problem))
    sto = solve_switching_times(problem, fb.arc_controls, fb.durations, ms_horizon=math.inf)
    assert sto.status == "converged", sto.message
    return problem, sto
