"""The old module path of the feedback simulation, kept so that existing imports still work.

The package exports the *function* :func:`~acrobot_ocp.simulation.simulate` under the name
``acrobot_ocp.simulate``, which shadows this module as an attribute of the package (``import
acrobot_ocp.simulate as m`` gives the function). The simulator lives in
:mod:`acrobot_ocp.simulation`, the result types in :mod:`acrobot_ocp.trajectory`; this module
only re-exports them for ``from acrobot_ocp.simulate import simulate, Trajectory``.
"""

from .simulation import simulate
from .trajectory import STATUS, Arc, Event, Trajectory

__all__ = ["STATUS", "Arc", "Event", "Trajectory", "simulate"]
