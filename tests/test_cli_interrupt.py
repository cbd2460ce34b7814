"""Ctrl-C reaches ``acrobot-ocp`` even inside IPOPT, and no finished work is lost.

CasADi turns an interrupt inside IPOPT into the solve status ``NonIpopt_Exception_Thrown``,
and a solver with fallbacks would go on to the next one. Here SIGINT is sent to ``solve``
and ``compare`` subprocesses at several moments of their IPOPT solves. Every time the
process must end within 2 s with status 130 and leave a valid JSON document: the cases
already finished, marked as interrupted.

The moments are found from the process itself, not guessed from the clock: IPOPT is running
once ``libipopt`` is mapped into the process (``/proc/<pid>/maps``, Linux), and a case of
``compare`` has finished when its successor's progress line appears on stderr.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc")

#: Seconds within which an interrupted run must have exited.
EXIT_LIMIT = 2.0


class _Run:
    """A CLI subprocess whose stderr lines are collected as they come."""

    def __init__(self, args: list[str], cwd: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "acrobot_ocp.cli", *args],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            cwd=cwd,
            env={**os.environ, "MPLBACKEND": "Agg"},
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, predicate, what: str, timeout: float = 600.0) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if self.proc.poll() is not None:
                pytest.fail(f"finished before {what}: status {self.proc.returncode}, {self.lines}")
            if time.monotonic() > deadline:
                self.proc.kill()
                pytest.fail(f"no {what} within {timeout} s")
            time.sleep(0.05)

    def in_ipopt(self) -> bool:
        try:
            return "libipopt" in Path(f"/proc/{self.proc.pid}/maps").read_text()
        except OSError:
            return False

    def interrupt(self) -> tuple[int, float]:
        """SIGINT; returns the exit status and the seconds it took to exit."""
        start = time.monotonic()
        self.proc.send_signal(signal.SIGINT)
        try:
            status = self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            pytest.fail("still running 30 s after SIGINT")
        self._reader.join(timeout=5)
        return status, time.monotonic() - start


def _document(path: Path) -> dict:
    assert path.exists(), "an interrupted run writes the JSON of what it finished"
    doc = json.loads(path.read_text())  # a whole document: written atomically
    assert doc["meta"]["status"] == "interrupted"
    assert doc["meta"]["command"].startswith("acrobot-ocp ")
    return doc


@pytest.mark.parametrize("delay", [0.5, 3.0, 8.0])
def test_solve_stops_inside_ipopt(tmp_path, delay):
    """A long direct solve (N = 1500), interrupted at several moments of its IPOPT solves."""
    out = tmp_path / "solve.json"
    run = _Run(["solve", "table1_case1.toml", "--N", "1500", "--json", str(out)], tmp_path)
    run.wait_for(run.in_ipopt, "IPOPT solve")
    time.sleep(delay)
    if run.proc.poll() is not None:
        pytest.fail(f"the solve ended within {delay} s: no moment left to interrupt")
    status, elapsed = run.interrupt()
    assert status == 130, run.lines
    assert elapsed < EXIT_LIMIT, f"exited {elapsed:.1f} s after SIGINT"
    doc = _document(out)
    assert doc["cases"] == []  # nothing finished: the solve itself was interrupted
    assert doc["unfinished"]["feedback"]["tf"] > 0  # the finished feedback part is kept
    assert any("interrupted" in line for line in run.lines)


@pytest.mark.parametrize(
    ("after", "delay"),
    [("first", 0.3), ("first", 2.0), ("second", 0.2), ("second", 0.8)],
    ids=["case1-direct", "case1-later", "case2-start", "case2-later"],
)
def test_compare_keeps_the_finished_cases(tmp_path, after, delay):
    """``compare`` on (case 3, case 1): interrupted inside the first case's IPOPT solves,
    nothing is finished; interrupted inside the second, the first is in the JSON. (The
    second case's first stages run while the first case's optimal chain does: after its
    progress line only its own optimal chain is left.)"""
    out = tmp_path / "compare.json"
    run = _Run(["compare", "table1_case3.toml", "table1_case1.toml", "--json", str(out)], tmp_path)
    if after == "first":
        run.wait_for(run.in_ipopt, "IPOPT solve")
    else:
        run.wait_for(lambda: any(line.startswith("[2/2]") for line in run.lines), "case 2")
    time.sleep(delay)
    if run.proc.poll() is not None:
        pytest.fail(f"compare ended within {delay} s: no moment left to interrupt")
    status, elapsed = run.interrupt()
    assert status == 130, run.lines
    assert elapsed < EXIT_LIMIT, f"exited {elapsed:.1f} s after SIGINT"
    doc = _document(out)
    names = [case["problem"]["name"] for case in doc["cases"]]
    # Whether the first case had finished when the signal came is the process's own word
    # (its successor's progress line), not the clock's: a fast machine finishes case 3 early.
    second_started = any(line.startswith("[2/2]") for line in run.lines)
    if second_started:
        assert names == ["table1_case3"], run.lines
    else:  # the signal came before case 2 began; case 3 may have just been recorded
        assert names in ([], ["table1_case3"]), run.lines
    for case in doc["cases"]:
        assert case["optimal"]["tf"] > 0 and case["status"] == "ok"
