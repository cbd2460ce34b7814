"""Make the prebuilt cache: everything a default ``compare`` computes once per machine.

``python -m acrobot_ocp.prebuild DIR`` runs the whole comparison (feedback, direct, optimal,
PMP) on one short problem with ``DIR`` as its cache, so ``DIR`` ends up holding the symbolic
derivation, the printed lambdify sources and every compiled C library that the comparison
uses. Those libraries take the model parameters as an input, so they serve every undamped
model and every problem with the default integrator settings, not only this one.

The wheel's build hook (``hatch_build.py``) runs it and installs ``DIR`` as the package's
``_prebuilt`` folder (see :mod:`acrobot_ocp.disk_cache`), so that the first run after
``pip install`` compiles nothing. Running the real pipeline, rather than a list of the
functions to compile, keeps the prebuilt cache complete whenever a stage gains compiled code.
It runs in a process of its own: it points the caches at ``DIR`` before anything is cached
in memory.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = ["main"]

#: The problem the prebuild solves: Table I case 3 (one switch, about 2.4 s of swing-up, the
#: shortest of the paper's cases), which passes through every compiled stage of ``compare``.
PROBLEM = "table1_case3.toml"


def main(argv: Sequence[str] | None = None) -> int:
    """Fill ``DIR`` (the first argument) with the cache of one default comparison.

    Returns
    -------
    int
        0 when libraries were compiled (whatever the comparison's status: their names are
        hashes of their code), 1 when none was or no C compiler is found (the package then
        compiles at run time, as without a prebuild).
    """
    parser = argparse.ArgumentParser(prog="python -m acrobot_ocp.prebuild")
    parser.add_argument("directory", type=Path, help="the folder to fill (created if needed)")
    args = parser.parse_args(argv)
    directory = args.directory.resolve()
    directory.mkdir(parents=True, exist_ok=True)
    os.environ["ACROBOT_OCP_CACHE"] = str(directory)
    os.environ["ACROBOT_OCP_PREBUILT"] = ""  # make everything here, read nothing from elsewhere

    from .codegen import has_compiler

    if not has_compiler():  # the comparison would run uncompiled and leave nothing
        print("prebuild: no C compiler found", file=sys.stderr)
        return 1
    from .compare import compare_case
    from .problem import load_problem

    start = time.perf_counter()
    case = compare_case(load_problem(PROBLEM))
    libraries = _tidy(directory)
    print(
        f"prebuild: {len(libraries)} libraries in {directory} after "
        f"{time.perf_counter() - start:.1f} s; the comparison ended {case.status}",
        file=sys.stderr,
    )
    return 0 if libraries else 1


def _tidy(directory: Path) -> list[Path]:
    """Drop the compile locks and make every entry readable by all (the cache writes its
    pickles owner-only, but an installed package may be shared); returns the libraries."""
    for path in directory.iterdir():
        if path.suffix == ".lock":
            path.unlink()
        elif path.is_file():
            path.chmod(0o755 if path.suffix == ".so" else 0o644)
    return sorted(directory.glob("*.so"))


if __name__ == "__main__":
    sys.exit(main())
