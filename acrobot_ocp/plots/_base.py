"""The figure helper shared by the plotting modules."""

from __future__ import annotations

import matplotlib.pyplot as plt
from matplotlib.figure import Figure

__all__ = ["_figure"]


def _figure(
    fig: Figure | None, nrows: int, ncols: int, *, figsize: tuple[float, float]
) -> tuple[Figure, list]:
    """The given figure cleared and filled with a grid of axes, or a new one."""
    if fig is None:
        fig = plt.figure(figsize=figsize)
    else:
        fig.clf()
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, [ax for row in axes for ax in row]
