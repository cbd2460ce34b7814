"""Sweep throughput (points per minute) serial vs processes (vs Dask), and a 400-point map.

Two measurements, both through :func:`acrobot_ocp.sweep.run_sweep` exactly as a user runs it
(CSV appends, progress off, worker start-up included: that is what a sweep costs):

1. throughput on a feedback-only grid (the energy law simulated per point) with the
   ``serial`` back end as the baseline, ``processes`` with all cores and, when installed,
   ``dask`` on a ``LocalCluster``; and the same for the full per-point work
   (``compare_case(problem).summary()``: feedback, direct, optimal, PMP) on a smaller grid --
   there the ``serial`` back end's points run their search in forked processes (see
   :func:`acrobot_ocp.optimal.refine`), the other back ends' workers search serially;
2. the wall time of a 400-point feedback-vs-optimal map (20 x 20 grid of ``(z1, z3)`` around
   the hanging position, ``processes`` back end, all cores).

Run ``python benchmarks/bench_sweep.py`` (about 40 minutes on two cores: the 400-point map
dominates, at ~10 CPU s per point for the whole chain) or ``--quick`` (4 map points, about a
minute and a half).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from acrobot_ocp.sweep import run_sweep, sweep_spec_from_dict
from benchmarks._harness import machine_header, markdown_table


def _grid_spec(name: str, evaluate: str, n1: int, n3: int) -> dict:
    return {
        "name": name,
        "model": "banavar_mahindrakar",
        "eps": 0.1,
        "beta": 4.0,
        "z0": ["pi", 0.0, 0.0, 0.5],
        "evaluate": evaluate,
        "grid": {
            "z1": {"start": "pi - 0.5", "stop": "pi + 0.5", "num": n1},
            "z3": {"start": -1.0, "stop": 1.0, "num": n3},
        },
    }


def _cpu() -> float:
    """CPU seconds of this process and of its reaped children (pool workers, Dask workers)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _time_sweep(table: dict, backend: str, workers: int) -> tuple[float, float, int, int]:
    """One complete sweep into a fresh folder: (wall s, CPU s, points, failed points).

    The CPU time counts the workers too (they are reaped when the pool or cluster closes), so
    it does not depend on how busy the machine is, unlike the wall time.
    """
    spec = sweep_spec_from_dict(table)
    with tempfile.TemporaryDirectory() as tmp:
        cpu0 = _cpu()
        start = time.perf_counter()
        res = run_sweep(spec, tmp, backend=backend, workers=workers, progress=False)
        elapsed = time.perf_counter() - start
        cpu = _cpu() - cpu0
    if res.status != "complete":
        raise RuntimeError(f"{backend}: {res.message}")
    failed = sum(1 for r in res.records if r.get("status") in ("error",))
    return elapsed, cpu, len(res.records), failed


def _throughput_rows(work: dict[str, dict], repeat: dict[str, int], workers: int) -> list[list]:
    """One row per (per-point work, backend); serial is each work's baseline.

    Dask runs last: its client leaves threads in this process, after which a process pool
    can no longer fork (see ``acrobot_ocp.sweep.backends._process_context``) and would be measured
    with spawned workers that rebuild the model, unlike a fresh ``acrobot-ocp sweep``.
    """
    backends = ["serial", "processes"]
    if importlib.util.find_spec("distributed") is not None:
        backends.append("dask")
    times: dict[tuple[str, str], tuple[float, float, int, int]] = {}
    for backend in backends:
        for label, table in work.items():
            w = 1 if backend == "serial" else workers
            runs = [_time_sweep(table, backend, w) for _ in range(repeat[label])]
            t = statistics.median(r[0] for r in runs)
            cpu = statistics.median(r[1] for r in runs)
            times[label, backend] = (t, cpu, runs[0][2], runs[0][3])
    rows = []
    for label in work:
        base = times[label, "serial"][0]
        for backend in backends:
            t, cpu, n, failed = times[label, backend]
            w = 1 if backend == "serial" else workers
            rows.append([label, backend, n, w, t, 60.0 * n / t, base / t, cpu / n, failed])
    return rows


def main(quick: bool = False) -> str:
    """Time the sweeps and return the Markdown tables (with a machine header).

    Parameters
    ----------
    quick : bool
        Far fewer points and one repeat (smoke test; numbers are rougher).
    """
    workers = os.cpu_count() or 1
    load0 = os.getloadavg()[0]
    repeat = 1 if quick else 3
    n_fb = (3, 4) if quick else (6, 8)  # 12 or 48 points
    # The whole chain costs ~10 CPU s per point: few points, one repeat.
    n_cmp = (1, 2) if quick else (2, 3)  # 2 or 6 points
    work = {
        "feedback": _grid_spec("fb", "feedback", *n_fb),
        "compare": _grid_spec("cmp", "compare", *n_cmp),
    }
    reps = {"feedback": repeat, "compare": 1}
    # The map first, in a process with no Dask threads yet (as a fresh CLI run would).
    n = 2 if quick else 20
    elapsed, cpu, points, failed = _time_sweep(
        _grid_spec("map400", "compare", n, n), "processes", workers
    )
    map_rows = [
        [f"{n} x {n} (z1, z3) map", points, workers, elapsed, 60 * points / elapsed,
         cpu / points, failed]
    ]  # fmt: skip
    rows = _throughput_rows(work, reps, workers)
    headers = [
        "per-point work",
        "backend",
        "points",
        "workers",
        "wall time (s, median)",
        "points/min",
        "speed-up vs serial",
        "CPU s/point (incl. workers)",
        "errors",
    ]
    load = os.getloadavg()[0]
    parts = [
        machine_header(),
        "",
        f"Sweep throughput ({'quick' if quick else 'full'} run, {repeat} repeat(s); worker "
        f"start-up included; load average {load0:.2f} before, {load:.2f} after: the wall-time "
        "speed-up of the parallel back ends is bounded by the cores other jobs leave free, the "
        "CPU time per point is not):",
        "",
        markdown_table(rows, headers, floatfmt=".3g"),
    ]
    parts += [
        "",
        "Feedback-vs-optimal map ("
        + ("quick: 4 points instead of 400" if quick else "400 points")
        + ", processes back end):",
        "",
        markdown_table(
            map_rows,
            ["map", "points", "workers", "wall time (s)", "points/min", "CPU s/point", "errors"],
            floatfmt=".4g",
        ),
    ]
    return "\n".join(parts)


if __name__ == "__main__":
    cli = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cli.add_argument("--quick", action="store_true", help="far fewer points (a few minutes)")
    print(main(quick=cli.parse_args().quick))
