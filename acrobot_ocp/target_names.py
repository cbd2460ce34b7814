"""The names of the terminal sets a problem may ask for, importable without CasADi: the
command line lists them in ``--help`` before any heavy import (see
:mod:`acrobot_ocp.terminal` for the sets themselves)."""

from __future__ import annotations

__all__ = ["TARGETS", "check_target_name"]

#: The terminal sets a problem may ask for.
TARGETS = ("energy", "upright", "catch")


def check_target_name(name: object) -> str:
    """``name`` when it is one of :data:`TARGETS`; a one-line ``ValueError`` naming it else."""
    if not isinstance(name, str) or name not in TARGETS:
        raise ValueError(f"unknown target {name!r}; allowed: {', '.join(TARGETS)}")
    return name
