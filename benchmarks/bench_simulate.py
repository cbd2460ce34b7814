"""CPU/wall time of the event-exact energy-law simulation: generated scalar vs NumPy rhs.

Two workloads, each with the right-hand side evaluated by the generated scalar ``math``
functions (what :func:`acrobot_ocp.simulate.simulate` uses by default) and by the vectorised
NumPy function on a ``(1, 4)`` batch (``model.functions.numpy["f"]``, the baseline):

* one Table I energy-phase simulation (case 1, rtol = atol = 1e-12), median of repeats;
* 1000 random starts below the surface (``--quick``: 50), angles uniform, momenta N(0, 1),
  fixed seed; every run must reach the surface.

Reported: time per simulation, switches located per second and the speed-up of the scalar
back end over the baseline. CPU time of this process (``time.process_time``), since the
machine is shared and the wall clock is stretched by other jobs; wall time is shown as well.

Run ``python benchmarks/bench_simulate.py`` (a few minutes) or ``--quick`` (~20 s).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from acrobot_ocp.problem import load_problem
from acrobot_ocp.simulate import simulate
from benchmarks._harness import machine_header, markdown_table

BACKENDS = {"NumPy (1,4) batch": "numpy", "generated scalar (math)": "scalar"}


def _starts(problem: Any, n: int, seed: int = 2026) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = []
    while len(out) < n:
        z = np.concatenate([rng.uniform(-np.pi, np.pi, 2), rng.normal(0.0, 1.0, 2)])
        if problem.model.S(z, problem.eps) < 0.0:
            out.append(z)
    return out


def _time(fn: Any) -> tuple[float, float, Any]:
    w0, c0 = time.perf_counter(), time.process_time()
    result = fn()
    return time.process_time() - c0, time.perf_counter() - w0, result


def main(quick: bool = False) -> str:
    """Run both workloads and return the Markdown table (with a machine header)."""
    problem = load_problem("table1_case1.toml")
    simulate(problem)  # warm up: the model's generated functions, the CasADi gradient of s
    repeat = 3 if quick else 7
    n_random = 50 if quick else 1000
    starts = _starts(problem, n_random)
    rows: list[list[Any]] = []

    single: dict[str, tuple[float, float, int]] = {}
    for label, rhs in BACKENDS.items():
        cpu, wall, sw = [], [], 0
        for _ in range(repeat):
            c, w, tr = _time(lambda rhs=rhs: simulate(problem, rhs=rhs))
            assert tr.reason == "reached_surface"
            cpu.append(c)
            wall.append(w)
            sw = tr.n_switches
        single[label] = (statistics.median(cpu), statistics.median(wall), sw)
    base = single["NumPy (1,4) batch"][0]
    for label, (c, w, sw) in single.items():
        rows.append(["Table I case 1, energy phase", 1, label, c, w, sw / c, base / c])

    many: dict[str, tuple[float, float, int]] = {}
    for label, rhs in BACKENDS.items():

        def run_all(rhs: str = rhs) -> int:
            total = 0
            for z0 in starts:
                tr = simulate(problem.replace(z0=z0, name="random"), rhs=rhs)
                if tr.reason != "reached_surface":
                    raise RuntimeError(f"random start {z0.tolist()} failed: {tr.message}")
                total += tr.n_switches
            return total

        c, w, total = _time(run_all)
        many[label] = (c, w, total)
    base = many["NumPy (1,4) batch"][0]
    for label, (c, w, total) in many.items():
        rows.append(
            [
                f"{n_random} random starts",
                n_random,
                label,
                c / n_random,
                w / n_random,
                total / c,
                base / c,
            ]
        )
    table = markdown_table(
        rows,
        headers=[
            "workload",
            "simulations",
            "right-hand side",
            "CPU s / simulation",
            "wall s / simulation",
            "switches located / CPU s",
            "speed-up vs NumPy",
        ],
    )
    total_sw = many["generated scalar (math)"][2]
    note = (
        f"DOP853, rtol = atol = 1e-12, events by root finding; {total_sw} switches in the "
        f"{n_random} random runs; single run: median of {repeat}."
    )
    return f"{machine_header()}\n\n{note}\n\n{table}\n"


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="50 random starts, 3 repeats")
    print(main(quick=parser.parse_args().quick))
