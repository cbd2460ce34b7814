"""acrobot_ocp: energy-based swing-up of the acrobot and time-optimal motion.

The public API, in pipeline order: parameters -> symbolic model -> generated functions ->
numeric model -> problem -> feedback simulation -> direct OCP -> switching structure ->
field of extremals -> true optimum -> Pontryagin check -> comparison -> sweeps; plus saving
and plotting.

The names are imported lazily, on first use (PEP 562), so that ``import acrobot_ocp`` and
the command line's ``--help`` do not load SymPy, SciPy, CasADi and Matplotlib; ``from
acrobot_ocp import X`` and ``acrobot_ocp.X`` work as if they had been imported here.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types
from typing import Any

__version__ = "0.1.0"

#: Public name -> the module of this package that defines it.
_LAZY: dict[str, str] = {
    "cache_info": "caching",
    "clear_caches": "caching",
    "ModelFunctions": "codegen",
    "generate": "codegen",
    "CaseComparison": "compare",
    "Comparison": "compare",
    "compare_case": "compare",
    "compare_cases": "compare",
    "Acrobot": "dynamics",
    "ControlAffineModel": "dynamics",
    "make_acrobot": "dynamics",
    "ExtremalField": "extremals",
    "sample_extremals": "extremals",
    "EnergyLaw": "feedback",
    "GlobalEnergyLaw": "feedback",
    "LQRBalance": "feedback",
    "LQRDesign": "feedback",
    "ReducedEnergyLaw": "feedback",
    "lqr_design": "feedback",
    "on_B": "feedback",
    "switching_function": "feedback",
    "wrap_angles": "feedback",
    "load": "io",
    "save": "io",
    "SymbolicModel": "model",
    "derive": "model",
    "CVODES": "ocp",
    "OCPResult": "ocp",
    "RK4": "ocp",
    "count_switches": "ocp",
    "solve_min_time": "ocp",
    "OptimalResult": "optimal",
    "default_processes": "optimal",
    "refine": "optimal",
    "second_order_check": "optimal",
    "shoot_indirect": "optimal",
    "solve_switching_times": "optimal",
    "AcrobotParams": "params",
    "available_models": "params",
    "load_model": "params",
    "animate": "plots",
    "plot_comparison": "plots",
    "plot_extremal_field": "plots",
    "plot_gap_heatmap": "plots",
    "plot_gap_vs_beta": "plots",
    "plot_hamiltonian": "plots",
    "plot_ocp": "plots",
    "plot_optimal": "plots",
    "plot_switch_histogram": "plots",
    "plot_switching": "plots",
    "plot_trajectory": "plots",
    "ControlArcs": "pmp",
    "ExtremalNodes": "pmp",
    "PMPReport": "pmp",
    "verify": "pmp",
    "Problem": "problem",
    "load_problem": "problem",
    "load_problems": "problem",
    "load_suite": "problem",
    "DoubleIntegrator": "reference",
    "double_integrator_optimum": "reference",
    "Arc": "trajectory",
    "Event": "trajectory",
    "Trajectory": "trajectory",
    "simulate": "simulate",
    "ControlVerification": "referee",
    "ExternalControl": "external",
    "load_control": "external",
    "verify_control": "referee",
    "DirectOptions": "options",
    "FeedbackOptions": "options",
    "RefineOptions": "options",
    "SwitchingStructure": "structure",
    "detect_structure": "structure",
    "structure_from_trajectory": "structure",
    "SweepResult": "sweep",
    "SweepSpec": "sweep",
    "load_results": "sweep",
    "load_sweep_spec": "sweep",
    "run_sweep": "sweep",
    "BalanceComparison": "manoeuvre",
    "compare_balance": "manoeuvre",
    "CatchEstimate": "roa",
    "catch_level": "roa",
    "time_to_balance": "roa",
    "Target": "terminal",
    "plot_balance": "plots.balance",
}

#: Public names that are also the names of modules of the package: the name is the function
#: (``acrobot_ocp.simulate(problem)``), never the module, whatever was imported first.
_SHADOWED = frozenset(name for name, module in _LAZY.items() if name == module)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        # A submodule not imported yet (``acrobot_ocp.plots`` after ``import acrobot_ocp``).
        if name.startswith("_") or importlib.util.find_spec(f"{__name__}.{name}") is None:
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
        return importlib.import_module(f".{name}", __name__)
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    object.__setattr__(sys.modules[__name__], name, value)
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


class _Package(types.ModuleType):
    """The package module: importing a submodule named like a public function (``simulate``)
    must not replace the function by the module, as the import system otherwise does."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _SHADOWED and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

__all__ = [
    "CVODES",
    "RK4",
    "Acrobot",
    "AcrobotParams",
    "Arc",
    "BalanceComparison",
    "CaseComparison",
    "CatchEstimate",
    "Comparison",
    "ControlAffineModel",
    "ControlArcs",
    "ControlVerification",
    "DirectOptions",
    "DoubleIntegrator",
    "EnergyLaw",
    "Event",
    "ExternalControl",
    "ExtremalField",
    "ExtremalNodes",
    "FeedbackOptions",
    "GlobalEnergyLaw",
    "LQRBalance",
    "LQRDesign",
    "ModelFunctions",
    "OCPResult",
    "OptimalResult",
    "PMPReport",
    "Problem",
    "ReducedEnergyLaw",
    "RefineOptions",
    "SweepResult",
    "SweepSpec",
    "SwitchingStructure",
    "SymbolicModel",
    "Target",
    "Trajectory",
    "__version__",
    "animate",
    "available_models",
    "cache_info",
    "catch_level",
    "clear_caches",
    "compare_balance",
    "compare_case",
    "compare_cases",
    "count_switches",
    "default_processes",
    "derive",
    "detect_structure",
    "double_integrator_optimum",
    "generate",
    "load",
    "load_control",
    "load_model",
    "load_problem",
    "load_problems",
    "load_results",
    "load_suite",
    "load_sweep_spec",
    "lqr_design",
    "make_acrobot",
    "on_B",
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
    "refine",
    "run_sweep",
    "sample_extremals",
    "save",
    "second_order_check",
    "shoot_indirect",
    "simulate",
    "solve_min_time",
    "solve_switching_times",
    "structure_from_trajectory",
    "switching_function",
    "time_to_balance",
    "verify",
    "verify_control",
    "wrap_angles",
]
