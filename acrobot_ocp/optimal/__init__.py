"""The true time-optimal bang-bang solution: switching-time optimisation, indirect shooting,
second-order check and a multi-start global search.

A direct solution on ``N`` intervals places its switches on the grid, so its ``tf`` carries an
``O(1/N)`` error. This subpackage turns a guessed switching *structure* (the sign of the
control on each arc) into the exact extremal of that structure and checks it:

1. **Switching-time optimisation** (:func:`solve_switching_times`, :mod:`.switching`): the
   arc durations are the variables of a small NLP with the terminal constraint
   ``g(z(tf)) = 0``, integrated by extrapolated explicit midpoint steps (:mod:`.flow`).
2. **Indirect polish** (:func:`shoot_indirect`, :mod:`.indirect`): Newton on
   ``(lam(0), t_1..t_{m-1}, tf, nu)`` with the exact Jacobian of the PMP residuals; by
   multiple shooting (:func:`shoot_indirect_ms`) where one flow cannot resolve them.
3. **Second-order check** (:func:`second_order_check`, :mod:`.second_order`): strict
   bang-bang on a dense grid and a positive definite reduced Hessian.
4. **Global search and the chain** (:func:`refine`, :mod:`.chain`): starts from the feedback
   law, the direct solutions and the field of extremals (:mod:`.starts`), a multi-start
   search over structures (:mod:`.search`), the best optimum polished and checked; the
   result is an :class:`OptimalResult` (:mod:`.result`).

Everything is generic over models with the ``ControlAffineModel`` interface: the acrobot with
the energy surface and the double integrator with the target ``z = 0``.
"""

from ..parallel import default_processes
from .chain import refine
from .flow import H_COARSE, H_FINE, STAGES
from .indirect import costate_from_multiplier, shoot_indirect, shoot_indirect_ms
from .result import IndirectSolution, OptimalResult, OptimalTrajectory, SwitchingTimeSolution
from .second_order import dense_trajectory, second_order_check
from .starts import FIELD_HORIZON
from .switching import solve_switching_times

__all__ = [
    "FIELD_HORIZON",
    "H_COARSE",
    "H_FINE",
    "STAGES",
    "IndirectSolution",
    "OptimalResult",
    "OptimalTrajectory",
    "SwitchingTimeSolution",
    "costate_from_multiplier",
    "default_processes",
    "dense_trajectory",
    "refine",
    "second_order_check",
    "shoot_indirect",
    "shoot_indirect_ms",
    "solve_switching_times",
]
