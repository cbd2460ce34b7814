"""``acrobot-ocp simulate``: the energy-based swing-up, optionally with the LQR catch."""

from __future__ import annotations

import argparse
from typing import Any

from .common import (
    CliError,
    Session,
    add_figure_format,
    check_output_file,
    positive_float,
    save_figure,
    say,
    use_agg,
)

__all__ = ["ANIMATION_TAIL", "add_simulate", "run_simulate"]

#: Seconds of the animation after the swing-up (or after the catch): enough to see the links
#: coast or settle, without rendering minutes of a trajectory that was not caught.
ANIMATION_TAIL = 5.0


def add_simulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate the energy-based swing-up (event-exact), optionally with LQR balance",
        description="Simulate the energy law u = -beta sign(Ehat chi) (global law: delta-kick "
        "on B) with exactly located switches until the surface Ehat = -eps; with --balance, "
        "coast with u = 0 until the LQR catch region and balance upright. Prints tf, the "
        "switches, S(z(tf)) and the catch time; with --out, writes the Fig. 2-style figure.",
    )
    p.add_argument("problem", help="problem TOML (path or a name in problems/)")
    p.add_argument("--balance", action="store_true", help="coast and catch with the LQR")
    p.add_argument("--law", choices=("global", "reduced"), help="energy law (default global)")
    p.add_argument("--max-time", type=positive_float, metavar="T", help="simulated time limit, s")
    p.add_argument("--out", metavar="DIR", help="write the figure (and the GIF) to this folder")
    add_figure_format(p)
    p.add_argument("--json", metavar="FILE", help="write the result as JSON")
    p.add_argument("--animate", action="store_true", help="also write a GIF of the links to DIR")
    p.add_argument("--fps", type=positive_float, default=25.0, help="GIF frames per second")
    p.add_argument(
        "--max-duration",
        type=positive_float,
        metavar="T",
        help="animate at most T simulated seconds (default: the swing-up, or the catch, "
        f"plus {ANIMATION_TAIL:g} s)",
    )
    p.add_argument("--no-figure", action="store_true", help="do not write the figure")


def _animation_span(traj: Any, max_duration: float | None) -> float:
    """Simulated seconds to animate: the swing-up (or the catch) plus a short tail."""
    import math

    if max_duration is not None:
        return min(max_duration, traj.t_end)
    catch = traj.phase_times.get("balance")
    end = catch if catch is not None else (traj.tf if math.isfinite(traj.tf) else traj.t_end)
    return min(end + ANIMATION_TAIL, traj.t_end)


def _animate(traj: Any, args: argparse.Namespace, name: str) -> None:
    from pathlib import Path

    from ..plots import animate

    path = check_output_file(Path(args.out) / f"{name}_trajectory.gif", "--out")
    span = _animation_span(traj, args.max_duration)
    n_frames = round(span * args.fps) + 1
    say(f"animation: {n_frames} frames ({span:.3g} s at {args.fps:g} fps) ...")

    def progress(done: int, total: int) -> None:
        if total >= 200 and (done % max(1, total // 10) == 0 or done == total):
            say(f"  frame {done}/{total}")

    gif = animate(traj, path, fps=args.fps, t_max=span, progress=progress)
    print(f"animation: {gif}")


def _print_trajectory(problem: Any, traj: Any, balance: bool) -> None:
    import numpy as np

    print(
        f"{problem.name}: z0 = {np.array2string(problem.z0, precision=6)}, beta = "
        f"{problem.beta:g}, eps = {problem.eps:g}, law = {traj.law}"
    )
    print(f"reason: {traj.reason} ({traj.message})")
    print(f"tf = {traj.tf:.12g} s" + ("" if np.isfinite(traj.tf) else " (surface not reached)"))
    print(f"switches: {traj.n_switches}")
    for k, ts in enumerate(traj.switch_times, start=1):
        print(f"  t_s{k} = {ts:.12g} s")
    print(f"S(z(tf)) = Ehat + eps = {traj.S_tf():.3e} J")
    if balance:
        t_catch = traj.phase_times.get("balance")
        print("catch: " + (f"t = {t_catch:.9g} s" if t_catch is not None else "never"))


def run_simulate(args: argparse.Namespace, session: Session) -> int:
    import math

    if args.animate and not args.out:
        raise CliError("--animate needs --out DIR (the folder of the GIF)")
    from ..problem import load_problem

    problem = load_problem(args.problem)
    from ..simulate import simulate

    session.settings = {"law": args.law, "balance": args.balance, "max_time": args.max_time}
    traj = simulate(problem, law=args.law, balance=args.balance or None, max_time=args.max_time)
    _print_trajectory(problem, traj, args.balance)
    session.add({"problem": problem.to_dict(), "feedback": traj.to_dict(samples=True)})
    session.write()
    if args.json:
        print(f"json: {args.json}")
    if args.out and not args.no_figure:
        use_agg()
        path = save_figure(traj.plot(), args.out, f"{problem.name}_trajectory", args.format)
        print(f"figure: {path}")
    if args.out and args.animate:
        use_agg()
        _animate(traj, args, problem.name)
    swung_up = math.isfinite(traj.tf)
    if args.balance and swung_up and not traj.success:
        print(
            f"{problem.name}: the swing-up reached the surface at tf = {traj.tf:.6g} s, but the "
            f"LQR did not catch it ({traj.reason}); exit status 0"
        )
        return 0
    return 0 if traj.success else 1
