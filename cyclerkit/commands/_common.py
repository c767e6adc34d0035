"""Options shared by the commands that read cycler files."""
from __future__ import annotations

import argparse


def add_read_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", help="force a format instead of detecting it (see 'cyclerkit info --formats')")
    p.add_argument("--tz", default="UTC",
                   help="IANA time zone of naive wall-clock timestamps in the file (default: UTC)")
    p.add_argument("--map", dest="column_map", metavar="MAP",
                   help="generic reader: key=header[:unit],... (time, voltage, current, temperature, step, ...) "
                        "or a TOML file; a leading '-' on current flips its sign")
    p.add_argument("--record", help="record inside a multi-record file (MATLAB struct), e.g. T25/Cell1")
    p.add_argument("--sheet", help="workbook sheet or channel number")


def read_kwargs(args: argparse.Namespace) -> dict:
    return dict(format=args.format, tz=args.tz, column_map=args.column_map, record=args.record, sheet=args.sheet)
