"""Parameters as run-time inputs: one compiled library serves every model."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from acrobot_ocp import codegen
from acrobot_ocp.codegen import (
    FUNCTION_NAMES,
    compile_functions,
    generate,
    parameter_names,
    parameter_vector,
    parametric_functions,
)
from acrobot_ocp.dynamics import make_acrobot, parametric_model
from acrobot_ocp.ocp.transcription import RK4, build_nlp
from acrobot_ocp.params import available_models, load_model
from acrobot_ocp.reference import DoubleIntegrator
from acrobot_ocp.sweep import point_problem, run_sweep, sweep_spec_from_dict
from acrobot_ocp.sweep.points import DIRECT_COLUMNS, FEEDBACK_COLUMNS, direct_point, with_inputs


def _states(n: int = 20, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    z = np.column_stack([rng.uniform(-np.pi, np.pi, (n, 2)), rng.uniform(-5.0, 5.0, (n, 2))])
    return z, rng.normal(size=(n, 4))


def _spec(**changes):
    """A small feedback-only sweep around the hanging position (cheap points)."""
    table = {
        "name": "model_axes",
        "eps": 0.1,
        "beta": 4.0,
        "z0": ["pi", 0.0, 0.0, 0.5],
        "evaluate": "feedback",
        "grid": {"z3": [-0.2, 0.2]},
    }
    table.update(changes)
    return table


def _models():
    damped = replace(load_model(), b1=0.05, b2=0.02, name="damped")
    return [*(load_model(m) for m in available_models()), damped]


@pytest.mark.parametrize("params", _models(), ids=lambda p: p.name)
def test_parametric_functions_equal_the_bound_ones(params):
    """``fn(z, p)`` at the model's ``p`` is ``model.casadi[fn](z)`` to rounding, for every
    function and model (damping included)."""
    funcs = generate(params)
    assert funcs.p.shape == (len(parameter_names(params.damped)),)
    np.testing.assert_array_equal(funcs.p, parameter_vector(params))
    z, lam = _states()
    for name in FUNCTION_NAMES:
        args = [z.T, lam.T] if name == "lam_f_zz" else [z.T]
        bound = np.array(funcs.casadi[name](*args))
        free = np.array(funcs.parametric[name](*args, funcs.p))
        scale = np.maximum(1.0, np.abs(bound))
        assert np.max(np.abs(free - bound) / scale) <= 1e-13, name


def test_the_parametric_code_depends_on_the_damping_only():
    a, b = make_acrobot("spong1995"), make_acrobot("gymnasium_book")
    assert a.parametric is b.parametric is parametric_functions(False)
    assert a.structure_key == b.structure_key
    damped = make_acrobot(replace(load_model(), b2=0.1))
    assert damped.structure_key != a.structure_key
    assert damped.parametric["f"].size1_in(1) == 8 and a.parametric["f"].size1_in(1) == 6
    # The serialised code (what keys the compiled-C cache) is the same for two models.
    sa = {k: f.serialize() for k, f in a.parametric.items()}
    sb = {k: f.serialize() for k, f in b.parametric.items()}
    assert sa == sb


def test_compiled_model_functions_build_one_library_for_every_model(tmp_path, monkeypatch):
    """Two models with ``compiled=True`` in an empty cache: one compile, and the compiled
    functions (bound to each model's numbers) agree with the SX ones."""
    monkeypatch.setenv("ACROBOT_OCP_CACHE", str(tmp_path))
    before = codegen.compile_count()
    funcs = [generate(load_model(m), compiled=True) for m in ("spong1995", "gymnasium_book")]
    assert codegen.compile_count() - before == 1
    assert len(list(tmp_path.glob("*.so"))) == 1
    z, lam = _states()
    for f in funcs:
        assert f.compiled is not None and set(f.compiled) == set(FUNCTION_NAMES)
        for name in ("f", "jac_f", "energy", "lam_f_zz"):
            args = [z.T, lam.T] if name == "lam_f_zz" else [z.T]
            ref = np.array(f.casadi[name](*args))
            np.testing.assert_allclose(
                np.array(f.compiled[name](*args)), ref, rtol=1e-13, atol=1e-13
            )


def test_compile_count_counts_cache_misses_only(tmp_path):
    f = parametric_functions(False)["chi"]
    before = codegen.compile_count()
    assert compile_functions({"chi": f}, directory=tmp_path, tag="cnt") is not None
    assert compile_functions({"chi": f}, directory=tmp_path, tag="cnt") is not None
    assert codegen.compile_count() - before == 1


def test_parametric_view_of_a_model_without_parameters():
    view = parametric_model(DoubleIntegrator())
    assert view.p.shape == (0,) and view.nx == 2
    z = np.array([0.3, -1.2])
    np.testing.assert_array_equal(
        np.array(view.functions["f"](z, ca.DM(0, 1))).ravel(), [-1.2, 0.0]
    )
    assert parametric_model(DoubleIntegrator()).cache_key == view.cache_key


def test_direct_solver_of_a_new_model_compiles_nothing():
    """The RK4 interval functions take ``p``: the NLP of a never-seen parameter set reuses
    the library of the first model (whatever the state of the disk cache)."""
    # The default substeps: the library the other direct solves use, so that a cold cache
    # does not compile one for this test alone (the property does not depend on substeps).
    method = RK4()
    ipopt = (("print_level", 0),)
    build_nlp(make_acrobot(), 10, method, ipopt, None)
    before = codegen.compile_count()
    for m2 in (1.7, 2.3):
        model = make_acrobot(replace(load_model(), m2=m2, name=f"m2={m2}"))
        built = build_nlp(model, 10, method, ipopt, None)
        assert built.N == 10
    assert codegen.compile_count() == before


# ------------------------------------------------------------------------ sweeps over the model
def test_model_axes_points_carry_their_model():
    """A mass-ratio axis: the model varies slowest, each point carries its parameters (m2 =
    ratio * m1, the rest of the preset kept), and the ids of the state grid are unchanged."""
    spec = sweep_spec_from_dict(_spec(grid={"mass_ratio": [1.5, 2.5], "z3": [-0.2, 0.2]}))
    assert len(spec) == 4 and spec.model_axes == ("mass_ratio",)
    assert set(spec.varying) == {"z3", "mass_ratio"}
    ratios = [p["model_axes"]["mass_ratio"] for p in spec.points]
    assert ratios == [1.5, 1.5, 2.5, 2.5]
    base = point_problem(sweep_spec_from_dict(_spec()).points[0]).model.params
    for p, ratio in zip(spec.points, ratios, strict=True):
        params = point_problem(p).model.params
        assert params.m2 == ratio * base.m1 and params.m1 == base.m1 and params.I2 == base.I2
    assert len({p["id"] for p in spec.points}) == 4
    # The state-only grid keeps its ids (no model table in its points).
    assert sweep_spec_from_dict(_spec()).points[0]["model"] == "banavar_mahindrakar"
    cols = with_inputs(FEEDBACK_COLUMNS, spec.model_axes)
    assert cols[: cols.index("eps") + 2][-2:] == ("eps", "mass_ratio")


def test_invalid_model_axis_values_fail_at_load():
    with pytest.raises(ValueError, match="lc2"):
        sweep_spec_from_dict(_spec(grid={"l2": [0.5, 2.0]}))  # lc2 = 1 m > l2
    with pytest.raises(ValueError, match="m2"):
        sweep_spec_from_dict(_spec(grid={"mass_ratio": [-1.0, 2.0]}))


def test_parameter_sweep_compiles_nothing_after_the_first_point(tmp_path):
    """Three masses of link 2 through the direct solver: whatever the first point compiles
    (nothing on a warm cache), no later point compiles (counted by codegen.compile_count)."""

    def counted(point):
        return {**direct_point(point), "compiles": codegen.compile_count()}

    table = {
        "name": "m2",
        "z0": ["pi", 0.0, 0.0, 0.5],
        "beta": 4.0,
        "evaluate": "direct",
        "grid": {"m2": [1.8, 2.0, 2.2]},
        "direct": {"N": 40},
    }
    result = run_sweep(
        table, tmp_path, point_fn=counted, columns=(*DIRECT_COLUMNS, "compiles"), progress=False
    )
    assert result.status == "complete"
    counts = [r["compiles"] for r in result.records]
    assert counts[1:] == [counts[0]] * 2
    for r in result.records:
        assert r["direct_success"] is True, r["message"]
        assert r["tf_direct"] <= r["tf_feedback"] + 1e-6
    # The table says which model each row is: the swept parameter is a column after eps.
    assert result.header[result.header.index("eps") + 1] == "m2"
    assert [float(r["m2"]) for r in result.records] == pytest.approx([1.8, 2.0, 2.2])
