"""The ``roadcalc`` command (DESIGN.md, Command line).

Each subcommand is a module of this package with ``register(subparsers)`` (cheap: argparse only)
and a ``run(args) -> int``. Exit status 0 on success, 1 when a run fails, 2 on bad input with one
line saying what and where (no traceback for a user's mistake).
"""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from roadcalc_ros.cli.common import PROG, UsageError, user_errors  # noqa: F401

#: order of the subcommands in the help text; every module here with a ``register`` is one
ORDER = ("measure", "invert", "simulate", "compare", "study", "run", "replay",
         "import_", "export", "campaign")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description="Virtual road profiles from measured "
                                 "spindle loads (Burger 2013): measurement replay, inversion, "
                                 "simulation of vehicle variants.")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    names = [m.name for m in pkgutil.iter_modules(__path__) if m.name not in ("common", "__main__")]
    names.sort(key=lambda n: (ORDER.index(n) if n in ORDER else len(ORDER), n))
    for name in names:
        module = importlib.import_module(f"{__name__}.{name}")
        if hasattr(module, "register"):
            module.register(sub)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except user_errors() as exc:
        print(f"{PROG} {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG} {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `roadcalc compare ... | head`: the reader went away
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
