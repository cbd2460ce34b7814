"""A catalogue of bad input to ``acrobot-ocp``, driven as a user would (subprocesses).

Every entry must end the same way, before any long computing: exit status 2, exactly one
line on stderr that names the flag, file or key at fault, no traceback, within 5 s.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest

#: Seconds of CPU a bad input may take to be reported (the interpreter and the imports
#: included). CPU time, not wall time, so that the limit holds on a loaded machine too (the
#: test machines are shared); the wall-clock bound only catches a run that does real work.
LIMIT = 5.0
WALL_LIMIT = 30.0

GOOD = "table1_case3.toml"
SPEC = str(Path(__file__).resolve().parents[1] / "sweeps" / "gap_map_small.toml")

#: Problem files, by name: their text.
FILES = {
    "neg_beta.toml": 'z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = -1.0\n',
    "zero_eps.toml": 'z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\neps = 0.0\n',
    "huge_eps.toml": 'z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\neps = 1000.0\n',
    "big_delta.toml": 'z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\ndelta = 5.0\n',
    "small_beta.toml": 'z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 0.005\ndelta = 0.01\n',
    "no_z0.toml": "beta = 4.0\n",
    "no_beta.toml": 'z0 = ["pi", 0.0, 0.5, 0.5]\n',
    "short_z0.toml": 'z0 = ["pi", 0.0, 0.5]\nbeta = 4.0\n',
    "nan_z0.toml": 'z0 = ["pi", 0.0, "nan", 0.0]\nbeta = 4.0\n',
    "word_z0.toml": 'z0 = ["pi", 0.0, "fish", 0.0]\nbeta = 4.0\n',
    "code_z0.toml": "z0 = [\"__import__('os')\", 0.0, 0.5, 0.5]\nbeta = 4.0\n",
    "typo_key.toml": 'z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\nbetta = 4.0\n',
    "bad_model.toml": 'model = "no_such_model"\nz0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\n',
    "bad_section.toml": 'z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\n[warp]\nN = 3\n',
    "bad_direct_key.toml": 'z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\n[direct]\nNN = 50\n',
    "direct_not_table.toml": 'z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\ndirect = 3\n',
    "neg_tol.toml": 'z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\n[direct]\ntol = -1\n',
    "frac_N.toml": 'z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\n[direct]\nN = 50.7\n',
    "word_N.toml": 'z0 = ["pi", 0.0, 0.5, 0.5]\nbeta = 4.0\n[direct]\nN = "abc"\n',
    "malformed.toml": "z0 = = [\n",
    "reached.toml": "z0 = [0.0, 0.0, 0.0, 0.0]\nbeta = 4.0\n",
    "suite_numbers.toml": "cases = [1, 2]\n",
    "suite_missing.toml": 'cases = ["no_such_case.toml"]\n',
    "suite_empty.toml": 'name = "nothing"\n',
    "suite_bad_case.toml": 'cases = ["table1_case3.toml", "typo_key.toml"]\n',
    "model_malformed.toml": "m1 = = 1\n",
}


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A folder with the problem files, a plain file, a folder, and the repository's cases."""
    root = tmp_path_factory.mktemp("errors")
    for name, text in FILES.items():
        (root / name).write_text(text)
    problems = Path(__file__).resolve().parents[1] / "problems"
    (root / GOOD).write_text((problems / GOOD).read_text())
    (root / "plain.txt").write_text("not a folder\n")
    (root / "folder").mkdir()
    (root / "folder.toml").mkdir()
    return root


#: (id, argv, text the one stderr line must contain). ``{w}`` is the work folder.
CATALOGUE = [
    # flags
    ("seed-negative", ["compare", GOOD, "--seed", "-1"], "--seed"),
    ("seed-word", ["compare", GOOD, "--seed", "x"], "--seed"),
    ("N-one", ["compare", GOOD, "--N", "1"], "--N"),
    ("N-fraction", ["solve", GOOD, "--N", "50.7"], "--N"),
    ("N-word", ["solve", GOOD, "--N", "abc"], "--N"),
    ("tol-negative", ["verify", GOOD, "--tol", "-1"], "--tol"),
    ("tol-nan", ["table1", "--tol", "nan"], "--tol"),
    ("method", ["verify", GOOD, "--method", "shooting"], "--method"),
    ("max-time", ["simulate", GOOD, "--max-time", "-3"], "--max-time"),
    ("fps", ["simulate", GOOD, "--fps", "0"], "--fps"),
    ("max-duration", ["simulate", GOOD, "--max-duration", "inf"], "--max-duration"),
    ("animate-without-out", ["simulate", GOOD, "--animate"], "--animate"),
    ("format", ["compare", GOOD, "--format", "jpg"], "--format"),
    ("workers", ["sweep", SPEC, "--workers", "0"], "--workers"),
    ("backend", ["sweep", SPEC, "--backend", "mpi"], "--backend"),
    ("verb", ["no_such_verb"], "no_such_verb"),
    ("missing-argument", ["solve"], "problem"),
    ("extra-argument", ["model", "spong1995", "extra"], "extra"),
    ("unknown-flag", ["solve", GOOD, "--fast"], "--fast"),
    # output paths, checked before any work
    ("out-is-file-solve", ["solve", GOOD, "--out", "{w}/plain.txt"], "--out"),
    ("out-is-file-simulate", ["simulate", GOOD, "--out", "{w}/plain.txt"], "--out"),
    ("out-is-file-compare", ["compare", GOOD, "--out", "{w}/plain.txt"], "--out"),
    ("out-is-file-verify", ["verify", GOOD, "--out", "{w}/plain.txt"], "--out"),
    ("out-under-file-sweep", ["sweep", SPEC, "--out", "{w}/plain.txt/sub"], "--out"),
    ("json-is-dir-solve", ["solve", GOOD, "--json", "{w}/folder"], "--json"),
    ("json-is-dir-table1", ["table1", "--json", "{w}/folder"], "--json"),
    ("json-in-sys", ["compare", GOOD, "--json", "/sys/x.json"], "--json"),
    ("json-under-file", ["model", "--json", "{w}/plain.txt/x.json"], "--json"),
    ("json-under-file-simulate", ["simulate", GOOD, "--json", "{w}/plain.txt/a/b.json"], "--json"),
    # files
    ("missing-problem-solve", ["solve", "{w}/missing.toml"], "missing.toml"),
    ("missing-problem-compare", ["compare", "{w}/missing.toml"], "missing.toml"),
    ("problem-is-dir", ["simulate", "{w}/folder.toml"], "folder.toml"),
    ("malformed-problem", ["verify", "{w}/malformed.toml"], "malformed.toml"),
    ("unknown-model-preset", ["model", "no_such_model"], "no_such_model"),
    ("malformed-model", ["model", "{w}/model_malformed.toml"], "model_malformed.toml"),
    ("missing-spec", ["sweep", "{w}/no_spec.toml"], "no_spec.toml"),
    # keys and values of problem files
    ("beta-negative", ["simulate", "{w}/neg_beta.toml"], "beta"),
    ("eps-zero", ["solve", "{w}/zero_eps.toml"], "eps"),
    ("eps-above-range", ["simulate", "{w}/huge_eps.toml"], "eps"),
    ("delta-above-beta", ["compare", "{w}/big_delta.toml"], "delta"),
    ("z0-missing", ["simulate", "{w}/no_z0.toml"], "z0"),
    ("beta-missing", ["simulate", "{w}/no_beta.toml"], "beta"),
    ("z0-short", ["solve", "{w}/short_z0.toml"], "z0"),
    ("z0-nan", ["solve", "{w}/nan_z0.toml"], "z0"),
    ("z0-word", ["verify", "{w}/word_z0.toml"], "fish"),
    ("z0-code", ["verify", "{w}/code_z0.toml"], "__import__"),
    ("key-typo", ["compare", "{w}/typo_key.toml"], "betta"),
    ("model-in-problem", ["simulate", "{w}/bad_model.toml"], "no_such_model"),
    ("section-unknown", ["solve", "{w}/bad_section.toml"], "warp"),
    ("direct-key-unknown", ["solve", "{w}/bad_direct_key.toml"], "NN"),
    ("direct-not-table", ["solve", "{w}/direct_not_table.toml"], "direct"),
    ("suite-numbers", ["compare", "{w}/suite_numbers.toml"], "cases"),
    ("suite-missing-case", ["compare", "{w}/suite_missing.toml"], "no_such_case.toml"),
    ("suite-bad-case", ["compare", "{w}/suite_bad_case.toml"], "betta"),
    ("target-reached-solve", ["solve", "{w}/reached.toml"], "already reached"),
    ("target-reached-compare", ["compare", "{w}/reached.toml"], "already reached"),
    ("target-reached-verify", ["verify", "{w}/reached.toml", "--method", "direct"], "reached"),
    # settings values, checked when the problem is built (the [direct] table's types/ranges)
    ("direct-tol-negative", ["solve", "{w}/neg_tol.toml"], "tol"),
    ("direct-N-fraction", ["solve", "{w}/frac_N.toml"], "N"),
    ("direct-N-word", ["solve", "{w}/word_N.toml"], "N"),
    # a kick above the torque bound, both written (without a delta the kick follows beta)
    ("kick-above-small-beta", ["simulate", "{w}/small_beta.toml"], "delta"),
]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def test_catalogue_is_large_enough():
    assert len(CATALOGUE) >= 40
    assert len({entry[0] for entry in CATALOGUE}) == len(CATALOGUE)


@pytest.mark.parametrize(
    ("argv", "named"), [e[1:] for e in CATALOGUE], ids=[e[0] for e in CATALOGUE]
)
def test_bad_input_is_one_line_exit_2(work, argv, named):
    args = [a.replace("{w}", str(work)) for a in argv]
    start, cpu = time.monotonic(), _children_cpu()
    proc = subprocess.run(
        [sys.executable, "-m", "acrobot_ocp.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        cwd=work,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    elapsed, cpu = time.monotonic() - start, _children_cpu() - cpu
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("acrobot-ocp"), lines[0]
    assert named in lines[0], lines[0]
    assert cpu < LIMIT and elapsed < WALL_LIMIT, f"{cpu:.1f} s CPU, {elapsed:.1f} s wall"
    assert not list(work.glob("*.png")), "no figure in the current folder unless asked"
