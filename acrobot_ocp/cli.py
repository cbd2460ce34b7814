"""The ``acrobot-ocp`` command: a thin layer of argument parsing over the library.

Each verb is a pair ``_add_<verb>(subparsers)`` / ``_cmd_<verb>(args) -> int`` listed in
``_VERBS``; invalid input (a bad file, a bad value) is reported as one line on stderr with
exit status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main"]


def _write_json(path: str | Path, data: dict[str, Any]) -> None:
    """Write JSON, creating the parent folder; NumPy values become plain numbers."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    def default(o: object) -> object:
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        raise TypeError(f"not JSON serialisable: {type(o).__name__}")

    path.write_text(json.dumps(data, indent=2, default=default) + "\n")


# --------------------------------------------------------------------------------------- model
def _add_model(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "model",
        help="print a model's parameters, constants, equilibrium energies and f(z)",
        description="Print the parameters, the constants c1..c5, the equilibrium energies "
        "E_dd, E_du, E_ud, E_uu and the symbolic vector field f(z) of a model.",
    )
    p.add_argument(
        "name",
        nargs="?",
        default=None,
        help="preset name or model TOML path (default: banavar_mahindrakar)",
    )
    p.add_argument("--latex", action="store_true", help="print f(z) as LaTeX")
    p.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")


def _cmd_model(args: argparse.Namespace) -> int:
    import sympy as sp

    from .dynamics import make_acrobot
    from .model import derive
    from .params import load_model

    params = load_model(args.name)
    acrobot = make_acrobot(params)
    sym = derive()
    print(f"model: {params.name}")
    print(f"source: {params.source}")
    units = {"m": "kg", "l": "m", "I": "kg m^2", "g": "m/s^2", "b": "N m s/rad"}
    for key, value in params.numeric.items():
        unit = units["l"] if key.startswith("l") else units.get(key[0], "")
        print(f"  {key:>3} = {value:<12.6g} {unit}")
    print("constants:")
    for key, value in params.constants.items():
        print(f"  {key} = {value:.6g}")
    energies = acrobot.equilibrium_energies()
    print("equilibrium energies (J):")
    for key, value in energies.items():
        print(f"  {key} = {value:.6g}")
    print("f(z), z = (q1 - pi/2, q2, p1, p2), zdot = f(z) + (0, 0, 0, 1) u:")
    for i, fi in enumerate(sym.f, start=1):
        text = sp.latex(fi) if args.latex else sp.pretty(fi, use_unicode=False, wrap_line=False)
        print(f"f{i} =" + ("\n" if "\n" in text else " ") + text)
    if args.json:
        _write_json(
            args.json,
            {
                "params": params.to_dict(),
                "constants": params.constants,
                "equilibrium_energies": energies,
            },
        )
    return 0


# -------------------------------------------------------------------------------- verify, table1
def _pmp_solution(problem: Any, method: str) -> Any:
    """The feedback trajectory, or the direct solution warm-started from it."""
    from .simulate import simulate

    trajectory = simulate(problem)
    if method == "feedback":
        return trajectory
    from .ocp import solve_min_time

    return solve_min_time(problem, guess=trajectory)


def _add_verify(sub: argparse._SubParsersAction) -> None:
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
    p.add_argument("--tol", type=float, default=1e-6, help="tolerance of the verdict")
    p.add_argument("--json", metavar="FILE", help="write the report as JSON")
    p.add_argument("--out", metavar="DIR", help="write the switching-function/H figure here")
    p.add_argument(
        "--strict", action="store_true", help="exit with status 1 when PMP is not satisfied"
    )


def _cmd_verify(args: argparse.Namespace) -> int:
    from .pmp import verify
    from .problem import load_problem

    problem = load_problem(args.problem)
    solution = _pmp_solution(problem, args.method)
    report = verify(problem, solution, tol=args.tol)
    print(
        f"{problem.name}: z0 = {np.array2string(problem.z0, precision=6)}, beta = "
        f"{problem.beta:g}, eps = {problem.eps:g}, method = {args.method}"
    )
    print(report.summary())
    if args.json:
        _write_json(
            args.json,
            {
                "problem": problem.to_dict(),
                args.method: {
                    "tf": report.tf,
                    "switch_times": report.switch_times,
                    "pmp": report.to_dict(samples=False),
                },
            },
        )
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        fig = report.plot()
        path = out / f"{problem.name}_{args.method}_pmp.png"
        fig.savefig(path, dpi=120)
        print(f"figure: {path}")
    return 1 if args.strict and not report.satisfied else 0


#: The paper's own verdict in Table I ("does the switching function match?"), by case order.
_PAPER_TABLE1 = ("Yes", "Yes", "No")


def _add_table1(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "table1",
        help="the paper's Table I (PMP check of the energy law) next to ours",
        description="For each Table I case: simulate the energy law, verify the necessary "
        "conditions, and print p (switches), tf, lam(tf), max |lam4(t_si)|/max |lam4|, the "
        "range of H and our verdict beside the paper's own column (judged by eye there).",
    )
    p.add_argument("suite", nargs="?", default="table1.toml", help="suite (default table1.toml)")
    p.add_argument("--tol", type=float, default=1e-6, help="tolerance of our verdict")
    p.add_argument("--json", metavar="FILE", help="write the reports as JSON")


def _cmd_table1(args: argparse.Namespace) -> int:
    from tabulate import tabulate

    from .pmp import verify
    from .problem import load_problems

    problems = load_problems([args.suite])
    rows, data = [], []
    for i, problem in enumerate(problems):
        report = verify(problem, _pmp_solution(problem, "feedback"), tol=args.tol)
        lam4 = np.abs(report.lam4_at_switches)
        paper = _PAPER_TABLE1[i] if i < len(_PAPER_TABLE1) else "-"
        rows.append(
            [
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
        )
        data.append(
            {"problem": problem.to_dict(), "paper": paper, "pmp": report.to_dict(samples=False)}
        )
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
        "terminal) <= tol; paper: judged by eye."
    )
    if args.json:
        _write_json(args.json, {"table1": data})
    return 0


# --------------------------------------------------------------------------------------- sweep
def _add_sweep(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a grid or random sweep over z0 and beta (serial, processes or dask)",
        description="Evaluate every point of a sweep spec (TOML: model, eps, beta, z0 and a "
        "[grid] or [random] table) and append one row per finished point to OUT/results.csv. "
        "Rerunning the same command resumes: points already in the table are skipped.",
    )
    p.add_argument("spec", help="sweep spec TOML (see sweeps/*.toml)")
    p.add_argument("--backend", choices=("serial", "processes", "dask"), default="serial")
    p.add_argument(
        "--scheduler", metavar="ADDRESS", help="dask scheduler address (default: a LocalCluster)"
    )
    p.add_argument("--workers", type=int, metavar="N", help="worker processes (default: all cores)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/<spec name>)")
    p.add_argument("--figures", action="store_true", help="also write the sweep's figures to DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def _cmd_sweep(args: argparse.Namespace) -> int:
    import signal

    from .sweep import load_sweep_spec, run_sweep

    spec = load_sweep_spec(args.spec)
    out = Path(args.out) if args.out else Path("results") / spec.name

    def on_term(signum: int, frame: object) -> None:
        # A kill (or a batch scheduler's SIGTERM) stops the sweep like Ctrl-C: workers are
        # terminated, the table keeps every finished row, the same command resumes.
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        result = run_sweep(
            spec,
            out,
            backend=args.backend,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=not args.no_progress,
        )
    except ImportError as exc:
        print(f"acrobot-ocp sweep: error: {exc}", file=sys.stderr)
        return 2
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(f"{spec.name}: {result.status}: {result.message}")
    print(
        f"backend {result.backend}, {result.n_computed} point(s) in {result.elapsed:.1f} s"
        + (
            f" ({60.0 * result.n_computed / result.elapsed:.1f} points/min)"
            if result.n_computed and result.elapsed > 0
            else ""
        )
    )
    for name in ("gap_percent", "tf_feedback", "tf_optimal"):
        if name in result.header and result.records:
            values = np.asarray(result.column(name), dtype=float)
            ok = values[np.isfinite(values)]
            if ok.size:
                print(
                    f"  {name}: min {ok.min():.6g}, median {np.median(ok):.6g}, "
                    f"max {ok.max():.6g} ({ok.size} points)"
                )
    if args.figures and result.records:
        import matplotlib

        matplotlib.use("Agg")
        for kind in ("heatmap", "gap_vs_beta", "switches"):
            value = "gap_percent" if "gap_percent" in result.header else "tf_feedback"
            try:
                fig = result.plot(kind, value=value)
            except ValueError:  # e.g. no two swept state components for a heatmap
                continue
            fig.savefig(out / f"{kind}.png", dpi=120)
            print(f"  wrote {out / f'{kind}.png'}")
    return 0 if result.status == "complete" else 1


# ------------------------------------------------------------------------------------ simulate
def _add_simulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate the energy-based swing-up (event-exact), optionally with LQR balance",
        description="Simulate the energy law u = -beta sign(Ehat chi) (global law: delta-kick "
        "on B) with exactly located switches until the surface Ehat = -eps; with --balance, "
        "coast with u = 0 until the LQR catch region and balance upright. Prints tf, the "
        "switches, S(z(tf)) and the catch time; writes the Fig. 2-style figure to DIR.",
    )
    p.add_argument("problem", help="problem TOML (path or a name in problems/)")
    p.add_argument("--balance", action="store_true", help="coast and catch with the LQR")
    p.add_argument("--law", choices=("global", "reduced"), help="energy law (default global)")
    p.add_argument("--max-time", type=float, metavar="T", help="simulated time limit, s")
    p.add_argument("--out", metavar="DIR", default=".", help="figure folder (default: .)")
    p.add_argument("--json", metavar="FILE", help="write the result as JSON")
    p.add_argument("--animate", action="store_true", help="also write a GIF of the links")
    p.add_argument("--no-figure", action="store_true", help="do not write the figure")


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .problem import load_problem
    from .simulate import simulate

    problem = load_problem(args.problem)
    traj = simulate(problem, law=args.law, balance=args.balance or None, max_time=args.max_time)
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
    if args.balance:
        t_catch = traj.phase_times.get("balance")
        print("catch: " + (f"t = {t_catch:.9g} s" if t_catch is not None else "never"))
    if args.json:
        _write_json(
            args.json, {"problem": problem.to_dict(), "feedback": traj.to_dict(samples=True)}
        )
        print(f"json: {args.json}")
    out = Path(args.out)
    if not args.no_figure:
        import matplotlib

        matplotlib.use("Agg")
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{problem.name}_trajectory.png"
        traj.plot().savefig(path, dpi=120)
        print(f"figure: {path}")
    if args.animate:
        from .plots import animate

        gif = animate(traj, out / f"{problem.name}_trajectory.gif")
        print(f"animation: {gif}")
    return 0 if traj.success else 1


# ------------------------------------------------------------------------------------ compare
def _add_compare(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        help="feedback law vs direct vs true time-optimal solution (the main job)",
        description="For each problem: simulate the energy law, check PMP on it, solve the "
        "direct minimum-time OCP, refine it to the true time optimum (switching times, "
        "indirect shooting, second-order check) and print one row per case. With no "
        "argument it runs the paper's Table I (problems/table1.toml).",
    )
    p.add_argument(
        "problems",
        nargs="*",
        metavar="PROBLEM_OR_SUITE.toml",
        help="problem or suite files (default: problems/table1.toml)",
    )
    p.add_argument(
        "--N",
        type=int,
        default=None,
        help="intervals of the direct method (default: the file's [direct] N or 100)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the multi-start search")
    p.add_argument("--json", metavar="FILE", help="write the comparison as JSON")
    p.add_argument("--out", metavar="DIR", help="write one comparison figure per case")


def _cmd_compare(args: argparse.Namespace) -> int:
    from .compare import Comparison, compare_case
    from .problem import load_problems

    problems = load_problems(args.problems or ["table1.toml"])
    if args.N is not None and args.N < 2:
        raise ValueError(f"--N must be at least 2, got {args.N}")
    cases = []
    for i, problem in enumerate(problems, start=1):
        print(f"[{i}/{len(problems)}] {problem.name} ...", file=sys.stderr, flush=True)
        case = compare_case(problem, N=args.N, seed=args.seed)
        cases.append(case)
        # Written after every case, so an interrupted run keeps what it finished.
        if args.json:
            _write_json(args.json, Comparison(tuple(cases)).to_dict())
        if args.out:
            for path in Comparison((case,)).save_figures(args.out):
                print(f"figure: {path}", file=sys.stderr)
    comparison = Comparison(tuple(cases))
    print(comparison.table())
    for case in cases:
        if not case.success:
            print(f"{case.problem.name}: {case.message}")
    print(
        "gap % = 100 (tf_feedback - tf_optimal) / tf_optimal; feedback PMP: does the energy "
        "law satisfy Pontryagin's conditions (largest normalised violation)."
    )
    if args.json:
        print(f"json: {args.json}")
    return 0 if comparison.success else 1


# --------------------------------------------------------------------------------------- solve
def _add_solve(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "solve",
        help="solve the minimum-time problem by direct multiple shooting (IPOPT)",
        description="Simulate the energy law for the warm start and the bound tf <= "
        "tf_feedback, then solve the minimum-time OCP to the surface S = 0 by direct "
        "multiple shooting with IPOPT. Prints tf, status, iterations, time, the switch count "
        "and the gap to the feedback time; writes the figure to DIR and optionally JSON.",
    )
    p.add_argument("problem", help="problem TOML (path or a name in problems/)")
    p.add_argument("--N", type=int, default=None, help="control intervals (default 100)")
    p.add_argument("--json", metavar="FILE", help="write the result as JSON")
    p.add_argument("--out", metavar="DIR", default=".", help="figure folder (default: .)")
    p.add_argument("--no-figure", action="store_true", help="do not write the figure")


def _cmd_solve(args: argparse.Namespace) -> int:
    from .ocp import solve_min_time
    from .problem import load_problem
    from .simulate import simulate

    problem = load_problem(args.problem)
    traj = simulate(problem, balance=False)
    if not traj.success:
        print(f"{problem.name}: the feedback law did not reach the surface ({traj.message})")
        return 1
    result = solve_min_time(problem, traj, N=args.N)
    gap = 100.0 * (traj.tf - result.tf) / traj.tf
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
    if args.json:
        _write_json(
            args.json,
            {
                "problem": problem.to_dict(),
                "feedback": {"tf": traj.tf, "switch_times": traj.switch_times},
                "direct": result.to_dict(),
                "gap_percent": gap,
            },
        )
        print(f"json: {args.json}")
    if not args.no_figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{problem.name}_direct.png"
        fig = result.plot(reference=traj)
        fig.savefig(path, dpi=120)
        plt.close(fig)
        print(f"figure: {path}")
    return 0 if result.success else 1


_VERBS: list[
    tuple[str, Callable[[argparse._SubParsersAction], None], Callable[[argparse.Namespace], int]]
] = [
    ("model", _add_model, _cmd_model),
    ("compare", _add_compare, _cmd_compare),
    ("simulate", _add_simulate, _cmd_simulate),
    ("solve", _add_solve, _cmd_solve),
    ("sweep", _add_sweep, _cmd_sweep),
    ("verify", _add_verify, _cmd_verify),
    ("table1", _add_table1, _cmd_table1),
]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="acrobot-ocp",
        description="Energy-based swing-up of the acrobot vs the time-optimal solution: "
        "symbolic model, feedback simulation, direct and indirect optimal control.",
    )
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    for _, add, _ in _VERBS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``acrobot-ocp``; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.verb is None:
        parser.print_help()
        return 0
    handler = {name: cmd for name, _, cmd in _VERBS}[args.verb]
    try:
        return handler(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"acrobot-ocp {args.verb}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into `head`: not an error of ours
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:  # pragma: no cover - interactive only
        print(f"acrobot-ocp {args.verb}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
