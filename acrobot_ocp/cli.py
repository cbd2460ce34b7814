"""The ``acrobot-ocp`` command: a thin layer of argument parsing over the library.

Each verb is a pair ``_add_<verb>(subparsers)`` / ``_cmd_<verb>(args) -> int`` listed in
``_VERBS``; invalid input (a bad file, a bad value) is reported as one line on stderr with
exit status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main"]


def _write_json(path: str | Path, data: dict[str, Any]) -> None:
    """Write JSON, creating the parent folder; NumPy values become plain numbers."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    def default(o: object) -> object:
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        raise TypeError(f"not JSON serialisable: {type(o).__name__}")

    path.write_text(json.dumps(data, indent=2, default=default) + "\n")


# --------------------------------------------------------------------------------------- model
def _add_model(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "model",
        help="print a model's parameters, constants, equilibrium energies and f(z)",
        description="Print the parameters, the constants c1..c5, the equilibrium energies "
        "E_dd, E_du, E_ud, E_uu and the symbolic vector field f(z) of a model.",
    )
    p.add_argument(
        "name",
        nargs="?",
        default=None,
        help="preset name or model TOML path (default: banavar_mahindrakar)",
    )
    p.add_argument("--latex", action="store_true", help="print f(z) as LaTeX")
    p.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")


def _cmd_model(args: argparse.Namespace) -> int:
    import sympy as sp

    from .dynamics import make_acrobot
    from .model import derive
    from .params import load_model

    params = load_model(args.name)
    acrobot = make_acrobot(params)
    sym = derive()
    print(f"model: {params.name}")
    print(f"source: {params.source}")
    units = {"m": "kg", "l": "m", "I": "kg m^2", "g": "m/s^2", "b": "N m s/rad"}
    for key, value in params.numeric.items():
        unit = units["l"] if key.startswith("l") else units.get(key[0], "")
        print(f"  {key:>3} = {value:<12.6g} {unit}")
    print("constants:")
    for key, value in params.constants.items():
        print(f"  {key} = {value:.6g}")
    energies = acrobot.equilibrium_energies()
    print("equilibrium energies (J):")
    for key, value in energies.items():
        print(f"  {key} = {value:.6g}")
    print("f(z), z = (q1 - pi/2, q2, p1, p2), zdot = f(z) + (0, 0, 0, 1) u:")
    for i, fi in enumerate(sym.f, start=1):
        text = sp.latex(fi) if args.latex else sp.pretty(fi, use_unicode=False, wrap_line=False)
        print(f"f{i} =" + ("\n" if "\n" in text else " ") + text)
    if args.json:
        _write_json(
            args.json,
            {
                "params": params.to_dict(),
                "constants": params.constants,
                "equilibrium_energies": energies,
            },
        )
    return 0


_VERBS: list[
    tuple[str, Callable[[argparse._SubParsersAction], None], Callable[[argparse.Namespace], int]]
] = [
    ("model", _add_model, _cmd_model),
]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="acrobot-ocp",
        description="Energy-based swing-up of the acrobot vs the time-optimal solution: "
        "symbolic model, feedback simulation, direct and indirect optimal control.",
    )
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    for _, add, _ in _VERBS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``acrobot-ocp``; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.verb is None:
        parser.print_help()
        return 0
    handler = {name: cmd for name, _, cmd in _VERBS}[args.verb]
    try:
        return handler(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"acrobot-ocp {args.verb}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # pragma: no cover - interactive only
        print(f"acrobot-ocp {args.verb}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
