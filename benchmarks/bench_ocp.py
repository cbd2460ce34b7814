"""Direct minimum-time OCP: this solver vs the textbook CasADi ``Opti`` formulation.

For every case of Table I and of ``problems/random20.toml``, in the same process:

(a) :func:`acrobot_ocp.ocp.solve_min_time` warm-started from the feedback trajectory
    (the wall time of the feedback simulation is listed separately and included in the ratio);
(b) the textbook formulation: ``Opti`` with free ``T`` by time scaling, the same RK4 (same
    substeps), the same ``N`` and IPOPT tolerance, a constant initial guess (``z = z0`` at
    every node, ``u = 0``, ``T`` = the feedback time) and capped iterations so that it ends.

Prints iterations, wall time, ``tf`` and success per case, and the median time ratio.
``python benchmarks/bench_ocp.py --quick`` runs Table I only.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from typing import Any

import casadi as ca
import numpy as np

from acrobot_ocp.ocp import RK4, _rk4_step, solve_min_time
from acrobot_ocp.problem import Problem, load_suite
from acrobot_ocp.simulate import simulate

try:  # run as a script or as a module
    from benchmarks._harness import machine_header, markdown_table
except ImportError:  # pragma: no cover
    from _harness import machine_header, markdown_table

N = 100
TOL = 1e-10
TEXTBOOK_MAX_ITER = 300
TEXTBOOK_MAX_WALL = 60.0


def textbook(problem: Problem, tf_guess: float, *, substeps: int) -> dict[str, Any]:
    """The textbook ``Opti`` transcription with a constant initial guess."""
    model = problem.model
    nx = model.nx
    f = model.casadi["f"]
    b = ca.DM(model.b)
    opti = ca.Opti()
    X = opti.variable(nx, N + 1)
    U = opti.variable(1, N)
    T = opti.variable()
    opti.minimize(T)
    h = T / N
    for k in range(N):
        opti.subject_to(X[:, k + 1] == _rk4_step(f, b, X[:, k], U[k], h, substeps))
    opti.subject_to(opti.bounded(-problem.beta, U, problem.beta))
    opti.subject_to(X[:, 0] == problem.z0)
    opti.subject_to(problem.terminal_function()(X[:, N]) == 0)
    opti.subject_to(T >= 0)
    opti.set_initial(X, np.tile(problem.z0[:, None], (1, N + 1)))
    opti.set_initial(U, 0.0)
    opti.set_initial(T, tf_guess)
    opti.solver(
        "ipopt",
        {"print_time": False},
        {
            "print_level": 0,
            "sb": "yes",
            "tol": TOL,
            "constr_viol_tol": TOL,
            "max_iter": TEXTBOOK_MAX_ITER,
            "max_wall_time": TEXTBOOK_MAX_WALL,
        },
    )
    start = time.perf_counter()
    try:
        sol = opti.solve()
        tf = float(sol.value(T))
    except RuntimeError:
        tf = float(opti.debug.value(T))
    elapsed = time.perf_counter() - start
    stats = opti.stats()
    status = str(stats.get("return_status", "unknown"))
    return {
        "iterations": int(stats.get("iter_count", 0)),
        "time": elapsed,
        "tf": tf,
        "success": status == "Solve_Succeeded",
        "status": status,
    }


def main(quick: bool = False) -> str:
    problems = load_suite("table1.toml")
    if not quick:
        problems += load_suite("random20.toml")
    method = RK4(substeps=4)
    # Build (and cache) the solver once, outside the timings: it is reused by every case.
    start = time.perf_counter()
    warm = problems[0]
    solve_min_time(warm, simulate(warm, balance=False), N=N, method=method)
    first_call = time.perf_counter() - start

    rows = []
    ratios = []
    ours_times = []
    ok_ours = ok_book = 0
    for problem in problems:
        t0 = time.perf_counter()
        traj = simulate(problem, balance=False)
        t_sim = time.perf_counter() - t0
        r = solve_min_time(problem, traj, N=N, method=method, tol=TOL)
        book = textbook(problem, traj.tf, substeps=method.substeps)
        ours = t_sim + r.solve_time
        ours_times.append(ours)
        ratios.append(book["time"] / ours)
        ok_ours += r.success
        ok_book += book["success"]
        print(
            f"{problem.name}: ours {r.success} {r.iterations} it {ours:.2f} s tf {r.tf:.6f}; "
            f"textbook {book['status']} {book['iterations']} it {book['time']:.2f} s",
            file=sys.stderr,
            flush=True,
        )
        rows.append(
            [
                problem.name,
                traj.tf,
                r.tf,
                100 * (traj.tf - r.tf) / traj.tf,
                r.success,
                r.strategy,
                r.iterations,
                t_sim,
                r.solve_time,
                book["success"],
                book["iterations"],
                book["time"],
                book["tf"],
                book["time"] / ours,
            ]
        )
    headers = [
        "case",
        "tf feedback (s)",
        "tf direct (s)",
        "gap %",
        "ok",
        "strategy",
        "iter",
        "sim (s)",
        "solve (s)",
        "textbook ok",
        "textbook iter",
        "textbook (s)",
        "textbook tf (s)",
        "time ratio",
    ]
    lines = [
        f"# Direct minimum-time OCP, N = {N}, RK4({method.substeps}), tol {TOL:g}",
        "",
        machine_header(),
        "",
        f"First call (builds and caches the NLP, then solves {warm.name}): {first_call:.2f} s.",
        f"Textbook: CasADi Opti, constant guess, max_iter {TEXTBOOK_MAX_ITER}, "
        f"max_wall_time {TEXTBOOK_MAX_WALL:g} s (its time includes building its NLP).",
        "",
        markdown_table(rows, headers),
        "",
        f"success: this solver {ok_ours}/{len(problems)}, textbook {ok_book}/{len(problems)}",
        f"median wall time (simulation + solve): {statistics.median(ours_times):.3f} s",
        f"median time ratio textbook / this solver: {statistics.median(ratios):.1f}x",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Table I only")
    print(main(quick=parser.parse_args().quick))
