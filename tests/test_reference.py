"""Stored answers: the 23 suite cases and the small gap map give what they gave before the
package was restructured (``tests/data/reference.json``, written by ``make_reference.py``).

Tolerances: the feedback law is an event-exact simulation, reproducible to 1e-9 on any
machine. An optimum is reproducible to 1e-9 once it is found, but which local optimum a
multi-start search finds first may differ between CPUs (IPOPT takes other steps), so the
optimal time may be *lower* than the stored one, never higher; where it is the same optimum its
switch times and verdicts must match to 1e-9. The direct solution must succeed where it did.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from acrobot_ocp import compare_case, load_suite, run_sweep

DATA = Path(__file__).parent / "data"
REFERENCE = json.loads((DATA / "reference.json").read_text())
SUITES = Path(__file__).parents[1] / "problems"
SAME = 1e-9  # the same answer
SAME_OPTIMUM = 1e-7  # tf this close: the same local optimum, so everything else must match


def _problems() -> dict:
    found = {}
    for suite in ("table1.toml", "random20.toml"):
        for problem in load_suite(SUITES / suite):
            found[problem.name] = problem
    return found


PROBLEMS = _problems()


def _check_optimum(tf: float, switches, verdict, stored: dict) -> None:
    assert tf <= stored["tf"] + SAME
    if abs(tf - stored["tf"]) < SAME_OPTIMUM:
        assert tf == pytest.approx(stored["tf"], abs=SAME)
        np.testing.assert_allclose(switches, stored["switch_times"], atol=SAME, rtol=0)
        assert verdict == stored["verdict"]


@pytest.mark.heavy
@pytest.mark.parametrize("stored", REFERENCE["cases"], ids=lambda c: c["name"])
def test_suite_case_is_unchanged(stored: dict, table1_chain) -> None:
    name = stored["name"]
    # Table I's compare_case(problem) is shared with the modules that solve those cases
    # (tests/conftest.py): the same call, the same numbers.
    case = (
        table1_chain.comparison(name)
        if name in table1_chain.NAMES
        else compare_case(PROBLEMS[name])
    )
    assert case.feedback.tf == pytest.approx(stored["feedback"]["tf"], abs=SAME)
    np.testing.assert_allclose(
        case.feedback.switch_times, stored["feedback"]["switch_times"], atol=SAME, rtol=0
    )
    assert case.feedback_pmp.satisfied == stored["feedback"]["pmp_satisfied"]
    assert case.direct.success == stored["direct"]["success"]
    opt = case.optimal
    assert opt.status == stored["optimal"]["status"], opt.message
    assert opt.pmp.satisfied == stored["optimal"]["pmp_satisfied"]
    _check_optimum(opt.tf, opt.switch_times, opt.second_order["verdict"], stored["optimal"])


@pytest.mark.heavy
def test_gap_map_small_is_unchanged(tmp_path: Path) -> None:
    spec = Path(__file__).parents[1] / "sweeps" / "gap_map_small.toml"
    result = run_sweep(spec, tmp_path, backend="serial", progress=False)
    rows = {int(r["index"]): r for r in result.records}
    assert sorted(rows) == [p["index"] for p in REFERENCE["gap_map_small"]]
    for stored in REFERENCE["gap_map_small"]:
        row = rows[stored["index"]]
        assert row["status"] == stored["status"], row
        assert float(row["tf_feedback"]) == pytest.approx(stored["tf_feedback"], abs=SAME)
        assert int(row["switches_feedback"]) == stored["switches_feedback"]
        tf = float(row["tf_optimal"])
        assert tf <= stored["tf_optimal"] + SAME
        if abs(tf - stored["tf_optimal"]) < SAME_OPTIMUM:
            assert int(row["switches_optimal"]) == stored["switches_optimal"]
            assert row["second_order"] == stored["second_order"]
