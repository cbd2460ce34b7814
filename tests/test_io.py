"""JSON/NPZ round trips of the result types are exact; foreign classes are refused."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from acrobot_ocp import io
from acrobot_ocp.pmp import verify
from acrobot_ocp.problem import Problem, load_problem
from acrobot_ocp.simulate import simulate


def assert_same(a, b, path="result"):
    """Deep equality: arrays bit-identical (dtype, shape, values), everything else ==."""
    if isinstance(a, Problem):
        assert a.to_dict() == b.to_dict(), path
    elif dataclasses.is_dataclass(a):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            va, vb = getattr(a, f.name), getattr(b, f.name)
            if callable(va) and not dataclasses.is_dataclass(va):
                assert vb is None, f"{path}.{f.name}"  # dense outputs are not written
            else:
                assert_same(va, vb, f"{path}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, path
        assert np.array_equal(a, b, equal_nan=True), path
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, dict) or hasattr(a, "items"):
        assert set(a) == set(b), path
        for k in a:
            assert_same(a[k], b[k], f"{path}[{k!r}]")
    elif isinstance(a, float) and np.isnan(a):
        assert np.isnan(b), path
    else:
        assert a == b, path


@pytest.fixture(scope="module")
def case1():
    problem = load_problem("problems/table1_case1.toml")
    trajectory = simulate(problem).energy_phase()
    return problem, trajectory, verify(problem, trajectory)


@pytest.mark.parametrize("suffix", [".json", ".npz"])
@pytest.mark.parametrize("which", ["trajectory", "pmp"])
def test_round_trip_is_exact(case1, tmp_path, suffix, which):
    problem, trajectory, report = case1
    obj = {"trajectory": trajectory, "pmp": report}[which]
    back = io.load(io.save(obj, tmp_path / f"r{suffix}"))
    assert_same(obj, back)
    assert back.problem.model is problem.model  # models are rebuilt from the cache


def test_foreign_class_is_refused(tmp_path):
    path = tmp_path / "evil.json"
    tree = {"__dataclass__": "subprocess.Popen", "fields": {}}
    path.write_text(json.dumps({"acrobot_ocp": 1, "result": tree}))
    with pytest.raises(ValueError, match="outside acrobot_ocp"):
        io.load(path)


def test_bad_files(tmp_path):
    with pytest.raises(ValueError, match=r"\.json or \.npz"):
        io.save({"a": 1}, tmp_path / "r.txt")
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(ValueError, match="malformed JSON"):
        io.load(broken)


DATA = Path(__file__).parent / "data"


def test_file_saved_by_v0_1_0_still_loads():
    """Saved before the package was restructured, with module paths as type names."""
    case = io.load(DATA / "table1_case3_comparison_v0.1.0.npz")
    assert type(case).__name__ == "CaseComparison"
    assert case.optimal.tf == 2.394881901114058
    assert case.optimal.success and case.optimal.status == "optimal"
    assert case.status == "ok" and case.direct.success
    assert case.problem.name == "table1_case3"
    assert case.feedback.switch_times.size == 1


def test_types_are_written_by_stable_name(case1, tmp_path):
    _, trajectory, _ = case1
    path = io.save(trajectory, tmp_path / "t.json")
    text = path.read_text()
    assert '"__dataclass__": "Trajectory"' in text and '"__namedtuple__": "Event"' in text
    assert "acrobot_ocp.simulate" not in text  # no module path: classes may move


def test_unregistered_types_are_refused(tmp_path):
    @dataclasses.dataclass(frozen=True)
    class Local:
        x: float

    with pytest.raises(TypeError, match="not a registered result type"):
        io.save(Local(1.0), tmp_path / "l.json")
    io.register_type(Local, "test_io.Local")
    assert io.load(io.save(Local(1.5), tmp_path / "l.json")) == Local(1.5)
    path = tmp_path / "unknown.json"
    tree = {"__dataclass__": "Nope", "fields": {}}
    path.write_text(json.dumps({"acrobot_ocp": 2, "result": tree}))
    with pytest.raises(ValueError, match="unknown type"):
        io.load(path)
