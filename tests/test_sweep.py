"""The sweep engine: specs, resume after a kill, identical numbers on every back end."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from acrobot_ocp import cli
from acrobot_ocp.sweep import (
    FEEDBACK_COLUMNS,
    SweepResult,
    load_results,
    load_sweep_spec,
    point_problem,
    run_sweep,
    sweep_spec_from_dict,
)

REPO = Path(__file__).resolve().parent.parent


def spec16(**changes):
    """A 4 x 4 grid of (z1, z3) around the hanging position, feedback only (cheap)."""
    table = {
        "name": "s16",
        "model": "banavar_mahindrakar",
        "eps": 0.1,
        "beta": 4.0,
        "z0": ["pi", 0.0, 0.0, 0.5],
        "evaluate": "feedback",
        "grid": {
            "z1": {"start": "pi - 0.4", "stop": "pi + 0.4", "num": 4},
            "z3": [-0.6, -0.2, 0.2, 0.6],
        },
    }
    table.update(changes)
    return table


def energy_point(point):
    """A cheap point function: the energy and S of z0 (no simulation)."""
    problem = point_problem(point)
    return {
        "name": point["name"],
        "E0": float(problem.model.energy(problem.z0)),
        "S0": float(problem.S(problem.z0)),
        "beta": problem.beta,
        "status": "ok",
    }


CALLS: list[int] = []


class Killed(BaseException):
    """Stands for a kill: not an ``Exception``, so the engine does not turn it into data."""


def counting_point(point):
    CALLS.append(point["index"])
    if KILL_AFTER[0] is not None and len(CALLS) > KILL_AFTER[0]:
        raise Killed
    return energy_point(point)


KILL_AFTER: list[int | None] = [None]


def _rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as fh:
        return list(csv.reader(fh))


# -------------------------------------------------------------------------------------- specs
def test_grid_points_are_deterministic_and_ordered():
    spec = sweep_spec_from_dict(spec16())
    assert len(spec) == 16
    assert spec.kind == "grid" and spec.varying == ("z1", "z3")
    z = np.array([p["z0"] for p in spec.points])
    # z1 is the slow axis, z3 the fast one; linspace end points exact.
    np.testing.assert_allclose(z[:4, 0], math.pi - 0.4, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(z[:4, 2], [-0.6, -0.2, 0.2, 0.6])
    np.testing.assert_allclose(z[-1, 0], math.pi + 0.4, rtol=0, atol=1e-15)
    assert np.all(z[:, 1] == 0.0) and np.all(z[:, 3] == 0.5)
    again = sweep_spec_from_dict(spec16())
    assert [p["id"] for p in spec.points] == [p["id"] for p in again.points]
    assert [p["index"] for p in spec.points] == list(range(16))
    assert len({p["id"] for p in spec.points}) == 16
    # The id hashes the inputs: another eps gives other ids at the same indices.
    other = sweep_spec_from_dict(spec16(eps=0.2))
    assert all(a["id"] != b["id"] for a, b in zip(spec.points, other.points, strict=True))
    assert all(a["id"][:5] == b["id"][:5] for a, b in zip(spec.points, other.points, strict=True))


def test_random_points_reproducible_and_in_range():
    table = spec16(
        grid=None,
        random={"n": 12, "seed": 3, "z1": {"low": "pi - 0.5", "high": "pi + 0.5"}, "z4": [-1, 1]},
        beta=[3.0, 5.0],
    )
    del table["grid"]
    spec = sweep_spec_from_dict(table)
    assert spec.kind == "random" and len(spec) == 24  # 12 states x 2 beta
    z = np.array([p["z0"] for p in spec.points])
    beta = np.array([p["beta"] for p in spec.points])
    assert np.all(np.abs(z[:, 0] - math.pi) <= 0.5) and np.all(np.abs(z[:, 3]) <= 1.0)
    np.testing.assert_array_equal(beta, [3.0, 5.0] * 12)
    np.testing.assert_array_equal(z[0::2], z[1::2])  # each state at both bounds
    same = sweep_spec_from_dict(table)
    assert [p["id"] for p in same.points] == [p["id"] for p in spec.points]
    table["random"]["seed"] = 4
    assert sweep_spec_from_dict(table).points[0]["z0"] != spec.points[0]["z0"]


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"colour": "red"}, r"unknown key\(s\) \['colour'\]"),
        ({"grid": {"z5": [1.0]}}, r"unknown key\(s\) \['z5'\] in \[grid\]"),
        ({"grid": {"z1": {"start": 0, "stop": 1, "num": 0}}}, r"grid.z1: empty range, num = 0"),
        ({"grid": {"z1": {"start": 1, "stop": 0, "num": 3}}}, r"grid.z1: empty range, start"),
        ({"grid": {"z1": []}}, r"grid.z1: empty list"),
        ({"grid": {"z1": {"start": 0, "stop": 1, "n": 3}}}, r"grid.z1: unknown key\(s\) \['n'\]"),
        ({"beta": -4.0}, r"beta: beta must be positive, got -4.0"),
        ({"beta": 0.0}, r"beta: beta must be positive, got 0.0"),
        ({"beta": {"start": -1, "stop": 2, "num": 4}}, r"beta: beta must be positive"),
        ({"grid": {"beta": [1.0, -2.0]}}, r"grid.beta: beta must be positive, got -2.0"),
        ({"eps": -0.1}, r"eps must be positive"),
        ({"eps": 100.0}, r"eps = 100.0 must be smaller than the energy range"),
        ({"z0": [1, 2, 3]}, r"z0 must be a list of 4 numbers"),
        ({"z0": ["pie", 0, 0, 0]}, r"z0\[0\] 'pie' is not a number"),
        ({"direct": {"NN": 100}}, r"unknown key\(s\) \['NN'\] in \[direct\]"),
        ({"evaluate": "magic"}, r"evaluate = 'magic' is not one of"),
        ({"model": "no_such_model"}, r"model: unknown model preset 'no_such_model'"),
        ({"random": {"n": 0, "z1": [0, 1]}}, r"give either \[grid\] or \[random\], not both"),
    ],
)
def test_malformed_spec_fails_before_work(tmp_path, changes, match):
    table = spec16(**changes)
    with pytest.raises(ValueError, match=match) as err:
        sweep_spec_from_dict(table)
    assert "\n" not in str(err.value)
    CALLS.clear()
    with pytest.raises(ValueError, match=match):
        run_sweep(table, tmp_path / "out", point_fn=counting_point, progress=False)
    assert CALLS == [] and not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("random", "match"),
    [
        ({"n": 0, "z1": [0, 1]}, r"random.n = 0: empty sample"),
        ({"n": 5, "z1": {"low": 1, "high": 0}}, r"random.z1: empty range, low = 1.0 > high = 0.0"),
        ({"n": 5, "beta": [-1, 2]}, r"random.beta: beta must be positive"),
        ({"n": 5, "seed": 0}, r"\[random\] names no component"),
        ({"n": 5, "z1": [0, 1], "size": 3}, r"unknown key\(s\) \['size'\] in \[random\]"),
    ],
)
def test_malformed_random_spec(random, match):
    table = spec16(random=random)
    del table["grid"]
    with pytest.raises(ValueError, match=match):
        sweep_spec_from_dict(table)


def test_malformed_toml_and_cli_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('model = "banavar_mahindrakar"\nbeta = [1.0,\n')
    with pytest.raises(ValueError, match=r"bad.toml: malformed TOML"):
        load_sweep_spec(bad)
    neg = tmp_path / "neg.toml"
    neg.write_text('z0 = ["pi", 0, 0, 0]\nbeta = -1\n[grid]\nz1 = [3.0, 3.1]\n')
    out = tmp_path / "out"
    assert cli.main(["sweep", str(neg), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("acrobot-ocp sweep: error:") and "beta must be positive" in err
    assert len(err.splitlines()) == 1
    assert not out.exists()
    assert cli.main(["sweep", str(tmp_path / "missing.toml")]) == 2


def test_shipped_specs_are_valid():
    specs = sorted((REPO / "sweeps").glob("*.toml"))
    assert specs, "no example specs in sweeps/"
    for path in specs:
        spec = load_sweep_spec(path)
        assert len(spec) >= 1


# ------------------------------------------------------------------------------------- resume
def test_kill_midway_then_resume_recomputes_only_missing(tmp_path):
    out = tmp_path / "out"
    CALLS.clear()
    KILL_AFTER[0] = 6
    try:
        with pytest.raises(Killed):
            run_sweep(spec16(), out, point_fn=counting_point, progress=False)
    finally:
        KILL_AFTER[0] = None
    rows = _rows(out / "results.csv")
    assert len(rows) == 1 + 6  # header + the six points that finished
    CALLS.clear()
    res = run_sweep(spec16(), out, point_fn=counting_point, progress=False)
    assert sorted(CALLS) == list(range(6, 16))  # only the missing ten
    assert res.status == "complete" and res.n_computed == 10 and res.n_resumed == 6
    # Nothing lost, nothing twice, and the same numbers as one uninterrupted run.
    clean = run_sweep(spec16(), tmp_path / "clean", point_fn=energy_point, progress=False)
    assert res.records == clean.records
    CALLS.clear()
    again = run_sweep(spec16(), out, point_fn=counting_point, progress=False)
    assert CALLS == [] and again.n_computed == 0 and again.records == clean.records


def swallowing_point(point):
    """Like a CasADi solve hit by Ctrl-C: the KeyboardInterrupt is caught, a record returned."""
    if point["index"] == 3:
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)  # the handler runs here and raises
        except KeyboardInterrupt:
            pass
    return energy_point(point)


def test_serial_interrupt_swallowed_by_a_solver_still_stops_the_sweep(tmp_path):
    out = tmp_path / "out"
    # Ctrl-C reaches a Python process in a terminal through its default handler. A suite run
    # as a background job (`cmd &` in a script, as CI may) starts with SIGINT ignored, which
    # Python and the pytest workers keep; the serial back end then has no handler to watch.
    # A notebook test (nbclient's asyncio handler, removed) resets the default, so this test
    # failed or passed with the order of the tests in its worker.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            run_sweep(spec16(), out, point_fn=swallowing_point, progress=False)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    rows = _rows(out / "results.csv")
    # Points 0..2 are kept; point 3 saw the interrupt, its record is not trusted.
    assert [int(r[1]) for r in rows[1:]] == [0, 1, 2]
    res = run_sweep(spec16(), out, point_fn=energy_point, progress=False)
    assert res.status == "complete" and res.n_resumed == 3 and res.n_computed == 13


def test_half_written_last_line_is_discarded(tmp_path):
    out = tmp_path / "out"
    full = run_sweep(spec16(), out, point_fn=energy_point, progress=False)
    path = out / "results.csv"
    lines = path.read_text().splitlines(keepends=True)
    # Drop the last three rows and leave half of the next one, as a kill mid-write would.
    keep = lines[:-3]
    path.write_text("".join(keep) + lines[-3][: len(lines[-3]) // 2])
    CALLS.clear()
    res = run_sweep(spec16(), out, point_fn=counting_point, progress=False)
    assert len(CALLS) == 3
    assert res.records == full.records
    assert path.read_text().count("\n") == 17 and path.read_text().endswith("\n")


def test_results_of_another_sweep_are_refused(tmp_path):
    out = tmp_path / "out"
    run_sweep(spec16(), out, point_fn=energy_point, progress=False)
    CALLS.clear()
    with pytest.raises(ValueError, match=r"not in this spec.*use another --out"):
        run_sweep(spec16(eps=0.2), out, point_fn=counting_point, progress=False)
    with pytest.raises(ValueError, match=r"has columns .* another sweep"):
        run_sweep(spec16(), out, progress=False)  # feedback columns, not energy_point's
    assert CALLS == []


def test_failing_point_is_data(tmp_path):
    def flaky(point):
        if point["index"] == 5:
            raise RuntimeError("solver\nexploded")
        return energy_point(point)

    res = run_sweep(spec16(), tmp_path, point_fn=flaky, progress=False)
    assert res.status == "complete" and "1 point(s) raised an error" in res.message
    rec = res.records[5]
    assert rec["status"] == "error" and rec["message"] == "RuntimeError: solver exploded"
    assert math.isnan(rec["E0"])
    assert all(r["status"] == "ok" for i, r in enumerate(res.records) if i != 5)


FLAKY_INDEX: list[int | None] = [5]


def flaky_point(point):
    """Raises on the point ``FLAKY_INDEX[0]`` (a failure that a retry may not see again)."""
    if point["index"] == FLAKY_INDEX[0]:
        raise RuntimeError("transient failure")
    return energy_point(point)


def test_error_rows_are_retried_on_request(tmp_path):
    out = tmp_path / "out"
    FLAKY_INDEX[0] = 5
    try:
        first = run_sweep(spec16(), out, point_fn=flaky_point, progress=False)
        assert first.status == "complete" and first.n_errors == 1
        assert first.to_dict()["n_errors"] == 1
        # By default an error row counts as done: nothing runs, the error is still reported.
        again = run_sweep(spec16(), out, point_fn=flaky_point, progress=False)
        assert again.n_computed == 0 and again.n_errors == 1 and again.n_retried == 0
        FLAKY_INDEX[0] = None
        CALLS.clear()
        retried = run_sweep(
            spec16(), out, point_fn=counting_point, progress=False, retry_errors=True
        )
    finally:
        FLAKY_INDEX[0] = 5
    assert CALLS == [5]
    assert retried.n_computed == 1 and retried.n_retried == 1 and retried.n_errors == 0
    assert "1 error row(s) retried" in retried.message and "raised an error" not in retried.message
    clean = run_sweep(spec16(), tmp_path / "clean", point_fn=energy_point, progress=False)
    assert retried.records == clean.records
    rows = _rows(out / "results.csv")
    assert len(rows) == 17 and len({r[0] for r in rows[1:]}) == 16
    # Nothing left to retry: a second retry computes nothing.
    CALLS.clear()
    final = run_sweep(spec16(), out, point_fn=counting_point, progress=False, retry_errors=True)
    assert CALLS == [] and final.n_retried == 0 and final.records == clean.records


def test_spec_without_grid_or_random_is_an_error(tmp_path):
    table = spec16()
    del table["grid"]
    with pytest.raises(ValueError, match=r"^<dict>: no \[grid\] or \[random\] table"):
        sweep_spec_from_dict(table)
    path = tmp_path / "one.toml"
    path.write_text('z0 = ["pi", 0, 0, 0]\nbeta = [3.0, 4.0]\n')
    with pytest.raises(ValueError, match=r"one.toml: no \[grid\] or \[random\]") as err:
        load_sweep_spec(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_shipped_spec_found_by_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # outside the checkout: only the shipped specs can answer
    for name in ("gap_map_small.toml", "sweeps/hanging_feedback.toml"):
        spec = load_sweep_spec(name)
        assert spec.name == Path(name).stem and Path(spec.source).is_absolute()
    with pytest.raises(FileNotFoundError, match=r"no_such_sweep\.toml: no such sweep spec"):
        load_sweep_spec("no_such_sweep.toml")
    with pytest.raises(FileNotFoundError):
        load_sweep_spec("elsewhere/gap_map_small.toml")  # a folder of its own is not shipped


def test_backend_registry():
    from acrobot_ocp.sweep import BACKENDS, REGISTRY, make_backend

    assert BACKENDS == ("serial", "processes", "dask")
    for name in BACKENDS:
        assert make_backend(name, workers=2).name == name == REGISTRY[name].name
    with pytest.raises(ValueError, match="backend must be one of"):
        make_backend("threads")
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        make_backend("processes", workers=0)
    with pytest.raises(ValueError, match="needs backend 'dask'"):
        make_backend("processes", scheduler="tcp://127.0.0.1:8786")


def test_unreachable_dask_scheduler_fails_fast_in_one_line(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    CALLS.clear()
    start = time.monotonic()
    unreachable = r"dask scheduler tcp://127.0.0.1:9 is unreachable"
    with pytest.raises(ConnectionError, match=unreachable) as first:
        run_sweep(
            spec16(),
            tmp_path / "a",
            backend="dask",
            scheduler="tcp://127.0.0.1:9",
            point_fn=counting_point,
            progress=False,
        )
    # A few seconds (the connect timeout), not Dask's default 30 s, and one line.
    assert time.monotonic() - start < 20.0 and CALLS == []
    assert "\n" not in str(first.value) and isinstance(first.value, ValueError)
    with pytest.raises(ValueError, match=r"dask scheduler 'nowhere': .*port") as err:
        run_sweep(spec16(), tmp_path / "b", backend="dask", scheduler="nowhere", progress=False)
    assert "\n" not in str(err.value)
    # The command line reports it like any bad input: status 2, one line.
    spec_path = tmp_path / "s.toml"
    spec_path.write_text('z0 = ["pi", 0, 0, 0.5]\nbeta = 4.0\n[grid]\nz1 = [3.0, 3.2]\n')
    argv = ["sweep", str(spec_path), "--backend", "dask", "--scheduler", "tcp://127.0.0.1:9"]
    assert cli.main([*argv, "--out", str(tmp_path / "c"), "--no-progress"]) == 2
    err_text = capsys.readouterr().err.strip()
    assert len(err_text.splitlines()) == 1 and "is unreachable" in err_text


def test_kill_subprocess_then_resume(tmp_path):
    """A real SIGKILL of ``acrobot-ocp sweep`` midway; the restart computes only the rest."""
    spec_path = tmp_path / "s16.toml"
    spec_path.write_text(
        'name = "s16"\nz0 = ["pi", 0.0, 0.0, 0.5]\nbeta = 4.0\nevaluate = "feedback"\n'
        '[grid]\nz1 = {start = "pi - 0.4", stop = "pi + 0.4", num = 4}\n'
        "z3 = [-0.6, -0.2, 0.2, 0.6]\n"
    )
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "acrobot_ocp.cli", "sweep", str(spec_path), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    path = out / "results.csv"
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if path.exists() and path.read_text().count("\n") >= 1 + 4:
                break
            time.sleep(0.02)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    before = path.read_text()
    done = before.count("\n") - 1
    assert 4 <= done < 16, f"the kill came too late ({done} rows)"
    res = run_sweep(load_sweep_spec(spec_path), out, progress=False)
    assert res.status == "complete" and len(res.records) == 16
    assert res.n_resumed == done and res.n_computed == 16 - done
    ids = [r["point_id"] for r in res.records]
    assert len(set(ids)) == 16
    assert path.read_text().startswith(before.rsplit("\n", 1)[0])  # old rows kept as written
    assert all(r["status"] == "reached_surface" for r in res.records)


# ----------------------------------------------------------------------------------- backends
def test_identical_numbers_on_every_backend(tmp_path):
    """16 points: serial, a process pool of 2 and a Dask LocalCluster of 2 worker processes."""
    pytest.importorskip("dask.distributed")
    spec = sweep_spec_from_dict(spec16())
    results = {
        backend: run_sweep(spec, tmp_path / backend, backend=backend, workers=2, progress=False)
        for backend in ("serial", "processes", "dask")
    }
    base = results["serial"]
    assert base.status == "complete" and len(base.records) == 16
    assert base.header == ("point_id", "index", *FEEDBACK_COLUMNS)
    tf = base.column("tf_feedback")
    assert np.all(np.isfinite(tf)) and np.all((tf > 1.0) & (tf < 20.0))
    assert np.all(base.column("switches_feedback") >= 1)
    for backend, res in results.items():
        assert res.backend == backend and res.status == "complete"
        assert res.records == base.records, backend  # bit for bit, sorted by point id
        # The files differ only in row order (completion order).
        assert sorted(_rows(res.path)) == sorted(_rows(base.path)), backend
    # The table read back from disk is the same as the run's.
    assert load_results(tmp_path / "dask").records == base.records


# ------------------------------------------------------------------------------------- result
def test_result_object_round_trip_and_plots(tmp_path):
    res = run_sweep(spec16(), tmp_path, point_fn=energy_point, progress=False)
    assert isinstance(res, SweepResult)
    data = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert data["status"] == "complete" and data["n_points"] == 16
    assert len(data["records"]) == 16 and data["records"][3]["index"] == 3
    E0 = res.column("E0")
    assert E0.shape == (16,) and E0.dtype == float
    # E0 at rest-free z0 equals the model's energy to the last bit (repr round trip).
    p = point_problem(res.spec.points[7])
    assert E0[7] == float(p.model.energy(p.z0))
    with pytest.raises(KeyError, match="no column 'nope'"):
        res.column("nope")
    fig = res.plot("heatmap", value="E0")
    assert fig.axes and fig.axes[0].get_xlabel().startswith("z1")
    fig2 = res.plot("gap_vs_beta", value="E0")
    assert fig2.axes
    assert res.plot(value="E0") is not None
    with pytest.raises(ValueError, match="kind must be"):
        res.plot("pie")


def test_cli_sweep_runs_and_resumes(tmp_path, capsys):
    spec_path = tmp_path / "small.toml"
    spec_path.write_text(
        'name = "small"\nz0 = ["pi", 0.0, 0.0, 0.5]\nbeta = 4.0\nevaluate = "feedback"\n'
        "[grid]\nbeta = [3.0, 5.0]\n"
    )
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec_path), "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "2/2 points" in text and str(out / "results.csv") in text
    assert cli.main(["sweep", str(spec_path), "--out", str(out), "--no-progress", "--figures"]) == 0
    text = capsys.readouterr().out
    assert "0 computed by this run, 2 resumed" in text and "tf_feedback: min" in text
    # Two beta values and no swept state: the beta figure and the histogram, no heat map.
    assert (out / "gap_vs_beta.png").exists() and (out / "switches.png").exists()
    assert not (out / "heatmap.png").exists()
    assert cli.main(["sweep", str(spec_path), "--backend", "serial", "--scheduler", "x"]) == 2
    assert os.path.exists(out / "sweep.json")


# -------------------------------------------------------------------------------------- plots
def _synthetic_table():
    """A 3 x 2 grid of (z1, z3) at two beta values, with one failed point (NaN gap)."""
    rows = []
    for z1 in (3.0, 3.2, 3.4):
        for z3 in (-0.5, 0.5):
            for beta in (3.0, 5.0):
                gap = 10 * z1 + z3 + beta
                rows.append(
                    {
                        "z1": z1,
                        "z3": z3,
                        "beta": beta,
                        "gap_percent": gap,
                        "switches_feedback": 4 if beta == 3.0 else 2,
                        "switches_optimal": 3,
                    }
                )
    rows[0]["gap_percent"] = math.nan
    return rows


def test_gap_heatmap_cells_are_means_per_cell():
    from acrobot_ocp.plots import plot_gap_heatmap

    rows = _synthetic_table()
    fig = plot_gap_heatmap(rows, x="z1", y="z3")
    mesh = fig.axes[0].collections[0]
    grid = np.ma.filled(mesh.get_array(), np.nan).reshape(2, 3)  # rows: z3, columns: z1
    want = np.array([[10 * z1 + z3 + 4.0 for z1 in (3.0, 3.2, 3.4)] for z3 in (-0.5, 0.5)])
    want[0, 0] = 10 * 3.0 - 0.5 + 5.0  # the cell with the failed point: only beta = 5 left
    np.testing.assert_allclose(grid, want, rtol=0, atol=1e-12)
    title = fig.axes[0].get_title()
    assert "mean of 2 points per cell" in title and "1 point(s) without a value" in title
    assert fig.axes[0].get_xlabel() == "z1 (rad)" and fig.axes[0].get_ylabel() == "z3 (kg m^2/s)"
    # Scattered points (a random sample) are drawn as markers, on a given axes.
    import matplotlib.pyplot as plt

    fig2, ax = plt.subplots()
    scattered = [
        {"z1": 3.0 + 0.1 * k, "z3": 0.05 * k**2, "gap_percent": float(k)} for k in range(7)
    ]
    assert plot_gap_heatmap(scattered, ax=ax) is fig2
    np.testing.assert_array_equal(ax.collections[0].get_array(), np.arange(7.0))


def test_gap_vs_beta_and_switch_histogram():
    from acrobot_ocp.plots import plot_gap_vs_beta, plot_switch_histogram

    rows = _synthetic_table()
    fig = plot_gap_vs_beta(rows)
    ax = fig.axes[0]
    points, median = ax.lines[0], ax.lines[1]
    assert len(points.get_xdata()) == 11  # the NaN point is left out
    np.testing.assert_array_equal(median.get_xdata(), [3.0, 5.0])
    gaps = np.array([r["gap_percent"] for r in rows])
    betas = np.array([r["beta"] for r in rows])
    want = [np.nanmedian(gaps[betas == b]) for b in (3.0, 5.0)]
    np.testing.assert_allclose(median.get_ydata(), want, rtol=0, atol=1e-12)
    fig = plot_switch_histogram(rows)
    heights = {
        round(patch.get_x() + patch.get_width() / 2, 6): patch.get_height()
        for patch in fig.axes[0].patches
    }
    # counts 2..4; feedback bars left of each tick, optimal bars right of it
    assert sum(heights.values()) == 24  # 12 points, two columns
    assert heights[round(2 - 0.2, 6)] == 6 and heights[round(4 - 0.2, 6)] == 6
    assert heights[round(3 + 0.2, 6)] == 12
    with pytest.raises(ValueError, match="none of the columns"):
        plot_switch_histogram([{"z1": 1.0}])


@pytest.mark.heavy
def test_compare_sweep_same_numbers_serial_and_processes(tmp_path):
    """The real per-point work (compare_case(problem).summary()) through the engine: two
    quick points (one switch from (pi, pi, 1, 1)), serial vs a process pool, bit for bit."""
    from acrobot_ocp.sweep import COMPARE_COLUMNS

    table = {
        "name": "cmp2",
        "z0": ["pi", "pi", 1.0, 1.0],
        "beta": 4.0,
        "evaluate": "compare",
        "grid": {"beta": [4.0, 5.0]},
    }
    serial = run_sweep(table, tmp_path / "serial", progress=False)
    procs = run_sweep(table, tmp_path / "processes", backend="processes", workers=2, progress=False)
    assert serial.header == ("point_id", "index", *COMPARE_COLUMNS)
    assert serial.status == procs.status == "complete"
    assert procs.records == serial.records
    for r in serial.records:
        assert r["status"] == "ok", r["message"]
        assert r["tf_optimal"] <= r["tf_feedback"] + 1e-9 and r["gap_percent"] >= -1e-7
        assert r["pmp_optimal_residual"] < 1e-6 and r["pmp_feedback_satisfied"] is False
