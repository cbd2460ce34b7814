"""``acrobot-ocp verify`` and ``acrobot-ocp table1``: Pontryagin's conditions on a solution."""

from __future__ import annotations

import argparse
import math
from typing import Any

from .common import Session, add_figure_format, positive_float, save_figure, say, use_agg

__all__ = ["PAPER_TABLE1", "add_table1", "add_verify", "paper_verdict", "run_table1", "run_verify"]


def _pmp_solution(problem: Any, method: str) -> Any:
    """The feedback trajectory, or the direct solution warm-started from it."""
    from ..simulate import simulate

    trajectory = simulate(problem)
    if method == "feedback":
        return trajectory
    from ..ocp import solve_min_time

    return solve_min_time(problem, guess=trajectory)


def add_verify(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "verify",
        help="check Pontryagin's conditions (costate, H = -1, switching function) on a solution",
        description="Simulate the energy law (or solve the direct OCP) for a problem and check "
        "the necessary conditions of minimum time: lam(tf) from transversality and H(tf) = -1, "
        "the costate by the state-transition matrix, H(t), lam4 at the switches (Theorem 4) "
        "and the sign agreement u = -beta sign(lam4).",
    )
    p.add_argument("problem", help="problem TOML (path or a name in problems/)")
    p.add_argument("--method", choices=("feedback", "direct"), default="feedback")
    p.add_argument(
        "--control",
        metavar="FILE",
        help="referee a control computed by another tool instead (CSV or NPZ of times and "
        "torques, JSON of arcs or of switch times): re-simulated event-exactly, it reports the "
        "first arrival or the miss at its claimed tf, the bound violation, the PMP verdict",
    )
    p.add_argument(
        "--hold",
        choices=("zoh", "foh"),
        help="how a CSV/NPZ control is held between its times (required for CSV)",
    )
    p.add_argument("--tf", type=positive_float, help="the claimed final time of the control, s")
    p.add_argument(
        "--optimum",
        type=positive_float,
        metavar="TF",
        help="the optimal time to state the control's gap against, s (default: none)",
    )
    p.add_argument("--tol", type=positive_float, default=1e-6, help="tolerance of the verdict")
    p.add_argument("--json", metavar="FILE", help="write the report as JSON")
    p.add_argument("--out", metavar="DIR", help="write the switching-function/H figure here")
    add_figure_format(p)
    p.add_argument(
        "--strict", action="store_true", help="exit with status 1 when PMP is not satisfied"
    )


def run_verify(args: argparse.Namespace, session: Session) -> int:
    import numpy as np

    from ..problem import load_problem

    problem = load_problem(args.problem)
    if args.control is not None:
        return _run_referee(args, session, problem)
    if args.method == "direct":
        from .solve import check_not_reached

        check_not_reached(problem)
    from ..comparison import pmp_dict
    from ..pmp import verify

    session.settings = {"tol": args.tol, "method": args.method}
    solution = _pmp_solution(problem, args.method)
    report = verify(problem, solution, tol=args.tol)
    print(
        f"{problem.name}: z0 = {np.array2string(problem.z0, precision=6)}, beta = "
        f"{problem.beta:g}, eps = {problem.eps:g}, method = {args.method}"
    )
    print(report.summary())
    session.add(
        {
            "problem": problem.to_dict(),
            args.method: {
                "tf": report.tf,
                "switch_times": report.switch_times,
                "pmp": pmp_dict(report),
            },
        }
    )
    session.write()
    if args.out:
        use_agg()
        path = save_figure(
            report.plot(), args.out, f"{problem.name}_{args.method}_pmp", args.format
        )
        print(f"figure: {path}")
    return 1 if args.strict and not report.satisfied else 0


def _run_referee(args: argparse.Namespace, session: Session, problem: Any) -> int:
    """``verify --control FILE``: the verdict on another tool's control; exit 1 when it does
    not reach the target or violates the bound (``--strict``: also when PMP fails)."""
    from ..external import load_control
    from ..referee import verify_control

    control = load_control(args.control, hold=args.hold, beta=problem.beta, tf=args.tf)
    session.settings = {"tol": args.tol, "control": str(args.control), "hold": args.hold}
    verdict = verify_control(problem, control, optimum=args.optimum, tol=args.tol)
    print(f"{problem.name}: control {args.control} ({control.kind})")
    print(verdict.summary())
    session.add({"problem": problem.to_dict(), "control": verdict.to_dict()})
    session.write()
    if args.out:
        use_agg()
        path = save_figure(verdict.plot(), args.out, f"{problem.name}_control", args.format)
        print(f"figure: {path}")
    failed = not verdict.verified or (args.strict and not (verdict.pmp and verdict.pmp.satisfied))
    return 1 if failed else 0


#: The paper's own verdict in Table I ("does the switching function match?"), keyed by the
#: case's initial state z0 on the paper's model with beta = 4 N m and eps = 0.1 J.
PAPER_TABLE1: tuple[tuple[tuple[float, float, float, float], str], ...] = (
    ((math.pi, 0.0, 0.5, 0.5), "Yes"),
    ((math.pi, 0.0, 0.0, 1.0), "Yes"),
    ((math.pi, math.pi, 1.0, 1.0), "No"),
)


def paper_verdict(problem: Any) -> str:
    """The paper's verdict for a problem of Table I, matched by initial state; ``"-"`` for a
    state (or a torque bound, eps, model) that is not in the paper."""
    params = getattr(problem.model, "params", None)
    if getattr(params, "name", None) != "banavar_mahindrakar":
        return "-"
    if abs(problem.beta - 4.0) > 1e-12 or abs(problem.eps - 0.1) > 1e-12:
        return "-"
    for z0, verdict in PAPER_TABLE1:
        if all(abs(float(a) - b) <= 1e-9 for a, b in zip(problem.z0, z0, strict=True)):
            return verdict
    return "-"


def add_table1(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "table1",
        help="the paper's Table I (PMP check of the energy law) next to ours",
        description="For each Table I case: simulate the energy law, verify the necessary "
        "conditions, and print p (switches), tf, lam(tf), max |lam4(t_si)|/max |lam4|, the "
        "range of H and our verdict beside the paper's own column (judged by eye there; '-' "
        "for an initial state that is not in the paper).",
    )
    p.add_argument("suite", nargs="?", default="table1.toml", help="suite (default table1.toml)")
    p.add_argument("--tol", type=positive_float, default=1e-6, help="tolerance of our verdict")
    p.add_argument("--json", metavar="FILE", help="write the reports as JSON")


def _table1_row(problem: Any, report: Any, paper: str) -> list[str]:
    import numpy as np

    lam4 = np.abs(report.lam4_at_switches)
    return [
        problem.name,
        "(" + ", ".join(f"{v:.4g}" for v in problem.z0) + ")",
        report.n_switches,
        f"{report.tf:.6f}",
        "(" + ", ".join(f"{v:.4f}" for v in report.lam_tf) + ")",
        f"{lam4.max():.3g}" if lam4.size else "-",
        f"[{report.H_range[0]:.4g}, {report.H_range[1]:.4g}]",
        f"{100 * report.sign_agreement:.2f}",
        "Yes" if report.satisfied else "No",
        paper,
    ]


def run_table1(args: argparse.Namespace, session: Session) -> int:
    from ..problem import load_problems

    problems = load_problems([args.suite])
    from tabulate import tabulate

    from ..comparison import pmp_dict
    from ..pmp import verify

    session.settings = {"tol": args.tol}
    rows = []
    for i, problem in enumerate(problems, start=1):
        say(f"[{i}/{len(problems)}] {problem.name} ...")
        report = verify(problem, _pmp_solution(problem, "feedback"), tol=args.tol)
        paper = paper_verdict(problem)
        rows.append(_table1_row(problem, report, paper))
        session.add({"problem": problem.to_dict(), "paper": paper, "pmp": pmp_dict(report)})
    headers = [
        "case",
        "z0",
        "p",
        "tf (s)",
        "lam(tf)",
        "max|lam4(t_si)|/max|lam4|",
        "H range",
        "sign agr. %",
        f"ours (tol {args.tol:g})",
        "paper",
    ]
    print("Table I of Banavar & Mahindrakar: is the energy law's switching time-optimal (PMP)?")
    print(tabulate(rows, headers=headers, tablefmt="github", disable_numparse=True))
    print(
        "ours: every normalised PMP residual (|H + 1|, lam4 at switches, sign disagreement, "
        "terminal) <= tol; paper: judged by eye, matched to our cases by initial state."
    )
    session.write()
    return 0
