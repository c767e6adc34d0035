"""Options shared by the commands that read cycler files."""
from __future__ import annotations

import argparse
import math
from typing import Any, Callable, Sequence


def add_read_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", help="force a format instead of detecting it (see 'cyclerkit info --formats')")
    p.add_argument("--tz", default="UTC",
                   help="IANA time zone of naive wall-clock timestamps in the file (default: UTC)")
    p.add_argument("--map", dest="column_map", metavar="MAP",
                   help="generic reader: key=header[:unit],... (time, voltage, current, temperature, step, ...) "
                        "or a TOML file; a leading '-' on current flips its sign")
    p.add_argument("--record", help="record inside a multi-record file (MATLAB struct), e.g. T25/Cell1, or a glob "
                                    "such as 'T25/SoC*/Cell1' (also FILE#RECORD)")
    p.add_argument("--sheet", help="workbook sheet or channel number")
    p.add_argument("--sign", choices=("charge-positive", "discharge-positive"),
                   help="how the file signs its current, overriding the vendor rule and the inference from the "
                        "voltage response (default: decided from the file, stated by 'info')")


def read_kwargs(args: argparse.Namespace) -> dict:
    return dict(format=args.format, tz=args.tz, column_map=args.column_map, record=args.record, sheet=args.sheet,
                sign=getattr(args, "sign", None))


def emit(args: argparse.Namespace, summary: dict, text: str | Callable[[], str] | None = None) -> None:
    """Print a command's result: *summary* as JSON with ``--json``, else *text*.

    *text* may be a callable, so that a human summary is only formatted when shown.
    """
    if getattr(args, "json", False):
        import json
        from .._io import jsonable  # stdlib only, but kept out of the CLI's start-up
        print(json.dumps(jsonable(summary), indent=2))
    elif text is not None:
        print(text() if callable(text) else text)


def warn_all(warnings: Sequence[str], *, source: str | None = None) -> None:
    """Send data warnings to the ``cyclerkit`` logger (stderr; hidden by ``-q``)."""
    import logging
    log = logging.getLogger("cyclerkit")
    for w in warnings:
        log.warning(f"warning: {source}: {w}" if source else f"warning: {w}")


def number(*, lo: float | None = None, hi: float | None = None, lo_open: bool = False, hi_open: bool = False,
           integer: bool = False, what: str = "") -> Callable[[str], float]:
    """An argparse ``type=`` that accepts a finite number within bounds.

    NaN and infinities are refused, as are values outside ``[lo, hi]``
    (open ends with *lo_open* / *hi_open*); argparse turns the refusal into a
    usage error (exit 2) naming the option.
    """
    def parse(text: str):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'a whole number' if integer else 'a number'}")
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if lo is not None and (value < lo or (lo_open and value == lo)):
            raise argparse.ArgumentTypeError(f"{text} is out of range: must be {'>' if lo_open else '>='} {lo:g}"
                                             + (f" ({what})" if what else ""))
        if hi is not None and (value > hi or (hi_open and value == hi)):
            raise argparse.ArgumentTypeError(f"{text} is out of range: must be {'<' if hi_open else '<='} {hi:g}"
                                             + (f" ({what})" if what else ""))
        return value
    parse.__name__ = "integer" if integer else "number"  # argparse names the type in its messages
    return parse


#: Common option types.
POSITIVE = number(lo=0.0, lo_open=True)
NON_NEGATIVE = number(lo=0.0)
FINITE = number()
FRACTION = number(lo=0.0, hi=1.0, what="a fraction 0-1")
POSITIVE_INT = number(lo=1, integer=True)
NON_NEGATIVE_INT = number(lo=0, integer=True)
#: A cell or ambient temperature, degC: physically possible and inside what cells are tested at.
TEMPERATURE_C = number(lo=-273.15, lo_open=True, hi=200.0, what="degC")


def add_output_options(p: argparse.ArgumentParser, *, required: bool = True, help: str = "output folder") -> None:
    """``-o/--out DIR`` and ``--no-clobber``, the same on every command that writes a folder."""
    p.add_argument("-o", "--out", required=required, metavar="DIR", help=help)
    p.add_argument("--no-clobber", action="store_true",
                   help="refuse to overwrite the outputs of an earlier run in DIR (default: replace exactly "
                        "the files the earlier run wrote, listed in DIR/manifest.json)")
