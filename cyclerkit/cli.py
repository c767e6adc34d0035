"""Command-line entry point: ``cyclerkit <command> ...``.

A thin layer: each command lives in :mod:`cyclerkit.commands.<name>` and
defines ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.  Command
modules import only the standard library at module level, so ``--help`` and
``--version`` answer without loading numpy or pandas.

Every command takes ``-v/--verbose``, ``-q/--quiet``, ``--json`` and
``--debug``.  Exit status (also in ``docs/cli.md``):

* 0 — success;
* 1 — data error: a bad or unreadable file, a fit the data cannot support,
  an output that could not be written (:class:`~cyclerkit.errors.CyclerkitError`);
* 2 — usage error: unknown option, missing argument, option value out of range
  (argparse, :class:`~cyclerkit.errors.UsageError`); bare ``cyclerkit`` prints
  the help and exits 2;
* 130 — interrupted (Ctrl-C or SIGTERM); nothing half-written is left.

An error is one line on stderr, ``cyclerkit: error: FILE line N: what``; with
``--json`` it is a JSON object on stdout instead (``{"error", "file", "line",
"column", "exit_code"}``).  ``--debug`` shows the traceback.
"""
from __future__ import annotations

import argparse
import importlib
import re
import signal
import sys
from typing import Sequence

from .errors import CyclerkitError

#: Sub-commands in the order ``cyclerkit --help`` lists them.
COMMANDS = ("info", "convert", "characterise", "simulate", "procedure", "export", "schedule", "report",
            "batch", "query")


def _common_options() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    g = common.add_argument_group("output and diagnostics")
    g.add_argument("-v", "--verbose", action="count", default=0,
                   help="more detail on stderr (-vv for debug messages)")
    g.add_argument("-q", "--quiet", action="store_true",
                   help="only errors on stderr; no progress bar")
    g.add_argument("--json", action="store_true",
                   help="print the summary (or the error) as JSON on stdout")
    g.add_argument("--debug", action="store_true", help="show Python tracebacks")
    return common


def build_parser(full: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; *full* names the sub-commands whose options are added (default: all).  The
    others get their name and help line only: ``cyclerkit --help`` lists every command without
    building 180 options it will not parse."""
    from . import __version__
    parser = argparse.ArgumentParser(
        prog="cyclerkit",
        description="Battery cycler data toolkit (current > 0 charges the cell).",
        epilog="exit status: 0 success, 1 data error, 2 usage error, 130 interrupted. "
               "'cyclerkit COMMAND --help' for a command's options.")
    parser.add_argument("--debug", action="store_true", help="show Python tracebacks")
    parser.add_argument("--version", action="version", version=f"cyclerkit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    common = _common_options()
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"cyclerkit.commands.{name}")
        except ModuleNotFoundError as exc:  # command not built yet
            if exc.name == f"cyclerkit.commands.{name}":
                continue
            raise
        if full is not None and name not in full:
            sub.add_parser(name, help=mod.HELP)
            continue
        p = sub.add_parser(name, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP),
                           parents=[common], formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _configure_logging(args: argparse.Namespace) -> None:
    import logging

    level = logging.ERROR if getattr(args, "quiet", False) else (
        logging.WARNING, logging.INFO, logging.DEBUG)[min(getattr(args, "verbose", 0), 2)]
    log = logging.getLogger("cyclerkit")
    log.setLevel(level)
    for h in list(log.handlers):
        if getattr(h, "_cyclerkit_cli", False):
            log.removeHandler(h)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("cyclerkit: %(levelname)s: %(message)s"
                                           if level <= logging.DEBUG else "cyclerkit: %(message)s"))
    handler._cyclerkit_cli = True  # type: ignore[attr-defined]
    log.addHandler(handler)
    log.propagate = False


def _report_error(args: argparse.Namespace, exc: BaseException, code: int) -> int:
    if getattr(args, "json", False):
        import json
        print(json.dumps({"error": getattr(exc, "reason", None) or str(exc), "message": str(exc),
                          "file": getattr(exc, "path", None) or getattr(exc, "filename", None),
                          "line": getattr(exc, "line", None), "column": getattr(exc, "column", None),
                          "exit_code": code}, default=str))
    else:
        # one line, even where a library's message (wrapped in ours) spans several
        text = re.sub(r"\s*[\r\n]+\s*", " ", str(exc).strip())
        print(f"cyclerkit: error: {text}", file=sys.stderr)
    return code


def _sigterm(signum, frame):  # pragma: no cover - exercised by the kill tests in a subprocess
    # SIGTERM unwinds like Ctrl-C, so the atomic writers remove their temporaries
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    # the command is the first word that names one (the top-level options take no value)
    parser = build_parser(full=[w for w in words if w in COMMANDS][:1])
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help(sys.stderr)
        return 2
    _configure_logging(args)
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _sigterm)
    except ValueError:  # not the main thread (e.g. called from a test runner thread)
        pass
    try:
        return int(args._run(args) or 0)
    except CyclerkitError as exc:
        if args.debug:
            raise
        return _report_error(args, exc, exc.exit_code)
    except KeyboardInterrupt:
        print("cyclerkit: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # output piped into a program that stopped reading (e.g. `| head`)
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (OSError, MemoryError) as exc:
        if args.debug:
            raise
        return _report_error(args, exc, 1)
    except Exception as exc:  # a bug: one line that says so, the traceback with --debug
        if args.debug:
            raise
        return _report_error(args, RuntimeError(
            f"internal error in '{args.command}' ({type(exc).__name__}: {exc}); this is a cyclerkit bug: rerun with "
            "--debug for the traceback and report it"), 70)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
