"""Wall time of the whole time-optimal chain per case, split by stage, and the Table I answers.

Per case: feedback simulation -> direct solve (``N = 100``, warm-started from the feedback)
-> structure detection -> field of extremals -> multi-start switching-time search -> accurate
switching-time solve -> indirect shooting -> second-order check -> doubling check -> PMP
verification. Every stage is timed once per case (the chain is deterministic; the solvers'
CasADi graphs are built on the first case and cached, so the first case carries the
construction cost -- it is reported, not hidden). The baseline is the direct solve of the
same case in the same process: the table gives the refinement's cost as a ratio of it.

Run ``python benchmarks/bench_optimal.py`` (Table I and ``problems/random20.toml``, ~3 min),
``--quick`` (Table I only, ~20 s) or ``--suite long`` (``problems/long_swingups.toml``: weak
torque, horizons of 6.7 to 30 s, solved by multiple shooting; tens of minutes).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from acrobot_ocp import load_problems
from acrobot_ocp.ocp import solve_min_time
from acrobot_ocp.optimal import default_processes, refine
from acrobot_ocp.simulate import simulate
from benchmarks._harness import machine_header, markdown_table

STAGES = (
    "feedback",
    "direct",
    "structure",
    "field",
    "search",
    "switching_time",
    "indirect",
    "second_order",
    "doubling",
    "pmp",
)


def _case(problem, processes):
    t0 = time.perf_counter()
    fb = simulate(problem)
    t_fb = time.perf_counter() - t0
    t0 = time.perf_counter()
    direct = solve_min_time(problem, guess=fb, N=100)
    t_direct = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = refine(problem, direct, feedback=fb, seed=0, processes=processes)
    t_refine = time.perf_counter() - t0
    stages = dict(res.stage_times)
    stages["feedback"] = t_fb
    stages["direct"] = t_direct
    return fb, direct, res, stages, t_fb + t_direct + t_refine, t_refine


def _fmt(times) -> str:
    return "[" + ", ".join(f"{t:.6f}" for t in times) + "]"


SUITES = {"short": ["table1.toml", "random20.toml"], "long": ["long_swingups.toml"]}


def main(quick: bool = False, processes: int | None = None, suite: str = "short") -> str:
    suites = ["table1.toml"] if quick else SUITES[suite]
    timing_rows, answer_rows = [], []
    totals, refines, chain_no_direct = [], [], []
    for suite_file in suites:
        for problem in load_problems([suite_file]):
            fb, direct, res, stages, total, t_refine = _case(problem, processes)
            totals.append(total)
            refines.append(t_refine)
            chain_no_direct.append(total - stages["direct"])
            timing_rows.append(
                [problem.name, total, *(stages.get(s, 0.0) for s in STAGES),
                 t_refine / stages["direct"]]
            )  # fmt: skip
            if suite_file == "table1.toml" or quick:
                pmp = res.pmp.max_residual if res.pmp is not None else float("nan")
                answer_rows.append(
                    [
                        problem.name,
                        f"{fb.tf:.6f}",
                        len(fb.switch_times),
                        _fmt(fb.switch_times),
                        f"{direct.tf:.6f}",
                        f"{res.tf:.10f}",
                        _fmt(res.switch_times),
                        f"{res.gap_percent:.3f}",
                        f"{pmp:.1e}",
                        res.second_order.get("verdict"),
                        "; ".join(f"{o['tf']:.6f} {o['signature']}" for o in res.local_optima),
                        res.status,
                    ]
                )
            else:
                answer_rows.append(
                    [problem.name, f"{fb.tf:.6f}", len(fb.switch_times), "", f"{direct.tf:.6f}",
                     f"{res.tf:.10f}", _fmt(res.switch_times), f"{res.gap_percent:.3f}",
                     f"{res.pmp.max_residual if res.pmp is not None else float('nan'):.1e}",
                     res.second_order.get("verdict"), str(len(res.local_optima)), res.status]
                )  # fmt: skip
    out = [
        "## Time-optimal chain (bench_optimal)",
        "",
        machine_header(),
        f"Search processes: {processes if processes is not None else default_processes()} "
        "(forked; 1 = serial search).",
        "",
        "Wall time per case, s, by stage (one run per case; the first case includes the",
        "construction of the cached CasADi graphs). `refine/direct` is the refinement's time",
        "over the direct solve of the same case.",
        "",
        markdown_table(timing_rows, ["case", "total", *STAGES, "refine/direct"], floatfmt=".2f"),
        "",
        f"Median total per case: {statistics.median(totals):.2f} s; median without the direct "
        f"solve: {statistics.median(chain_no_direct):.2f} s; median refine alone: "
        f"{statistics.median(refines):.2f} s; slowest total {max(totals):.2f} s "
        f"(goal: {'median < 10 s, none over 60 s' if suite == 'long' else 'total < 2 s'}); "
        f"{sum(r[-1] == 'optimal' for r in answer_rows)} of {len(answer_rows)} cases optimal.",
        "",
        markdown_table(
            answer_rows,
            [
                "case",
                "feedback tf",
                "fb switches",
                "fb switch times",
                "direct tf",
                "optimal tf",
                "optimal switch times",
                "gap %",
                "PMP residual",
                "second order",
                "local optima",
                "status",
            ],
            floatfmt=".10g",
        ),
        "",
    ]
    return "\n".join(out)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Table I only")
    parser.add_argument(
        "--suite", choices=sorted(SUITES), default="short",
        help="short: Table I and random20 (default); long: problems/long_swingups.toml",
    )  # fmt: skip
    parser.add_argument(
        "--processes", type=int, help="search processes (default: refine's, the usable CPUs)"
    )
    args = parser.parse_args()
    print(main(quick=args.quick, processes=args.processes, suite=args.suite))
