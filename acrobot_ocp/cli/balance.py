"""The balance targets on the command line: ``compare --target catch|upright|energy``.

``acrobot-ocp compare`` calls :func:`add_target_option` on its parser and, for problems whose
target is ``"catch"`` or ``"upright"`` (from the file or ``--target``), hands them to
:func:`run_balance`, which prints one row per case of the whole manoeuvre
(:func:`acrobot_ocp.manoeuvre.compare_balance`) and adds each case's JSON to the session.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

__all__ = ["add_target_option", "balance_row", "run_balance", "with_target"]

_HEADER = (
    f"{'case':26s} {'target':8s} {'rho':>8s} {'fb S=0':>8s} {'fb catch':>10s} "
    f"{'fb bal.':>9s} {'opt tf':>9s} {'opt bal.':>9s}  status"
)


def add_target_option(parser: argparse.ArgumentParser) -> None:
    """``--target {energy,upright,catch}``: the terminal set, overriding the files'."""
    from ..target_names import TARGETS  # not terminal: --help must not import CasADi

    parser.add_argument(
        "--target",
        choices=TARGETS,
        default=None,
        help="terminal set: the energy surface, the upright point or the LQR catch set "
        "(default: each file's target); a balance target compares the whole manoeuvre",
    )


def with_target(problems: Sequence[Any], target: str | None) -> list[Any]:
    """The problems with ``target`` (``None``: as loaded)."""
    return [p if target is None else p.replace(target=target) for p in problems]


def _time(x: float | None, width: int) -> str:
    return f"{'-':>{width}s}" if x is None else f"{x:{width}.4f}"


def balance_row(comparison: Any) -> str:
    """One table row: feedback time to ``S = 0``, catch and balance times, optimal ``tf``
    and balance time (``-``: not caught, not balanced or not solved)."""
    fb = comparison.feedback
    main = comparison.optimal.get(comparison.target)
    tf = None if main is None or main.tf != main.tf else main.tf
    caught = "not caught" if fb.catch_time is None else f"{fb.catch_time:10.4f}"
    return (
        f"{comparison.problem.name:26s} {comparison.target:8s} {comparison.estimate.rho:8.4g} "
        f"{_time(fb.energy_tf, 8)} {caught:>10s} {_time(fb.time_to_balance, 9)} "
        f"{_time(tf, 9)} {_time(None if main is None else main.time_to_balance, 9)}  "
        f"{comparison.status}"
    )


def run_balance(problems: Sequence[Any], session: Any, *, seed: int = 0) -> int:
    """Compare the whole manoeuvre for each problem; 0 when every case ends optimal, else 1.

    Each case's :meth:`~acrobot_ocp.manoeuvre.BalanceComparison.to_dict` is added to the
    session (written after every case) and a row printed.
    """
    from ..interrupts import check_interrupted
    from ..manoeuvre import compare_balance
    from .common import say

    rows, failed = [], []
    for i, problem in enumerate(problems, start=1):
        say(f"[{i}/{len(problems)}] {problem.name} ({problem.terminal_set.kind}) ...")
        comparison = compare_balance(problem, seed=seed)
        check_interrupted()
        session.add(comparison.to_dict())
        rows.append(balance_row(comparison))
        if comparison.status != "optimal":
            failed.append(f"{problem.name}: {comparison.message}")
    session.write()
    print(_HEADER)
    print("\n".join(rows))
    print(
        "fb: energy law to S = 0, first entry into the catch set V(w) < rho (coast), balanced "
        "(|w| <= 1e-3, saturated LQR); opt: time-optimal swing-up to the target, balanced. "
        "rho is an estimate of the saturated LQR's region of attraction."
    )
    for line in failed:
        print(line, file=sys.stderr)
    return 1 if failed else 0
