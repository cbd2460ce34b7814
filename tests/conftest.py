"""Test configuration: headless plotting, figures closed after every test."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# The tests count compiles and derivations: a prebuilt cache (an installed wheel's, or one
# made in the checkout) would serve them. Tests of the prebuilt cache set their own.
os.environ.setdefault("ACROBOT_OCP_PREBUILT", "")

import matplotlib.pyplot as plt
import pytest


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")
