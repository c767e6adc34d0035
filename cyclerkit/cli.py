"""Command-line entry point: ``cyclerkit <command> ...``.

A thin layer: each command lives in :mod:`cyclerkit.commands.<name>` and
defines ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.
Errors a user can cause are :class:`cyclerkit.errors.CyclerkitError`; they
are printed as one line, ``cyclerkit: error: ...``, with exit status 2.
``--debug`` shows the traceback instead.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from .errors import CyclerkitError

#: Sub-commands in the order ``cyclerkit --help`` lists them.
COMMANDS = ("info", "convert", "characterise", "simulate", "procedure")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cyclerkit",
        description="Battery cycler data toolkit (current > 0 charges the cell).")
    parser.add_argument("--debug", action="store_true", help="show Python tracebacks")
    from . import __version__
    parser.add_argument("--version", action="version", version=f"cyclerkit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"cyclerkit.commands.{name}")
        except ModuleNotFoundError as exc:  # command not built yet
            if exc.name == f"cyclerkit.commands.{name}":
                continue
            raise
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show Python tracebacks")
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except CyclerkitError as exc:
        if getattr(args, "debug", False):
            raise
        print(f"cyclerkit: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cyclerkit: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # output piped into a program that stopped reading (e.g. `| head`)
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (OSError, MemoryError) as exc:
        if getattr(args, "debug", False):
            raise
        print(f"cyclerkit: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
