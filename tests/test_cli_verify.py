"""The ``verify`` and ``table1`` verbs of ``acrobot-ocp``: subprocess runs, JSON, figures,
errors."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from acrobot_ocp.cli import main
from acrobot_ocp.pmp import verify
from acrobot_ocp.problem import load_problem

simulate = pytest.importorskip("acrobot_ocp.simulate").simulate


def run(*args: str, cwd=None) -> subprocess.CompletedProcess:
    # The installed console script when there is one (as a user runs it), else the module.
    exe = shutil.which("acrobot-ocp")
    cmd = [exe] if exe else [sys.executable, "-m", "acrobot_ocp.cli"]
    return subprocess.run(
        [*cmd, *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )


@pytest.fixture(scope="module")
def table1_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("table1") / "table1.json"
    proc = run("table1", "--json", str(path))
    return proc, path


def test_table1_prints_ours_beside_the_paper(table1_run):
    proc, _ = table1_run
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "Table I" in out
    header = next(line for line in out.splitlines() if line.startswith("| case"))
    for col in ("z0", "p", "tf (s)", "lam(tf)", "max|lam4(t_si)|/max|lam4|", "H range", "paper"):
        assert col in header
    rows = [line for line in out.splitlines() if line.startswith("| table1_case")]
    assert len(rows) == 3
    cells = [[c.strip() for c in row.strip("|").split("|")] for row in rows]
    # The paper's own column, unchanged, and ours next to it.
    assert [c[-1] for c in cells] == ["Yes", "Yes", "No"]
    assert all(c[-2] in ("Yes", "No") for c in cells)
    # Switch counts of the feedback law.
    for case, c in zip((1, 2, 3), cells, strict=True):
        problem = load_problem(f"table1_case{case}.toml")
        trajectory = simulate(problem)
        assert int(c[2]) == len(trajectory.switch_times)
        assert float(c[3]) == pytest.approx(trajectory.tf, abs=1e-6)


def test_table1_json_is_deterministic_across_processes(table1_run):
    proc, path = table1_run
    assert proc.returncode == 0, proc.stderr
    data = json.loads(path.read_text())["cases"]
    assert [d["paper"] for d in data] == ["Yes", "Yes", "No"]
    for case, entry in zip((1, 2, 3), data, strict=True):
        problem = load_problem(f"table1_case{case}.toml")
        ours = verify(problem, simulate(problem)).to_dict(samples=False)
        pmp = entry["pmp"]
        assert pmp["checks"] == ("complete" if ours["status"] == "ok" else ours["status"])
        assert pmp["n_switches"] == ours["n_switches"]
        assert pmp["satisfied"] == ours["satisfied"]
        # Same numbers in another process: the whole chain is deterministic.
        np.testing.assert_array_equal(pmp["lam_tf"], ours["lam_tf"])
        np.testing.assert_array_equal(pmp["lam4_at_switches"], ours["lam4_at_switches"])
        assert pmp["H_range"] == ours["H_range"]
        assert pmp["tf"] == ours["tf"]


def test_verify_writes_json_and_figure(tmp_path):
    json_path = tmp_path / "v.json"
    out = tmp_path / "figs"
    proc = run("verify", "table1_case3.toml", "--json", str(json_path), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "lam(tf)" in proc.stdout and "H(tf)" in proc.stdout
    doc = json.loads(json_path.read_text())
    assert set(doc) == {"meta", "units", "cases"}
    data = doc["cases"][0]
    assert set(data) == {"problem", "feedback"}
    fb = data["feedback"]
    assert set(fb) == {"tf", "switch_times", "pmp"}
    assert fb["pmp"]["n_switches"] == len(fb["switch_times"]) == 1
    assert abs(fb["pmp"]["H_tf"] + 1.0) < 1e-10
    assert abs(fb["pmp"]["lam_tf"][3] - 0.25) < 1e-10  # u(tf) = -4: lam4(tf) = -1/u(tf)
    assert "samples" not in fb["pmp"]
    figure = out / "table1_case3_feedback_pmp.png"
    assert figure.exists() and figure.stat().st_size > 10_000


def test_verify_in_process_and_strict(capsys):
    assert main(["verify", "table1_case3.toml"]) == 0
    out = capsys.readouterr().out
    assert "PMP NOT satisfied" in out or "PMP satisfied" in out
    report = verify(load_problem("table1_case3.toml"), simulate(load_problem("table1_case3.toml")))
    expected = 0 if report.satisfied else 1
    assert main(["verify", "table1_case3.toml", "--strict"]) == expected


def test_verify_errors_are_one_line(tmp_path, capsys):
    proc = run("verify", str(tmp_path / "nope.toml"))
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "acrobot-ocp verify: error:" in proc.stderr and "nope.toml" in proc.stderr
    assert "Traceback" not in proc.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text("z0 = [0, 0, 0, 0]\nbeta = -1\n")
    assert main(["verify", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "beta" in err
    with pytest.raises(SystemExit) as exc:
        main(["verify", "table1_case1.toml", "--method", "shooting"])
    assert exc.value.code == 2 and "invalid choice" in capsys.readouterr().err


@pytest.mark.heavy
def test_verify_direct_method(tmp_path):
    pytest.importorskip("acrobot_ocp.ocp")
    json_path = tmp_path / "d.json"
    proc = run("verify", "table1_case3.toml", "--method", "direct", "--json", str(json_path))
    assert proc.returncode == 0, proc.stderr
    data = json.loads(json_path.read_text())["cases"][0]
    pmp = data["direct"]["pmp"]
    assert pmp["source"] == "direct"
    assert pmp["costate_rel_diff"] is not None


def test_table1_matches_the_paper_by_initial_state(tmp_path):
    """Case 3 alone is still the paper's "No"; a state that is not in the paper gets "-"."""
    from acrobot_ocp.cli.pmp import paper_verdict

    assert paper_verdict(load_problem("table1_case3.toml")) == "No"
    assert paper_verdict(load_problem("table1_case1.toml")) == "Yes"
    other = load_problem("table1_case3.toml").replace(z0=np.array([np.pi, 0.0, 0.3, 0.3]))
    assert paper_verdict(other) == "-"
    assert paper_verdict(load_problem("table1_case3.toml").replace(beta=3.0)) == "-"
    proc = run("table1", "table1_case3.toml")
    assert proc.returncode == 0, proc.stderr
    row = next(line for line in proc.stdout.splitlines() if line.startswith("| table1_case3"))
    assert row.strip().strip("|").split("|")[-1].strip() == "No"


@pytest.fixture(scope="module")
def case3_arcs(tmp_path_factory):
    """The energy law's own arcs on Table I case 3, as another tool would export them."""
    problem = load_problem("table1_case3.toml")
    traj = simulate(problem)
    arcs = [[a.t0, a.t1, float(a.u)] for a in traj.energy_phase().arcs]
    folder = tmp_path_factory.mktemp("control")
    return problem, traj, arcs, folder


def _control_file(folder, name: str, arcs, tf: float):
    path = folder / name
    path.write_text(json.dumps({"arcs": arcs, "tf": tf, "source": "test"}))
    return path


def test_verify_control_reaches_where_the_arcs_say(case3_arcs):
    """The feedback arcs re-simulated from the file arrive at the feedback time, on S = 0."""
    _problem, traj, arcs, folder = case3_arcs
    control = _control_file(folder, "arcs.json", arcs, traj.tf)
    out = folder / "arcs_verdict.json"
    proc = run("verify", "table1_case3.toml", "--control", str(control), "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "first arrival" in proc.stdout
    verdict = json.loads(out.read_text())["cases"][0]["control"]
    assert verdict["reached"] is True and verdict["status"] == "verified"
    assert verdict["t_reach"] == pytest.approx(traj.tf, abs=1e-8)
    assert abs(verdict["miss"]) < 1e-8 and verdict["bound_violation"] == 0.0
    assert verdict["pmp"]["satisfied"] is False  # the energy law is not time-optimal here


def test_verify_control_stopped_early_misses(case3_arcs, capsys):
    """Cut 0.2 s before the arrival: not reached, the miss is the energy still lacking."""
    _problem, traj, arcs, folder = case3_arcs
    early = traj.tf - 0.2
    cut = [[t0, min(t1, early), u] for t0, t1, u in arcs if t0 < early]
    control = _control_file(folder, "early.json", cut, early)
    out = folder / "early_verdict.json"
    argv = ["verify", "table1_case3.toml", "--control", str(control), "--json", str(out)]
    assert main(argv) == 1
    assert "target not reached" in capsys.readouterr().out
    verdict = json.loads(out.read_text())["cases"][0]["control"]
    assert verdict["reached"] is False and verdict["status"] != "verified"
    assert verdict["tf_claimed"] == pytest.approx(early, abs=1e-12)
    assert verdict["miss"] < -1e-3  # still below the surface S = 0, J


def test_verify_control_flags_a_bound_violation(case3_arcs, capsys):
    problem, traj, arcs, folder = case3_arcs
    strong = [[t0, t1, 1.5 * u] for t0, t1, u in arcs]
    control = _control_file(folder, "strong.json", strong, traj.tf)
    out = folder / "strong_verdict.json"
    argv = ["verify", "table1_case3.toml", "--control", str(control), "--json", str(out)]
    assert main(argv) == 1
    capsys.readouterr()
    verdict = json.loads(out.read_text())["cases"][0]["control"]
    assert verdict["status"] != "verified"
    assert verdict["bound_violation"] == pytest.approx(0.5 * problem.beta, rel=1e-9)


def test_verify_control_bad_files_are_one_line(case3_arcs, tmp_path):
    csv = tmp_path / "u.csv"
    csv.write_text("t,u\n0,4\n1,-4\n")
    for args in (
        ["--control", str(csv)],  # a CSV does not say how its samples are held
        ["--control", str(tmp_path / "missing.json")],
        ["--control", str(_control_file(tmp_path, "nan.json", [[0, 1, float("nan")]], 1.0))],
    ):
        proc = run("verify", "table1_case3.toml", *args)
        assert proc.returncode == 2, (args, proc.stdout, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
