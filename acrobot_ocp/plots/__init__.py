"""Figures. Every function takes ``ax=`` or ``fig=``, returns the figure and never calls
``show()``; the result objects' ``.plot()`` methods delegate here.

One module per kind of result: :mod:`.pmp`, :mod:`.trajectory` (with the animation),
:mod:`.solutions` (comparison, direct, optimal), :mod:`.sweep` (sweep tables, the field of
extremals), :mod:`.balance` (the whole manoeuvre to balance); every figure is importable
from ``acrobot_ocp.plots``.
"""

from ._base import _figure
from .balance import animate_manoeuvre, plot_balance
from .pmp import plot_hamiltonian, plot_switching
from .solutions import plot_comparison, plot_ocp, plot_optimal
from .sweep import plot_extremal_field, plot_gap_heatmap, plot_gap_vs_beta, plot_switch_histogram
from .trajectory import animate, plot_trajectory

__all__ = [
    "_figure",
    "animate",
    "animate_manoeuvre",
    "plot_balance",
    "plot_comparison",
    "plot_extremal_field",
    "plot_gap_heatmap",
    "plot_gap_vs_beta",
    "plot_hamiltonian",
    "plot_ocp",
    "plot_optimal",
    "plot_switch_histogram",
    "plot_switching",
    "plot_trajectory",
]
