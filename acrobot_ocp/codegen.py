"""Code generation: the symbolic model becomes CasADi functions, NumPy callables and C.

Three back ends are produced from the same sympy expressions:

* **CasADi SX** :class:`casadi.Function` objects — the building blocks of the OCP graphs;
* **NumPy** callables, vectorised over a batch ``(n, 4)`` of states, and scalar ``math``
  callables for the single-state calls an ODE right-hand side makes;
* optional **compiled C** through CasADi's code generator and the system C compiler, cached
  on disk under a hash of the generated functions, with a fallback (and a warning) to the
  uncompiled functions when no compiler is found.

The parameters are run-time inputs wherever code is compiled: :func:`parametric_functions`
takes the parameter vector ``p = (c1, c2, c3, c4, c5, g)`` (and ``b1, b2`` for a damped
model) as a last input, so one compiled library serves every model of a machine. The SX
functions bound to one model (``ModelFunctions.casadi``) keep the numbers folded in (their
constant subexpressions are evaluated once, when they are built), for the graphs that are
built per model anyway and not compiled. The NumPy and scalar back ends bind the numbers to
the lambdified expressions, which are generated once per process for every model.
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import CodeType
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from .caching import model_cache
from .disk_cache import cache_dir, find_cached, read_entry, store_entry
from .model import derivation_key, derive
from .params import AcrobotParams

if TYPE_CHECKING:  # sympy prints the functions once; a warm run only reads what it printed
    import sympy as sp

    from .model import SymbolicModel

__all__ = [
    "FUNCTION_NAMES",
    "ModelFunctions",
    "cache_dir",
    "compile_count",
    "compile_functions",
    "generate",
    "has_compiler",
    "parameter_names",
    "parameter_vector",
    "parametric_functions",
]

#: The functions every back end provides, with their sympy sources in :class:`SymbolicModel`.
FUNCTION_NAMES = ("f", "jac_f", "energy", "chi", "grad_S", "hess_S", "lam_f_zz")

_CASADI_MATH = {
    "sin": ca.sin,
    "cos": ca.cos,
    "tan": ca.tan,
    "sqrt": ca.sqrt,
    "exp": ca.exp,
    "log": ca.log,
    "Abs": ca.fabs,
    "pi": np.pi,
}


#: Shape of each function's value and whether it takes the costate, fixed by the derivation
#: (four states; checked against it by the tests): with these and the printed sources, a run
#: builds every back end without sympy.
SIGNATURES: dict[str, tuple[tuple[int, ...], bool]] = {
    "f": ((4,), False),
    "jac_f": ((4, 4), False),
    "energy": ((1,), False),
    "chi": ((1,), False),
    "grad_S": ((4,), False),
    "hess_S": ((4, 4), False),
    "lam_f_zz": ((4, 4), True),
}


def _sources(model: SymbolicModel) -> dict[str, tuple[sp.Matrix, bool]]:
    """Expression and whether it takes the costate, per function name."""
    import sympy as sp

    return {
        "f": (model.f, False),
        "jac_f": (model.jac_f, False),
        "energy": (sp.Matrix([model.E]), False),
        "chi": (sp.Matrix([model.chi]), False),
        "grad_S": (model.grad_S, False),
        "hess_S": (model.hess_S, False),
        "lam_f_zz": (model.lam_f_zz, True),
    }


#: The modules the scalar and vectorised back ends print for.
_MODULES = {"math": math, "numpy": np}


def _modules(module: str) -> list[object] | str:
    return [_CASADI_MATH] if module == "casadi" else module


#: The Python source sympy printed for each ``(name, module)``, as read from the disk cache
#: (``None`` until read): printing with common-subexpression elimination is most of the cost
#: of building a model's back ends, and the source depends only on :func:`derivation_key`.
_PRINTED: list[dict[tuple[str, str], str] | None] = [None]


def _printed_path() -> tuple[Path, str]:
    key = derivation_key()
    return cache_dir() / f"lambdified_{key}.pickle", key


def _printed() -> dict[tuple[str, str], str]:
    printed = _PRINTED[0]
    if printed is None:
        path, key = _printed_path()
        stored = read_entry(path.name, key)
        printed = _PRINTED[0] = dict(stored) if isinstance(stored, dict) else {}
    return printed


@model_cache(maxsize=4)
def _namespace(module: str) -> dict[str, object]:
    """The globals lambdify gives the functions it prints for ``module`` (``sin`` and the like
    bound to that module's functions)."""
    import sympy as sp

    x = sp.Symbol("x")
    return dict(sp.lambdify([x], x, modules=_modules(module)).__globals__)


def _global_names(code: CodeType) -> set[str]:
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, CodeType):
            names |= _global_names(const)
    return names


def _plain_namespace(code: CodeType, module: str) -> dict[str, object] | None:
    """The globals a printed function uses, taken from ``module`` itself, as lambdify binds
    them (``sin`` is ``math.sin``, ``numpy.sin`` or ``casadi.sin``); ``None`` when the code
    uses a name the module lacks (then lambdify's own namespace serves)."""
    table: dict[str, object] = _CASADI_MATH if module == "casadi" else vars(_MODULES[module])
    namespace = {}
    for name in _global_names(code) - {"_lambdifygenerated"}:
        if name not in table:
            return None
        namespace[name] = table[name]
    return namespace


def _from_source(source: str, module: str) -> Callable[..., list] | None:
    """The function of a printed source, in the namespace lambdify gives ``module``."""
    try:
        # Our own printed code, read back only when its checksum and key match (as the
        # compiled library beside it is loaded).
        code = compile(source, "<acrobot_ocp lambdified>", "exec")
        namespace = _plain_namespace(code, module)
        if namespace is None:
            namespace = dict(_namespace(module))
        exec(code, namespace)
        fn = namespace["_lambdifygenerated"]
    except Exception:  # a source that does not run is printed again
        return None
    return fn if callable(fn) else None


@model_cache(maxsize=64)
def _lambdified(name: str, module: str) -> tuple[Callable[..., list], tuple[int, ...]]:
    """Lambdify one model function, with the constants as trailing arguments (cached in memory,
    and its printed source on disk)."""
    # Column vectors come out as 1-D arrays, matrices as 2-D.
    shape, with_lam = SIGNATURES[name]
    printed = _printed()
    source = printed.get((name, module))
    fn = _from_source(source, module) if isinstance(source, str) else None
    if fn is None:
        import sympy as sp

        model = derive()
        expr = _sources(model)[name][0]
        args = [*model.z, *(model.lam if with_lam else []), *model.constants]
        fn = sp.lambdify(args, list(expr), modules=_modules(module), cse=True)
        with contextlib.suppress(OSError, TypeError):  # no source to keep: print next time
            printed[(name, module)] = inspect.getsource(fn)
            store_entry(*_printed_path(), printed)
    return fn, shape


def _constants(params: AcrobotParams) -> tuple[float, ...]:
    return (params.c1, params.c2, params.c3, params.c4, params.c5, params.g, params.b1, params.b2)


def parameter_names(damped: bool) -> tuple[str, ...]:
    """Names of the entries of the parameter vector ``p`` of :func:`parametric_functions`.

    An undamped model has ``b1 = b2 = 0`` folded into its code (the damping terms vanish from
    the expressions), a damped one takes them as the last two entries.
    """
    names = ("c1", "c2", "c3", "c4", "c5", "g")
    return (*names, "b1", "b2") if damped else names


def parameter_vector(params: AcrobotParams) -> np.ndarray:
    """The run-time parameter vector ``p`` of one model (see :func:`parameter_names`)."""
    return np.array(_constants(params)[: len(parameter_names(params.damped))], dtype=float)


def _casadi_function(
    name: str, constants: Sequence[float | ca.SX], p: ca.SX | None = None
) -> ca.Function:
    """The SX function ``name`` with the constants given as numbers, or as entries of ``p``
    (then a last input of the function)."""
    fn, shape = _lambdified(name, "casadi")
    z = ca.SX.sym("z", 4)
    inputs = [z]
    zs = [z[i] for i in range(4)]
    if SIGNATURES[name][1]:
        lam = ca.SX.sym("lam", 4)
        inputs.append(lam)
        zs += [lam[i] for i in range(4)]
    names = ["z", "lam"][: len(inputs)]
    if p is not None:
        inputs.append(p)
        names.append("p")
    flat = [ca.SX(e) if not isinstance(e, ca.SX) else e for e in fn(*zs, *constants)]
    # sympy flattens row-major, CasADi reshapes column-major: build transposed and transpose.
    rows, cols = (shape[0], 1) if len(shape) == 1 else shape
    out = ca.reshape(ca.vertcat(*flat), cols, rows).T
    return ca.Function(name, inputs, [out], names, [name])


@model_cache(maxsize=2)
def parametric_functions(damped: bool) -> dict[str, ca.Function]:
    """The model functions with the parameters as a last input ``p`` (one set per process).

    Parameters
    ----------
    damped : bool
        Whether ``p`` carries the damping ``b1, b2`` (see :func:`parameter_names`); an
        undamped model's code has them folded to zero.

    Returns
    -------
    dict of str to casadi.Function
        ``f(z, p)``, ``jac_f(z, p)``, ..., ``lam_f_zz(z, lam, p)``: the functions of
        :data:`FUNCTION_NAMES`, the same expressions as the bound ones of
        :class:`ModelFunctions` with the numbers left symbolic. Solvers build their compiled
        integrators from these, so the compiled code does not depend on the model.
    """
    p = ca.SX.sym("p", len(parameter_names(damped)))
    # The same arguments in the same order as a bound function's numbers: the expression
    # graph is the bound one's, evaluated at run time.
    constants: list[float | ca.SX] = [p[i] for i in range(p.numel())]
    if not damped:
        constants += [0.0, 0.0]
    return {name: _casadi_function(name, constants, p) for name in FUNCTION_NAMES}


def _numpy_function(name: str, params: AcrobotParams) -> Callable[..., np.ndarray]:
    """Vectorised callable: ``z`` of shape ``(n, 4)`` gives ``(n, *shape)``."""
    fn, shape = _lambdified(name, "numpy")
    consts = _constants(params)

    def evaluate(z: np.ndarray, lam: np.ndarray | None = None) -> np.ndarray:
        cols = [z[:, i] for i in range(4)]
        if lam is not None:
            cols += [lam[:, i] for i in range(4)]
        n = z.shape[0]
        values = fn(*cols, *consts)
        out = np.empty((n, len(values)))
        for k, v in enumerate(values):
            out[:, k] = v  # broadcasts the entries that are constant in z
        return out.reshape((n, *shape))

    return evaluate


def _math_function(name: str, params: AcrobotParams) -> Callable[..., np.ndarray]:
    """Scalar callable for one state (the ODE right-hand side): plain floats, no NumPy."""
    fn, shape = _lambdified(name, "math")
    consts = _constants(params)

    def evaluate(z: Sequence[float], lam: Sequence[float] | None = None) -> np.ndarray:
        args = [*z] if lam is None else [*z, *lam]
        return np.array(fn(*args, *consts), dtype=float).reshape(shape)

    return evaluate


@dataclass(frozen=True)
class ModelFunctions:
    """The generated functions of one parameter set, per back end.

    Attributes
    ----------
    casadi : dict of str to casadi.Function
        SX functions ``f(z)``, ``jac_f(z)``, ``energy(z)``, ``chi(z)``, ``grad_S(z)``,
        ``hess_S(z)``, ``lam_f_zz(z, lam)`` with the model's numbers folded in; each accepts
        ``4 x n`` matrices (CasADi maps over columns).
    numpy : dict of str to callable
        Batch callables on ``(n, 4)`` arrays.
    math : dict of str to callable
        Single-state callables returning arrays of the function's shape.
    compiled : dict of str to casadi.Function or None
        The same functions, calling the compiled C library of :func:`parametric_functions`
        with this model's parameter vector, when requested and a compiler is available.
    parametric : dict of str to casadi.Function
        The functions with the parameter vector as a last input (see
        :func:`parametric_functions`); shared by every model with the same damping.
    p : numpy.ndarray
        This model's parameter vector (see :func:`parameter_vector`).
    """

    casadi: dict[str, ca.Function]
    numpy: dict[str, Callable[..., np.ndarray]]
    math: dict[str, Callable[..., np.ndarray]]
    compiled: dict[str, ca.Function] | None = None
    parametric: dict[str, ca.Function] = field(default_factory=dict)
    p: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _compiler() -> str | None:
    for cc in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


def has_compiler() -> bool:
    """Whether a C compiler is found (``$CC``, ``gcc``, ``cc`` or ``clang``)."""
    return _compiler() is not None


def compile_functions(
    functions: dict[str, ca.Function],
    *,
    directory: Path | None = None,
    tag: str = "acrobot",
    optimization: str = "-O2",
) -> dict[str, ca.Function] | None:
    """Compile CasADi functions to one shared library, cached on disk by content hash.

    Parameters
    ----------
    functions : dict of str to casadi.Function
        The functions to compile. The cache key hashes their serialisation, the CasADi
        version, the optimisation flag and the platform; functions that take
        the model parameters as an input (:func:`parametric_functions`) give one library
        for every model.
    directory : Path, optional
        Cache directory; default the user cache (:func:`cache_dir`), where a library is also
        found in the prebuilt cache of an installed wheel (see :mod:`acrobot_ocp.disk_cache`),
        which needs no compiler; a prebuilt library that does not load here is built in the
        user cache instead.
    tag : str
        Prefix of the library name.
    optimization : str
        The compiler's optimisation flag (``-O1`` compiles the large generated files of the
        integrators about 1.3x faster than ``-O2``, at the same run time).

    Returns
    -------
    dict of str to casadi.Function or None
        External functions with the same names, or ``None`` (with a warning) when no C
        compiler is available, compilation fails or the library cannot be loaded — callers
        then use their uncompiled functions (CasADi's virtual machine, the Python back ends).
    """
    explicit = directory
    directory = cache_dir() if explicit is None else Path(explicit)
    name = f"{tag}_{_library_key(functions, optimization)}.so"
    lib = directory / name
    if explicit is None and not lib.exists():  # the library an installed wheel ships
        lib = find_cached(name) or lib
    if lib.exists():
        loaded = _load(functions, lib, quiet=lib.parent != directory)
        if loaded is not None or lib.parent == directory:
            return loaded
        lib = directory / name  # a shipped library this machine cannot load: build one here
    cc = _compiler()
    if cc is None:
        warnings.warn("no C compiler found: using the uncompiled functions", stacklevel=2)
        return None
    directory.mkdir(parents=True, exist_ok=True)
    # One compiler per library at a time: the workers of a process pool starting on an
    # empty cache wait for the first one instead of all compiling the same file.
    with _file_lock(directory / f"{name[:-3]}.lock"):
        if not lib.exists() and not _build(functions, cc, optimization, directory, lib):
            return None
    return _load(functions, lib)


def _library_key(functions: dict[str, ca.Function], optimization: str) -> str:
    """Hash of everything that changes what a library computes: the code (the serialised
    functions), the generator (CasADi's version), the optimisation flag and the machine. Not
    the compiler's name: another compiler of the same C gives the same functions, and a
    library built where the wheel was built must be found where it is installed."""
    digest = hashlib.sha256(
        "|".join(
            (str(getattr(ca, "__version__", "")), optimization, platform.machine(), sys.platform)
        ).encode()
    )
    for name in sorted(functions):
        digest.update(name.encode())
        digest.update(functions[name].serialize().encode())
    return digest.hexdigest()[:16]


def _load(
    functions: dict[str, ca.Function], lib: Path, *, quiet: bool = False
) -> dict[str, ca.Function] | None:
    """The functions of ``lib``; ``None`` (with a warning unless ``quiet``) when it does not
    load (damaged, or built for another system)."""
    try:
        return {name: ca.external(name, str(lib)) for name in functions}
    except RuntimeError as exc:
        if not quiet:
            warnings.warn(
                f"cannot load {lib} ({str(exc).strip()[:120]}); using the uncompiled functions",
                stacklevel=3,
            )
        return None


@contextlib.contextmanager
def _file_lock(path: Path) -> Iterator[None]:
    try:
        import fcntl
    except ImportError:  # no advisory locks (Windows): parallel compiles stay correct, just slower
        yield
        return
    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


_COMPILES = [0]


def compile_count() -> int:
    """How many C libraries this process has compiled (cache misses of
    :func:`compile_functions`): what a sweep over model parameters must not increase after
    its first point."""
    return _COMPILES[0]


def _build(
    functions: dict[str, ca.Function], cc: str, optimization: str, directory: Path, lib: Path
) -> bool:
    _COMPILES[0] += 1
    with tempfile.TemporaryDirectory(dir=directory) as tmp:
        source = Path(tmp) / f"{lib.stem}.c"
        gen = ca.CodeGenerator(source.name, {"with_header": False})
        for name in sorted(functions):
            gen.add(functions[name])
        gen.generate(tmp + os.sep)
        tmp_lib = Path(tmp) / lib.name
        result = subprocess.run(
            [cc, optimization, "-fPIC", "-shared", str(source), "-o", str(tmp_lib)],
            capture_output=True,
            text=True,
            check=False,
        )
        if result.returncode != 0:
            warnings.warn(
                f"C compilation failed ({cc}): {result.stderr.strip()[:200]}; "
                "using the uncompiled functions",
                stacklevel=3,
            )
            return False
        # Atomic: a process that did not take the lock must not see a half-written file.
        os.replace(tmp_lib, lib)
    return True


def _bound_compiled(library: dict[str, ca.Function], p: np.ndarray) -> dict[str, ca.Function]:
    """The compiled parametric functions with their last input (``p``) bound to ``p``."""
    out = {}
    for name, ext in library.items():
        names = ext.name_in()[:-1]
        args = [ca.MX.sym(n, ext.size1_in(i), ext.size2_in(i)) for i, n in enumerate(names)]
        out[name] = ca.Function(name, args, [ext(*args, ca.DM(p))], names, ext.name_out())
    return out


def generate(params: AcrobotParams, *, compiled: bool = False) -> ModelFunctions:
    """Generate every back end of the model for one parameter set.

    Parameters
    ----------
    params : AcrobotParams
        The physical parameters: folded into the bound SX functions, bound to the NumPy and
        scalar back ends, and passed as the run-time input ``p`` of the compiled library.
    compiled : bool
        Also provide the functions compiled to C (one library per machine, cached on disk).
    """
    consts = _constants(params)
    parametric = parametric_functions(params.damped)
    p = parameter_vector(params)
    library = compile_functions(parametric, tag="acrobot_model") if compiled else None
    return ModelFunctions(
        casadi={name: _casadi_function(name, consts) for name in FUNCTION_NAMES},
        numpy={name: _numpy_function(name, params) for name in FUNCTION_NAMES},
        math={name: _math_function(name, params) for name in FUNCTION_NAMES},
        compiled=None if library is None else _bound_compiled(library, p),
        parametric=parametric,
        p=p,
    )
