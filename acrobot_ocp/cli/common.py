"""What every verb shares: output paths checked before any work, the JSON document written
atomically with its ``meta`` block, figures in the chosen format, argument types.

Nothing here imports NumPy, CasADi or the solvers at module level, so that ``--help`` and
input errors answer at once.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import shlex
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "UNITS",
    "CliError",
    "Session",
    "add_figure_format",
    "check_output_dir",
    "check_output_file",
    "int_at_least",
    "non_negative_int",
    "positive_float",
    "save_figure",
    "say",
    "use_agg",
    "versions",
    "write_json_atomic",
]

#: Units of the numbers in the JSON documents (SI throughout, as in the library).
UNITS: dict[str, str] = {
    "time": "s",
    "angle": "rad",
    "momentum": "kg m^2/s",
    "torque": "N m",
    "energy": "J",
    "gap_percent": "%",
    "state": "(z1, z2, z3, z4) = (q1 - pi/2 [rad], q2 [rad], p1 [kg m^2/s], p2 [kg m^2/s])",
}


class CliError(ValueError):
    """Bad input found by the command line itself (a flag, a path): exit status 2."""


# ------------------------------------------------------------------------------ argument types
def non_negative_int(text: str) -> int:
    """``argparse`` type of ``--seed``: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}")
    return value


def int_at_least(low: int) -> Any:
    """``argparse`` type: an integer >= ``low`` (e.g. ``--N``, ``--workers``)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}")
        return value

    return parse


def positive_float(text: str) -> float:
    """``argparse`` type: a positive finite number (tolerances, times, rates)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def add_figure_format(p: argparse.ArgumentParser) -> None:
    """The ``--format`` flag of the verbs that write figures."""
    p.add_argument(
        "--format",
        choices=("png", "pdf", "svg"),
        default="png",
        help="figure file format (default png; pdf or svg for papers)",
    )


# ------------------------------------------------------------------------------- output paths
def _nearest_existing(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(".")


def _probe_writable(folder: Path, flag: str, path: Path) -> None:
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".acrobot-ocp-probe-"):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise CliError(f"{flag} {path}: cannot write in {folder} ({reason})") from None


def check_output_file(path: str | Path, flag: str) -> Path:
    """Fail now, not after the work, when ``path`` cannot be written as a file.

    Nothing is created: the nearest existing folder on the way is probed with a temporary
    file, which is removed again.
    """
    path = Path(path)
    if path.is_dir():
        raise CliError(f"{flag} {path}: is a directory, not a file")
    base = _nearest_existing(path.parent)
    if not base.is_dir():
        raise CliError(f"{flag} {path}: {base} is a file, not a folder")
    _probe_writable(base, flag, path)
    return path


def check_output_dir(path: str | Path, flag: str) -> Path:
    """Fail now when ``path`` is an existing file, lies under a file, or is not writable."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise CliError(f"{flag} {path}: is a file, not a folder")
    base = _nearest_existing(path)
    if not base.is_dir():
        raise CliError(f"{flag} {path}: {base} is a file, not a folder")
    _probe_writable(base, flag, path)
    return path


# -------------------------------------------------------------------------------- JSON, meta
def _json_default(o: object) -> object:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _strict(o: object) -> object:
    """Plain data with every NaN or infinity as ``None``: strict JSON has no NaN, and a
    number that is not one (a gap without an optimum, a stage without a result) is null."""
    import numpy as np

    if isinstance(o, dict):
        return {k: _strict(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_strict(v) for v in o]
    if isinstance(o, (np.ndarray, np.generic)):
        return _strict(o.tolist())
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def write_json_atomic(path: str | Path, data: dict[str, Any]) -> None:
    """Write strict JSON (NaN and infinities as ``null``) through a temporary file and
    ``os.replace``: the file on disk is always a whole document, the previous one or the new
    one, even when interrupted."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(_strict(data), indent=2, default=_json_default, allow_nan=False) + "\n"
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _ipopt_version() -> str:
    import casadi

    folder = Path(casadi.__file__).parent
    for lib in sorted(folder.glob("libipopt*")):
        parts = lib.name.split(".")
        numbers = [p for p in parts if p.isdigit()]
        if len(numbers) >= 3:
            return ".".join(numbers[-3:])
    return "unknown"


def versions() -> dict[str, str]:
    """Versions of the package and of the libraries that decide its numbers."""
    import casadi
    import numpy

    package = sys.modules[__name__.rsplit(".", 2)[0]]

    return {
        "acrobot_ocp": str(getattr(package, "__version__", "unknown")),
        "casadi": str(getattr(casadi, "__version__", "unknown")),
        "ipopt": _ipopt_version(),
        "numpy": numpy.__version__,
        "python": platform.python_version(),
    }


@dataclass
class Session:
    """One run of a verb: what it has finished so far, and where to write it.

    Verbs append each finished case with :meth:`add`; the JSON document is rewritten after
    every case, so an interrupted or failing run keeps all the work it finished.
    """

    verb: str
    argv: Sequence[str]
    json_path: Path | None = None
    seed: int | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    cases: list[dict[str, Any]] = field(default_factory=list)
    top: dict[str, Any] = field(default_factory=dict)
    created: str = field(
        default_factory=lambda: _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    )

    def meta(self, status: str) -> dict[str, Any]:
        return {
            **versions(),
            "command": shlex.join(["acrobot-ocp", *self.argv]),
            "verb": self.verb,
            "seed": self.seed,
            "settings": self.settings,
            "created": self.created,
            "status": status,
        }

    def document(self, status: str) -> dict[str, Any]:
        return {"meta": self.meta(status), "units": UNITS, **self.top, "cases": self.cases}

    def add(self, case: dict[str, Any]) -> None:
        self.cases.append(case)
        self.write("running")

    def write(self, status: str = "complete") -> None:
        if self.json_path is not None:
            write_json_atomic(self.json_path, self.document(status))


# ---------------------------------------------------------------------------------- figures
def save_figure(fig: Any, folder: str | Path, stem: str, fmt: str, dpi: int = 120) -> Path:
    """Save and close a figure as ``folder/stem.fmt``; returns the path."""
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}.{fmt}"
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def use_agg() -> None:
    """Headless figures: the CLI never opens a window."""
    import matplotlib

    matplotlib.use("Agg")


def say(*parts: object) -> None:
    """Progress for the user, on stderr (stdout carries the results)."""
    print(*parts, file=sys.stderr, flush=True)
