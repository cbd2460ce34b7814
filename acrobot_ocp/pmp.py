"""Pontryagin checks of a bang-bang control: costate by the state-transition matrix.

The paper asks whether the energy law ``u = -beta sign(Ehat chi)`` is time-optimal and answers
with necessary conditions: fix ``lam(tf)`` by transversality and ``H(tf) = -1``, integrate the
costate backwards, and check that the switching function ``s_a = lam4`` vanishes where the
control switches (Theorem 4). :func:`verify` computes every one of these quantities for any
control given as constant-control arcs -- the feedback :class:`Trajectory`, a direct
:class:`OCPResult`, a refined optimal solution, or a plain list ``[(t0, t1, u), ...]`` -- and
turns them into numbers with a tolerance (:class:`PMPReport`).

Every input is first reduced to one small representation, :class:`ControlArcs` (initial state
and a sequence of constant-control arcs ending at ``tf``); the state is then re-integrated on
each arc with tight tolerances, so the verdict does not depend on how the input was computed.
The module is generic over models with the ``ControlAffineModel`` interface (``nx``, ``b``,
``f``, ``jac_f``, ``casadi``, ``terminal_function``): the acrobot with the scalar energy
surface ``S``, and the double integrator of :mod:`acrobot_ocp.reference` with the vector
target ``z = 0``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from .io import to_plain
from .problem import Problem

__all__ = [
    "ArcFlow",
    "ControlArcs",
    "PMPReport",
    "as_arcs",
    "propagate",
    "verify",
]

#: Statuses a report can carry; all but the first three mean some checks could not be made.
STATUSES = (
    "ok",
    "no_switching",
    "not_bang_bang",
    "too_short",
    "undefined_costate",
    "integration_failed",
)


# ----------------------------------------------------------------------------- input reduction
@dataclass(frozen=True, eq=False)
class ControlArcs:
    """A piecewise-constant control as a sequence of arcs, the common input of :func:`verify`.

    Parameters
    ----------
    z0 : numpy.ndarray, shape (nx,)
        State at the start of the first arc.
    arcs : tuple of (float, float, float)
        ``(t0, t1, u)`` per arc, contiguous (``t1`` of one arc is ``t0`` of the next), ending
        at ``tf``; times in s, ``u`` in N m (or the model's input unit).
    source : str
        What the arcs came from: ``"feedback"``, ``"direct"``, ``"optimal"`` or ``"arcs"``.
    t_nodes, lam_nodes : numpy.ndarray or None
        For a direct solution: its node times ``(N+1,)`` and multiplier costates ``(N+1, nx)``,
        compared with the state-transition-matrix costate by :func:`verify`.
    note : str
        What the source said about itself when it is not a finished solution (a simulation
        that stopped before the surface, a solver that failed); repeated in the report.
    """

    z0: np.ndarray
    arcs: tuple[tuple[float, float, float], ...]
    source: str = "arcs"
    t_nodes: np.ndarray | None = field(default=None, repr=False)
    lam_nodes: np.ndarray | None = field(default=None, repr=False)
    note: str = ""

    @property
    def t0(self) -> float:
        return self.arcs[0][0] if self.arcs else 0.0

    @property
    def tf(self) -> float:
        return self.arcs[-1][1] if self.arcs else 0.0

    @property
    def controls(self) -> np.ndarray:
        return np.array([a[2] for a in self.arcs], dtype=float)


def _clean_arcs(
    raw: Sequence[Sequence[float]], *, merge_tol: float, what: str
) -> tuple[tuple[float, float, float], ...]:
    """Validate contiguity, drop empty arcs, merge neighbours whose controls agree."""
    arcs: list[tuple[float, float, float]] = []
    for k, item in enumerate(raw):
        try:
            t0, t1, u = (float(v) for v in item)
        except (TypeError, ValueError):
            raise ValueError(f"{what}: arc #{k} must be (t0, t1, u), got {item!r}") from None
        if not (math.isfinite(t0) and math.isfinite(t1) and math.isfinite(u)):
            raise ValueError(f"{what}: arc #{k} has non-finite values {(t0, t1, u)}")
        if t1 < t0:
            raise ValueError(f"{what}: arc #{k} ends before it starts: t0 = {t0}, t1 = {t1}")
        if arcs and abs(t0 - arcs[-1][1]) > 1e-9 * max(1.0, abs(t0)):
            raise ValueError(
                f"{what}: arcs must be contiguous, arc #{k} starts at {t0} "
                f"but the previous one ends at {arcs[-1][1]}"
            )
        if arcs:
            t0 = arcs[-1][1]  # snap the boundary exactly
        if t1 == t0:
            continue
        if arcs and abs(u - arcs[-1][2]) <= merge_tol:
            p0, p1, pu = arcs[-1]
            # Duration-weighted mean keeps the integral of u (the impulse) of the merged arcs.
            arcs[-1] = (p0, t1, (pu * (p1 - p0) + u * (t1 - t0)) / (t1 - p0))
        else:
            arcs.append((t0, t1, u))
    return tuple(arcs)


def as_arcs(
    problem: Problem, trajectory_or_result: object, *, merge_tol: float | None = None
) -> ControlArcs:
    """Reduce a trajectory or a solver result to :class:`ControlArcs`.

    Parameters
    ----------
    problem : Problem
        Supplies ``z0`` for inputs that do not carry it and ``beta`` for the merge tolerance.
    trajectory_or_result : object
        One of: :class:`ControlArcs`; a feedback ``Trajectory`` (its arcs up to ``tf``, the end
        of the energy phase); an ``OCPResult`` (``t_nodes``, ``u``; intervals with equal
        consecutive controls merged); an ``OptimalResult`` (``arc_controls``,
        ``switch_times``, ``tf``); or a sequence of ``(t0, t1, u)`` triples.
    merge_tol : float, optional
        Neighbouring arcs whose controls differ by at most this much are merged; default
        ``1e-9 beta`` (a direct solution sits on its bounds only to the NLP tolerance).

    Raises
    ------
    ValueError
        The input is of no known kind, or its arcs are not contiguous / not finite.
    """
    obj = trajectory_or_result
    tol = 1e-9 * problem.beta if merge_tol is None else float(merge_tol)
    z0 = np.asarray(problem.z0, dtype=float)
    if isinstance(obj, ControlArcs):
        return obj
    if hasattr(obj, "t_nodes") and hasattr(obj, "lam_nodes") and hasattr(obj, "u"):
        t_nodes = np.asarray(obj.t_nodes, dtype=float).reshape(-1)
        u = np.asarray(obj.u, dtype=float).reshape(-1)
        if t_nodes.size != u.size + 1:
            raise ValueError(
                f"OCPResult: t_nodes has {t_nodes.size} entries, expected len(u) + 1 = {u.size + 1}"
            )
        raw = [(t_nodes[k], t_nodes[k + 1], u[k]) for k in range(u.size)]
        z_nodes = getattr(obj, "z_nodes", None)
        if z_nodes is not None and np.size(z_nodes):
            z0 = np.asarray(z_nodes, dtype=float)[0]
        lam = getattr(obj, "lam_nodes", None)
        lam = None if lam is None else np.asarray(lam, dtype=float)
        note = "" if getattr(obj, "success", True) else "the direct solve did not succeed"
        return ControlArcs(
            z0, _clean_arcs(raw, merge_tol=tol, what="OCPResult"), "direct", t_nodes, lam, note
        )
    if hasattr(obj, "arc_controls") and hasattr(obj, "switch_times") and hasattr(obj, "tf"):
        controls = [float(c) for c in obj.arc_controls]
        times = [0.0, *(float(t) for t in obj.switch_times), float(obj.tf)]
        if len(times) != len(controls) + 1:
            raise ValueError(
                f"OptimalResult: {len(controls)} arc controls need {len(controls) - 1} "
                f"switch times, got {len(times) - 2}"
            )
        raw = [(times[k], times[k + 1], controls[k]) for k in range(len(controls))]
        return ControlArcs(z0, _clean_arcs(raw, merge_tol=tol, what="OptimalResult"), "optimal")
    if hasattr(obj, "arcs") and hasattr(obj, "tf"):
        # The energy phase only: it ends at tf (S = 0); coasting and LQR balance come after.
        tf = float(obj.tf) if obj.tf is not None else math.inf
        tf = tf if math.isfinite(tf) else math.inf
        raw = []
        for arc in obj.arcs:
            if getattr(arc, "phase", "energy") != "energy" or arc.u is None:
                break
            t0, t1, u = float(arc.t0), float(arc.t1), float(arc.u)
            if t0 >= tf:
                break
            raw.append((t0, min(t1, tf), u))
        z = getattr(obj, "z", None)
        if z is not None and np.size(z):
            z0 = np.asarray(z, dtype=float).reshape(-1, problem.model.nx)[0]
        reason = str(getattr(obj, "reason", "reached_surface"))
        note = "" if reason in ("reached_surface", "caught") else f"trajectory stopped: {reason}"
        return ControlArcs(
            z0, _clean_arcs(raw, merge_tol=tol, what="Trajectory"), "feedback", note=note
        )
    if isinstance(obj, Sequence) and not isinstance(obj, (str, bytes)):
        return ControlArcs(z0, _clean_arcs(obj, merge_tol=tol, what="arcs"), "arcs")
    raise ValueError(
        "verify needs a Trajectory, an OCPResult, an OptimalResult, ControlArcs or a list of "
        f"(t0, t1, u) arcs, got {type(obj).__name__}"
    )


# ----------------------------------------------------------------------- state and costate flow
@dataclass(frozen=True, eq=False)
class ArcFlow:
    """State and state-transition matrix along :class:`ControlArcs`, with dense output.

    Notes
    -----
    On arc ``i`` the state solves ``zdot = f(z) + b u_i`` forward from ``z0``; the matrix
    ``Phi(t, tf)`` solves ``d/dt Phi(t, tf) = -(df/dz)^T(z(t)) Phi(t, tf)`` backwards from
    ``Phi(tf, tf) = I``, arc by arc (``b u`` is constant, so the arcs join continuously), so
    that every costate is ``lam(t) = Phi(t, tf) lam(tf)``. Equivalently
    ``Phi(t, tf) = (d z(tf) / d z(t))^T``. Each arc is integrated in segments of at most
    ``SEGMENT`` s, and the state that ``df/dz`` is evaluated at runs backwards beside ``Phi``
    from the forward state at each segment's end, rather than coming from the forward dense
    output (which costs an interpolation per stage); restarted every 0.5 s it stays as
    accurate (``Phi`` within 2e-11 of a 1e-13 integration, median of the 23 suite cases,
    optimal and feedback), where over a whole arc of 2 s it was 4x less accurate (7.6e-11
    against 1.9e-11 on random20_14's optimum). A segment whose backward state drifts more
    than ``BACKWARD_DRIFT`` from the forward one is redone along the forward dense output.

    ``z_nodes`` and ``phi_nodes`` hold the values at the arc boundaries as the integrator ends
    there; they are more accurate than the dense interpolants between steps (DOP853's dense
    output is about ten times less accurate than its steps: ~1e-9 against ~1e-10 relative at
    ``rtol = 1e-12`` on the acrobot), so the checks use them wherever they can.
    """

    arcs: ControlArcs
    state: tuple[Callable[[Any], np.ndarray], ...] = field(repr=False)
    stm: tuple[Callable[[Any], np.ndarray], ...] = field(repr=False)
    z_nodes: np.ndarray = field(repr=False)
    phi_nodes: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0)), repr=False)
    nx: int = 4
    success: bool = True
    message: str = ""

    @property
    def boundaries(self) -> np.ndarray:
        return np.array([self.arcs.t0] + [a[1] for a in self.arcs.arcs])

    def arc_index(self, t: float) -> int:
        """Index of the arc holding ``t`` (the earlier one at a boundary)."""
        k = int(np.searchsorted(self.boundaries, t, side="left")) - 1
        return min(max(k, 0), len(self.arcs.arcs) - 1)

    def z(self, t: float) -> np.ndarray:
        """State at time ``t``, shape ``(nx,)``."""
        return np.asarray(self.state[self.arc_index(t)](t)).reshape(self.nx)

    def Phi(self, t: float) -> np.ndarray:
        """State-transition matrix ``Phi(t, tf)`` of the costate equation, ``(nx, nx)``."""
        return np.asarray(self.stm[self.arc_index(t)](t)).reshape(self.nx, self.nx)


SEGMENT = 0.5
"""Longest stretch, s, over which the state runs backwards beside ``Phi`` before it restarts
from the forward state (:class:`ArcFlow`)."""
BACKWARD_DRIFT = 1e-9
"""Largest relative gap between the backward and the forward state at a segment's start for
which the costate runs along the backward state (:class:`ArcFlow`)."""


def _ode_functions(model: Any) -> tuple[Callable[[Any], np.ndarray], Callable[[Any], np.ndarray]]:
    """``f(z)`` and ``df/dz(z)`` for an integrator's right-hand side: the model's generated
    scalar functions where it has them, which skip the input validation of ``model.f`` (a
    third of the cost of a call; the integrations check their own output)."""
    generated = getattr(getattr(model, "functions", None), "math", None)
    if generated is not None:
        return generated["f"], generated["jac_f"]
    return (
        lambda z: np.asarray(model.f(z, 0.0), dtype=float),
        lambda z: np.asarray(model.jac_f(z), dtype=float),
    )


@dataclass(frozen=True)
class _Segments:
    """Dense output of one arc integrated in segments: a time goes to the interpolant of its
    segment, of whose output only that segment's ``rows`` are kept (shape ``(rows,)`` or
    ``(rows, n)``)."""

    starts: np.ndarray
    parts: tuple[Callable[[Any], np.ndarray], ...]
    rows: tuple[slice, ...]

    def __call__(self, t: Any) -> np.ndarray:
        t_arr = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.starts, t_arr, side="right") - 1, 0, len(self.parts) - 1)
        if t_arr.ndim == 0:
            return np.asarray(self.parts[int(k)](t_arr))[self.rows[int(k)]]
        if t_arr.size == 0:  # (rows, 0), as an OdeSolution gives
            return np.asarray(self.parts[0](self.starts[:1]))[self.rows[0]][:, :0]
        out = None
        for j in np.unique(k):
            mask = k == j
            col = np.asarray(self.parts[j](t_arr[mask]))[self.rows[j]]
            if out is None:
                out = np.empty((col.shape[0], t_arr.size))
            out[:, mask] = col
        return out


def propagate(
    problem: Problem,
    trajectory_or_result: object,
    *,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> ArcFlow:
    """Integrate the state forward and ``Phi(t, tf)`` backward along the arcs (DOP853, dense).

    Parameters
    ----------
    problem : Problem
        Model and initial state.
    trajectory_or_result : object
        Anything :func:`as_arcs` accepts.
    rtol, atol : float
        Tolerances of :func:`scipy.integrate.solve_ivp` (method ``DOP853``).

    Returns
    -------
    ArcFlow
        ``success`` is False (with a message) if an integration failed; never raises for that.
    """
    arcs = as_arcs(problem, trajectory_or_result)
    model = problem.model
    nx = int(model.nx)
    b = np.asarray(model.b, dtype=float)
    f, jac_f = _ode_functions(model)
    z = np.asarray(arcs.z0, dtype=float).copy()
    # Each arc in segments of at most SEGMENT s; the forward state at their ends is where the
    # backward state restarts, so it never drifts over a long arc.
    cuts = [
        np.linspace(t0, t1, max(1, math.ceil((t1 - t0) / SEGMENT)) + 1) for t0, t1, _ in arcs.arcs
    ]
    states: list[_Segments] = []
    ends: list[list[np.ndarray]] = []  # the forward state at every cut of every arc
    z_nodes = [z.copy()]
    for (t0, t1, u), cut in zip(arcs.arcs, cuts, strict=True):
        bu = b * u

        def rhs(_t: float, y: np.ndarray, bu: np.ndarray = bu) -> np.ndarray:
            return f(y) + bu

        parts, at = [], [z.copy()]
        for a, c in itertools.pairwise(cut):
            sol = solve_ivp(
                rhs, (a, c), z, method="DOP853", rtol=rtol, atol=atol, dense_output=True
            )
            if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
                msg = f"state integration failed on arc [{t0:.6g}, {t1:.6g}]: {sol.message}"
                return ArcFlow(
                    arcs, tuple(states), (), np.array(z_nodes), nx=nx, success=False, message=msg
                )
            parts.append(sol.sol)
            z = sol.y[:, -1].copy()
            at.append(z.copy())
        states.append(_Segments(cut[:-1], tuple(parts), (slice(None),) * len(parts)))
        ends.append(at)
        z_nodes.append(z.copy())

    stms: list[Callable[[Any], np.ndarray]] = [None] * len(states)  # type: ignore[list-item]
    phi = np.eye(nx).reshape(-1)
    phi_nodes = np.zeros((len(states) + 1, nx, nx))
    phi_nodes[-1] = np.eye(nx)
    for i in range(len(states) - 1, -1, -1):
        t0, t1, u = arcs.arcs[i]
        bu = b * u

        # The state runs backwards beside Phi from each segment's end: its steps cost less
        # than evaluating the forward dense output at every stage (see Notes).
        def rhs_back(_t: float, y: np.ndarray, bu: np.ndarray = bu) -> np.ndarray:
            zz = y[:nx]
            dphi = -(jac_f(zz).T @ y[nx:].reshape(nx, nx)).reshape(-1)
            return np.concatenate((f(zz) + bu, dphi))

        cut, at, parts, kept = cuts[i], ends[i], [], []
        for j in range(len(cut) - 2, -1, -1):
            zsol = states[i].parts[j]

            def rhs_phi(t: float, y: np.ndarray, zsol: Callable = zsol) -> np.ndarray:
                return -(jac_f(zsol(t)).T @ y.reshape(nx, nx)).reshape(-1)

            sol = solve_ivp(
                rhs_back, (cut[j + 1], cut[j]), np.concatenate((at[j + 1], phi)),
                method="DOP853", rtol=rtol, atol=atol, dense_output=True,
            )  # fmt: skip
            drift = np.max(np.abs(sol.y[:nx, -1] - at[j])) / max(1.0, np.max(np.abs(at[j])))
            if sol.status == 0 and drift <= BACKWARD_DRIFT:
                part, phi_end, rows = sol.sol, sol.y[nx:, -1], slice(nx, None)
            else:
                sol = solve_ivp(
                    rhs_phi, (cut[j + 1], cut[j]), phi, method="DOP853", rtol=rtol, atol=atol,
                    dense_output=True,
                )  # fmt: skip
                part, phi_end, rows = sol.sol, sol.y[:, -1], slice(None)
            if sol.status != 0 or not np.all(np.isfinite(phi_end)):
                msg = f"costate (STM) integration failed on arc [{t0:.6g}, {t1:.6g}]: {sol.message}"
                return ArcFlow(
                    arcs, tuple(states), (), np.array(z_nodes), nx=nx, success=False, message=msg
                )
            parts.insert(0, part)
            kept.insert(0, rows)
            phi = phi_end.copy()
        stms[i] = _Segments(cut[:-1], tuple(parts), tuple(kept))
        phi_nodes[i] = phi.reshape(nx, nx)
    return ArcFlow(arcs, tuple(states), tuple(stms), np.array(z_nodes), phi_nodes, nx)


# ----------------------------------------------------------------------------------- the report
@dataclass(frozen=True, eq=False)
class PMPReport:
    """The Pontryagin verdict on one piecewise-constant control.

    Attributes
    ----------
    lam_tf : numpy.ndarray, shape (nx,)
        Costate at ``tf`` from transversality and ``H(tf) = -1``.
    nu : numpy.ndarray, shape (m,)
        Multiplier(s) of the terminal constraint(s): ``lam(tf) = (dg/dz)^T nu``.
    alpha : numpy.ndarray, shape (nx,)
        ``(dg/dz_i)/(dg/dz . b)`` for a scalar constraint, the paper's ``[alpha1 alpha2 alpha3
        1]``; for ``m > 1`` the vector ``lam(tf)/lam4(tf)``.
    H_tf : float
        ``H(tf) = lam(tf)^T (f(z(tf)) + b u(tf))``.
    H_range : tuple of float
        ``(min H, max H)`` over the whole horizon, from ``H`` at both ends of every arc (it is
        constant on an arc), evaluated on the integrator's end values.
    lam4_at_switches : numpy.ndarray, shape (p,)
        ``s_a(t_si) / max_t |s_a(t)|`` at the switching times of the control.
    lam4_max : float
        ``max_t |s_a(t)|`` (so that the raw values are ``lam4_at_switches * lam4_max``).
    sign_agreement : float
        Fraction of ``[t0, tf]`` on which ``u = -beta sign(s_a)`` (to ``bang_tol beta``).
    orthogonality : numpy.ndarray, shape (p,)
        Theorem 4 as cosines: ``<a, Phi(t_si, tf)^T b> / (|a| |Phi(t_si, tf)^T b|)`` with
        ``a = alpha``; zero on an extremal.
    switch_time_gaps : numpy.ndarray, shape (p,)
        Distance (s) from each switching time of the control to the nearest zero of ``s_a``
        (``inf`` when ``s_a`` has no zero). For the energy law the switching times are the
        zeros of ``s = Ehat chi``, so these are the paper's gaps between the zeros of ``s`` and
        of ``s_a``.
    switch_times : numpy.ndarray, shape (p,)
        Times (s) where the control changes by more than ``bang_tol beta``.
    s_zeros, s_a_zeros : numpy.ndarray
        Zeros of ``s = Ehat chi`` (acrobot only; empty otherwise) and of ``s_a = lam4``.
    remark3 : float
        ``<f(z(tf)), lam(tf)>`` (Remark 3: zero without damping, so ``lam4(tf) = -1/u(tf)``).
    terminal_residual : float
        ``max |g(z(tf))|`` of the re-integrated state.
    residuals : dict
        The named normalised residuals whose maximum is ``max_residual``: ``terminal``,
        ``H`` (``max |H + 1|``), ``switching`` (``max |lam4_at_switches|``) and ``sign``
        (``1 - sign_agreement``).
    max_residual : float
        Largest entry of ``residuals``.
    satisfied : bool
        ``max_residual <= tol`` and the status allowed all checks.
    tol : float
        The tolerance used.
    status, message : str
        One of :data:`STATUSES` and a sentence saying what was found or why checks are missing.
    source : str
        What was verified (``feedback``, ``direct``, ``optimal``, ``arcs``).
    tf : float
        Final time, s.
    n_switches : int
        ``p``, the number of switches.
    u_tf : float
        Control on the last arc.
    costate_rel_diff : float or None
        For a direct solution: ``max_k |lam_ocp(t_k) - lam(t_k)| / max_k |lam(t_k)|`` between
        its multiplier costates and the STM costate at its nodes.
    costate_scale, costate_rel_diff_scaled : float or None
        The factor ``c`` that best fits ``lam_ocp ~ c lam`` (least squares over the nodes) and
        the relative difference after that scaling. The two costates differ in normalisation
        when the solution is no exact extremal: ``lam(tf)`` here makes ``H(tf) = -1``, while
        the NLP's stationarity in ``tf`` makes the time average of its discrete ``H`` equal
        ``-1``; on a non-constant ``H`` (a misplaced switch) these differ by a factor.
    t, lam, H, s_a, s, u : numpy.ndarray
        Dense samples for plots: ``(n,)``, ``(n, nx)``, ``(n,)``, ``(n,)``, ``(n,)`` or empty,
        ``(n,)``; each arc is sampled including both ends, so a jump of ``H`` at a switch shows.
    problem : Problem or None
        The problem verified.

    Notes
    -----
    ``H(z, lam, u) = lam^T (f(z) + b u)``, ``lamdot = -(df/dz)^T lam``, ``s_a = b^T lam``;
    on a time-optimal extremal ``H = -1`` throughout and ``u = -beta sign(s_a)``.
    """

    lam_tf: np.ndarray
    nu: np.ndarray
    alpha: np.ndarray
    H_tf: float
    H_range: tuple[float, float]
    lam4_at_switches: np.ndarray
    lam4_max: float
    sign_agreement: float
    orthogonality: np.ndarray
    switch_time_gaps: np.ndarray
    switch_times: np.ndarray
    s_zeros: np.ndarray
    s_a_zeros: np.ndarray
    remark3: float
    terminal_residual: float
    residuals: Mapping[str, float]
    max_residual: float
    satisfied: bool
    tol: float
    status: str
    message: str
    source: str = "arcs"
    tf: float = float("nan")
    n_switches: int = 0
    u_tf: float = float("nan")
    costate_rel_diff: float | None = None
    costate_scale: float | None = None
    costate_rel_diff_scaled: float | None = None
    t: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    lam: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    H: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    s_a: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    s: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    u: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    problem: Problem | None = field(default=None, repr=False)

    _SAMPLES = ("t", "lam", "H", "s_a", "s", "u")

    def to_dict(self, *, samples: bool = True) -> dict[str, Any]:
        """Plain data for JSON (non-finite numbers become ``None``).

        Parameters
        ----------
        samples : bool
            Include the dense samples ``t, lam, H, s_a, s, u`` (under ``"samples"``).
        """
        out: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            if name in self._SAMPLES or name == "problem":
                continue
            out[name] = to_plain(getattr(self, name))
        if samples:
            out["samples"] = {k: to_plain(getattr(self, k)) for k in self._SAMPLES}
        return out

    def summary(self) -> str:
        """A few lines for the terminal."""
        lam = ", ".join(f"{v:.6g}" for v in self.lam_tf)
        lines = [
            f"status: {self.status} ({self.source}, tf = {self.tf:.10g} s, "
            f"{self.n_switches} switches)",
            f"lam(tf) = [{lam}], nu = {np.array2string(self.nu, precision=6)}",
            f"H(tf) = {self.H_tf:.12g}, H range = [{self.H_range[0]:.6g}, {self.H_range[1]:.6g}]",
            f"<f(z(tf)), lam(tf)> = {self.remark3:.3g}, |g(z(tf))| = {self.terminal_residual:.3g}",
        ]
        if self.n_switches:
            big = float(np.max(np.abs(self.lam4_at_switches)))
            gap = float(np.max(self.switch_time_gaps))
            lines.append(
                f"max |lam4(t_si)|/max|lam4| = {big:.3g}, max |cos Theorem 4| = "
                f"{float(np.max(np.abs(self.orthogonality))):.3g}, max switch gap = {gap:.3g} s"
            )
        lines.append(f"sign agreement u = -beta sign(lam4): {100 * self.sign_agreement:.6g} %")
        if self.costate_rel_diff is not None:
            lines.append(
                f"multiplier vs STM costate, relative difference: {self.costate_rel_diff:.3g} "
                f"(best scale {self.costate_scale:.6g}, then {self.costate_rel_diff_scaled:.3g})"
            )
        verdict = "satisfied" if self.satisfied else "NOT satisfied"
        lines.append(f"PMP {verdict}: max residual {self.max_residual:.3g} (tol {self.tol:g})")
        lines.append(self.message)
        return "\n".join(lines)

    def plot(self, fig: Any = None) -> Any:
        """Switching functions (top) and Hamiltonian (bottom); see :mod:`acrobot_ocp.plots`."""
        from .plots import _figure, plot_hamiltonian, plot_switching

        fig, axes = _figure(fig, 2, 1, figsize=(8.0, 6.0))
        plot_switching(self, ax=axes[0])
        plot_hamiltonian(self, ax=axes[1])
        fig.tight_layout()
        return fig


def _empty_report(
    problem: Problem, arcs: ControlArcs, status: str, message: str, tol: float, **extra: Any
) -> PMPReport:
    nx = int(problem.model.nx)
    nan = float("nan")
    fields: dict[str, Any] = {
        "lam_tf": np.full(nx, nan),
        "nu": np.full(1, nan),
        "alpha": np.full(nx, nan),
        "H_tf": nan,
        "H_range": (nan, nan),
        "lam4_at_switches": np.zeros(0),
        "lam4_max": nan,
        "sign_agreement": nan,
        "orthogonality": np.zeros(0),
        "switch_time_gaps": np.zeros(0),
        "switch_times": np.zeros(0),
        "s_zeros": np.zeros(0),
        "s_a_zeros": np.zeros(0),
        "remark3": nan,
        "terminal_residual": nan,
        "residuals": {},
        "max_residual": float("inf"),
        "satisfied": False,
        "tol": tol,
        "status": status,
        "message": message + (f"; {arcs.note}" if arcs.note else ""),
        "source": arcs.source,
        "tf": arcs.tf,
        "n_switches": 0,
        "u_tf": arcs.arcs[-1][2] if arcs.arcs else nan,
        "problem": problem,
    }
    fields.update(extra)
    return PMPReport(**fields)


# --------------------------------------------------------------------------------- zero finding
def _zeros(
    flow: ArcFlow, values: Callable[[int, np.ndarray], np.ndarray], grids: list[np.ndarray]
) -> np.ndarray:
    """Zeros of a function continuous in t, by sign changes on the grids and Brent's method.

    ``values(i, t)`` evaluates the function on arc ``i`` at the times ``t``. A double root
    without a sign change is not found (documented limitation of sampling).
    """
    zeros: list[float] = []
    for i, grid in enumerate(grids):
        v = values(i, grid)
        for k in range(grid.size - 1):
            if v[k] == 0.0:
                zeros.append(float(grid[k]))
            elif v[k] * v[k + 1] < 0.0:
                root = brentq(
                    lambda t, i=i: float(values(i, np.array([t]))[0]),
                    grid[k],
                    grid[k + 1],
                    xtol=1e-15,
                    rtol=4 * np.finfo(float).eps,
                )
                zeros.append(float(root))
        if v[-1] == 0.0:
            zeros.append(float(grid[-1]))
    zeros.sort()
    out: list[float] = []
    for z in zeros:  # a zero on an arc boundary is seen from both arcs
        if not out or z - out[-1] > 1e-13 * max(1.0, abs(z)):
            out.append(z)
    return np.array(out)


# ----------------------------------------------------------------------------------- the verify
def _terminal_jacobian(problem: Problem, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``g(z)`` (m,) and ``dg/dz`` (m, nx) of the problem's terminal constraint."""
    fn = problem.terminal_function()
    zs = ca.SX.sym("z", int(problem.model.nx))
    g = fn(zs)
    jac = ca.Function("dg", [zs], [g, ca.jacobian(g, zs)])
    g_val, G = jac(z)
    return np.array(g_val, dtype=float).reshape(-1), np.array(G, dtype=float).reshape(
        -1, int(problem.model.nx)
    )


def _fit_costate(G: np.ndarray, h: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray | None, str]:
    """``nu`` with ``h^T nu = -1`` minimising ``|rows nu|`` (minimum norm among minimisers).

    Used when there are ``m > 1`` terminal constraints: transversality then leaves ``m``
    unknowns, of which ``H(tf) = -1`` fixes one; the switching conditions ``s_a(t_si) = 0``
    (``rows``, normalised to unit length) fix the rest in the least-squares sense.
    """
    del G
    hn = float(h @ h)
    if hn == 0.0:
        return None, "H(tf) = -1 cannot hold: f(z(tf)) + b u(tf) is tangent to the target"
    nu_p = -h / hn
    m = h.size
    # Orthonormal basis of the null space of h^T (the directions that keep H(tf) = -1).
    q, _ = np.linalg.qr(np.column_stack([h, np.eye(m)]))
    null = q[:, 1:m]
    note = ""
    if rows.size and null.size:
        y, *_ = np.linalg.lstsq(rows @ null, -rows @ nu_p, rcond=None)
        nu = nu_p + null @ y
        n_free = m - 1
        if rows.shape[0] < n_free:
            note = (
                f"lam(tf) is not fixed by H(tf) = -1 and {rows.shape[0]} switching condition(s) "
                f"for {m} terminal constraints: minimum-norm choice"
            )
        else:
            note = (
                f"lam(tf) fitted to H(tf) = -1 and the {rows.shape[0]} switching condition(s) "
                f"({m} terminal constraints): the switching residual tests only the "
                f"{rows.shape[0] - n_free} condition(s) beyond the {n_free} used to fix it"
            )
    else:
        nu = nu_p
        if m > 1:
            note = f"lam(tf) not fixed by H(tf) = -1 alone for {m} terminal constraints: "
            note += "minimum-norm choice"
    return nu, note


def verify(
    problem: Problem,
    trajectory_or_result: object,
    *,
    tol: float = 1e-6,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    bang_tol: float = 1e-6,
    n_samples: int = 2000,
) -> PMPReport:
    """Check Pontryagin's necessary conditions of minimum time on a piecewise-constant control.

    Parameters
    ----------
    problem : Problem
        Model, ``z0``, ``beta`` and the terminal constraint ``g(z) = 0`` (the surface ``S`` of
        the acrobot, ``z = 0`` for the double integrator).
    trajectory_or_result : object
        A feedback ``Trajectory``, an ``OCPResult``, an ``OptimalResult``, :class:`ControlArcs`
        or a list of ``(t0, t1, u)`` arcs (see :func:`as_arcs`).
    tol : float
        Tolerance on every normalised residual for ``satisfied``.
    rtol, atol : float
        Tolerances of the state and costate integrations (DOP853).
    bang_tol : float
        Relative tolerance (of ``beta``) for "the control is on a bound" and for a switch.
    n_samples : int
        Approximate number of dense samples (spread over the arcs by duration).

    Returns
    -------
    PMPReport
        Degenerate inputs (too short, no switch, not bang-bang, ``u(tf) = 0`` or
        ``chi(z(tf)) = 0``) give a report with a status and message, never an exception.

    Notes
    -----
    With terminal constraint(s) ``g(z(tf)) = 0`` (``m`` of them), transversality gives
    ``lam(tf) = (dg/dz)^T nu``. For ``m = 1`` (the acrobot, ``g = S``) ``H(tf) = -1`` fixes

    ``nu = -1 / (dS/dz . (f(z(tf)) + b u(tf)))``,

    which without damping (``dS/dz . f = dE/dt|_{u=0} = 0``, Remark 3) is
    ``nu = -1/(u(tf) chi(z(tf)))`` and ``lam(tf) = lam4(tf) [alpha, 1]`` with
    ``lam4(tf) = -1/u(tf)`` and ``alpha_i = (dS/dz_i)/(dS/dz4)`` -- the paper's construction;
    ``<f(z(tf)), lam(tf)>`` is reported (``remark3``) so a model with damping shows the
    difference. For ``m > 1`` (e.g. the double integrator's ``z(tf) = 0``, ``m = nx``) ``nu`` is
    the minimum-norm minimiser of the normalised switching conditions ``|s_a(t_si)|`` subject to
    ``H(tf) = -1`` (a least-squares fit; the report's message says how many conditions it
    consumed). Then ``lam(t) = Phi(t, tf) lam(tf)`` (:func:`propagate`),
    ``H(t) = lam^T (f + b u)`` on every arc (constant on each arc; at a switch it jumps by
    ``s_a(t_si) (u+ - u-)``), and the Theorem-4 inner products are
    ``<alpha, Phi(t_si, tf)^T b> = s_a(t_si) / s_a(tf)``, reported as cosines.
    """
    if not (math.isfinite(tol) and tol > 0.0):
        raise ValueError(f"tol must be a positive finite number, got {tol!r}")
    arcs = as_arcs(problem, trajectory_or_result)
    model = problem.model
    nx = int(model.nx)
    beta = float(problem.beta)
    b = np.asarray(model.b, dtype=float)

    if not arcs.arcs or arcs.tf - arcs.t0 <= 1e-12 * max(1.0, abs(arcs.tf)):
        return _empty_report(
            problem,
            arcs,
            "too_short",
            f"too short: the control has {len(arcs.arcs)} arc(s) of total length "
            f"{arcs.tf - arcs.t0:.3g} s; nothing to verify",
            tol,
        )
    flow = propagate(problem, arcs, rtol=rtol, atol=atol)
    if not flow.success:
        return _empty_report(problem, arcs, "integration_failed", flow.message, tol)

    controls = arcs.controls
    T = arcs.tf - arcs.t0
    u_tf = float(controls[-1])
    z_tf = flow.z_nodes[-1]
    jumps = np.abs(np.diff(controls)) > bang_tol * beta
    switch_idx = np.flatnonzero(jumps)  # switch between arc k and k + 1
    switch_times = np.array([arcs.arcs[k][1] for k in switch_idx])
    p = int(switch_times.size)
    on_bound = np.abs(np.abs(controls) - beta) <= bang_tol * beta

    g_val, G = _terminal_jacobian(problem, z_tf)
    m = g_val.size
    f_tf = np.asarray(model.f(z_tf, 0.0), dtype=float)
    h = G @ (f_tf + b * u_tf)  # (m,): dH(tf)/dnu
    terminal_residual = float(np.max(np.abs(g_val)))
    fit_note = ""
    # The trajectory meets the target tangentially when dg/dt = G (f + b u) vanishes relative
    # to its factors: then nu = -1/(G (f + b u)) is undefined (or meaninglessly large).
    tangent_tol = 1e-9 * float(np.linalg.norm(G)) * float(np.linalg.norm(f_tf + b * u_tf))
    if m == 1:
        gb = float(G[0] @ b)
        if u_tf == 0.0 or abs(gb) <= 1e-9 * float(np.linalg.norm(G)) or abs(h[0]) <= tangent_tol:
            why = []
            if u_tf == 0.0:
                why.append("u(tf) = 0")
            if abs(gb) <= 1e-9 * float(np.linalg.norm(G)):
                why.append(f"dS/dz . b = chi(z(tf)) = {gb:.3g} = 0")
            if not why:
                why.append(f"dS/dz . (f + b u) = {h[0]:.3g} = 0 at tf")
            return _empty_report(
                problem,
                arcs,
                "undefined_costate",
                f"{' and '.join(why)}: nu = -1/(u(tf) chi(z(tf))) is undefined, so lam(tf) "
                "is not fixed by transversality and H(tf) = -1",
                tol,
                terminal_residual=terminal_residual,
                switch_times=switch_times,
                n_switches=p,
            )
        nu = np.array([-1.0 / h[0]])
        alpha = G[0] / gb
    else:
        rows = np.array([b @ flow.phi_nodes[k + 1] @ G.T for k in switch_idx]).reshape(p, m)
        norms = np.linalg.norm(rows, axis=1)
        rows = rows[norms > 0] / norms[norms > 0, None]
        nu_fit, fit_note = _fit_costate(G, h, rows)
        if nu_fit is None:
            return _empty_report(
                problem,
                arcs,
                "undefined_costate",
                f"{fit_note}; lam(tf) is undefined",
                tol,
                terminal_residual=terminal_residual,
                switch_times=switch_times,
                n_switches=p,
            )
        nu = nu_fit
        alpha = np.full(nx, np.nan)
    lam_tf = G.T @ nu
    if m > 1:
        lam4_tf = float(b @ lam_tf)
        alpha = lam_tf / lam4_tf if lam4_tf != 0.0 else lam_tf.copy()

    # Dense samples, each arc with both ends; more samples on longer arcs.
    grids = []
    for t0, t1, _u in arcs.arcs:
        n = max(8, math.ceil(n_samples * (t1 - t0) / T))
        grids.append(np.linspace(t0, t1, n + 1))

    def z_on(i: int, t: np.ndarray) -> np.ndarray:
        return np.asarray(flow.state[i](t), dtype=float).T.reshape(-1, nx)

    def lam_on(i: int, t: np.ndarray) -> np.ndarray:
        phi = np.asarray(flow.stm[i](t), dtype=float).T.reshape(-1, nx, nx)
        return phi @ lam_tf

    def s_a_on(i: int, t: np.ndarray) -> np.ndarray:
        return lam_on(i, t) @ b

    has_energy = hasattr(model, "Ehat") and hasattr(model, "chi")

    def s_on(i: int, t: np.ndarray) -> np.ndarray:
        zz = z_on(i, t)
        return np.asarray(model.Ehat(zz), dtype=float) * np.asarray(model.chi(zz), dtype=float)

    t_all, lam_all, H_all, u_all, s_all = [], [], [], [], []
    for i, grid in enumerate(grids):
        zz = z_on(i, grid)
        ll = lam_on(i, grid)
        u_i = controls[i]
        fz = np.asarray(model.f(zz, 0.0), dtype=float).reshape(-1, nx) + b * u_i
        t_all.append(grid)
        lam_all.append(ll)
        H_all.append(np.einsum("ij,ij->i", ll, fz))
        u_all.append(np.full(grid.size, u_i))
        if has_energy:
            s_all.append(s_on(i, grid))
    t_s = np.concatenate(t_all)
    lam_s = np.concatenate(lam_all)
    H_s = np.concatenate(H_all)
    u_s = np.concatenate(u_all)
    s_s = np.concatenate(s_all) if has_energy else np.zeros(0)
    s_a_s = lam_s @ b

    H_tf = float(lam_tf @ (f_tf + b * u_tf))
    remark3 = float(f_tf @ lam_tf)
    # H at both ends of every arc, from the integrator's end values (H is constant on an arc,
    # so these are all its values; the dense samples are for plots).
    lam_nodes = flow.phi_nodes @ lam_tf
    H_ends = []
    for i, u_i in enumerate(controls):
        for j in (i, i + 1):
            fz = np.asarray(model.f(flow.z_nodes[j], 0.0), dtype=float) + b * u_i
            H_ends.append(float(lam_nodes[j] @ fz))
    H_ends_a = np.array(H_ends)
    lam4_max = float(max(np.max(np.abs(s_a_s)), np.max(np.abs(lam_nodes @ b))))
    s_a_zeros = _zeros(flow, s_a_on, grids)
    s_zeros = _zeros(flow, s_on, grids) if has_energy else np.zeros(0)

    lam4_sw = np.array([float(lam_nodes[k + 1] @ b) for k in switch_idx])
    lam4_sw_n = lam4_sw / lam4_max if lam4_max > 0 else lam4_sw
    ortho = []
    for k in switch_idx:
        v = flow.phi_nodes[k + 1].T @ b
        den = float(np.linalg.norm(alpha) * np.linalg.norm(v))
        ortho.append(float(alpha @ v) / den if den > 0 else float("nan"))
    ortho_a = np.array(ortho)
    if s_a_zeros.size:
        gaps = np.array([float(np.min(np.abs(s_a_zeros - t))) for t in switch_times])
    else:
        gaps = np.full(p, np.inf)

    # Measure of the time where u = -beta sign(s_a), exactly between the zeros of s_a.
    agree = 0.0
    for i, (t0, t1, u_i) in enumerate(arcs.arcs):
        cuts = [t0, *[z for z in s_a_zeros if t0 < z < t1], t1]
        for a0, a1 in itertools.pairwise(cuts):
            sgn = float(np.sign(s_a_on(i, np.array([0.5 * (a0 + a1)]))[0]))
            if sgn != 0.0 and abs(u_i + beta * sgn) <= bang_tol * beta:
                agree += a1 - a0
    sign_agreement = agree / T

    residuals = {
        "terminal": terminal_residual,
        "H": float(np.max(np.abs(H_ends_a + 1.0))),
        "switching": float(np.max(np.abs(lam4_sw_n))) if p else 0.0,
        "sign": max(0.0, 1.0 - sign_agreement),
    }
    max_residual = max(residuals.values())

    costate_rel_diff = costate_scale = costate_rel_diff_scaled = None
    if arcs.lam_nodes is not None and arcs.t_nodes is not None and arcs.lam_nodes.size:
        lam_ocp = np.asarray(arcs.lam_nodes, dtype=float).reshape(-1, nx)
        if lam_ocp.shape[0] == arcs.t_nodes.size:
            lam_ref = np.array([flow.Phi(t) @ lam_tf for t in arcs.t_nodes])
            scale = float(np.max(np.linalg.norm(lam_ref, axis=1)))
            if scale > 0 and np.all(np.isfinite(lam_ocp)):
                diff = float(np.max(np.linalg.norm(lam_ocp - lam_ref, axis=1)))
                costate_rel_diff = diff / scale
                costate_scale = float(np.sum(lam_ocp * lam_ref) / np.sum(lam_ref * lam_ref))
                diff_c = np.max(np.linalg.norm(lam_ocp - costate_scale * lam_ref, axis=1))
                costate_rel_diff_scaled = float(diff_c) / (abs(costate_scale) * scale)

    if p == 0:
        status = "no_switching"
        note = "no switching: Theorem 4 is vacuous"
    elif not np.all(on_bound):
        status = "not_bang_bang"
        off = float(sum(a[1] - a[0] for a, ok in zip(arcs.arcs, on_bound, strict=True) if not ok))
        note = (
            f"not bang-bang: |u| < beta on {int(np.sum(~on_bound))} arc(s), "
            f"{100 * off / T:.3g} % of the time"
        )
    else:
        status = "ok"
        note = f"bang-bang with {p} switch(es)"
    failed = [f"{k} {v:.3g}" for k, v in residuals.items() if not v <= tol]
    satisfied = not failed
    verdict = "all checks pass" if satisfied else "fails: " + ", ".join(failed)
    message = f"{note}; {verdict} (tol {tol:g})"
    if residuals["terminal"] > tol:
        message += f"; the control does not end on the target: |g(z(tf))| = {terminal_residual:.3g}"
    if arcs.note:
        message += f"; {arcs.note}"
    if fit_note:
        message += f"; {fit_note}"
    return PMPReport(
        lam_tf=lam_tf,
        nu=np.asarray(nu, dtype=float).reshape(-1),
        alpha=alpha,
        H_tf=H_tf,
        H_range=(float(np.min(H_ends_a)), float(np.max(H_ends_a))),
        lam4_at_switches=lam4_sw_n,
        lam4_max=lam4_max,
        sign_agreement=float(sign_agreement),
        orthogonality=ortho_a,
        switch_time_gaps=gaps,
        switch_times=switch_times,
        s_zeros=s_zeros,
        s_a_zeros=s_a_zeros,
        remark3=remark3,
        terminal_residual=terminal_residual,
        residuals=residuals,
        max_residual=float(max_residual),
        satisfied=bool(satisfied),
        tol=float(tol),
        status=status,
        message=message,
        source=arcs.source,
        tf=float(arcs.tf),
        n_switches=p,
        u_tf=u_tf,
        costate_rel_diff=costate_rel_diff,
        costate_scale=costate_scale,
        costate_rel_diff_scaled=costate_rel_diff_scaled,
        t=t_s,
        lam=lam_s,
        H=H_s,
        s_a=s_a_s,
        s=s_s,
        u=u_s,
        problem=problem,
    )
