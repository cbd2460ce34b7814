"""A control computed by another tool, as data and as files.

:class:`ExternalControl` holds a control -- piecewise constant on intervals (``"zoh"``),
piecewise linear through node values (``"foh"``) or constant arcs (``"arcs"``) -- with the final
time its tool claims. :func:`load_control` reads one from CSV, NPZ or JSON and rejects a
malformed file with one line naming the file and the fault; :func:`export_control` writes this
toolkit's own results (``OptimalResult``, ``OCPResult``) and any :class:`ExternalControl` in the
same formats. The referee (:mod:`acrobot_ocp.referee`) re-simulates them.

Times in s, torques in N m.
"""

from __future__ import annotations

import csv
import json
import math
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["HOLDS", "KINDS", "ExternalControl", "export_control", "load_control"]

#: Kinds of control: zero-order hold on intervals, first-order hold through nodes, arcs.
KINDS = ("zoh", "foh", "arcs")
#: Holds a sampled control (CSV, NPZ) may declare.
HOLDS = ("zoh", "foh")

_TIME_EPS = 1e-12  # s: the first time must be 0 to this, boundaries meet to this (relative)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


# ------------------------------------------------------------------------------- the control
@dataclass(frozen=True, eq=False)
class ExternalControl:
    """A control computed by another tool, as data.

    Parameters
    ----------
    kind : {"zoh", "foh", "arcs"}
        ``"zoh"``: ``u[k]`` holds on ``[t[k], t[k+1])`` for ``k = 0 .. n-2``; ``"foh"``: ``u``
        is linear between the nodes ``(t[k], u[k])``; ``"arcs"``: as ``"zoh"``, the
        boundaries of constant-control arcs (from a JSON of arcs or of switch times).
    t : array_like, shape (n,)
        Times, s, strictly increasing, ``n >= 2``, ``t[0] = 0`` (the time of ``z0``).
    u : array_like, shape (n,) or (n-1,)
        Torques, N m. For ``"zoh"``/``"arcs"`` the ``n`` times give ``n - 1`` intervals:
        ``u`` has ``n - 1`` values, or ``n`` of which the last is not used (tools write a
        repeat of the last interval's value there, or NaN: both are accepted and the stored
        ``u[-1]`` is set to ``u[-2]``). For ``"foh"`` ``u`` has ``n`` values.
    tf_claimed : float
        The final time the tool reports, s; ``nan`` when it reports none (then the last time
        ``t[-1]`` is the horizon). At most ``t[-1]`` (to 1e-9 relative); a claim below
        ``t[-1]`` cuts the control there.
    source : str
        What computed it (a tool's name, a file name).
    z : array_like, shape (n, nx), optional
        The states the tool claims at the times ``t`` (drawn by :func:`plot_verification`).
    """

    kind: str
    t: np.ndarray
    u: np.ndarray
    tf_claimed: float = math.nan
    source: str = ""
    z: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown kind (hold) {self.kind!r}; expected one of {KINDS}")
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1:
            raise ValueError(f"times must be 1-D (n,), got shape {t.shape}")
        if t.size < 2:
            raise ValueError(f"need at least 2 times, got {t.size}")
        if not np.all(np.isfinite(t)):
            raise ValueError(f"times contain NaN or inf (first at index {_first_bad(t)})")
        steps = np.diff(t)
        if np.any(steps <= 0.0):
            k = int(np.argmax(steps <= 0.0))
            raise ValueError(
                f"times must increase strictly: t[{k}] = {float(t[k])!r}, "
                f"t[{k + 1}] = {float(t[k + 1])!r}"
            )
        if abs(t[0]) > _TIME_EPS:
            raise ValueError(f"the first time must be 0 (the time of z0), got {float(t[0])!r}")
        object.__setattr__(self, "t", _readonly(t))
        object.__setattr__(self, "u", _readonly(self._checked_u(t)))
        object.__setattr__(self, "tf_claimed", self._checked_tf(t))
        object.__setattr__(self, "source", str(self.source))
        if self.z is not None:
            z = np.asarray(self.z, dtype=float)
            if z.ndim != 2 or z.shape[0] != t.size:
                raise ValueError(f"claimed states must have shape ({t.size}, nx), got {z.shape}")
            if not np.all(np.isfinite(z)):
                raise ValueError("claimed states contain NaN or inf")
            object.__setattr__(self, "z", _readonly(z))

    def _checked_u(self, t: np.ndarray) -> np.ndarray:
        u = np.asarray(self.u, dtype=float)
        n = t.size
        if u.ndim != 1:
            raise ValueError(f"torques must be 1-D, got shape {u.shape}")
        if self.piecewise_constant:
            if u.size == n - 1:
                u = np.append(u, u[-1])
            elif u.size == n:
                u = u.copy()
                u[-1] = u[-2]  # the last value is not used by a zero-order hold
            else:
                raise ValueError(
                    f"{n} times of a {self.kind} control need {n - 1} or {n} torques, got {u.size}"
                )
        elif u.size != n:
            raise ValueError(f"{n} times of a foh control need {n} torques, got {u.size}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"torques contain NaN or inf (first at index {_first_bad(u)})")
        return u

    def _checked_tf(self, t: np.ndarray) -> float:
        try:
            tf = float(self.tf_claimed)
        except (TypeError, ValueError):
            raise ValueError(f"tf_claimed must be a number, got {self.tf_claimed!r}") from None
        if math.isnan(tf):
            return tf
        if not math.isfinite(tf) or tf <= t[0]:
            raise ValueError(f"tf_claimed must be a finite time after 0, got {tf!r}")
        if tf > t[-1] + 1e-9 * max(1.0, t[-1]):
            raise ValueError(
                f"tf_claimed = {tf!r} lies beyond the last time t[-1] = {float(t[-1])!r}"
            )
        return tf

    @property
    def piecewise_constant(self) -> bool:
        """``True`` for ``"zoh"`` and ``"arcs"``."""
        return self.kind != "foh"

    @property
    def horizon(self) -> float:
        """The time checked, s: ``tf_claimed``, or ``t[-1]`` when the tool claims none."""
        return float(self.t[-1]) if math.isnan(self.tf_claimed) else self.tf_claimed

    @property
    def arcs(self) -> list[tuple[float, float, float]]:
        """``(t0, t1, u)`` per interval up to :attr:`horizon` (piecewise-constant kinds)."""
        if not self.piecewise_constant:
            raise ValueError("a foh control has no constant arcs")
        T = self.horizon
        out = []
        for k in range(self.t.size - 1):
            t0, t1 = float(self.t[k]), float(self.t[k + 1])
            if t0 >= T:
                break
            out.append((t0, min(t1, T), float(self.u[k])))
        if T > out[-1][1]:  # a claim a rounding beyond t[-1]: the last value holds
            out[-1] = (out[-1][0], T, out[-1][2])
        return out

    def value(self, times: object) -> np.ndarray:
        """The torque at ``times`` (s), N m, shape of ``times`` (1-D).

        Right-continuous for the piecewise-constant kinds, linear interpolation for ``"foh"``;
        the last value holds after ``t[-1]``.
        """
        ts = np.atleast_1d(np.asarray(times, dtype=float))
        if not self.piecewise_constant:
            return np.interp(ts, self.t, self.u)
        k = np.clip(np.searchsorted(self.t, ts, side="right") - 1, 0, self.t.size - 2)
        return self.u[k]

    def truncated(self, t_end: float, *, source: str | None = None) -> ExternalControl:
        """The control stopped at ``t_end`` (s), with ``tf_claimed = t_end``."""
        t_end = float(t_end)
        if not 0.0 < t_end <= self.t[-1]:
            raise ValueError(f"t_end must lie in (0, {float(self.t[-1])!r}], got {t_end!r}")
        keep = self.t < t_end
        t = np.append(self.t[keep], t_end)
        u = np.append(self.u[keep], self.value(t_end))
        z = None
        if self.z is not None:
            z = np.vstack([self.z[keep], [np.interp(t_end, self.t, c) for c in self.z.T]])
        name = f"{self.source} (stopped at {t_end:.6g} s)" if source is None else source
        return ExternalControl(self.kind, t, u, t_end, name, z)

    @classmethod
    def from_arcs(
        cls, arcs: Sequence[Sequence[float]], *, tf: float = math.nan, source: str = "arcs"
    ) -> ExternalControl:
        """From contiguous ``(t0, t1, u)`` arcs starting at 0 (s, s, N m)."""
        if not isinstance(arcs, Sequence) or isinstance(arcs, (str, bytes)) or not arcs:
            raise ValueError("arcs must be a non-empty list of [t0, t1, u]")
        times: list[float] = []
        values: list[float] = []
        for k, arc in enumerate(arcs):
            if not isinstance(arc, Sequence) or isinstance(arc, (str, bytes)) or len(arc) != 3:
                raise ValueError(f"arc #{k} must be [t0, t1, u], got {arc!r}")
            try:
                t0, t1, u = (float(v) for v in arc)
            except (TypeError, ValueError):
                raise ValueError(f"arc #{k} must hold three numbers, got {arc!r}") from None
            if times and abs(t0 - times[-1]) > _TIME_EPS * max(1.0, abs(t0)):
                raise ValueError(
                    f"arcs must be contiguous: arc #{k} starts at {t0!r}, "
                    f"the previous one ends at {times[-1]!r}"
                )
            if not times:
                times.append(t0)
            times.append(t1)
            values.append(u)
        return cls("arcs", np.array(times), np.array(values), tf, source)

    @classmethod
    def from_switch_times(
        cls,
        switch_times: Sequence[float],
        tf: float,
        first_sign: float,
        beta: float,
        *,
        source: str = "switch_times",
    ) -> ExternalControl:
        """Bang-bang ``u = +-beta`` from ``first_sign`` (+1 or -1), switching at ``switch_times``.

        ``tf`` (s) ends the last arc and is the claimed final time; ``beta`` in N m.
        """
        if first_sign not in (1, -1):
            raise ValueError(f"first_sign must be +1 or -1, got {first_sign!r}")
        try:
            beta = float(beta)
            tf = float(tf)
            sw = np.asarray(switch_times, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("switch_times, tf and beta must be numbers") from None
        if not (math.isfinite(beta) and beta > 0.0):
            raise ValueError(f"beta must be a positive number, got {beta!r}")
        if sw.ndim != 1:
            raise ValueError(f"switch_times must be a flat list, got shape {sw.shape}")
        t = np.concatenate([[0.0], sw, [tf]])
        u = first_sign * beta * (-1.0) ** np.arange(t.size - 1)
        return cls("arcs", t, u, tf, source)


def _first_bad(a: np.ndarray) -> int:
    return int(np.argmax(~np.isfinite(a)))


# ----------------------------------------------------------------------------------- reading
def load_control(
    path: str | Path,
    *,
    hold: str | None = None,
    beta: float | None = None,
    tf: float | None = None,
) -> ExternalControl:
    """Read a control file.

    Parameters
    ----------
    path : str or Path
        ``.csv`` / ``.txt``: rows ``t,u`` (s, N m), an optional header line ``t,u`` (which may
        name further columns ``z1,...,z{nx}``: the claimed states), ``#`` comment lines.
        ``.npz``: arrays ``t`` (n,), ``u`` (n,) or (n-1,), optional ``hold`` (a string),
        ``tf`` (the claimed final time), ``z`` (n, nx), ``source``. ``.json``: either
        ``{"arcs": [[t0, t1, u], ...]}`` or ``{"switch_times": [...], "tf": T,
        "first_sign": 1 or -1}`` (then ``u = +-beta`` alternating), each with optional
        ``"tf"``, ``"source"``, and for switch times ``"beta"``.
    hold : {"zoh", "foh"}, optional
        How the samples of a CSV or NPZ file are held between the times. A CSV says nothing
        about it, so it must be given; an NPZ may carry it (a contradiction is an error). A
        JSON of arcs is piecewise constant: ``None`` or ``"zoh"``.
    beta : float, optional
        Torque magnitude of a switch-times file that has no ``"beta"`` key, N m.
    tf : float, optional
        The claimed final time, s; overrides the file's (a CSV has none: its last time is the
        horizon otherwise).

    Returns
    -------
    ExternalControl

    Raises
    ------
    ValueError
        One line ``"<path>: <what is wrong>"`` for a missing path, a directory, an unknown
        suffix, an empty or unreadable file, missing keys, wrong shapes, fewer than 2 times,
        non-increasing times, NaN or inf, an unknown or missing hold.
    """
    path = Path(path)
    try:
        if hold is not None and hold not in HOLDS:
            raise ValueError(f"unknown hold {hold!r}; expected one of {HOLDS}")
        if not path.exists():
            raise ValueError("no such file")
        if not path.is_file():
            raise ValueError("not a file (a directory?)")
        suffix = path.suffix.lower()
        if suffix in (".csv", ".txt"):
            control = _read_csv(path, hold)
        elif suffix == ".npz":
            control = _read_npz(path, hold)
        elif suffix == ".json":
            control = _read_json(path, hold, beta)
        else:
            raise ValueError(f"unknown file type {suffix or '(none)'!r}; use .csv, .npz or .json")
        if tf is not None:
            control = replace(control, tf_claimed=tf)
    except (ValueError, OSError) as exc:
        raise ValueError(f"{path}: {_one_line(exc)}") from None
    return control


def _need_hold(hold: str | None, what: str) -> str:
    if hold is None:
        raise ValueError(f"{what} does not say how its samples are held: pass hold='zoh' or 'foh'")
    return hold


def _read_csv(path: Path, hold: str | None) -> ExternalControl:
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise ValueError("not a text CSV file") from None
    lines = [(i, ln) for i, ln in enumerate(text.splitlines(), 1) if ln.strip() and ln[:1] != "#"]
    if not lines:
        raise ValueError("empty: no rows of times and torques")
    rows = list(csv.reader([ln for _, ln in lines], skipinitialspace=True))
    header = None
    if rows[0] and not _is_number(rows[0][0]):
        header = [h.strip().lower() for h in rows[0]]
        lines, rows = lines[1:], rows[1:]
        expected = ["t", "u"] + [f"z{i}" for i in range(1, len(header) - 1)]
        if header[:2] != ["t", "u"] or header != expected:
            raise ValueError(f"header must be 't,u' (then optionally z1,...), got {header}")
    width = len(header) if header else 2
    data = np.empty((len(rows), width))
    for r, ((lineno, _), row) in enumerate(zip(lines, rows, strict=True)):
        if len(row) != width:
            raise ValueError(f"line {lineno} has {len(row)} columns, expected {width}")
        for c, cell in enumerate(row):
            try:
                data[r, c] = float(cell)
            except ValueError:
                raise ValueError(
                    f"line {lineno}, column {c + 1}: {cell!r} is not a number"
                ) from None
    kind = _need_hold(hold, "a CSV file")
    z = data[:, 2:] if width > 2 else None
    return ExternalControl(kind, data[:, 0], data[:, 1], source=path.name, z=z)


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _read_npz(path: Path, hold: str | None) -> ExternalControl:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"not a readable NPZ archive ({_one_line(exc)})") from None
    missing = [k for k in ("t", "u") if k not in arrays]
    if missing:
        raise ValueError(f"missing array(s) {missing}; it has {sorted(arrays)}")
    file_hold = str(arrays["hold"].item()) if "hold" in arrays else None
    if file_hold is not None and file_hold not in HOLDS:
        raise ValueError(f"unknown hold {file_hold!r} in the file; expected one of {HOLDS}")
    if hold is not None and file_hold is not None and hold != file_hold:
        raise ValueError(f"the file says hold {file_hold!r}, the caller {hold!r}")
    kind = _need_hold(hold or file_hold, "the NPZ file")
    for key in ("t", "u"):
        if arrays[key].ndim != 1:
            raise ValueError(f"array {key!r} must be 1-D, got shape {arrays[key].shape}")
    try:
        tf = float(arrays["tf"]) if "tf" in arrays else math.nan
    except (TypeError, ValueError):
        raise ValueError(f"tf must be a number, got {arrays['tf']!r}") from None
    source = str(arrays["source"].item()) if "source" in arrays else path.name
    return ExternalControl(kind, arrays["t"], arrays["u"], tf, source, arrays.get("z"))


def _read_json(path: Path, hold: str | None, beta: float | None) -> ExternalControl:
    try:
        data = json.loads(path.read_text())
    except UnicodeDecodeError:
        raise ValueError("not a text JSON file") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"not valid JSON ({exc})") from None
    if hold not in (None, "zoh"):
        raise ValueError(f"a JSON of arcs is piecewise constant; hold {hold!r} does not apply")
    if not isinstance(data, dict):
        raise ValueError("the top level must be an object with 'arcs' or 'switch_times'")
    has = [k for k in ("arcs", "switch_times") if k in data]
    if len(has) != 1:
        raise ValueError(
            f"needs exactly one of the keys 'arcs', 'switch_times'; it has {sorted(data)}"
        )
    source = str(data.get("source", path.name))
    if has == ["arcs"]:
        tf = data.get("tf")
        tf = math.nan if tf is None else _number(tf, "tf")  # null: no claim
        return ExternalControl.from_arcs(data["arcs"], tf=tf, source=source)
    missing = [k for k in ("tf", "first_sign") if k not in data]
    if missing:
        raise ValueError(f"switch times need the key(s) {missing}")
    amplitude = data.get("beta", beta)
    if amplitude is None:
        raise ValueError("switch times need beta: pass beta= or give a 'beta' key")
    return ExternalControl.from_switch_times(
        data["switch_times"],
        _number(data["tf"], "tf"),
        data["first_sign"],
        _number(amplitude, "beta"),
        source=source,
    )


def _number(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    return float(value)


# ----------------------------------------------------------------------------------- writing
def export_control(result: Any, path: str | Path, *, kind: str | None = None) -> Path:
    """Write a control file that :func:`load_control` reads back to the same numbers.

    Parameters
    ----------
    result : OptimalResult, OCPResult or ExternalControl
        An ``OptimalResult``: its arcs (``arc_controls`` between ``0``, ``switch_times``,
        ``tf``), to ``.json``. An ``OCPResult``: its zero-order-hold control on the nodes
        (``t_nodes`` (N+1,), ``u`` (N,), the node states ``z_nodes`` as claimed states), to
        ``.csv`` or ``.npz``. An :class:`ExternalControl`: as it is.
    path : str or Path
        The suffix chooses the format: ``.json`` (piecewise-constant controls only), ``.csv``
        (no claimed time and no hold: the control is written up to its horizon, read it with
        ``hold=``), ``.npz`` (``t``, ``u``, ``hold``, ``tf``, ``source`` and ``z`` if known).
    kind : str, optional
        For an ``OptimalResult``: ``"arcs"`` (default, ``{"arcs": [[t0, t1, u], ...]}``) or
        ``"switch_times"`` (``{"switch_times", "tf", "first_sign", "beta"}``; needs
        alternating ``+-beta``). For an ``OCPResult``: ``"zoh"`` (the default, the only one).
        For an ``ExternalControl``: its own kind.

    Returns
    -------
    Path
        The file written. Numbers are written with ``repr`` precision (exact round trip).

    Raises
    ------
    ValueError
        An unknown result type, a kind that does not fit it, or a suffix that does not.
    """
    path = Path(path)
    control, form = _as_control(result, kind)
    suffix = path.suffix.lower()
    if suffix == ".json":
        if not control.piecewise_constant:
            raise ValueError(f"{path}: a foh control cannot be written as arcs; use .csv or .npz")
        path.write_text(json.dumps(_json_data(control, form), indent=1) + "\n")
    elif suffix in (".csv", ".txt"):
        if control.tf_claimed < control.t[-1]:
            control = control.truncated(control.tf_claimed, source=control.source)
        _write_csv(control, path)
    elif suffix == ".npz":
        arrays: dict[str, Any] = {"t": control.t, "u": control.u, "tf": control.tf_claimed}
        arrays["hold"] = np.array("foh" if control.kind == "foh" else "zoh")
        arrays["source"] = np.array(control.source)
        if control.z is not None:
            arrays["z"] = control.z
        with path.open("wb") as fh:
            np.savez(fh, **arrays)
    else:
        raise ValueError(f"{path}: unknown file type {suffix!r}; use .json, .csv or .npz")
    return path


def _as_control(result: Any, kind: str | None) -> tuple[ExternalControl, str]:
    """The result as an :class:`ExternalControl` and the JSON form (``arcs``/``switch_times``)."""
    if isinstance(result, ExternalControl):
        if kind not in (None, result.kind):
            raise ValueError(f"an ExternalControl of kind {result.kind!r} cannot be {kind!r}")
        return result, "arcs"
    if all(hasattr(result, a) for a in ("arc_controls", "switch_times", "tf")):
        if kind not in (None, "arcs", "switch_times"):
            raise ValueError(f"an OptimalResult exports as 'arcs' or 'switch_times', not {kind!r}")
        t = np.concatenate([[0.0], np.asarray(result.switch_times, dtype=float), [result.tf]])
        u = np.asarray(result.arc_controls, dtype=float)
        source = "acrobot_ocp optimal"
        return ExternalControl("arcs", t, u, float(result.tf), source), kind or "arcs"
    if all(hasattr(result, a) for a in ("t_nodes", "u", "z_nodes")):
        if kind not in (None, "zoh"):
            raise ValueError(f"an OCPResult exports as 'zoh', not {kind!r}")
        u = np.asarray(result.u, dtype=float).reshape(-1)
        source = f"acrobot_ocp direct N = {u.size}"
        z = np.asarray(result.z_nodes, dtype=float)
        return ExternalControl("zoh", result.t_nodes, u, float(result.tf), source, z), "arcs"
    raise ValueError(
        "export_control needs an OptimalResult, an OCPResult or an ExternalControl, got "
        f"{type(result).__name__}"
    )


def _json_data(control: ExternalControl, form: str) -> dict[str, Any]:
    arcs = control.arcs
    tf = control.horizon
    if form == "arcs":
        return {"arcs": [list(a) for a in arcs], "tf": tf, "source": control.source}
    u = np.array([a[2] for a in arcs])
    beta = float(abs(u[0]))
    alternating = np.all(u[1:] == -u[:-1]) and beta > 0.0
    if not alternating:
        raise ValueError("switch times need a control alternating between +beta and -beta")
    return {
        "switch_times": [a[0] for a in arcs[1:]],
        "tf": tf,
        "first_sign": 1 if u[0] > 0 else -1,
        "beta": beta,
        "source": control.source,
    }


def _write_csv(control: ExternalControl, path: Path) -> None:
    header = ["t", "u"]
    columns = [control.t, control.u]
    if control.z is not None:
        header += [f"z{i + 1}" for i in range(control.z.shape[1])]
        columns += list(control.z.T)
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for row in zip(*columns, strict=True):
            writer.writerow([repr(float(v)) for v in row])
