"""The referee: verify a swing-up control computed by any other tool.

Another tool (Drake, rockit, acados, a script) reports a control and a final time. Whether the
answer is feasible is a question about the control alone: integrate it accurately from ``z0``
and see where the state meets the terminal set. :func:`verify_control` does that for an
:class:`~acrobot_ocp.external.ExternalControl` (read by :func:`load_control`, written by
:func:`export_control`): it re-simulates the control (DOP853 at tight tolerances, restarted at
every interval boundary so that the control's corners are exact), finds the first arrival on
the surface ``g(z) = 0`` event-exactly, and reports the miss at the claimed time, the torque
bound violation, Pontryagin's verdict (:func:`acrobot_ocp.verify`, for piecewise-constant
controls) and the gap to an optimum, as a :class:`ControlVerification`;
:func:`plot_verification` draws the re-simulated energy against the claim.

Times are in s, torques in N m, the surface value ``g = S = Ehat + eps`` in J (for the
double integrator ``g = z``, in state units). A failure of the control (it misses, it violates
the bound, the integration blows up) is a status of the result; exceptions are raised only for
invalid input.
"""

from __future__ import annotations

from ..external import HOLDS, KINDS, ExternalControl, export_control, load_control
from .report import STATUSES, ControlVerification, plot_verification
from .verification import verify_control

__all__ = [
    "HOLDS",
    "KINDS",
    "STATUSES",
    "ControlVerification",
    "ExternalControl",
    "export_control",
    "load_control",
    "plot_verification",
    "verify_control",
]
