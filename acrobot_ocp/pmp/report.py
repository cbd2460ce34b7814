"""The Pontryagin verdict on one piecewise-constant control (:class:`PMPReport`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..io import to_plain
from ..problem import Problem
from .arcs import ControlArcs

__all__ = ["STATUSES", "PMPReport"]

#: Statuses a report can carry; all but the first three mean some checks could not be made.
STATUSES = (
    "ok",
    "no_switching",
    "not_bang_bang",
    "too_short",
    "undefined_costate",
    "integration_failed",
)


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
        from ..plots import _figure, plot_hamiltonian, plot_switching

        fig, axes = _figure(fig, 2, 1, figsize=(8.0, 6.0))
        plot_switching(self, ax=axes[0])
        plot_hamiltonian(self, ax=axes[1])
        fig.tight_layout()
        return fig


def empty_report(
    problem: Problem, arcs: ControlArcs, status: str, message: str, tol: float, **extra: Any
) -> PMPReport:
    """A report that could not make every check: NaN quantities, a status and a message."""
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
