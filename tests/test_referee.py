"""The referee: controls from other tools, re-simulated and judged.

The referee is tested on answers whose quality is known: this toolkit's own optimal arcs
(exact to ~1e-10), its direct N = 100 controls (RK4 on a grid: a miss of order 1e-2 J), a
control pushed beyond the torque bound, one stopped early, the double integrator's closed-form
optimum; and on every malformed file a user could hand it.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from matplotlib.figure import Figure

import acrobot_ocp as ao
from acrobot_ocp.referee import (
    ControlVerification,
    ExternalControl,
    export_control,
    load_control,
    plot_verification,
    verify_control,
)


def _chain(chain, name: str):
    # simulate(problem, balance=False), solve_min_time(problem, feedback) and
    # refine(problem, direct, feedback=feedback), shared with the other modules that solve
    # Table I (tests/conftest.py).
    problem, direct, optimum = chain.problem(name), chain.direct(name), chain.optimum(name)
    assert optimum.status == "optimal", optimum.message
    return problem, direct, optimum


@pytest.fixture(scope="module")
def case3(table1_chain):
    return _chain(table1_chain, "table1_case3")


@pytest.fixture(scope="module")
def case2(table1_chain):
    return _chain(table1_chain, "table1_case2")


@pytest.fixture(params=["case3", "case2"])
def solved(request):
    return request.getfixturevalue(request.param)


# --------------------------------------------------------------------------- own round trips
@pytest.mark.parametrize("form", ["arcs", "switch_times"])
def test_own_optimum_round_trip_verifies_exactly(solved, form, tmp_path):
    problem, _, optimum = solved
    path = export_control(optimum, tmp_path / "optimal.json", kind=form)
    control = load_control(path, beta=problem.beta)
    assert control.kind == "arcs"
    np.testing.assert_array_equal(control.t[1:-1], optimum.switch_times)
    assert control.tf_claimed == optimum.tf
    v = verify_control(problem, control, optimum=optimum)
    # The exact arcs arrive at tf to about 1e-11 s and sit on the surface to about 2e-10 J;
    # the bounds leave a margin for other machines.
    assert v.status == "verified", v.message
    assert v.reached
    assert abs(v.t_reach - optimum.tf) <= 1e-9
    assert v.tf_verified == v.t_reach
    assert v.miss_abs <= 1e-9
    assert v.bound_violation == 0.0
    assert abs(v.gap_percent) <= 1e-7
    assert v.pmp is not None and v.pmp.satisfied, v.pmp_note
    assert v.pmp.max_residual <= 1e-8
    assert v.pmp.n_switches == len(optimum.switch_times)


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_own_direct_round_trip_misses_by_its_discretisation_error(solved, suffix, tmp_path):
    problem, direct, optimum = solved
    path = export_control(direct, tmp_path / f"direct{suffix}")
    control = load_control(path, hold="zoh")
    np.testing.assert_array_equal(control.t, direct.t_nodes)
    np.testing.assert_array_equal(control.u[:-1], direct.u)
    v = verify_control(problem, control, optimum=optimum)
    # RK4 on the grid under-predicts the energy gain (by 1e-4 to 1e-2 J on these cases), so
    # the exact trajectory crosses the surface a little before the claimed tf (under 1 ms).
    assert 1e-4 < v.miss_abs < 0.1
    assert v.miss > 0.0
    assert v.status == "verified", v.message
    assert v.t_reach < direct.tf
    assert direct.tf - v.t_reach < 1e-3
    # Never faster than the optimum: the exact first arrival of an admissible control.
    assert v.t_reach >= optimum.tf - 1e-9
    assert 0.0 <= v.gap_percent < 0.1
    assert v.pmp is not None


def test_bound_violation_is_flagged(case3):
    problem, _, optimum = case3
    t = np.concatenate([[0.0], optimum.switch_times, [optimum.tf]])
    u = 1.1 * np.asarray(optimum.arc_controls)
    v = verify_control(problem, ExternalControl("arcs", t, u, optimum.tf, "1.1 beta"))
    assert v.status == "bound_violation"
    assert v.bound_violation == pytest.approx(0.1 * problem.beta, abs=1e-12)
    assert v.u_max == pytest.approx(1.1 * problem.beta, abs=1e-12)
    assert math.isnan(v.tf_verified)
    # More torque pumps faster: it arrives well before the optimum and overshoots the surface.
    assert v.reached and v.t_reach < optimum.tf - 0.1
    assert "violates the torque bound by 0.4 N m" in v.message


def test_bound_within_solver_tolerance_is_not_a_violation(case3):
    problem, _, optimum = case3
    t = np.concatenate([[0.0], optimum.switch_times, [optimum.tf]])
    u = (1.0 + 1e-8) * np.asarray(optimum.arc_controls)
    v = verify_control(problem, ExternalControl("arcs", t, u, optimum.tf))
    assert v.bound_violation == pytest.approx(4e-8, rel=1e-6)
    assert v.status == "verified"


@pytest.mark.parametrize("kind", ["arcs", "zoh"])
def test_control_stopped_early_is_not_reached(case3, kind, tmp_path):
    problem, direct, optimum = case3
    source = optimum if kind == "arcs" else direct
    path = export_control(source, tmp_path / ("c.json" if kind == "arcs" else "c.npz"))
    control = load_control(path).truncated(source.tf - 0.2)
    assert control.tf_claimed == pytest.approx(source.tf - 0.2, abs=1e-15)
    v = verify_control(problem, control, optimum=optimum)
    assert v.status == "infeasible"
    assert not v.reached
    assert math.isnan(v.t_reach) and math.isnan(v.tf_verified) and math.isnan(v.gap_percent)
    # 0.2 s before its end the control is still some joules below the surface.
    assert -5.0 < v.miss < -1.0
    assert v.miss_abs == -v.miss
    assert "does not reach the target" in v.message
    assert v.pmp is not None and "not reached" in v.pmp_note


def test_foh_control_through_the_optimal_nodes(case3):
    """A first-order hold through samples of the bang-bang optimum smooths its switch: it
    verifies, slower than the optimum, and gets no PMP check."""
    problem, _, optimum = case3
    t = np.linspace(0.0, optimum.tf, 201)
    exact = ExternalControl(
        "arcs", np.r_[0.0, optimum.switch_times, optimum.tf], np.asarray(optimum.arc_controls)
    )
    foh = ExternalControl("foh", t, exact.value(t), optimum.tf, "foh")
    v = verify_control(problem, foh, optimum=optimum)
    assert v.pmp is None and "first-order-hold" in v.pmp_note
    assert v.bound_violation == 0.0
    # The ramp over the switch's interval loses a little pumping: it misses, by a few mJ.
    assert v.status == "infeasible"
    assert -0.1 < v.miss < 0.0
    assert foh.value(optimum.tf) == pytest.approx(optimum.arc_controls[-1])


def test_first_arrival_before_the_claim(case3):
    """A tool that claims more time than its control needs: verified at the first arrival."""
    problem, _, optimum = case3
    t = np.array([0.0, *optimum.switch_times, optimum.tf + 0.05])
    c = ExternalControl("arcs", t, np.asarray(optimum.arc_controls), source="late claim")
    v = verify_control(problem, c, optimum=optimum)
    assert v.status == "verified"
    assert abs(v.t_reach - optimum.tf) <= 1e-9
    assert v.tf_claimed == pytest.approx(optimum.tf + 0.05)
    assert v.miss > 0.0


def test_report_is_plain_data_and_plots(case3):
    problem, direct, optimum = case3
    v = verify_control(
        problem,
        ExternalControl("zoh", direct.t_nodes, direct.u, direct.tf, "direct", direct.z_nodes),
        optimum=optimum,
    )
    assert isinstance(v, ControlVerification)
    data = v.to_dict(samples=True)
    text = json.dumps(data, allow_nan=False)
    assert json.loads(text)["status"] == "verified"
    assert data["pmp"]["status"] in ("ok", "not_bang_bang")
    assert len(data["samples"]["t"]) == len(v.t) == v.z.shape[0] == v.g.shape[0]
    assert v.t[0] == 0.0 and v.t[-1] == pytest.approx(direct.tf + v.time_tol)
    assert v.problem is problem
    early = verify_control(problem, ExternalControl("zoh", direct.t_nodes, direct.u).truncated(1.0))
    assert early.to_dict()["t_reach"] is None
    fig = v.plot()
    assert isinstance(fig, Figure)
    assert len(fig.axes[0].lines) >= 4  # re-simulated, claimed nodes, surface, tf, arrival
    fig2 = plot_verification(early, fig=fig)
    assert fig2 is fig
    assert len(v.summary().splitlines()) == 4  # message, arrival, PMP, gap


# ------------------------------------------------------------------------- double integrator
def test_double_integrator_optimum_reaches_the_origin(tmp_path):
    problem = ao.Problem(ao.DoubleIntegrator(), np.array([1.0, 0.0]), beta=1.0)
    exact = ao.double_integrator_optimum(problem.z0, problem.beta)
    t = np.array([0.0, exact.switch_time, exact.tf])
    control = ExternalControl("arcs", t, np.asarray(exact.arc_controls), exact.tf, "closed form")
    path = export_control(control, tmp_path / "di.json", kind="arcs")
    v = verify_control(problem, load_control(path), optimum=exact.tf)
    assert v.status == "verified", v.message
    assert v.miss_abs <= 1e-10  # the norm |z(tf)|
    assert v.t_reach == exact.tf and v.gap_percent == 0.0
    assert v.pmp is not None and v.pmp.satisfied
    assert plot_verification(v) is not None
    short = verify_control(problem, control.truncated(1.9))
    assert short.status == "infeasible"
    assert short.miss == pytest.approx(math.hypot(0.005, 0.1), rel=1e-9)  # z(1.9) = (0.005, -0.1)


# ----------------------------------------------------------------------- malformed inputs
_BAD_FILES = {
    "empty.csv": ("", "empty"),
    "comments_only.csv": ("# t,u\n\n", "empty"),
    "one_column.csv": ("0\n1\n2\n", "columns"),
    "three_columns.csv": ("0,1,2\n1,1,2\n", "columns"),
    "one_row.csv": ("t,u\n0,1\n", "at least 2 times"),
    "decreasing.csv": ("t,u\n0,1\n0.5,1\n0.4,1\n", "increase strictly"),
    "repeated.csv": ("t,u\n0,1\n0.5,1\n0.5,1\n", "increase strictly"),
    "nan.csv": ("t,u\n0,1\n0.5,nan\n1,1\n", "NaN or inf"),
    "inf_time.csv": ("t,u\n0,1\ninf,1\n", "NaN or inf"),
    "text.csv": ("t,u\n0,1\n0.5,fast\n", "not a number"),
    "ragged.csv": ("t,u\n0,1\n0.5\n", "columns"),
    "bad_header.csv": ("time,torque\n0,1\n1,1\n", "header"),
    "late_start.csv": ("t,u\n0.1,1\n1,1\n", "first time must be 0"),
    "no_u.npz": ({"t": [0.0, 1.0]}, "missing array"),
    "length.npz": ({"t": [0.0, 1.0, 2.0], "u": [1.0], "hold": "foh"}, "need 3 torques"),
    "shape.npz": ({"t": [[0.0, 1.0], [2.0, 3.0]], "u": [1.0, 1.0], "hold": "zoh"}, "1-D"),
    "cubic.npz": ({"t": [0.0, 1.0], "u": [1.0, 1.0], "hold": "cubic"}, "unknown hold"),
    "no_hold.npz": ({"t": [0.0, 1.0], "u": [1.0, 1.0]}, "pass hold="),
    "garbage.npz": (b"not a zip archive", "not a readable NPZ"),
    "syntax.json": ('{"arcs": [[0, 1, 4]', "not valid JSON"),
    "list.json": ("[[0, 1, 4]]", "top level must be an object"),
    "no_keys.json": ('{"controls": []}', "exactly one of the keys"),
    "gap.json": ('{"arcs": [[0, 1, 4], [1.5, 2, -4]]}', "contiguous"),
    "short_arc.json": ('{"arcs": [[0, 1]]}', "must be [t0, t1, u]"),
    "empty_arcs.json": ('{"arcs": []}', "non-empty"),
    "no_first_sign.json": ('{"switch_times": [0.5], "tf": 1.0}', "first_sign"),
    "sign.json": ('{"switch_times": [0.5], "tf": 1.0, "first_sign": 0, "beta": 4}', "+1 or -1"),
    "switch_after_tf.json": (
        '{"switch_times": [0.5, 1.5], "tf": 1.0, "first_sign": 1, "beta": 4}',
        "increase strictly",
    ),
    "tf_beyond.json": ('{"arcs": [[0, 1, 4]], "tf": 2.0}', "beyond the last time"),
    "unknown.txt.gz": ("0,1\n", "unknown file type"),
}


def _write(path, content):
    if isinstance(content, dict):
        np.savez(path, **{k: np.asarray(v) for k, v in content.items()})
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)


@pytest.mark.parametrize("name", sorted(_BAD_FILES))
def test_malformed_file_is_one_line_naming_the_file(name, tmp_path):
    content, fault = _BAD_FILES[name]
    path = tmp_path / name
    _write(path, content)
    hold = "zoh" if path.suffix == ".csv" else None
    with pytest.raises(ValueError) as info:
        load_control(path, hold=hold, beta=None)
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith(f"{path}: ")
    assert fault in text, text


@pytest.mark.parametrize(
    ("make", "kwargs", "fault"),
    [
        (lambda d: d / "missing.csv", {"hold": "zoh"}, "no such file"),
        (lambda d: d, {"hold": "zoh"}, "not a file"),
        (lambda d: _text(d / "ok.csv", "t,u\n0,1\n1,1\n"), {}, "pass hold="),
        (lambda d: _text(d / "ok.csv", "t,u\n0,1\n1,1\n"), {"hold": "linear"}, "unknown hold"),
        (lambda d: _text(d / "a.json", '{"arcs": [[0, 1, 4]]}'), {"hold": "foh"}, "piecewise"),
        (
            lambda d: _text(d / "s.json", '{"switch_times": [0.5], "tf": 1, "first_sign": 1}'),
            {},
            "need beta",
        ),
        (lambda d: _text(d / "ok.csv", "t,u\n0,1\n1,1\n"), {"hold": "zoh", "tf": 3.0}, "beyond"),
    ],
)
def test_bad_path_or_arguments_are_one_line(make, kwargs, fault, tmp_path):
    path = make(tmp_path)
    with pytest.raises(ValueError) as info:
        load_control(path, **kwargs)
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"{path}: ") and fault in text, text


def _text(path, content):
    path.write_text(content)
    return path


def test_well_formed_files_read(tmp_path):
    csv_path = _text(tmp_path / "c.csv", "# from a tool\nt, u\n0, 1\n0.5, -1\n1.0, nan\n")
    c = load_control(csv_path, hold="zoh", tf=0.9)
    assert c.kind == "zoh" and c.tf_claimed == 0.9 and c.horizon == 0.9
    assert c.u.tolist() == [1.0, -1.0, -1.0]  # the unused last value of a zero-order hold
    assert c.arcs == [(0.0, 0.5, 1.0), (0.5, 0.9, -1.0)]
    plain = load_control(_text(tmp_path / "p.csv", "0,0\n2,4\n"), hold="foh")
    assert plain.value([1.0]).tolist() == [2.0] and math.isnan(plain.tf_claimed)
    s = load_control(
        _text(tmp_path / "s.json", '{"switch_times": [0.25, 0.5], "tf": 1, "first_sign": -1}'),
        beta=2.0,
    )
    assert s.u.tolist() == [-2.0, 2.0, -2.0, -2.0] and s.tf_claimed == 1.0
    np.savez(tmp_path / "n.npz", t=[0.0, 1.0], u=[3.0], hold="zoh", tf=1.0, source="peer")
    n = load_control(tmp_path / "n.npz")
    assert n.source == "peer" and n.u.tolist() == [3.0, 3.0]
    with pytest.raises(ValueError, match="the file says hold 'zoh', the caller 'foh'"):
        load_control(tmp_path / "n.npz", hold="foh")


def test_invalid_arguments_of_verify(case3):
    problem, direct, _ = case3
    with pytest.raises(ValueError, match="ExternalControl"):
        verify_control(problem, direct)
    c = ExternalControl("zoh", direct.t_nodes, direct.u)
    with pytest.raises(ValueError, match="rtol"):
        verify_control(problem, c, rtol=0.0)
    with pytest.raises(ValueError, match="optimum"):
        verify_control(problem, c, optimum="fast")
    with pytest.raises(ValueError, match="columns"):
        verify_control(problem, ExternalControl("zoh", [0.0, 1.0], [1.0], z=np.zeros((2, 3))))
    with pytest.raises(ValueError, match="an OCPResult exports as 'zoh'"):
        export_control(direct, "x.npz", kind="foh")
    with pytest.raises(ValueError, match="needs an OptimalResult"):
        export_control([1, 2], "x.json")
