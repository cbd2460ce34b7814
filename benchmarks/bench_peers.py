"""Peers: rockit, Drake and the textbook CasADi ``Opti`` on the minimum-time swing-up, refereed.

Each peer solves the same problem as this toolkit's direct method -- the paper's model,
``beta = 4 N m``, ``eps = 0.1 J``, minimum ``T`` subject to the dynamics, ``|u| <= beta``,
``z(0) = z0`` and ``S(z(T)) = 0``, ``N = 100`` intervals -- in its own transcription:

- ``opti``: the textbook CasADi ``Opti`` formulation (free ``T`` by time scaling, RK4 with 4
  substeps per interval, IPOPT), as in ``bench_ocp``; piecewise-constant control;
- ``rockit``: ``Ocp(T=FreeTime(...))``, ``MultipleShooting(N=100, M=4, intg="rk")``, IPOPT;
  piecewise-constant control;
- ``drake``: pydrake ``DirectCollocation`` (Hermite-Simpson, 101 knots, equal time steps in
  ``[0.002, 0.1] s``), SNOPT (IPOPT when SNOPT is not available); first-order-hold control;
- ``acrobot_ocp``: this toolkit's own direct solver (warm start only: it starts from the
  feedback law by design), for comparison.

Each runs cold (constant guess: ``z = z0`` at every node, ``u = 0``, ``T`` = the feedback
law's time) and warm (the feedback law's trajectory, ``ao.simulate``, sampled at the nodes),
once per case (a solve takes seconds to a minute; IPOPT capped at 300 iterations and 60 s,
SNOPT at 60 s). Every answer -- converged or not -- is written as a control file on its own
grid (zero-order hold for the piecewise-constant ones, first-order hold for Drake's), read
back and re-simulated by :func:`acrobot_ocp.referee.verify_control`: the table shows success
as reported and as verified, the reported and the verified ``tf`` (or the miss ``S(z(tf))``
in J), the gap to this toolkit's optimum and the wall time (building the transcription and
solving). A peer whose package is missing gets a note row (``pip install ".[peers]"``).

``python benchmarks/bench_peers.py --quick`` runs Table I only; the full run adds
``problems/random20.toml``; ``python -m benchmarks --peers`` runs it from the runner.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import os
import signal
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from tabulate import tabulate

import acrobot_ocp as ao
from acrobot_ocp.referee import ExternalControl, export_control, load_control, verify_control

try:  # run as a script or as a module
    from benchmarks._harness import machine_header
except ImportError:  # pragma: no cover
    from _harness import machine_header

N = 100
SUBSTEPS = 4
TOL = 1e-10
MAX_ITER = 300
MAX_WALL = 60.0
DT_BOUNDS = (0.002, 0.1)  # s, Drake's time step bounds (tf in [0.2, 10] s)
STARTS = ("cold", "warm")


# ------------------------------------------------------------------------------------ starts
def start_guess(problem: ao.Problem, traj: Any, start: str) -> dict[str, Any]:
    """Node times, states ``(N+1, nx)``, controls ``(N+1,)`` and ``T`` of a start."""
    T = float(traj.tf)
    tn = np.linspace(0.0, T, N + 1)
    if start == "cold":
        return {"t": tn, "z": np.tile(problem.z0, (N + 1, 1)), "u": np.zeros(N + 1), "T": T}
    return {"t": tn, "z": traj.sample(tn), "u": traj.control(tn), "T": T}


def _answer(
    ok: bool, status: str, t: Any, u: Any, z: Any, kind: str, wall: float, source: str
) -> dict:
    """A peer's answer; ``control`` is ``None`` (with ``invalid`` saying why) when the answer
    is no control at all (a failed solve's iterate with a negative ``T``, NaN)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    out = {"ok": bool(ok), "status": status, "tf": float(t[-1]), "wall": wall, "invalid": ""}
    try:
        u = np.asarray(u, dtype=float).reshape(-1)
        z = np.asarray(z, dtype=float)
        out["control"] = ExternalControl(kind, t, u, float(t[-1]), source, z)
    except ValueError as exc:
        out["control"] = None
        out["invalid"] = str(exc)
    return out


def _ipopt_options() -> dict[str, Any]:
    return {
        "print_level": 0,
        "sb": "yes",
        "tol": TOL,
        "constr_viol_tol": TOL,
        "max_iter": MAX_ITER,
        "max_wall_time": MAX_WALL,
    }


# -------------------------------------------------------------------------------- the peers
def _rk4(f: ca.Function, b: ca.DM, x: Any, u: Any, h: Any) -> Any:
    """``SUBSTEPS`` classical RK4 steps of ``xdot = f(x) + b u`` over ``h``."""
    dt = h / SUBSTEPS
    for _ in range(SUBSTEPS):
        k1 = f(x) + b * u
        k2 = f(x + dt / 2 * k1) + b * u
        k3 = f(x + dt / 2 * k2) + b * u
        k4 = f(x + dt * k3) + b * u
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def peer_opti(problem: ao.Problem, guess: dict[str, Any]) -> dict[str, Any]:
    """The textbook ``Opti`` transcription (multiple shooting, time scaling)."""
    start = time.perf_counter()
    f, b = problem.model.casadi["f"], ca.DM(problem.model.b)
    opti = ca.Opti()
    X, U, T = opti.variable(problem.model.nx, N + 1), opti.variable(1, N), opti.variable()
    opti.minimize(T)
    for k in range(N):
        opti.subject_to(X[:, k + 1] == _rk4(f, b, X[:, k], U[k], T / N))
    opti.subject_to(opti.bounded(-problem.beta, U, problem.beta))
    opti.subject_to(X[:, 0] == problem.z0)
    opti.subject_to(problem.terminal_function()(X[:, N]) == 0)
    opti.subject_to(T >= 0)
    opti.set_initial(X, guess["z"].T)
    opti.set_initial(U, guess["u"][:-1])
    opti.set_initial(T, guess["T"])
    opti.solver("ipopt", {"print_time": False}, _ipopt_options())
    try:
        sol = opti.solve()
        value = sol.value
    except RuntimeError:
        value = opti.debug.value
    status = str(opti.stats().get("return_status", "unknown"))
    tf = float(value(T))
    t = np.linspace(0.0, tf, N + 1)
    u, z = np.append(value(U), np.nan), np.asarray(value(X)).T
    wall = time.perf_counter() - start
    return _answer(status == "Solve_Succeeded", status, t, u, z, "zoh", wall, "CasADi Opti")


def peer_rockit(problem: ao.Problem, guess: dict[str, Any]) -> dict[str, Any]:
    """rockit: free end time, multiple shooting with the same RK4 (expanded to SX)."""
    from rockit import FreeTime, MultipleShooting, Ocp

    start = time.perf_counter()
    f, b = problem.model.casadi["f"], ca.DM(problem.model.b)
    ocp = Ocp(T=FreeTime(guess["T"]))
    x = ocp.state(problem.model.nx)
    u = ocp.control()
    ocp.set_der(x, f(x) + b * u)
    ocp.subject_to(ocp.at_t0(x) == problem.z0)
    ocp.subject_to(ocp.at_tf(problem.terminal_function()(x)) == 0)
    ocp.subject_to(-problem.beta <= (u <= problem.beta))
    ocp.subject_to(ocp.T >= 0)
    ocp.add_objective(ocp.T)
    ocp.set_initial(x, guess["z"].T)
    ocp.set_initial(u, guess["u"][:-1])
    ocp.solver("ipopt", {"print_time": False, "expand": True, "ipopt": _ipopt_options()})
    ocp.method(MultipleShooting(N=N, M=SUBSTEPS, intg="rk", expand=True))
    try:
        sol = ocp.solve()
    except RuntimeError:
        sol = ocp.non_converged_solution
    status = str(sol.stats.get("return_status", "unknown"))
    t, u_s = sol.sample(u, grid="control")  # (N+1,): the last value repeats the last interval
    _, z = sol.sample(x, grid="control")
    wall = time.perf_counter() - start
    return _answer(status == "Solve_Succeeded", status, t, u_s, z, "zoh", wall, "rockit")


@functools.lru_cache(maxsize=4)
def _drake_model(params: Any) -> tuple[Any, Callable[[Any], Any]]:
    """The acrobot as a pydrake ``SymbolicVectorSystem`` (from the Hamiltonian in DESIGN.md's
    coordinates) and its ``Ehat`` as a symbolic function of a state."""
    from pydrake.symbolic import Variable, cos
    from pydrake.systems.primitives import SymbolicVectorSystem

    c1, c2, c3, c4, c5, g = (params.c1, params.c2, params.c3, params.c4, params.c5, params.g)

    def ehat(z: Any) -> Any:
        z1, z2, p1, p2 = z
        d11, d12, d22 = c1 + c2 + 2 * c3 * cos(z2), c2 + c3 * cos(z2), c2
        kinetic = 0.5 * (d22 * p1 * p1 - 2 * d12 * p1 * p2 + d11 * p2 * p2) / (d11 * d22 - d12**2)
        return kinetic + c4 * g * cos(z1) + c5 * g * cos(z1 + z2) - (c4 + c5) * g

    z = [Variable(f"z{i + 1}") for i in range(4)]
    u = Variable("u")
    H = ehat(z)
    zdot = [
        H.Differentiate(z[2]),
        H.Differentiate(z[3]),
        -H.Differentiate(z[0]),
        -H.Differentiate(z[1]) + u,
    ]
    system = SymbolicVectorSystem(state=z, input=[u], dynamics=zdot)
    return system, ehat


def drake_model_error(problem: ao.Problem, n: int = 20) -> float:
    """``max |f_drake - f|`` over random states and torques: the peer solves the same model."""
    system, _ = _drake_model(problem.model.params)
    context = system.CreateDefaultContext()
    rng = np.random.default_rng(0)
    err = 0.0
    for _ in range(n):
        z, u = rng.uniform(-3, 3, 4), rng.uniform(-problem.beta, problem.beta)
        context.SetContinuousState(z)
        system.get_input_port(0).FixValue(context, [u])
        zdot = system.EvalTimeDerivatives(context).CopyToVector()
        err = max(err, float(np.max(np.abs(zdot - problem.model.f(z, u)))))
    return err


def _drake_solver() -> tuple[Any, Any, str]:
    from pydrake.solvers import IpoptSolver, SnoptSolver, SolverOptions

    options = SolverOptions()
    if SnoptSolver().available() and SnoptSolver().enabled():
        options.SetOption(SnoptSolver.id(), "Time limit", MAX_WALL)
        return SnoptSolver(), options, "SNOPT"
    for key, value in _ipopt_options().items():
        options.SetOption(IpoptSolver.id(), key, value)
    return IpoptSolver(), options, "IPOPT"


def peer_drake(problem: ao.Problem, guess: dict[str, Any]) -> dict[str, Any]:
    """pydrake ``DirectCollocation``: minimum time, first-order-hold input."""
    from pydrake.planning import DirectCollocation
    from pydrake.trajectories import PiecewisePolynomial

    start = time.perf_counter()
    system, ehat = _drake_model(problem.model.params)
    dircol = DirectCollocation(system, system.CreateDefaultContext(), N + 1, *DT_BOUNDS)
    prog = dircol.prog()
    dircol.AddEqualTimeIntervalsConstraints()
    u = dircol.input()[0]
    dircol.AddConstraintToAllKnotPoints(u <= problem.beta)
    dircol.AddConstraintToAllKnotPoints(-u <= problem.beta)
    prog.AddBoundingBoxConstraint(problem.z0, problem.z0, dircol.initial_state())
    prog.AddConstraint(ehat(dircol.final_state()) + problem.eps == 0)
    dircol.AddFinalCost(dircol.time())
    u_guess = PiecewisePolynomial.FirstOrderHold(guess["t"], guess["u"][None, :])
    z_guess = PiecewisePolynomial.FirstOrderHold(guess["t"], guess["z"].T)
    dircol.SetInitialTrajectory(u_guess, z_guess)
    solver, options, solver_name = _drake_solver()
    result = solver.Solve(prog, None, options)
    t = dircol.GetSampleTimes(result)
    u_s = dircol.GetInputSamples(result)[0]
    z = dircol.GetStateSamples(result).T
    wall = time.perf_counter() - start
    status = str(result.get_solution_result()).split(".")[-1]
    source = f"Drake DirectCollocation ({solver_name})"
    return _answer(result.is_success(), status, t, u_s, z, "foh", wall, source)


def peer_acrobot_ocp(problem: ao.Problem, traj: Any) -> tuple[dict[str, Any], Any]:
    """This toolkit's direct solver (its own warm start from the feedback law) and its result."""
    start = time.perf_counter()
    r = ao.solve_min_time(problem, traj, N=N)
    wall = time.perf_counter() - start
    u = np.append(r.u, np.nan)
    answer = _answer(r.success, r.status, r.t_nodes, u, r.z_nodes, "zoh", wall, "acrobot_ocp")
    return answer, r


#: name -> (module that must be importable, pip package, solve function)
PEERS: dict[str, tuple[str | None, str, Callable[..., dict[str, Any]]]] = {
    "opti": (None, "casadi", peer_opti),
    "rockit": ("rockit", "rockit-meco", peer_rockit),
    "drake": ("pydrake", "drake", peer_drake),
}


def _available(module: str | None) -> bool:
    return module is None or importlib.util.find_spec(module) is not None


# --------------------------------------------------------------------------------- referee
def referee(problem: ao.Problem, answer: dict[str, Any], optimum: Any, folder: Path) -> Any:
    """Write the answer as a control file on its own grid, read it back, re-simulate it;
    ``None`` for an answer that is no control."""
    if answer["control"] is None:
        return None
    path = export_control(answer["control"], folder / f"{problem.name}_{answer['name']}.npz")
    return verify_control(problem, load_control(path), optimum=optimum)


def _verified(r: dict[str, Any]) -> bool:
    return r["v"] is not None and r["v"].verified


def _miss(r: dict[str, Any]) -> float:
    return r["v"].miss if r["v"] is not None else float("nan")


def _row(r: dict[str, Any]) -> list[Any]:
    a, v, problem = r["a"], r["v"], r["problem"]
    if v is None:
        why = f"tf = {a['tf']:.3g} s" if a["tf"] <= 0.0 else a["invalid"]
        verdict = f"no (not a control: {why})"
    else:
        verdict = "yes" if v.verified else f"no ({v.status})"
    return [
        problem.name,
        r["peer"],
        r["start"],
        f"{'yes' if a['ok'] else 'no'} ({a['status']})",
        verdict,
        f"{a['tf']:.6f}",
        f"{v.tf_verified:.6f}" if _verified(r) else "-",
        f"{_miss(r):+.3g}",
        f"{v.gap_percent:+.3f}" if _verified(r) else "-",
        f"{a['wall']:.2f}",
        f"{r['opt'].tf:.6f}",
    ]


HEADERS = [
    "case",
    "peer",
    "start",
    "reported ok",
    "verified ok",
    "reported tf (s)",
    "verified tf (s)",
    "S(z(tf)) (J)",
    "gap to optimum %",
    "wall (s)",
    "optimum tf (s)",
]


def _summary(records: list[dict[str, Any]]) -> list[list[Any]]:
    """Per peer and start: counts, false claims, median miss, gap and wall time."""
    rows = []
    keys = list(dict.fromkeys((r["peer"], r["start"]) for r in records))
    for peer, start in keys:
        rs = [r for r in records if r["peer"] == peer and r["start"] == start]
        gaps = [r["v"].gap_percent for r in rs if _verified(r)]
        false = sum(r["a"]["ok"] and not _verified(r) for r in rs)
        misses = [abs(_miss(r)) for r in rs if r["v"] is not None]
        below = sum(r["a"]["ok"] and r["a"]["tf"] < r["opt"].tf - 1e-9 for r in rs)
        rows.append(
            [
                peer,
                start,
                len(rs),
                sum(r["a"]["ok"] for r in rs),
                sum(_verified(r) for r in rs),
                false,
                below,
                f"{statistics.median(misses):.3g}" if misses else "-",
                f"{statistics.median(gaps):.3f}" if gaps else "-",
                f"{statistics.median(r['a']['wall'] for r in rs):.2f}",
            ]
        )
    return rows


SUMMARY_HEADERS = [
    "peer",
    "start",
    "runs",
    "reported ok",
    "verified ok",
    "reported ok, not verified",
    "reported tf below the optimum",
    "median |S(z(tf))| (J)",
    "median gap % (verified)",
    "median wall (s)",
]


def _run_case(problem: ao.Problem, peers: list[str], folder: Path) -> list[dict[str, Any]]:
    traj = ao.simulate(problem, balance=False)
    own, direct = peer_acrobot_ocp(problem, traj)
    optimum = ao.refine(problem, direct, feedback=traj)
    own["name"] = "acrobot_ocp_warm"
    runs = [("acrobot_ocp", "warm", own)]
    for name in peers:
        for start in STARTS:
            answer = PEERS[name][2](problem, start_guess(problem, traj, start))
            answer["name"] = f"{name}_{start}"
            runs.append((name, start, answer))
    records = []
    for name, start, answer in runs:
        v = referee(problem, answer, optimum, folder)
        r = {"peer": name, "start": start, "a": answer, "v": v, "opt": optimum, "problem": problem}
        records.append(r)
        verdict = v.status if v is not None else f"invalid ({answer['invalid']})"
        tf_v = f", verified tf {v.tf_verified:.6f}" if _verified(r) else ""
        print(
            f"{problem.name} {name} {start}: reported {answer['ok']} ({answer['status']}) tf "
            f"{answer['tf']:.6f}, {answer['wall']:.1f} s; {verdict}{tf_v}, S(z(tf)) = "
            f"{_miss(r):+.3g} J (load {os.getloadavg()[0]:.2f})",
            file=sys.stderr,
            flush=True,
        )
    return records


def _table(rows: list[list[Any]], headers: list[str]) -> str:
    """Markdown, the cells as formatted here (no re-parsing of numbers)."""
    return tabulate(rows, headers=headers, tablefmt="github", disable_numparse=True)


#: Set by the SIGTERM handler; the run stops before its next case.
_STOP = {"requested": False}


def _stop(signum: int, frame: Any) -> None:
    # Only a flag: an exception raised inside a solver's C code could be swallowed as a
    # failed solve.
    _STOP["requested"] = True


def main(quick: bool = False) -> str:
    problems = ao.load_suite("table1.toml")
    if not quick:
        problems += ao.load_suite("random20.toml")
    peers = [name for name, (module, _, _) in PEERS.items() if _available(module)]
    missing = [(name, pkg) for name, (module, pkg, _) in PEERS.items() if not _available(module)]
    notes = []
    if "drake" in peers:
        _, _, solver_name = _drake_solver()
        err = drake_model_error(problems[0])
        notes.append(f"Drake: {solver_name}; its symbolic model matches `model.f` to {err:.1e}.")
    records: list[dict[str, Any]] = []
    start = time.perf_counter()
    done = 0
    # A run stopped by SIGTERM (``timeout``) still prints the table of the cases it finished.
    previous = signal.signal(signal.SIGTERM, _stop)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for problem in problems:
                if _STOP["requested"]:
                    notes.append(f"**Cut short by SIGTERM after {done} of {len(problems)} cases.**")
                    break
                records += _run_case(problem, peers, Path(tmp))
                done += 1
    finally:
        signal.signal(signal.SIGTERM, previous)
    elapsed = time.perf_counter() - start
    rows = [_row(r) for r in records]
    for name, pkg in missing:
        rows.append(
            ["-", name, "-", f"skipped: {pkg} not installed (pip install '.[peers]')"]
            + ["-"] * (len(HEADERS) - 4)
        )
    lines = [
        f"# Peers on the minimum-time swing-up, N = {N}, refereed by verify_control",
        "",
        machine_header(),
        "",
        f"{done} cases, paper's model, beta = 4 N m, eps = 0.1 J; each peer once per "
        f"case and start (IPOPT: tol {TOL:g}, max_iter {MAX_ITER}, max_wall_time {MAX_WALL:g} "
        f"s; SNOPT: time limit {MAX_WALL:g} s); wall time = building the transcription + "
        "solving. Verified: the reported control re-simulated from z0 (DOP853, rtol = atol = "
        "1e-12) reaches S = 0 by the reported tf (+1e-9 s) within |u| <= beta (1 + 1e-6); "
        "verified tf = the first arrival. S(z(tf)) < 0: below the surface at the reported tf.",
        *notes,
        f"Total {elapsed:.0f} s.",
        "",
        _table(rows, HEADERS),
        "",
        _table(_summary(records), SUMMARY_HEADERS),
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Table I only")
    print(main(quick=parser.parse_args().quick))
