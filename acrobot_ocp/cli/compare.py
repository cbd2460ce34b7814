"""``acrobot-ocp compare``: feedback law vs direct vs true time-optimal solution."""

from __future__ import annotations

import argparse
import sys

from .balance import add_target_option, run_balance, with_target
from .common import Session, add_figure_format, int_at_least, non_negative_int, say, use_agg

__all__ = ["add_compare", "run_compare"]


def add_compare(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        help="feedback law vs direct vs true time-optimal solution (the main job)",
        description="For each problem: simulate the energy law, check PMP on it, solve the "
        "direct minimum-time OCP, refine it to the true time optimum (switching times, "
        "indirect shooting, second-order check) and print one row per case. With no "
        "argument it runs the paper's Table I (problems/table1.toml). A case that fails is "
        "reported and the others still run; the exit status is then 1.",
    )
    p.add_argument(
        "problems",
        nargs="*",
        metavar="PROBLEM_OR_SUITE.toml",
        help="problem or suite files (default: problems/table1.toml)",
    )
    p.add_argument(
        "--N",
        type=int_at_least(2),
        default=None,
        help="intervals of the direct method (default: the file's [direct] N or 100)",
    )
    p.add_argument(
        "--seed", type=non_negative_int, default=0, help="seed of the multi-start search"
    )
    p.add_argument("--json", metavar="FILE", help="write the comparison as JSON")
    p.add_argument("--out", metavar="DIR", help="write one comparison figure per case")
    add_figure_format(p)
    add_target_option(p)


def run_compare(args: argparse.Namespace, session: Session) -> int:
    from ..interrupts import check_interrupted
    from ..problem import load_problems
    from .solve import check_not_reached, with_direct_settings

    problems, intervals = [], {}
    loaded = with_target(load_problems(args.problems or ["table1.toml"]), args.target)
    for problem in loaded:
        problem, intervals[problem.name] = with_direct_settings(problem, args.N)
        check_not_reached(problem)
        problems.append(problem)
    if any(p.terminal_set.kind != "energy" for p in problems):
        # A balance target: the whole manoeuvre (energy law, coast and catch against the
        # time-optimal swing-ups to the catch set and to the upright point).
        session.settings = {"optimal": {"seed": args.seed}, "target": args.target}
        return run_balance(problems, session, seed=args.seed)
    from ..compare import Comparison, compare_cases  # the solvers, once the input is good

    # The values used: one N for every case, or the N of each case (from its file).
    used_n = set(intervals.values())
    session.settings = {
        "direct": {"N": used_n.pop() if len(used_n) == 1 else intervals},
        "optimal": {"seed": args.seed},
    }
    if args.out:
        use_agg()
    cases = []
    progress = [f"[{i}/{len(problems)}] {p.name} ..." for i, p in enumerate(problems, start=1)]
    say(progress[0])
    for i, case in enumerate(compare_cases(problems, seed=args.seed), start=1):
        check_interrupted()  # a case of interrupted solves is not finished: never recorded
        cases.append(case)
        session.add(case.to_dict())  # written after every case: an interrupt keeps them
        if args.out:
            for path in Comparison((case,)).save_figures(args.out, args.format):
                say(f"figure: {path}")
        check_interrupted()
        if i < len(progress):
            say(progress[i])
    comparison = Comparison(tuple(cases))
    session.top["success"] = comparison.success
    session.write()
    print(comparison.table())
    print(comparison.gap_summary())
    for case in cases:
        if not case.success:
            print(f"{case.problem.name}: {case.message}")
    print(
        "gap % = 100 (tf_feedback - tf_optimal) / tf_optimal, only where the optimum was "
        "found (optimal status 'optimal'; '- (status)' otherwise); feedback PMP: does the "
        "energy law satisfy Pontryagin's conditions (largest normalised violation)."
    )
    if args.json:
        print(f"json: {args.json}")
    failed = [c.problem.name for c in cases if not c.success]
    if failed:
        print(
            f"acrobot-ocp compare: {len(failed)} of {len(cases)} case(s) failed: "
            + ", ".join(failed),
            file=sys.stderr,
        )
        return 1
    return 0
