"""Evaluations per second of the model functions ``f`` and ``jac_f`` per back end.

For one state (the call an ODE right-hand side or a shooting step makes) and for a batch of
10^5 states (post-processing a trajectory, a sweep), the NumPy callables are the baseline;
against them run the scalar ``math`` back end (what the simulator uses for single states),
the public :meth:`Acrobot.f` (validation plus the ``math`` back end), CasADi SX
``Function`` calls and the same functions compiled to C, with the numbers folded in and with
the parameter vector as a run-time input (what the solvers' compiled integrators use: one
library for every model). Batches go to CasADi through
``Function.map(n)`` built once outside the timing. Every candidate returns a NumPy array
(``DM.full()`` included in the time), so the numbers are what a caller gets.

Run ``python benchmarks/bench_model.py`` (1-4 min, depending on the load of the machine) or
``--quick`` (about 15 s).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from acrobot_ocp.codegen import compile_functions
from acrobot_ocp.dynamics import make_acrobot
from benchmarks._harness import machine_header, markdown_table

BATCH = 100_000


def _median_cpu(fn: Callable[[], Any], *, repeat: int, number: int) -> float:
    """Median over ``repeat`` runs of the process CPU time of ``number`` calls, per call.

    CPU time, not wall time: the machine is shared and other jobs stretch the wall clock
    (measured 3-6x under load) but not the CPU time of this single-threaded process.
    """
    times = []
    for _ in range(repeat):
        start = time.process_time()
        for _ in range(number):
            fn()
        times.append((time.process_time() - start) / number)
    return statistics.median(times)


def _timed(fn: Callable[[], Any], *, min_run: float, repeat: int) -> float:
    """Median seconds per call, with ``number`` calls per repeat chosen to last ``min_run``."""
    fn()  # warm up (first-call allocations, lazy initialisation)
    number = 1
    while True:
        start = time.process_time()
        for _ in range(number):
            fn()
        if time.process_time() - start >= min_run or number >= 1_000_000:
            break
        number *= 4
    return _median_cpu(fn, repeat=repeat, number=number)


def _rows(
    candidates: dict[str, Callable[[], Any]], states: int, func: str, **timing: Any
) -> list[list[Any]]:
    times = {name: _timed(fn, **timing) for name, fn in candidates.items()}
    base = times["NumPy"]
    return [[func, states, name, t * 1e6, states / t, base / t] for name, t in times.items()]


def main(quick: bool = False) -> str:
    """Time the back ends and return the Markdown table (with a machine header).

    Parameters
    ----------
    quick : bool
        Shorter runs (fewer repeats) for a smoke test; the batch size stays 10^5.
    """
    timing = {"min_run": 0.01, "repeat": 3} if quick else {"min_run": 0.2, "repeat": 7}
    acro = make_acrobot()
    funcs = acro.functions
    rng = np.random.default_rng(0)
    batch = np.column_stack(
        [rng.uniform(-np.pi, np.pi, (BATCH, 2)), rng.uniform(-5.0, 5.0, (BATCH, 2))]
    )
    z = batch[0].copy()
    z_row = batch[:1].copy()
    batch_t = np.ascontiguousarray(batch.T)
    batch_dm = ca.DM(batch_t)

    with tempfile.TemporaryDirectory() as cache:
        start = time.perf_counter()
        compiled = compile_functions(
            {k: funcs.casadi[k] for k in ("f", "jac_f")}, directory=Path(cache), tag="bench"
        )
        build = time.perf_counter() - start
        parametric = compile_functions(
            {k: funcs.parametric[k] for k in ("f", "jac_f")}, directory=Path(cache), tag="bench_p"
        )
        p = ca.DM(funcs.p)
        rows: list[list[Any]] = []
        for func in ("f", "jac_f"):
            sx = funcs.casadi[func]
            single: dict[str, Callable[[], Any]] = {
                "NumPy": lambda func=func: funcs.numpy[func](z_row),
                "math": lambda func=func: funcs.math[func](z),
                f"Acrobot.{func} (math)": (lambda: acro.f(z))
                if func == "f"
                else (lambda: acro.jac_f(z)),
                "CasADi SX": lambda sx=sx: sx(z).full(),
            }
            sx_map = sx.map(BATCH)
            many: dict[str, Callable[[], Any]] = {
                "NumPy": lambda func=func: funcs.numpy[func](batch),
                "CasADi SX": lambda m=sx_map: m(batch_t).full(),
                # Without the NumPy <-> DM copies, which dominate the batch calls.
                "CasADi SX (DM in/out)": lambda m=sx_map: m(batch_dm),
            }
            if compiled is not None:
                cc = compiled[func]
                single["compiled C"] = lambda cc=cc: cc(z).full()
                cc_map = cc.map(BATCH)
                many["compiled C"] = lambda m=cc_map: m(batch_t).full()
                many["compiled C (DM in/out)"] = lambda m=cc_map: m(batch_dm)
            if parametric is not None:
                cp = parametric[func]
                single["compiled C, p input"] = lambda cp=cp: cp(z, p).full()
                # p is the same for every state: a non-repeated input of the map.
                cp_map = cp.map("map_p", "serial", BATCH, [1], [])
                many["compiled C, p input"] = lambda m=cp_map: m(batch_t, p).full()
                many["compiled C, p input (DM in/out)"] = lambda m=cp_map: m(batch_dm, p)
            rows += _rows(single, 1, func, **timing)
            rows += _rows(many, BATCH, func, **timing)

    table = markdown_table(
        rows,
        ["function", "states", "back end", "µs per call", "states / s", "speed-up vs NumPy"],
        floatfmt=("", "", "", ".3g", ".3g", ".2f"),
    )
    note = (
        f"C build of f and jac_f: {build:.2f} s (cold cache)"
        if compiled is not None
        else "compiled C: no compiler, skipped"
    )
    mode = "quick" if quick else "full"
    return (
        f"{machine_header()}\n\nbench_model ({mode}; process CPU time, medians of "
        f"{timing['repeat']} repeats; "
        f"{note})\n\n{table}"
    )


if __name__ == "__main__":
    cli = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cli.add_argument("--quick", action="store_true", help="short runs (under ~20 s)")
    print(main(quick=cli.parse_args().quick))
