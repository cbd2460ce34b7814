"""``acrobot-ocp sweep``: a grid or random sweep over z0 and beta, resumable."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from .common import Session, add_figure_format, int_at_least, save_figure, use_agg

__all__ = ["add_sweep", "run_sweep"]


def add_sweep(sub: argparse._SubParsersAction) -> None:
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
    p.add_argument(
        "--workers", type=int_at_least(1), metavar="N", help="worker processes (default: all)"
    )
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/<spec name>)")
    p.add_argument("--figures", action="store_true", help="also write the sweep's figures to DIR")
    add_figure_format(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument(
        "--retry-errors",
        action="store_true",
        help="compute again the points whose earlier evaluation raised (rows with status error)",
    )


def _print_summary(result: Any) -> None:
    import numpy as np

    for name in ("gap_percent", "tf_feedback", "tf_optimal"):
        if name in result.header and result.records:
            values = np.asarray(result.column(name), dtype=float)
            ok = values[np.isfinite(values)]
            if ok.size:
                print(
                    f"  {name}: min {ok.min():.6g}, median {np.median(ok):.6g}, "
                    f"max {ok.max():.6g} ({ok.size} points)"
                )


def _figure_kinds(result: Any) -> list[str]:
    """The figures that say something about this sweep: gap vs beta only when beta varies."""
    import numpy as np

    kinds = ["heatmap", "switches"]
    if "beta" in result.header:
        beta = np.asarray(result.column("beta"), dtype=float)
        if np.unique(beta[np.isfinite(beta)]).size > 1:
            kinds.insert(1, "gap_vs_beta")
    return kinds


def _write_figures(result: Any, out: Path, fmt: str) -> None:
    use_agg()
    value = "gap_percent" if "gap_percent" in result.header else "tf_feedback"
    for kind in _figure_kinds(result):
        try:
            fig = result.plot(kind, value=value)
        except ValueError:  # e.g. no two swept state components for a heatmap
            continue
        print(f"  wrote {save_figure(fig, out, kind, fmt)}")


def run_sweep(args: argparse.Namespace, session: Session) -> int:
    import signal

    from ..sweep import load_sweep_spec
    from ..sweep import run_sweep as sweep

    spec = load_sweep_spec(args.spec)
    out = Path(args.out) if args.out else Path("results") / spec.name

    def on_term(signum: int, frame: object) -> None:
        # A kill (or a batch scheduler's SIGTERM) stops the sweep like Ctrl-C: workers are
        # terminated, the table keeps every finished row, the same command resumes.
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        result = sweep(
            spec,
            out,
            backend=args.backend,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=not args.no_progress,
            retry_errors=args.retry_errors,
        )
    except ImportError as exc:
        print(f"acrobot-ocp sweep: error: {exc}", file=sys.stderr)
        return 2
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(f"{spec.name}: {result.status}: {result.message}")
    rate = (
        f" ({60.0 * result.n_computed / result.elapsed:.1f} points/min)"
        if result.n_computed and result.elapsed > 0
        else ""
    )
    print(f"backend {result.backend}, {result.n_computed} point(s) in {result.elapsed:.1f} s{rate}")
    _print_summary(result)
    if args.figures and result.records:
        _write_figures(result, out, args.format)
    if result.n_errors:
        print(
            f"acrobot-ocp sweep: {result.n_errors} point(s) raised (status error in "
            f"{result.path}); --retry-errors computes them again",
            file=sys.stderr,
        )
        return 1
    return 0 if result.status == "complete" else 1
