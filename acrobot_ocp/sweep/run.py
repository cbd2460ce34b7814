"""The sweep engine: :func:`run_sweep` evaluates the points missing from a results table.

The stages: the spec and the back end are checked; the table in the output folder is opened
and checked to belong to this sweep (a half-written last line cut off, error rows removed on
request); the points not in it are handed to the back end; each record is appended as it
arrives; the table is read back and summarised.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Generator, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..interrupts import check_interrupted
from .backends import PointStream, make_backend
from .points import ID_COLUMNS, POINT_FUNCTIONS, PointFunction, point_inputs, with_inputs
from .result import SweepResult, summarise
from .spec import SweepSpec, load_sweep_spec, spec_table, sweep_spec_from_dict
from .table import RESULTS_FILE, SPEC_FILE, ResultsTable, read_table

__all__ = ["run_sweep"]


def _as_spec(spec: SweepSpec | str | Path | Mapping[str, Any]) -> SweepSpec:
    if isinstance(spec, SweepSpec):
        return spec
    if isinstance(spec, Mapping):
        return sweep_spec_from_dict(spec)
    return load_sweep_spec(spec)


def _point_function(
    spec: SweepSpec, point_fn: PointFunction | None, columns: Sequence[str] | None
) -> tuple[PointFunction, tuple[str, ...] | None]:
    """The point function and the columns it writes (inputs first); ``None`` when only the
    first record (or an existing table) can tell."""
    if point_fn is None:
        point_fn, default = POINT_FUNCTIONS[spec.evaluate]
        columns = default if columns is None else columns
    if columns is None:
        return point_fn, None
    return point_fn, with_inputs(tuple(columns), spec.model_axes)


def _open_table(
    spec: SweepSpec, out: Path, columns: tuple[str, ...] | None, retry_errors: bool
) -> tuple[ResultsTable, int]:
    """The folder's table, refused when it belongs to another sweep, and the number of error
    rows removed for a retry."""
    out.mkdir(parents=True, exist_ok=True)
    table = ResultsTable(out / RESULTS_FILE)
    expected = (*ID_COLUMNS, *columns) if columns is not None else None
    table.check_owner((p["id"] for p in spec.points), expected)
    retried = table.drop_errors() if retry_errors else 0
    (out / SPEC_FILE).write_text(
        json.dumps({"spec": spec.to_dict(), "table": spec_table(spec)}, indent=2) + "\n"
    )
    return table, retried


def _bar(spec: SweepSpec, done: int, progress: bool) -> Any:
    from tqdm import tqdm

    class _Bar(tqdm):
        # No monitor thread: a forked process pool must start from a single-threaded parent
        # (see backends._process_context), and the monitor only tunes the refresh interval.
        monitor_interval = 0

    return _Bar(
        total=len(spec.points),
        initial=done,
        desc=spec.name,
        unit="pt",
        file=sys.stderr,
        disable=not progress,
        smoothing=0.1,
    )


def _nothing() -> Generator[tuple[str, dict[str, Any]], None, None]:
    yield from ()


def _record_all(
    stream: PointStream,
    table: ResultsTable,
    spec: SweepSpec,
    columns: tuple[str, ...] | None,
    bar: Any,
) -> int:
    """Append every record of ``stream`` to ``table`` as it arrives; the number written.

    Without known columns the first record sets them (``status`` and ``message`` always get
    one: an error record carries only them).
    """
    point_of = {p["id"]: p for p in spec.points}
    written = errors = 0
    for pid, record in stream:
        # A point whose evaluation overlapped Ctrl-C may carry its artefacts (a solve cut
        # short): it is dropped, every point finished before stays in the table.
        check_interrupted()
        if table.header is None:
            if columns is None:
                extra = tuple(c for c in ("status", "message") if c not in record)
                columns = with_inputs((*record, *extra), spec.model_axes)
            table.start(columns)
        table.append(point_of[pid], {**point_inputs(point_of[pid]), **record})
        written += 1
        if record.get("status") == "error":
            errors += 1
            bar.set_postfix(errors=errors, refresh=False)
        bar.update(1)
    return written


def run_sweep(
    spec: SweepSpec | str | Path | Mapping[str, Any],
    out: str | Path,
    *,
    backend: str = "serial",
    workers: int | None = None,
    scheduler: str | None = None,
    point_fn: PointFunction | None = None,
    columns: Sequence[str] | None = None,
    progress: bool = True,
    retry_errors: bool = False,
) -> SweepResult:
    """Evaluate every point of a sweep not yet in ``OUT/results.csv``, appending as they finish.

    Parameters
    ----------
    spec : SweepSpec, path or mapping
        The sweep (validated before any work starts); a path may name a shipped spec.
    out : str or Path
        Output folder: ``results.csv`` (one row per point, appended and flushed as points
        finish, in completion order) and ``sweep.json`` (the spec).
    backend : {"serial", "processes", "dask"}
        A name of :data:`~acrobot_ocp.sweep.backends.REGISTRY`. ``processes``: a
        :class:`concurrent.futures.ProcessPoolExecutor`; ``dask``: a ``dask.distributed``
        client on ``scheduler``, or a ``LocalCluster``.
    workers : int, optional
        Worker count of ``processes`` and of a local Dask cluster (default: all cores).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); only with ``dask``.
    point_fn : callable, optional
        ``point (dict) -> record (dict)``; by default the spec's ``evaluate`` function
        (:func:`evaluate_point` or :func:`feedback_point`). For ``processes``/``dask`` it must
        be a module-level (picklable, importable) function.
    columns : sequence of str, optional
        The record keys written to the table; by default those of the spec's point function,
        or for a custom ``point_fn`` the keys of the first record finished (plus ``status``
        and ``message``); keys a record has beyond the columns are not written, missing ones
        are left empty.
    progress : bool
        Show a progress bar (tqdm: count, rate and ETA) on stderr.
    retry_errors : bool
        Evaluate again the points whose row in the table is an error (``status ==
        "error"``): their rows are removed first. By default they count as done.

    Returns
    -------
    SweepResult
        The whole table (resumed and new rows) sorted by point index; ``n_errors`` counts
        the points whose evaluation raised.

    Raises
    ------
    ValueError
        Invalid spec, backend or worker count, or a results file in ``out`` that belongs to
        another sweep (other columns or point ids); raised before any point is evaluated.
        A malformed Dask scheduler address.
    SchedulerUnreachableError
        No Dask scheduler answers at ``scheduler`` within a few seconds; a
        ``ConnectionError`` and a ``ValueError``, with a one-line message.
    ImportError
        ``dask`` without ``dask.distributed`` installed.

    Notes
    -----
    Resume: the point ids already in the table are skipped; a half-written last line (from a
    kill) is discarded first. The numbers do not depend on the back end: every point is
    evaluated by the same function from the same plain data, and the table is read back
    sorted by point index.
    """
    spec = _as_spec(spec)
    engine = make_backend(backend, workers=workers, scheduler=scheduler)
    point_fn, cols = _point_function(spec, point_fn, columns)
    table, n_retried = _open_table(spec, Path(out), cols, retry_errors)
    if cols is None:
        cols = table.columns
    done = table.done()
    todo = [p for p in spec.points if p["id"] not in done]

    start = time.perf_counter()
    # The workers start here, before the progress bar (and its monitor thread) exists.
    stream = engine.start(point_fn, todo) if todo else _nothing()
    bar = None
    try:
        bar = _bar(spec, len(done), progress)
        n_computed = _record_all(stream, table, spec, cols, bar)
    finally:
        if bar is not None:
            bar.close()
        stream.close()
        table.close()
    table.ensure_header(cols or ())
    # Read back what was written (the same conversion as load_results, whatever the backend).
    header, rows = read_table(table.path, repair=False)
    assert header is not None
    return summarise(
        spec,
        table.path,
        header,
        rows,
        n_computed=n_computed,
        n_resumed=len(done),
        n_retried=n_retried,
        elapsed=time.perf_counter() - start,
        backend=engine.name,
    )
