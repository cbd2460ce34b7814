"""Former home of the forked-worker helpers, kept for the modules that still import it.

Everything here lives in :mod:`acrobot_ocp.parallel`.
"""

from .parallel import become_worker, fork_is_safe, side_by_side, terminate_workers

__all__ = ["become_worker", "fork_is_safe", "side_by_side", "terminate_workers"]
