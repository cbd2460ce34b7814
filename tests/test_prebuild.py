"""The prebuilt cache: what an installed wheel carries so that its first run compiles nothing.

The quick tests check the lookup order (user cache, then prebuilt, never written to) on a
small library and on the derivation entry; the heavy one runs the prebuild as the wheel's
build hook does and then a ``compare`` on an empty user cache, which must compile nothing
and derive nothing.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from acrobot_ocp.codegen import compile_count, compile_functions
from acrobot_ocp.disk_cache import (
    cache_dir,
    find_cached,
    prebuilt_dir,
    read_entry,
    store_entry,
)
from acrobot_ocp.model import cached_derivation, derivation_count, derivation_key

ROOT = Path(__file__).resolve().parent.parent


def _square() -> dict[str, ca.Function]:
    x = ca.SX.sym("x", 2)
    return {"square_pb": ca.Function("square_pb", [x], [x * x])}


@pytest.fixture
def caches(tmp_path, monkeypatch):
    """An empty user cache and a prebuilt folder, both private to the test."""
    user, prebuilt = tmp_path / "user", tmp_path / "prebuilt"
    prebuilt.mkdir()
    monkeypatch.setenv("ACROBOT_OCP_CACHE", str(user))
    monkeypatch.setenv("ACROBOT_OCP_PREBUILT", str(prebuilt))
    return user, prebuilt


def test_prebuilt_folder_from_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("ACROBOT_OCP_PREBUILT", str(tmp_path))
    assert prebuilt_dir() == tmp_path
    monkeypatch.setenv("ACROBOT_OCP_PREBUILT", "")
    assert prebuilt_dir() is None


def test_user_cache_wins_over_prebuilt(caches):
    user, prebuilt = caches
    assert find_cached("entry.so") is None
    (prebuilt / "entry.so").write_bytes(b"prebuilt")
    assert find_cached("entry.so") == prebuilt / "entry.so"
    user.mkdir()
    (user / "entry.so").write_bytes(b"user")
    assert find_cached("entry.so") == user / "entry.so"


def test_library_from_prebuilt_compiles_nothing(caches):
    user, prebuilt = caches
    # The library as the wheel's build made it: compiled into the prebuilt folder.
    assert compile_functions(_square(), directory=prebuilt, tag="pb") is not None
    before = compile_count()
    lib = compile_functions(_square(), tag="pb")
    assert lib is not None
    assert compile_count() == before
    assert not user.exists() or not list(user.glob("*.so"))  # nothing written to the user cache
    np.testing.assert_array_equal(np.asarray(lib["square_pb"]([3.0, -2.0])).ravel(), [9.0, 4.0])


def test_prebuilt_library_needs_no_compiler(caches, monkeypatch, recwarn):
    """Installed where there is no C compiler (a slim image), the wheel's libraries serve."""
    _, prebuilt = caches
    assert compile_functions(_square(), directory=prebuilt, tag="pb_nocc") is not None
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(prebuilt))  # no gcc, cc or clang on it
    lib = compile_functions(_square(), tag="pb_nocc")
    assert lib is not None
    assert not [w for w in recwarn if "compiler" in str(w.message)]
    np.testing.assert_array_equal(np.asarray(lib["square_pb"]([2.0, 5.0])).ravel(), [4.0, 25.0])


def test_prebuilt_library_that_does_not_load_is_built_in_the_user_cache(caches):
    """A shipped library this machine cannot load (another libc, damage) is not the end of
    compiled code: it is built again where the user's cache is."""
    user, prebuilt = caches
    assert compile_functions(_square(), directory=prebuilt, tag="pb_bad") is not None
    (shipped,) = prebuilt.glob("pb_bad_*.so")
    shipped.write_bytes(b"not a shared library for this machine")
    before = compile_count()
    lib = compile_functions(_square(), tag="pb_bad")
    assert lib is not None
    assert compile_count() == before + 1
    assert [p.name for p in user.glob("pb_bad_*.so")] == [shipped.name]


def test_library_compiles_into_user_cache_without_prebuilt(caches, monkeypatch):
    user, _ = caches
    monkeypatch.setenv("ACROBOT_OCP_PREBUILT", "")
    before = compile_count()
    assert compile_functions(_square(), tag="pb_user") is not None
    assert compile_count() == before + 1
    assert len(list(user.glob("pb_user_*.so"))) == 1


def test_entries_read_from_prebuilt_and_checked(caches):
    user, prebuilt = caches
    store_entry(prebuilt / "e.pickle", "key", {"a": 1})
    assert read_entry("e.pickle", "key") == {"a": 1}
    assert read_entry("e.pickle", "another key") is None  # a stale entry is not used
    store_entry(user / "e.pickle", "key", {"a": 2})
    assert read_entry("e.pickle", "key") == {"a": 2}


def test_derivation_from_prebuilt_derives_nothing(caches):
    user, prebuilt = caches
    cached_derivation(prebuilt)  # what the prebuild leaves there (derived once if missing)
    before = derivation_count()
    cached_derivation()
    assert derivation_count() == before
    assert not (user / f"derivation_{derivation_key()}.pickle").exists()
    assert cache_dir() == user


@pytest.mark.heavy
def test_prebuild_then_first_compare_compiles_nothing(tmp_path):
    """The build hook's prebuild, then a first ``compare`` on an empty user cache: every
    library, the derivation and the printed sources come from the prebuilt folder."""
    prebuilt, user = tmp_path / "prebuilt", tmp_path / "user"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    env.pop("ACROBOT_OCP_PREBUILT", None)
    made = subprocess.run(
        [sys.executable, "-m", "acrobot_ocp.prebuild", str(prebuilt)],
        env=env, capture_output=True, text=True, check=False, timeout=900,
    )  # fmt: skip
    assert made.returncode == 0, made.stderr[-2000:]
    assert len(list(prebuilt.glob("*.so"))) >= 4
    assert not list(prebuilt.glob("*.lock"))
    env.update(ACROBOT_OCP_CACHE=str(user), ACROBOT_OCP_PREBUILT=str(prebuilt))
    # Another problem than the prebuild's own (Table I case 3): the libraries serve it too.
    problem = ROOT / "problems" / "table1_case1.toml"
    run = subprocess.run(
        [sys.executable, "-m", "acrobot_ocp.cli", "compare", str(problem)],
        env=env, capture_output=True, text=True, check=False, timeout=600,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    assert "4.7631901830" in run.stdout
    written = sorted(p.name for p in user.glob("*")) if user.exists() else []
    assert written == []
