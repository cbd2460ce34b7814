"""The ``acrobot-ocp simulate`` verb, run as a subprocess and in-process."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from acrobot_ocp.cli import main
from acrobot_ocp.plots import animate
from acrobot_ocp.problem import load_problem
from acrobot_ocp.simulate import simulate


def run_cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "acrobot_ocp.cli", *args],
        capture_output=True,
        text=True,
        check=False,
        cwd=cwd,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )


def test_simulate_verb_writes_json_and_figure(tmp_path):
    out = tmp_path / "figs"
    js = tmp_path / "res" / "case2.json"
    proc = run_cli(
        "simulate", "table1_case2.toml", "--balance", "--out", str(out), "--json", str(js)
    )
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert "tf = 4.58" in text and "switches: 5" in text and "catch: t = 9.39" in text
    assert "S(z(tf))" in text
    fig = out / "table1_case2_trajectory.png"
    assert fig.exists() and fig.stat().st_size > 10_000
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = json.loads(js.read_text())
    assert doc["meta"]["status"] == "complete" and doc["units"]["time"] == "s"
    data = doc["cases"][0]
    fb = data["feedback"]
    assert data["problem"]["name"] == "table1_case2"
    assert fb["reason"] == "caught" and fb["n_switches"] == 5
    # the numbers in the JSON are those of the library
    ref = simulate(load_problem("table1_case2.toml"))
    assert fb["tf"] == pytest.approx(ref.tf, abs=1e-12)
    np.testing.assert_allclose(fb["switch_times"], ref.switch_times, atol=1e-12)
    assert abs(fb["S_tf"]) < 1e-10
    assert fb["phase_times"]["balance"] == pytest.approx(9.3949, abs=1e-3)
    assert len(fb["t"]) == len(fb["u"]) == len(fb["z"])


def test_simulate_verb_energy_phase_only(tmp_path):
    proc = run_cli("simulate", "table1_case3.toml", "--out", str(tmp_path), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "reason: reached_surface" in proc.stdout and "switches: 1" in proc.stdout
    assert "catch" not in proc.stdout
    assert (tmp_path / "table1_case3_trajectory.png").exists()


def test_simulate_verb_failure_status_and_bad_input(tmp_path, capsys):
    # the reduced law stays on B: not an error, but exit status 1
    path = tmp_path / "rest.toml"
    path.write_text('name = "rest"\nz0 = ["pi", 0.0, 0.0, 0.0]\nbeta = 4.0\n')
    assert main(["simulate", str(path), "--law", "reduced", "--no-figure"]) == 1
    assert "reason: equilibrium" in capsys.readouterr().out
    # bad input: one line on stderr, exit 2, no traceback
    bad = tmp_path / "bad.toml"
    bad.write_text('z0 = ["pi", 0.0, 0.0, 0.0]\nbeta = -1.0\n')
    proc = run_cli("simulate", str(bad), "--no-figure")
    assert proc.returncode == 2
    assert "beta must be a positive" in proc.stderr and "Traceback" not in proc.stderr
    assert main(["simulate", str(tmp_path / "missing.toml"), "--no-figure"]) == 2
    assert "no such problem file" in capsys.readouterr().err


def test_animation_gif(tmp_path):
    traj = simulate(load_problem("table1_case3.toml"))
    path = animate(traj, tmp_path / "a" / "swing.gif", fps=5, t_max=1.0, dpi=40)
    assert path.exists() and path.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    from PIL import Image

    with Image.open(path) as im:
        assert im.n_frames == 6
    with pytest.raises(ValueError, match="fps"):
        animate(traj, tmp_path / "x.gif", fps=0)


def test_animation_of_an_uncaught_balance_is_bounded(tmp_path):
    """Case 3 swings up at 2.41 s, and the LQR does not catch it before the 300 s limit.
    Rendering stops a few seconds after the swing-up; the swing-up counts (exit 0), and the
    output says that the catch failed."""
    proc = run_cli(
        "simulate", "table1_case3.toml", "--balance", "--animate", "--out", str(tmp_path),
        "--fps", "5", "--no-figure",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "did not catch" in proc.stdout and "catch: never" in proc.stdout
    gif = tmp_path / "table1_case3_trajectory.gif"
    from PIL import Image

    with Image.open(gif) as im:
        span = (im.n_frames - 1) / 5
    assert 2.4 < span <= 2.41 + 5.0 + 0.2  # the swing-up and a short tail, not 300 s
    assert sorted(p.name for p in tmp_path.iterdir()) == [gif.name]  # no partial file left
    proc = run_cli(
        "simulate", "table1_case3.toml", "--animate", "--out", str(tmp_path / "b"),
        "--fps", "5", "--max-duration", "1", "--no-figure",
    )  # fmt: skip
    with Image.open(tmp_path / "b" / "table1_case3_trajectory.gif") as im:
        assert im.n_frames == 6


def test_animation_progress_is_reported():
    traj = simulate(load_problem("table1_case3.toml"))
    seen = []
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        animate(
            traj,
            f"{folder}/p.gif",
            fps=5,
            t_max=1.0,
            dpi=30,
            progress=lambda i, n: seen.append((i, n)),
        )
    assert seen[-1] == (6, 6) and len(seen) == 6


def test_version():
    proc = run_cli("--version")
    assert proc.returncode == 0
    from acrobot_ocp import __version__

    assert proc.stdout.strip() == f"acrobot-ocp {__version__}"
