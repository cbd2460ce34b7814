"""Pontryagin checks of a bang-bang control: costate by the state-transition matrix.

The paper asks whether the energy law ``u = -beta sign(Ehat chi)`` is time-optimal and answers
with necessary conditions: fix ``lam(tf)`` by transversality and ``H(tf) = -1``, integrate the
costate backwards, and check that the switching function ``s_a = lam4`` vanishes where the
control switches (Theorem 4). :func:`verify` computes every one of these quantities for any
control given as constant-control arcs -- the feedback :class:`Trajectory`, a direct
:class:`OCPResult`, a refined optimal solution, or a plain list ``[(t0, t1, u), ...]`` -- and
turns them into numbers with a tolerance (:class:`PMPReport`).

Every input is first reduced to one small representation, :class:`ControlArcs` (initial state
and a sequence of constant-control arcs ending at ``tf``; :mod:`.arcs`); the state is then re-
integrated on each arc with tight tolerances (:mod:`.flow`), so the verdict does not depend on
how the input was computed. A multiple-shooting candidate that carries its state and costate at
its segment starts (:class:`ExtremalNodes`) is integrated segment by segment from them instead
(:mod:`.segments`): one flow cannot resolve a long chaotic horizon. The checks are
:mod:`.verification`, the report :mod:`.report`. The package is generic over models with the
``ControlAffineModel`` interface (``nx``, ``b``, ``f``, ``jac_f``, ``casadi``,
``terminal_function``): the acrobot with the scalar energy surface ``S``, and the double
integrator of :mod:`acrobot_ocp.reference` with the vector target ``z = 0``.
"""

from .arcs import ControlArcs, ExtremalNodes, as_arcs
from .flow import BACKWARD_DRIFT, SEGMENT, ArcFlow, propagate
from .report import STATUSES, PMPReport
from .segments import SegmentFlow, propagate_segments
from .verification import verify

__all__ = [
    "BACKWARD_DRIFT",
    "SEGMENT",
    "STATUSES",
    "ArcFlow",
    "ControlArcs",
    "ExtremalNodes",
    "PMPReport",
    "SegmentFlow",
    "as_arcs",
    "propagate",
    "propagate_segments",
    "verify",
]
