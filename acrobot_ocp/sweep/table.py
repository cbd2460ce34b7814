"""The resumable results table: ``OUT/results.csv``, one row per finished point.

Rows are appended and flushed as points finish (in completion order), so that a killed sweep
keeps every finished point; on restart a half-written last line is cut off and the point ids
already in the table are skipped. Reading types the columns back (bool, int, float or text)
and sorts the rows by point index, so the table read back does not depend on the back end.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from .points import ID_COLUMNS

__all__ = ["RESULTS_FILE", "SPEC_FILE", "ResultsTable", "cell", "read_table", "records_from_rows"]

RESULTS_FILE = "results.csv"
SPEC_FILE = "sweep.json"


def cell(value: Any) -> Any:
    """A value as the CSV writer should see it: plain Python, one physical line; a missing
    value (``None``, NaN: a stage without a result, a gap without an optimum) is an empty
    cell, read back as NaN in a numeric column."""
    if value is None:
        return ""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and math.isnan(value):
        return ""
    if isinstance(value, str):
        return " ".join(value.splitlines())
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        return json.dumps(np.asarray(value).tolist())
    return value


def _convert_column(values: Sequence[str]) -> list[Any]:
    """Type a CSV column back: bool, int or float when every non-empty cell parses, else str.

    Empty cells (a failed point's missing values) are ``None`` in bool and text columns and
    NaN in numeric ones.
    """
    present = [v for v in values if v != ""]
    if present and all(v in ("True", "False") for v in present):
        return [None if v == "" else v == "True" for v in values]
    if len(present) == len(values):  # an int column only without gaps (else floats with NaN)
        try:
            return [int(v) for v in values]
        except ValueError:
            pass
    try:
        return [math.nan if v == "" else float(v) for v in values]
    except ValueError:
        return list(values)


def read_table(path: Path, *, repair: bool) -> tuple[list[str] | None, list[list[str]]]:
    """Header and rows of a results file; a half-written last line (a kill) is discarded.

    With ``repair`` the file itself is truncated to its last complete line, so that appends
    continue on a clean line.
    """
    if not path.exists():
        return None, []
    raw = path.read_bytes()
    if raw and not raw.endswith(b"\n"):
        cut = raw.rfind(b"\n") + 1
        raw = raw[:cut]
        if repair:
            with path.open("r+b") as fh:
                fh.truncate(cut)
    rows = list(csv.reader(io.StringIO(raw.decode())))
    if not rows:
        return None, []
    header, body = rows[0], rows[1:]
    return header, [r for r in body if len(r) == len(header)]


def records_from_rows(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[dict[str, Any]]:
    """Typed records, one per row, sorted by point index."""
    rows = sorted(rows, key=lambda r: int(r[1]))
    cols = {h: _convert_column([r[i] for r in rows]) for i, h in enumerate(header)}
    return [{h: cols[h][j] for h in header} for j in range(len(rows))]


class ResultsTable:
    """The results file of one sweep, open for resuming and appending.

    Parameters
    ----------
    path : Path
        ``OUT/results.csv``; a half-written last line is cut off the file on opening.

    Attributes
    ----------
    header : list of str or None
        ``point_id``, ``index`` and the point columns; ``None`` while the file has none.
    rows : list of list of str
        The complete rows, as text, in file order (appended rows included).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.header, self.rows = read_table(path, repair=True)
        if self.header is None:
            self.rows = []
        self._fh: IO[str] | None = None
        self._writer: Any = None

    @property
    def columns(self) -> tuple[str, ...] | None:
        """The point columns (after the id columns), ``None`` without a header."""
        return None if self.header is None else tuple(self.header[len(ID_COLUMNS) :])

    def done(self) -> set[str]:
        """The ids of the points already in the table."""
        return {r[0] for r in self.rows}

    def check_owner(self, ids: Iterable[str], expected: Sequence[str] | None) -> None:
        """Refuse a table of another sweep: other columns, or point ids not in ``ids``."""
        if self.header is not None and expected is not None and tuple(self.header) != expected:
            raise ValueError(
                f"{self.path} has columns {self.header}, this sweep writes {list(expected)}: "
                "it belongs to another sweep; use another --out"
            )
        foreign = sorted({r[0] for r in self.rows} - set(ids))
        if foreign:
            raise ValueError(
                f"{self.path} holds {len(foreign)} point(s) not in this spec (e.g. "
                f"{foreign[0]}): it belongs to another sweep; use another --out"
            )

    def drop_errors(self) -> int:
        """Remove the rows whose ``status`` is ``"error"`` so that their points run again.

        The file is rewritten (to a temporary file, then renamed over it) with the other rows
        as they were; returns the number of rows removed.
        """
        if self.header is None or "status" not in self.header:
            return 0
        k = self.header.index("status")
        keep = [r for r in self.rows if r[k] != "error"]
        dropped = len(self.rows) - len(keep)
        if dropped:
            tmp = self.path.with_name(self.path.name + ".tmp")
            with tmp.open("w", newline="") as fh:
                writer = csv.writer(fh)
                writer.writerow(self.header)
                writer.writerows(keep)
            os.replace(tmp, self.path)
            self.rows = keep
        return dropped

    def append(self, point: Mapping[str, Any], record: Mapping[str, Any]) -> None:
        """Write one point's row now (flushed); the header first when the file has none.

        The record's keys beyond the columns are not written, missing ones are left empty.
        """
        header = self.header
        if header is None:
            raise ValueError("the table has no columns yet: call start() first")
        if self._fh is None:
            self._fh = self.path.open("a" if self.path.exists() else "w", newline="")
            self._writer = csv.writer(self._fh)
            if self._fh.tell() == 0:
                self._writer.writerow(header)
        row = [point["id"], point["index"], *(cell(record.get(c)) for c in header[2:])]
        self._writer.writerow(row)
        self._fh.flush()
        self.rows.append([str(v) for v in row])

    def start(self, columns: Sequence[str]) -> None:
        """Set the columns of a table that has none yet (the header is written with the
        first row)."""
        if self.header is None:
            self.header = [*ID_COLUMNS, *columns]

    def close(self) -> None:
        """Close the file (appended rows are already flushed)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
            self._writer = None

    def ensure_header(self, columns: Sequence[str]) -> None:
        """A table that never got a row: write its header alone, so the folder says what the
        sweep writes."""
        if self.header is None:
            self.start(columns)
            assert self.header is not None
            with self.path.open("w", newline="") as fh:
                csv.writer(fh).writerow(self.header)
