"""Direct multiple shooting for the minimum-time problem, solved with IPOPT through CasADi.

The question: the least time ``tf`` in which ``zdot = f(z) + b u``, ``|u| <= beta``, carries
``z(0) = z0`` onto the terminal set ``g(z(tf)) = 0`` (the energy surface ``S = 0`` for the
acrobot, the origin for the double integrator). :func:`solve_min_time` transcribes it on a
time-scaled horizon with piecewise-constant control, warm-starts every node from a feasible
trajectory (by default the feedback trajectory of the energy law), reaches the bang-bang
optimum through a regularised homotopy whose last stage holds the switching structure (with
the plain solve, a horizon continuation and a grid continuation as fallbacks), and turns the
multipliers of the continuity constraints into costate estimates in the convention of the
design (``H = lam^T (f + b u) = -1``, ``u = -beta sign(lam4)``, ``lam(tf) = nu grad S``).

Modules, in the order of a solve:

* :mod:`.transcription` -- the NLP (RK4 / CVODES per interval), built once and cached;
* :mod:`.warmstart` -- warm starts resampled on the grid;
* :mod:`.attempt` -- one IPOPT call and the session shared by the strategies;
* :mod:`.strategies` -- the registry of strategies;
* :mod:`.result` -- :class:`OCPResult`;
* :mod:`.solve` -- :func:`solve_min_time`.
"""

from .result import OCPResult, count_switches
from .solve import solve_min_time
from .strategies import DEFAULT_CHAIN, STRATEGIES
from .transcription import CVODES, RK4, Method
from .transcription import _rk4_step as _rk4_step

__all__ = [
    "CVODES",
    "DEFAULT_CHAIN",
    "RK4",
    "STRATEGIES",
    "Method",
    "OCPResult",
    "count_switches",
    "solve_min_time",
]
