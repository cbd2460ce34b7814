"""acrobot_ocp: energy-based swing-up of the acrobot and time-optimal motion.

The public API, in pipeline order: parameters -> symbolic model -> generated functions ->
numeric model -> problem -> feedback simulation -> direct OCP -> switching structure ->
field of extremals -> true optimum -> Pontryagin check -> comparison -> sweeps; plus saving
and plotting.
"""

from .caching import cache_info, clear_caches
from .codegen import ModelFunctions, generate
from .compare import CaseComparison, Comparison, compare_case
from .dynamics import Acrobot, ControlAffineModel, make_acrobot
from .extremals import ExtremalField, sample_extremals
from .feedback import (
    EnergyLaw,
    GlobalEnergyLaw,
    LQRBalance,
    LQRDesign,
    ReducedEnergyLaw,
    lqr_design,
    on_B,
    switching_function,
    wrap_angles,
)
from .io import load, save
from .model import SymbolicModel, derive
from .ocp import CVODES, RK4, OCPResult, count_switches, solve_min_time
from .optimal import (
    OptimalResult,
    default_processes,
    refine,
    second_order_check,
    shoot_indirect,
    solve_switching_times,
)
from .params import AcrobotParams, available_models, load_model
from .plots import (
    animate,
    plot_comparison,
    plot_extremal_field,
    plot_gap_heatmap,
    plot_gap_vs_beta,
    plot_hamiltonian,
    plot_ocp,
    plot_optimal,
    plot_switch_histogram,
    plot_switching,
    plot_trajectory,
)
from .pmp import ControlArcs, PMPReport, verify
from .problem import Problem, load_problem, load_problems, load_suite
from .reference import DoubleIntegrator, double_integrator_optimum
from .simulate import Arc, Event, Trajectory, simulate
from .structure import SwitchingStructure, detect_structure, structure_from_trajectory
from .sweep import SweepResult, SweepSpec, load_results, load_sweep_spec, run_sweep

__version__ = "0.1.0"

__all__ = [
    "CVODES",
    "RK4",
    "Acrobot",
    "AcrobotParams",
    "Arc",
    "CaseComparison",
    "Comparison",
    "ControlAffineModel",
    "ControlArcs",
    "DoubleIntegrator",
    "EnergyLaw",
    "Event",
    "ExtremalField",
    "GlobalEnergyLaw",
    "LQRBalance",
    "LQRDesign",
    "ModelFunctions",
    "OCPResult",
    "OptimalResult",
    "PMPReport",
    "Problem",
    "ReducedEnergyLaw",
    "SweepResult",
    "SweepSpec",
    "SwitchingStructure",
    "SymbolicModel",
    "Trajectory",
    "__version__",
    "animate",
    "available_models",
    "cache_info",
    "clear_caches",
    "compare_case",
    "count_switches",
    "default_processes",
    "derive",
    "detect_structure",
    "double_integrator_optimum",
    "generate",
    "load",
    "load_model",
    "load_problem",
    "load_problems",
    "load_results",
    "load_suite",
    "load_sweep_spec",
    "lqr_design",
    "make_acrobot",
    "on_B",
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
    "verify",
    "wrap_angles",
]
