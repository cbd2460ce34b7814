"""The ``acrobot-ocp`` command: a thin layer of argument parsing over the library.

Each verb is a module of this package with ``add(subparsers)`` and ``run(args, session) ->
int``. The dispatcher in :func:`main` gives every verb the same behaviour:

- bad input (a flag, a file, a value, an output path) is one line on stderr, exit status 2,
  never a traceback, and is found before any computing: output paths are checked first;
- Ctrl-C stops the run within moments, even inside IPOPT (:mod:`acrobot_ocp.interrupts`),
  writes the JSON of the cases already finished, and exits with status 130;
- the JSON says what produced it (the ``meta`` block: versions, command, seed, settings).

Nothing heavy is imported until a verb runs, so ``--help`` and ``--version`` answer at once.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import NoReturn

from .common import CliError, Session, check_output_dir, check_output_file

__all__ = ["CliError", "main"]

_VERB_MODULES = ("model", "compare", "simulate", "solve", "sweep", "verify", "table1")


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line: ``acrobot-ocp VERB: error: ...``."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def _verb_module(name: str) -> ModuleType:
    import importlib

    return importlib.import_module(f".{'pmp' if name in ('verify', 'table1') else name}", __name__)


def _parser() -> argparse.ArgumentParser:
    from .. import __version__

    parser = _Parser(
        prog="acrobot-ocp",
        description="Energy-based swing-up of the acrobot vs the time-optimal solution: "
        "symbolic model, feedback simulation, direct and indirect optimal control.",
    )
    parser.add_argument("--version", action="version", version=f"acrobot-ocp {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser)
    for name in _VERB_MODULES:
        getattr(_verb_module(name), f"add_{name}")(sub)
    return parser


#: Output flags of the verbs, checked before any work: dest -> (kind, flag).
_OUTPUTS = {"json": ("file", "--json"), "out": ("dir", "--out")}


def _check_outputs(args: argparse.Namespace) -> None:
    for dest, (kind, flag) in _OUTPUTS.items():
        value = getattr(args, dest, None)
        if value is None:
            continue
        check = check_output_file if kind == "file" else check_output_dir
        check(value, flag)


def _run_verb(args: argparse.Namespace, session: Session) -> int:
    """The verb with interrupts caught; returns its status, 130 when interrupted."""
    from ..interrupts import catch_interrupts

    run = getattr(_verb_module(args.verb), f"run_{args.verb}")
    try:
        with catch_interrupts():
            return int(run(args, session))
    except KeyboardInterrupt:
        pass
    # Outside catch_interrupts: Ctrl-C is back to Python's default while the last JSON is
    # written (atomically, so a second Ctrl-C leaves the previous whole document).
    session.write("interrupted")
    n = len(session.cases)
    where = f"; {n} finished case(s) in {session.json_path}" if session.json_path else ""
    print(f"acrobot-ocp {args.verb}: interrupted{where}", file=sys.stderr)
    return 130


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``acrobot-ocp``; returns the exit status.

    ``argv`` defaults to the process's command line. Called that way (as the program), an
    interrupted run ends the process at once after its JSON is written, without the
    interpreter's teardown of the solvers' objects, which can take a second or more.
    """
    status = _main(list(sys.argv[1:] if argv is None else argv))
    if status == 130 and argv is None:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    return status


def _main(argv: list[str]) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.verb is None:
        parser.print_help()
        return 0
    try:
        _check_outputs(args)
        json_path = Path(args.json) if getattr(args, "json", None) else None
        session = Session(args.verb, argv, json_path=json_path, seed=getattr(args, "seed", None))
        return _run_verb(args, session)
    except BrokenPipeError:  # output piped into `head`: not an error of ours
        sys.stderr.close()
        return 0
    except (ValueError, OSError) as exc:  # bad input, or a file that cannot be read/written
        print(f"acrobot-ocp {args.verb}: error: {_one_line(exc)}", file=sys.stderr)
        return 2


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__
