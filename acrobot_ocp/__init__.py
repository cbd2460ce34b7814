"""acrobot_ocp: energy-based swing-up of the acrobot and time-optimal motion.

The public API, in pipeline order: parameters -> symbolic model -> generated functions ->
numeric model -> problem -> methods -> results.
"""

from .codegen import ModelFunctions, generate
from .dynamics import Acrobot, ControlAffineModel, make_acrobot
from .model import SymbolicModel, derive
from .params import AcrobotParams, available_models, load_model
from .problem import Problem, load_problem, load_problems, load_suite
from .reference import DoubleIntegrator, double_integrator_optimum

__version__ = "0.1.0"

__all__ = [
    "Acrobot",
    "AcrobotParams",
    "ControlAffineModel",
    "DoubleIntegrator",
    "ModelFunctions",
    "Problem",
    "SymbolicModel",
    "__version__",
    "available_models",
    "derive",
    "double_integrator_optimum",
    "generate",
    "load_model",
    "load_problem",
    "load_problems",
    "load_suite",
    "make_acrobot",
]
