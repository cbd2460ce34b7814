"""``acrobot-ocp model``: a model's parameters, constants, equilibrium energies and f(z)."""

from __future__ import annotations

import argparse

from .common import Session

__all__ = ["add_model", "run_model"]


def add_model(sub: argparse._SubParsersAction) -> None:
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


def run_model(args: argparse.Namespace, session: Session) -> int:
    import sympy as sp

    from ..dynamics import make_acrobot
    from ..model import derive
    from ..params import load_model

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
    session.top.update(
        params=params.to_dict(), constants=params.constants, equilibrium_energies=energies
    )
    session.write()
    return 0
