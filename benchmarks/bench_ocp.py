"""Direct minimum-time OCP: this solver vs the textbook CasADi ``Opti`` formulation.

For every case of Table I and of ``problems/random20.toml``, in the same process:

(a) :func:`acrobot_ocp.ocp.solve_min_time` warm-started from the feedback trajectory
    (the wall time of the feedback simulation is listed separately and included in the ratio),
    ``REPEATS`` times: the first run and the median of the runs are listed;
(b) the textbook formulation: ``Opti`` with free ``T`` by time scaling, the same RK4 (same
    substeps), the same ``N`` and IPOPT tolerance, a constant initial guess (``z = z0`` at
    every node, ``u = 0``, ``T`` = the feedback time) and capped iterations so that it ends;
    run once per case (it takes seconds to a minute).

Also the first call in a fresh process (``python -c``: import, model, simulation, then the
timed first ``solve_min_time``, which builds the NLP), with the compiled per-interval blocks
in the disk cache (warm) and with an empty cache directory (cold: includes compiling them).

Prints iterations, wall time, ``tf`` and success per case, the median wall time, the median
time ratio and the load average before and after. ``python benchmarks/bench_ocp.py --quick``
runs Table I only.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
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
REPEATS = 3

_FRESH = """
import json, time
t0 = time.perf_counter()
from acrobot_ocp.ocp import RK4, solve_min_time
from acrobot_ocp.problem import load_suite
from acrobot_ocp.simulate import simulate
problem = load_suite("table1.toml")[0]
t1 = time.perf_counter()
traj = simulate(problem, balance=False)
t2 = time.perf_counter()
first = solve_min_time(problem, traj, N={N}, method=RK4(substeps={substeps}))
t3 = time.perf_counter()
again = solve_min_time(problem, traj, N={N}, method=RK4(substeps={substeps}))
t4 = time.perf_counter()
print(json.dumps({{"setup": t1 - t0, "sim": t2 - t1, "first": t3 - t2, "again": t4 - t3,
                  "build": first.stats["build_time"], "name": problem.name,
                  "success": bool(first.success)}}))
"""


def fresh_process(substeps: int, *, cold: bool) -> dict[str, Any]:
    """Time the first solve in a new Python process (cold: an empty compiled-code cache)."""
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as tmp:
        if cold:
            env["ACROBOT_OCP_CACHE"] = tmp
        out = subprocess.run(
            [sys.executable, "-c", _FRESH.format(N=N, substeps=substeps)],
            capture_output=True,
            text=True,
            check=True,
            env=env,
        )
    return json.loads(out.stdout.strip().splitlines()[-1])


def load() -> str:
    """The 1-minute load average (another engineer may be using the cores)."""
    return f"{os.getloadavg()[0]:.2f}"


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
    load_start = load()
    problems = load_suite("table1.toml")
    if not quick:
        problems += load_suite("random20.toml")
    method = RK4(substeps=4)
    fresh_warm = fresh_process(method.substeps, cold=False)
    fresh_cold = fresh_process(method.substeps, cold=True)
    # In this process: the first call builds (and caches) the solver reused by every case.
    start = time.perf_counter()
    warm = problems[0]
    first = solve_min_time(warm, simulate(warm, balance=False), N=N, method=method)
    first_call = time.perf_counter() - start

    rows = []
    ratios = []
    ours_times = []
    iterations = []
    ok_ours = ok_book = 0
    for problem in problems:
        t0 = time.perf_counter()
        traj = simulate(problem, balance=False)
        t_sim = time.perf_counter() - t0
        runs = [solve_min_time(problem, traj, N=N, method=method, tol=TOL) for _ in range(REPEATS)]
        r = runs[0]
        solve = statistics.median(x.solve_time for x in runs)
        book = textbook(problem, traj.tf, substeps=method.substeps)
        ours = t_sim + solve
        ours_times.append(ours)
        iterations.append(r.iterations)
        ratios.append(book["time"] / ours)
        ok_ours += r.success
        ok_book += book["success"]
        print(
            f"{problem.name}: ours {r.success} {r.iterations} it {ours:.3f} s tf {r.tf:.6f}; "
            f"textbook {book['status']} {book['iterations']} it {book['time']:.2f} s "
            f"(load {load()})",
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
                len(r.stats["attempts"]),
                r.iterations,
                t_sim,
                r.solve_time,
                solve,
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
        "IPOPT calls",
        "iter",
        "sim (s)",
        "solve, 1st run (s)",
        f"solve, median of {REPEATS} (s)",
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
        f"Load average (1 min): {load_start} at the start, {load()} at the end.",
        "",
        "First call in a fresh process (import + model: "
        f"{fresh_warm['setup']:.2f} s, simulation {fresh_warm['sim']:.2f} s, then "
        f"{fresh_warm['name']}): first solve {fresh_warm['first']:.2f} s (building the NLP "
        f"{fresh_warm['build']:.2f} s of it) with the compiled blocks in the disk cache, "
        f"{fresh_cold['first']:.2f} s (building {fresh_cold['build']:.2f} s) with an empty "
        f"cache (compiles them); the same solve again in that process: "
        f"{fresh_warm['again']:.2f} s.",
        f"First call in this process (builds the NLP, solves {warm.name}): {first_call:.2f} s, "
        f"of which building {first.stats['build_time']:.2f} s.",
        f"Textbook: CasADi Opti, constant guess, max_iter {TEXTBOOK_MAX_ITER}, "
        f"max_wall_time {TEXTBOOK_MAX_WALL:g} s (its time includes building its NLP).",
        "",
        markdown_table(rows, headers),
        "",
        f"success: this solver {ok_ours}/{len(problems)}, textbook {ok_book}/{len(problems)}",
        f"median IPOPT iterations (all attempts of a case): {statistics.median(iterations):g}",
        f"median wall time (simulation + median solve): {statistics.median(ours_times):.3f} s",
        f"median time ratio textbook / this solver: {statistics.median(ratios):.1f}x",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Table I only")
    print(main(quick=parser.parse_args().quick))
