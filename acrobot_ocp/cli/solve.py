"""``acrobot-ocp solve``: the minimum-time problem by direct multiple shooting (IPOPT)."""

from __future__ import annotations

import argparse
from typing import Any

from .common import CliError, Session, add_figure_format, int_at_least, save_figure, use_agg

__all__ = ["add_solve", "check_not_reached", "run_solve", "with_direct_settings"]


def check_not_reached(problem: Any) -> None:
    """Refuse a problem whose initial state already lies on or beyond the target surface:
    its minimum time is 0, and there is nothing to solve."""
    if not problem.already_reached:
        return
    import numpy as np

    value = np.asarray(problem.S(problem.z0), dtype=float).reshape(-1)
    if value.size == 1 and getattr(problem.terminal_set, "kind", "energy") == "energy":
        raise CliError(
            f"{problem.name}: the target is already reached at z0 (S(z0) = Ehat + eps = "
            f"{value[0]:.6g} J >= 0): the minimum time is tf = 0"
        )
    raise CliError(
        f"{problem.name}: the target is already reached at z0: the minimum time is tf = 0"
    )


def with_direct_settings(problem: Any, N: int | None) -> tuple[Any, int]:
    """The problem with the number of intervals actually used written into its ``[direct]``
    table (the command line's ``--N``, else the file's, else 100), so that the JSON says it."""
    settings = {k: dict(v) for k, v in problem.settings.items()}
    direct = settings.setdefault("direct", {})
    n = int(N if N is not None else direct.get("N", 100))
    direct["N"] = n
    return problem.replace(settings=settings), n


def add_solve(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "solve",
        help="solve the minimum-time problem by direct multiple shooting (IPOPT)",
        description="Simulate the energy law for the warm start and the bound tf <= "
        "tf_feedback, then solve the minimum-time OCP to the surface S = 0 by direct "
        "multiple shooting with IPOPT. Prints tf, status, iterations, time, the switch count "
        "and the gap to the feedback time; with --out, writes the figure; optionally JSON.",
    )
    p.add_argument("problem", help="problem TOML (path or a name in problems/)")
    p.add_argument("--N", type=int_at_least(2), default=None, help="control intervals (100)")
    p.add_argument("--json", metavar="FILE", help="write the result as JSON")
    p.add_argument("--out", metavar="DIR", help="write the figure to this folder")
    add_figure_format(p)
    p.add_argument("--no-figure", action="store_true", help="do not write the figure")


def _print_result(problem: Any, traj: Any, result: Any, gap: float) -> None:
    import numpy as np

    print(
        f"{problem.name}: z0 = {np.array2string(problem.z0, precision=6)}, beta = "
        f"{problem.beta:g}, eps = {problem.eps:g}, N = {result.N}"
    )
    print(f"status: {result.status} (success: {result.success}, strategy: {result.strategy})")
    print(f"tf = {result.tf:.10g} s (feedback {traj.tf:.10g} s, gap {gap:.3f} %)")
    print(f"iterations: {result.iterations}, time: {result.solve_time:.3f} s")
    print(f"switches: {result.switch_count}, on a bound: {100 * result.bang_fraction:.1f} %")
    print(
        f"max defect {result.stats['max_defect']:.2e}, |S(z_N)| "
        f"{result.stats['terminal_residual']:.2e}"
    )
    if not result.success:
        print(f"message: {result.message}")


def run_solve(args: argparse.Namespace, session: Session) -> int:
    from ..problem import load_problem

    problem, n = with_direct_settings(load_problem(args.problem), args.N)
    session.settings = {"direct": dict(problem.section("direct"))}
    check_not_reached(problem)
    from ..interrupts import check_interrupted
    from ..ocp import solve_min_time  # the solvers load once the input is known to be good
    from ..simulate import simulate

    traj = simulate(problem, balance=False)
    feedback = {"tf": traj.tf, "switch_times": traj.switch_times, "reason": traj.reason}
    if not traj.success:
        print(f"{problem.name}: the feedback law did not reach the surface ({traj.message})")
        session.add({"problem": problem.to_dict(), "feedback": feedback, "status": "failed"})
        session.write()
        return 1
    # Until the solve returns, an interrupted run keeps the feedback part.
    session.top["unfinished"] = {"problem": problem.to_dict(), "feedback": feedback}
    result = solve_min_time(problem, traj, N=n)
    check_interrupted()  # a result of interrupted solves is not a result: never recorded
    del session.top["unfinished"]
    gap = 100.0 * (traj.tf - result.tf) / traj.tf
    _print_result(problem, traj, result, gap)
    session.add(
        {
            "problem": problem.to_dict(),
            "feedback": feedback,
            "direct": result.to_dict(),
            "gap_percent": gap,
        }
    )
    session.write()
    if args.json:
        print(f"json: {args.json}")
    if args.out and not args.no_figure:
        use_agg()
        fig = result.plot(reference=traj)
        print(f"figure: {save_figure(fig, args.out, f'{problem.name}_direct', args.format)}")
    return 0 if result.success else 1
