"""Start-up costs of the command line: compiling, new models, the import of the CLI.

Every figure is the wall time of a fresh ``acrobot-ocp`` process (what a user waits for),
as a median over repeats, against a baseline measured in the same run:

* ``compare`` on an empty user cache with the prebuilt cache that an installed wheel carries
  (made here as the wheel's build hook makes it, by ``python -m acrobot_ocp.prebuild``)
  against the same on a warm user cache: what the first run after ``pip install`` pays; and
  the same without a prebuilt cache (an editable install, or a build without a compiler),
  which compiles at run time;
* the prebuild itself, which ``pip install`` runs once;
* ``compare`` on the whole of Table I (the quick start's command), warm, against the one case;
* ``compare`` on a never-seen parameter set (a model file with a new ``m2`` each repeat)
  against the default preset, both on a warm cache: the compiled code takes the parameters as
  an input, so a new model should compile nothing;
* ``acrobot-ocp --help`` against ``python -c "import numpy"``: the cost of starting the CLI;
* ``acrobot-ocp solve`` on a problem file with an input error (a ``z0`` of length 3) against
  the same baseline: a bad file must be answered before the model is built.

Each cache is a private temporary folder (``ACROBOT_OCP_CACHE``, ``ACROBOT_OCP_PREBUILT``),
so the user's cache is neither used nor touched. Run ``python benchmarks/bench_startup.py``
(several minutes: every ``compare`` solves the problem from scratch) or ``--quick`` (one
repeat each).
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._harness import machine_header, markdown_table  # noqa: E402

#: The problem every ``compare`` of the benchmark solves (one case keeps the run in minutes).
PROBLEM = ROOT / "problems" / "table1_case1.toml"
#: The suite of the quick start's ``acrobot-ocp compare``, timed warm.
TABLE1 = ROOT / "problems" / "table1.toml"


def _cli() -> list[str]:
    """The installed ``acrobot-ocp``, else this interpreter on the CLI's ``main`` (its return
    value is the exit status, which the input-error row needs)."""
    exe = shutil.which("acrobot-ocp")
    return [exe] if exe else [sys.executable, "-m", "acrobot_ocp.cli"]


def _run(
    argv: Sequence[str], cache: Path, *, prebuilt: Path | None = None, fails: bool = False
) -> float:
    """Wall time of one fresh process on the user cache ``cache`` and the prebuilt cache
    ``prebuilt`` (none by default); an exit status other than the expected one (zero, or
    non-zero when ``fails``) stops the benchmark with the process's output."""
    env = {
        **os.environ,
        "ACROBOT_OCP_CACHE": str(cache),
        "ACROBOT_OCP_PREBUILT": str(prebuilt or ""),
        "PYTHONPATH": str(ROOT),
    }
    start = time.perf_counter()
    proc = subprocess.run(argv, env=env, capture_output=True, text=True, check=False)
    elapsed = time.perf_counter() - start
    if (proc.returncode != 0) != fails:
        raise RuntimeError(f"{' '.join(argv)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return elapsed


def _new_model_problem(folder: Path, rng: random.Random) -> Path:
    """A copy of :data:`PROBLEM` on a model file with a mass of link 2 never used before."""
    model = (ROOT / "models" / "banavar_mahindrakar.toml").read_text()
    m2 = 2.0 + rng.uniform(-0.2, 0.2)
    lines = [f"m2 = {m2!r}" if line.startswith("m2 ") else line for line in model.splitlines()]
    path = folder / f"model_{m2:.12f}.toml"
    path.write_text("\n".join(lines) + "\n")
    problem = PROBLEM.read_text().replace('model = "banavar_mahindrakar"', f'model = "{path}"')
    out = folder / f"problem_{m2:.12f}.toml"
    out.write_text(problem)
    return out


def _median(times: list[float]) -> float:
    return statistics.median(times)


def main(quick: bool = False) -> str:
    """Run the comparisons and return the Markdown table (with a machine header)."""
    repeat = 1 if quick else 3
    cli = _cli()
    rng = random.Random(20261220)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        warm = tmp_path / "warm_cache"
        compare = [*cli, "compare", str(PROBLEM)]
        prebuilt = tmp_path / "prebuilt"
        prebuild = _run([sys.executable, "-m", "acrobot_ocp.prebuild", str(prebuilt)], prebuilt)
        _run(compare, warm)  # fills the warm cache
        first = [_run(compare, tmp_path / f"first_{k}", prebuilt=prebuilt) for k in range(repeat)]
        cold = [_run(compare, tmp_path / f"empty_{k}") for k in range(repeat)]
        warm_times = [_run(compare, warm) for _ in range(repeat)]
        w = _median(warm_times)
        rows.append(["compare, empty cache, prebuilt", _median(first), "compare, warm cache"])
        rows[-1] += [w, _median(first) / w]
        rows.append(["compare, empty cache, no prebuilt", _median(cold), "compare, warm cache"])
        rows[-1] += [w, _median(cold) / w]
        rows.append(["prebuild (once, at pip install)", prebuild, "compare, warm cache"])
        rows[-1] += [w, prebuild / w]

        table1 = [_run([*cli, "compare", str(TABLE1)], warm) for _ in range(repeat)]
        rows.append(["compare table1.toml (3 cases), warm", _median(table1)])
        rows[-1] += [f"compare {PROBLEM.name}, warm", w, _median(table1) / w]

        new = [
            _run([*cli, "compare", str(_new_model_problem(tmp_path, rng))], warm)
            for _ in range(repeat)
        ]
        rows.append(["compare, never-seen parameters", _median(new), "compare, default preset"])
        rows[-1] += [_median(warm_times), _median(new) / _median(warm_times)]

        helps = [_run([*cli, "--help"], warm) for _ in range(2 * repeat + 1)]
        numpy = [_run([sys.executable, "-c", "import numpy"], warm) for _ in range(2 * repeat + 1)]
        rows.append(["acrobot-ocp --help", _median(helps), 'python -c "import numpy"'])
        rows[-1] += [_median(numpy), _median(helps) / _median(numpy)]

        bad = tmp_path / "bad_z0.toml"
        bad.write_text("z0 = [0.1, 0.2, 0.3]\nbeta = 1.0\n")
        errors = [_run([*cli, "solve", str(bad)], warm, fails=True) for _ in range(2 * repeat + 1)]
        rows.append(["acrobot-ocp solve bad_z0.toml", _median(errors), 'python -c "import numpy"'])
        rows[-1] += [_median(numpy), _median(errors) / _median(numpy)]

    table = markdown_table(
        rows,
        ["figure", "median s", "baseline", "baseline median s", "ratio"],
        floatfmt=".2f",
    )
    mode = "quick" if quick else "full"
    return (
        f"{machine_header()}\n\nbench_startup ({mode}; wall time of fresh processes, medians "
        f"of {repeat} repeats, `compare` on {PROBLEM.name}):\n\n{table}\n"
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="one repeat of each figure")
    args = parser.parse_args()
    print(main(quick=args.quick))
