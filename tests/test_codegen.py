"""Back ends agree (NumPy batch, scalar math, CasADi SX, compiled C); the C cache and fallback."""

from __future__ import annotations

import subprocess
import warnings
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from acrobot_ocp import codegen
from acrobot_ocp.codegen import FUNCTION_NAMES, cache_dir, compile_functions, generate
from acrobot_ocp.dynamics import make_acrobot
from acrobot_ocp.params import load_model

N_STATES = 100
TOL = 1e-12  # relative, the bound for back-end agreement


def _states(n: int = N_STATES, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    z = np.column_stack([rng.uniform(-np.pi, np.pi, (n, 2)), rng.uniform(-5.0, 5.0, (n, 2))])
    lam = rng.normal(size=(n, 4))
    return z, lam


def _call_casadi(fn: ca.Function, name: str, z: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Evaluate a CasADi function column by column (it maps over 4 x n inputs) as (n, ...)."""
    n = z.shape[0]
    args = [z.T] if name != "lam_f_zz" else [z.T, lam.T]
    out = np.array(fn(*args))
    rows = fn.size1_out(0)
    cols = fn.size2_out(0)
    # n outputs of shape rows x cols stacked horizontally.
    out = out.reshape(rows, n, cols).transpose(1, 0, 2)
    return out[:, :, 0] if cols == 1 else out


def _assert_close(a: np.ndarray, b: np.ndarray, what: str) -> float:
    """Max relative difference, scaled per entry by max(1, |a|); returns it."""
    rel = np.max(np.abs(a - b) / np.maximum(1.0, np.abs(a)))
    assert rel <= TOL, f"{what}: relative difference {rel:.3g} > {TOL}"
    return float(rel)


@pytest.fixture(scope="module")
def compiled_acrobot(tmp_path_factory):
    """The default model with compiled C, built into a private cache folder."""
    params = load_model()
    funcs = generate(params)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ACROBOT_OCP_CACHE", str(tmp_path_factory.mktemp("c_cache")))
        compiled = compile_functions(funcs.casadi)
    assert compiled is not None, "gcc is on the machine: the C back end must build"
    return funcs, compiled


@pytest.mark.parametrize("name", FUNCTION_NAMES)
def test_back_ends_agree(compiled_acrobot, name):
    funcs, compiled = compiled_acrobot
    z, lam = _states()
    with_lam = name == "lam_f_zz"
    ref = funcs.numpy[name](z, lam if with_lam else None)
    single = np.stack([funcs.math[name](z[k], lam[k] if with_lam else None) for k in range(len(z))])
    ref2 = ref if ref.ndim > 1 else ref[:, None]
    cas = _call_casadi(funcs.casadi[name], name, z, lam)
    cc = _call_casadi(compiled[name], name, z, lam)
    assert np.all(np.isfinite(ref))
    assert single.shape == ref.shape
    _assert_close(ref, single, f"{name}: numpy vs math")
    _assert_close(ref2.reshape(cas.shape), cas, f"{name}: numpy vs casadi")
    _assert_close(cas, cc, f"{name}: casadi vs compiled")


def test_compiled_acrobot_through_make_acrobot(tmp_path, monkeypatch):
    monkeypatch.setenv("ACROBOT_OCP_CACHE", str(tmp_path))
    # Parameters nobody else uses (make_acrobot caches per parameter set), so that the library
    # is built here, in this folder; the damping makes f differ from the undamped preset's.
    params = replace(load_model("gymnasium_book"), b1=0.0123, b2=0.0456, name="codegen_test")
    acro = make_acrobot(params, compiled=True)
    assert acro.compiled is not None and set(acro.compiled) == set(FUNCTION_NAMES)
    assert len(list(tmp_path.glob("acrobot_*.so"))) == 1
    assert make_acrobot(params, compiled=True) is acro
    z, _ = _states(20, seed=3)
    _assert_close(acro.f(z), _call_casadi(acro.compiled["f"], "f", z, z), "f compiled")
    _assert_close(
        acro.jac_f(z), _call_casadi(acro.compiled["jac_f"], "jac_f", z, z), "jac_f compiled"
    )


def test_compiled_cache_is_reused(tmp_path, monkeypatch):
    funcs = generate(load_model("spong1995"))
    first = compile_functions(funcs.casadi, directory=tmp_path, tag="t")
    assert first is not None
    libs = list(tmp_path.glob("t_*.so"))
    assert len(libs) == 1
    stat = libs[0].stat()
    assert not [p for p in tmp_path.iterdir() if p.is_dir()]  # the build folder is removed

    def no_compiler(*args, **kwargs):
        raise AssertionError("recompiled although the library is cached")

    monkeypatch.setattr(subprocess, "run", no_compiler)
    second = compile_functions(funcs.casadi, directory=tmp_path, tag="t")
    assert second is not None
    assert list(tmp_path.glob("t_*.so")) == libs
    after = libs[0].stat()
    assert (after.st_mtime_ns, after.st_ino) == (stat.st_mtime_ns, stat.st_ino)
    z, _ = _states(5)
    np.testing.assert_array_equal(np.array(first["f"](z.T)), np.array(second["f"](z.T)))


def test_cache_key_depends_on_the_parameters(tmp_path):
    a = generate(load_model("spong1995")).casadi
    b = generate(load_model("gymnasium_book")).casadi
    assert compile_functions({"f": a["f"]}, directory=tmp_path) is not None
    assert compile_functions({"f": b["f"]}, directory=tmp_path) is not None
    assert len(list(tmp_path.glob("*.so"))) == 2


def test_no_compiler_falls_back_with_a_warning(tmp_path, monkeypatch):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(codegen.shutil, "which", lambda name: None)
    funcs = generate(load_model())
    with pytest.warns(UserWarning, match="no C compiler found"):
        assert compile_functions(funcs.casadi, directory=tmp_path) is None
    assert not list(tmp_path.iterdir())
    with pytest.warns(UserWarning, match="no C compiler found"):
        fallback = generate(load_model(), compiled=True)
    assert fallback.compiled is None
    z, _ = _states(3)
    np.testing.assert_allclose(fallback.numpy["f"](z), funcs.numpy["f"](z), rtol=0, atol=0)


def test_failing_compiler_falls_back_with_a_warning(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "false")  # exists on every POSIX machine and always fails
    funcs = generate(load_model())
    with pytest.warns(UserWarning, match=r"C compilation failed \(false\)"):
        assert compile_functions({"f": funcs.casadi["f"]}, directory=tmp_path) is None
    assert not list(tmp_path.glob("*.so"))


def test_damaged_cached_library_falls_back_with_a_warning(tmp_path):
    funcs = generate(load_model())
    assert compile_functions({"f": funcs.casadi["f"]}, directory=tmp_path, tag="d") is not None
    (lib,) = tmp_path.glob("d_*.so")
    lib.write_bytes(b"not a shared library")
    with pytest.warns(UserWarning, match="cannot load"):
        assert compile_functions({"f": funcs.casadi["f"]}, directory=tmp_path, tag="d") is None


def test_cache_dir_from_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("ACROBOT_OCP_CACHE", str(tmp_path / "x"))
    assert cache_dir() == tmp_path / "x"
    monkeypatch.delenv("ACROBOT_OCP_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_dir() == tmp_path / "acrobot_ocp"


def test_casadi_function_signatures():
    funcs = generate(load_model())
    shapes = {
        "f": (4, 1),
        "jac_f": (4, 4),
        "energy": (1, 1),
        "chi": (1, 1),
        "grad_S": (4, 1),
        "hess_S": (4, 4),
        "lam_f_zz": (4, 4),
    }
    for name, shape in shapes.items():
        fn = funcs.casadi[name]
        assert fn.name() == name
        assert fn.n_in() == (2 if name == "lam_f_zz" else 1)
        assert fn.size_in(0) == (4, 1)
        assert fn.size_out(0) == shape
        assert fn.name_out(0) == name
    # Symbolic use inside a larger graph: jac_f is the CasADi Jacobian of f.
    z = ca.SX.sym("z", 4)
    jac = ca.Function("j", [z], [ca.jacobian(funcs.casadi["f"](z), z)])
    zs, _ = _states(10, seed=7)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for zk in zs:
            np.testing.assert_allclose(
                np.array(jac(zk)), np.array(funcs.casadi["jac_f"](zk)), rtol=1e-12, atol=1e-12
            )


_PRINT_VALUES = """
import sys
import numpy as np
from acrobot_ocp.dynamics import make_acrobot
from acrobot_ocp.model import derivation_count
a = make_acrobot()
rng = np.random.default_rng(1)
z, lam = rng.normal(size=(20, 4)), rng.normal(size=(20, 4))
parts = [a.f(z), a.jac_f(z), a.lam_f_zz(z, lam), a.f(z[0]), a.lam_f_zz(z[0], lam[0]),
         np.array(a.casadi["lam_f_zz"](z[0], lam[0])),
         np.array(a.parametric["f"](z[1], a.parameter_vector))]
print(derivation_count(), "sympy" in sys.modules,
      np.concatenate([np.ravel(p) for p in parts]).tobytes().hex())
"""


def test_disk_cache_of_the_derivation_gives_the_same_numbers(tmp_path):
    """A fresh process on a warm cache derives nothing, does not import sympy, and evaluates
    bit for bit what the first one did; a damaged cache entry is rebuilt, with the same
    numbers."""
    import os
    import sys

    env = {**os.environ, "ACROBOT_OCP_CACHE": str(tmp_path)}

    def run() -> tuple[str, str, str]:
        out = subprocess.run(
            [sys.executable, "-c", _PRINT_VALUES],
            capture_output=True,
            text=True,
            check=True,
            env=env,
            timeout=600,
        ).stdout.split()
        return out[0], out[1], out[2]

    derived, used_sympy, cold = run()
    assert (derived, used_sympy) == ("1", "True")
    entries = sorted(p.name for p in tmp_path.glob("*.pickle"))
    assert [n.split("_")[0] for n in entries] == ["derivation", "lambdified"]
    assert run() == ("0", "False", cold)
    for entry in tmp_path.glob("*.pickle"):
        entry.write_bytes(entry.read_bytes()[:-7])  # truncated: fails its checksum
    assert run() == ("1", "True", cold)


def test_printed_functions_need_no_sympy_to_run():
    """What a warm run reads instead of the derivation: the value shapes of
    ``codegen.SIGNATURES`` are the derivation's, and a printed source gets the very
    functions lambdify would bind (``math.sin``, ``numpy.sin``, ``casadi.sin``), so it
    computes the same numbers."""
    from acrobot_ocp.model import derive

    model = derive()
    for name, (shape, with_lam) in codegen.SIGNATURES.items():
        expr, takes_lam = codegen._sources(model)[name]
        rows, cols = expr.shape
        assert shape == ((rows,) if cols == 1 else (rows, cols)) and with_lam == takes_lam
    for module in ("math", "numpy", "casadi"):
        codegen._lambdified("f", module)  # printed (and kept) if this cache lacks it
        source = codegen._printed()[("f", module)]
        code = compile(source, "<printed>", "exec")
        plain = codegen._plain_namespace(code, module)
        assert plain is not None and {"sin", "cos"} <= set(plain)
        bound = codegen._namespace(module)
        assert all(plain[k] is bound[k] for k in plain), module
    # A name the module lacks leaves it to lambdify's namespace.
    assert codegen._plain_namespace(compile("x = besselj(1)", "<p>", "exec"), "math") is None
