"""The result of a sweep: its table read back, sorted by point index, with the run's counts."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..comparison import gap_census
from .spec import SweepSpec, load_sweep_spec, sweep_spec_from_dict
from .table import RESULTS_FILE, SPEC_FILE, read_table, records_from_rows

__all__ = ["SweepResult", "load_results", "summarise"]


@dataclass(frozen=True, eq=False)
class SweepResult:
    """The table of a sweep, sorted by point index.

    Attributes
    ----------
    spec : SweepSpec
        The sweep.
    path : Path
        The results file (``OUT/results.csv``).
    header : tuple of str
        Column names: ``point_id``, ``index``, then the point function's columns.
    records : tuple of dict
        One dict per finished point, sorted by ``index``.
    n_computed, n_resumed : int
        Points evaluated by this run, and points found already done in the table.
    elapsed : float
        Wall time of this run, s.
    backend : str
        Back end used.
    status : str
        ``"complete"`` (every point of the spec is in the table) or ``"incomplete"``.
    message : str
        Counts, the number of points whose evaluation raised and, for a table with a
        ``gap_percent`` column, :attr:`gap_summary`.
    n_errors : int
        Points of the table whose evaluation raised (``status == "error"``); a command line
        exits non-zero when there are any.
    n_retried : int
        Error rows this run removed to evaluate their points again (``retry_errors``).
    """

    spec: SweepSpec
    path: Path
    header: tuple[str, ...]
    records: tuple[Mapping[str, Any], ...]
    n_computed: int = 0
    n_resumed: int = 0
    elapsed: float = 0.0
    backend: str = "serial"
    status: str = "complete"
    message: str = ""
    n_errors: int = 0
    n_retried: int = 0

    @property
    def success(self) -> bool:
        """Every point of the spec is in the table (some may be error rows: see
        :attr:`n_errors`)."""
        return self.status == "complete"

    @property
    def columns(self) -> dict[str, np.ndarray]:
        """Column name -> array over the points (object arrays for text columns)."""
        out = {}
        for h in self.header:
            values = [r[h] for r in self.records]
            try:
                arr = np.array(values)
                if arr.dtype.kind in "USO":
                    arr = np.array(values, dtype=object)
            except (ValueError, TypeError):
                arr = np.array(values, dtype=object)
            out[h] = arr
        return out

    @property
    def gap_summary(self) -> str:
        """How many points have a gap and, counted apart by ``optimal_status``, how many have
        none (see :func:`~acrobot_ocp.compare.gap_census`); ``""`` without a gap column."""
        return _gap_summary(self.header, self.records)

    def column(self, name: str) -> np.ndarray:
        """One column as an array; ``KeyError`` names the available columns."""
        if name not in self.header:
            raise KeyError(f"no column {name!r}; columns: {list(self.header)}")
        return self.columns[name]

    def to_dict(self) -> dict[str, Any]:
        """Plain data: the spec, the counts and the table as a list of records (NaN -> None)."""
        return {
            "spec": self.spec.to_dict(),
            "path": str(self.path),
            "header": list(self.header),
            "records": [{k: _json_value(v) for k, v in r.items()} for r in self.records],
            "n_points": len(self.spec.points),
            "n_computed": self.n_computed,
            "n_resumed": self.n_resumed,
            "n_errors": self.n_errors,
            "n_retried": self.n_retried,
            "elapsed": self.elapsed,
            "backend": self.backend,
            "status": self.status,
            "message": self.message,
        }

    def plot(
        self,
        kind: str | None = None,
        *,
        value: str = "gap_percent",
        ax: Any = None,
        fig: Any = None,
    ) -> Any:
        """A figure of the sweep (see :mod:`acrobot_ocp.plots`).

        ``kind`` is ``"heatmap"`` (two swept state components), ``"gap_vs_beta"`` or
        ``"switches"``; by default a heatmap when two or more state components vary, the gap
        vs ``beta`` when ``beta`` varies, else the switch-count histogram. For a
        feedback-only sweep pass ``value="tf_feedback"``.
        """
        from .. import plots

        varying = self.spec.varying
        states = [k for k in varying if k != "beta"]
        if kind is None:
            if len(states) >= 2:
                kind = "heatmap"
            else:
                kind = "gap_vs_beta" if "beta" in varying else "switches"
        if kind == "heatmap":
            if len(states) < 2:
                raise ValueError(f"a heatmap needs two swept state components, got {states}")
            return plots.plot_gap_heatmap(
                self, x=states[0], y=states[1], value=value, ax=ax, fig=fig
            )
        if kind == "gap_vs_beta":
            return plots.plot_gap_vs_beta(self, value=value, ax=ax, fig=fig)
        if kind == "switches":
            return plots.plot_switch_histogram(self, ax=ax, fig=fig)
        raise ValueError(f"kind must be 'heatmap', 'gap_vs_beta' or 'switches', got {kind!r}")


def _json_value(value: Any) -> Any:
    """NaN/inf (missing values of failed points) as ``None``: strict JSON has no NaN."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _gap_summary(header: Sequence[str], records: Sequence[Mapping[str, Any]]) -> str:
    if "gap_percent" not in header:
        return ""
    statuses = [r.get("optimal_status") for r in records]
    gaps = [r.get("gap_percent", math.nan) for r in records]
    return gap_census(statuses, [g if isinstance(g, float) else math.nan for g in gaps])


def summarise(
    spec: SweepSpec,
    path: Path,
    header: Sequence[str],
    rows: Sequence[Sequence[str]],
    **counts: Any,
) -> SweepResult:
    """The :class:`SweepResult` of a table: the rows of this spec's points, typed and sorted.

    ``counts`` are the run's ``n_computed``, ``n_resumed``, ``n_retried``, ``elapsed`` and
    ``backend`` (none for a table read back by :func:`load_results`).
    """
    wanted = {p["id"] for p in spec.points}
    records = records_from_rows(header, [r for r in rows if r[0] in wanted])
    done = len(records)
    total = len(spec.points)
    errors = sum(1 for r in records if r.get("status") == "error")
    status = "complete" if done == total else "incomplete"
    message = f"{done}/{total} points in {path}"
    if "n_computed" in counts:
        message += (
            f" ({counts['n_computed']} computed by this run, {counts.get('n_resumed', 0)} resumed)"
        )
    if counts.get("n_retried"):
        message += f"; {counts['n_retried']} error row(s) retried"
    gaps = _gap_summary(header, records)
    if gaps:
        message += f"; {gaps}"
    if errors:
        message += (
            f"; {errors} point(s) raised an error (status 'error', see 'message'; "
            "rerun with retry_errors=True, --retry-errors, to compute them again)"
        )
    return SweepResult(
        spec=spec,
        path=path,
        header=tuple(header),
        records=tuple(records),
        status=status,
        message=message,
        n_errors=errors,
        **counts,
    )


def load_results(out: str | Path, spec: SweepSpec | str | Path | None = None) -> SweepResult:
    """Read the table of a sweep (finished or not) from ``OUT/results.csv``.

    Parameters
    ----------
    out : str or Path
        The sweep's output folder.
    spec : SweepSpec or path, optional
        The spec; by default the copy the sweep wrote to ``OUT/sweep.json``.
    """
    out = Path(out)
    if spec is None:
        meta = out / SPEC_FILE
        if not meta.exists():
            raise FileNotFoundError(f"{meta}: no such file (pass the spec)")
        spec = sweep_spec_from_dict(json.loads(meta.read_text())["table"], origin=str(meta))
    elif not isinstance(spec, SweepSpec):
        spec = load_sweep_spec(spec)
    path = out / RESULTS_FILE
    header, rows = read_table(path, repair=False)
    if header is None:
        raise FileNotFoundError(f"{path}: no results yet")
    return summarise(spec, path, header, rows)
