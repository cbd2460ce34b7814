"""Run every benchmark of the project and write one Markdown document.

Each ``benchmarks/bench_*.py`` module defines ``main(quick: bool = False) -> str`` returning
its Markdown table (medians of repeats, ratios against the baseline it defines). This runner
calls each one in a fresh Python process (so that caches warmed by one benchmark do not flatter
the next, and a crash stays a row of the report), then prints a single document: the machine
header once, and per benchmark its title, table and wall time. The README quotes it.

The peer benchmark (``bench_peers``: rockit, Drake, the textbook ``Opti``, each refereed by
``verify_control``) needs the optional packages (``pip install ".[peers]"``) and minutes, so it
is not part of the default run: ``--peers`` runs it alone (``--only bench_peers`` too).

Usage::

    python -m benchmarks [--quick] [--out FILE] [--only NAME ...]
    python -m benchmarks --peers [--quick]
    python benchmarks/run.py --quick
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks._harness import machine_header  # noqa: E402

__all__ = ["discover", "main", "run_all", "run_one"]

_CHILD = (
    "import sys; sys.path.insert(0, {root!r}); import importlib; "
    "m = importlib.import_module('benchmarks.{name}'); "
    "sys.stdout.write(m.main(quick={quick!r}))"
)


#: Benchmarks left out of the default run (optional packages, long): run them by name.
OPTIONAL = ("bench_peers",)


def discover(*, optional: bool = True) -> list[str]:
    """Module names of the benchmarks (``bench_*.py`` in this folder), sorted; without the
    :data:`OPTIONAL` ones when ``optional`` is false."""
    names = sorted(p.stem for p in (ROOT / "benchmarks").glob("bench_*.py"))
    return names if optional else [n for n in names if n not in OPTIONAL]


def _title(name: str) -> str:
    """First line of the module docstring, read without importing the module."""
    import ast

    path = ROOT / "benchmarks" / f"{name}.py"
    doc = ast.get_docstring(ast.parse(path.read_text())) or name
    return doc.strip().splitlines()[0].rstrip(".")


def run_one(name: str, *, quick: bool = False, timeout: float | None = None) -> tuple[str, float]:
    """Run one benchmark's ``main(quick=...)`` in a fresh process.

    Returns ``(markdown, seconds)``; a failure (non-zero exit, timeout) is returned as a short
    Markdown note with the last lines of its stderr, not raised.
    """
    code = _CHILD.format(root=str(ROOT), name=name, quick=quick)
    start = time.perf_counter()
    try:
        proc = subprocess.run(
            [sys.executable, "-c", code],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return f"**failed**: timed out after {timeout:.0f} s", time.perf_counter() - start
    elapsed = time.perf_counter() - start
    if proc.returncode != 0:
        tail = "\n".join(proc.stderr.strip().splitlines()[-5:])
        return f"**failed** (exit {proc.returncode}):\n\n```\n{tail}\n```", elapsed
    # Each benchmark may print its own machine line; the document has it once, at the top.
    lines = [ln for ln in proc.stdout.strip().splitlines() if not ln.startswith("Machine:")]
    return "\n".join(lines).strip(), elapsed


def run_all(
    *, quick: bool = False, only: Sequence[str] | None = None, timeout: float | None = None
) -> str:
    """Run the benchmarks (all but :data:`OPTIONAL`, or those named in ``only``) and return the
    Markdown document."""
    names = discover()
    if not only:
        names = discover(optional=False)
    else:
        wanted = [n if n.startswith("bench_") else f"bench_{n}" for n in only]
        unknown = sorted(set(wanted) - set(names))
        if unknown:
            raise ValueError(f"unknown benchmark(s) {unknown}; available: {names}")
        names = [n for n in names if n in wanted]
    mode = "quick" if quick else "full"
    parts = [
        f"# acrobot_ocp benchmarks ({mode} run)",
        "",
        machine_header(),
        "",
        f"Started {time.strftime('%Y-%m-%d %H:%M:%S %Z')}; each benchmark in a fresh process; "
        "times are medians of repeats, ratios against each benchmark's own baseline run in the "
        "same process.",
    ]
    for name in names:
        print(f"running {name} ({mode}) ...", file=sys.stderr, flush=True)
        body, seconds = run_one(name, quick=quick, timeout=timeout)
        parts += ["", f"## {name}: {_title(name)}", "", body, "", f"_{name}: {seconds:.1f} s_"]
    return "\n".join(parts) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks", description="Run every benchmark; print one Markdown report."
    )
    parser.add_argument("--quick", action="store_true", help="small versions (smoke test)")
    parser.add_argument("--out", metavar="FILE", help="also write the report to FILE")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="run only these benchmarks")
    parser.add_argument("--timeout", type=float, default=None, help="seconds allowed per benchmark")
    parser.add_argument(
        "--peers",
        action="store_true",
        help="run the peer benchmark (bench_peers: rockit, Drake, Opti; pip install '.[peers]')",
    )
    args = parser.parse_args(argv)
    only = [*(args.only or []), *(["bench_peers"] if args.peers else [])]
    try:
        text = run_all(quick=args.quick, only=only or None, timeout=args.timeout)
    except ValueError as exc:
        print(f"benchmarks: error: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(text)
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
