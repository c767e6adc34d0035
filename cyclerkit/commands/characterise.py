"""``cyclerkit characterise FILE [FILE ...]``: OCV-SOC, R0-SOC, RC pairs, Arrhenius and
bandwidth from pulse/rest, HPPC or GITT tests (see :mod:`cyclerkit.characterisation`)."""
from __future__ import annotations

import argparse
from pathlib import Path

from ._common import (FRACTION, POSITIVE, TEMPERATURE_C, add_output_options, add_read_options, emit,
                      read_kwargs)
from .report import add_report_option, write_report

HELP = "fit SOC- and temperature-dependent ECM tables (OCV, R0, RC pairs, Arrhenius) from pulse tests"
DESCRIPTION = (
    "Characterise a cell from pulse/rest, HPPC or GITT tests: one file per temperature (several files "
    "at one temperature are one test). Writes parameters.json, CSV tables, a PyBaMM Thevenin parameter "
    "set, summary.txt, plots (and with --report html,pdf report.html / report.pdf) into --out (default: "
    "<first file stem>_characterisation/ next to it). "
    "Multi-record files (MATLAB structs) are given as FILE#RECORD. Current > 0 charges the cell.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="+", metavar="FILE",
                   help="test files (FILE#RECORD for a record of a multi-record file; FILE#GLOB, e.g. 'pulse.mat#T25/*/Cell1', for several)")
    p.add_argument("--capacity-Ah", type=POSITIVE, default=None, dest="capacity_Ah",
                   help="cell capacity for SOC, Ah (default: from a full discharge in the data)")
    p.add_argument("--soc0", type=FRACTION, default=None, metavar="FRACTION",
                   help="SOC (0-1) of the first row, for records that never reach full or empty")
    p.add_argument("--temperature", type=TEMPERATURE_C, nargs="+", default=None, metavar="C", dest="temperature",
                   help="test temperature in °C, one per file or one for all "
                        "(default: mean of the measured temperature column)")
    p.add_argument("--rc", type=int, default=2, choices=(1, 2, 3), help="number of RC pairs (default 2)")
    add_output_options(p, required=False,
                       help="output folder (default: <first file stem>_characterisation next to it)")
    p.add_argument("--partial", action="store_true",
                   help="return what the data supports, with flags, instead of stopping at the first problem")
    add_read_options(p)
    p.add_argument("--soc-grid", default=None, metavar="GRID",
                   help="SOC grid of the tables: 'measured' or comma list of fractions (default 0.05..0.95)")
    p.add_argument("--require-arrhenius", action="store_true",
                   help="fail unless an activation energy can be fitted (needs >= 2 temperatures)")
    p.add_argument("--no-plots", action="store_true", help="do not write PNG plots")
    p.add_argument("--arx", action="store_true",
                   help="also identify each pulse/rest by linear ARX least squares (the paper's method) and "
                        "compare it with the lmfit fits; unreliable on coarsely logged or 1 mV-resolution data")
    add_report_option(p)


def _inputs(args):
    """The files as given, or read here where a read option applies.

    A record glob (``FILE#T25/*/Cell1``) is read as the Python API reads it: the
    records it names are joined in time order into one record (the MATLAB
    reader's rule), so the CLI and ``characterise([(path, glob)])`` agree."""
    kw = read_kwargs(args)
    if all(v is None for k, v in kw.items() if k != "tz"):
        return args.files
    from ..parsers import read
    items = []
    for f in args.files:
        path, _, rec = f.partition("#")
        df, meta = read(path, **(kw | ({"record": rec} if rec else {})))
        meta.source_path = f
        items.append((df, meta))
    return items


def _soc_grid(text: str | None):
    if not text:
        return None
    if text == "measured":
        return "measured"
    from ..errors import UsageError
    try:
        grid = [float(x) for x in text.split(",")]
    except ValueError:
        raise UsageError(f"--soc-grid: {text!r} is not 'measured' or a comma list of numbers") from None
    if not all(0.0 <= g <= 1.0 for g in grid):
        raise UsageError(f"--soc-grid: {text!r}: SOC points are fractions 0-1")
    return grid


def run(args: argparse.Namespace) -> int:
    from .._io import check_output_folder, output_folder
    from ..characterisation import characterise
    grid = _soc_grid(args.soc_grid)
    first = Path(args.files[0].partition("#")[0])
    out = Path(args.out) if args.out else first.with_name(f"{first.stem}_characterisation")
    check_output_folder(out)  # before minutes of fitting, not after
    from .._progress import Progress
    with Progress("characterise", quiet=args.quiet or args.json, unit="stage") as bar:
        result = characterise(_inputs(args), capacity_Ah=args.capacity_Ah, temperatures_C=args.temperature,
                              soc0=args.soc0,
                              n_rc=args.rc, soc_grid=grid, partial=args.partial, tz=args.tz,
                              require_arrhenius=args.require_arrhenius, arx=args.arx, progress=bar)
    with output_folder(out, no_clobber=args.no_clobber, command="characterise") as tmp:
        written = result.write(tmp)
        if args.report:  # the plots are the report's figures: drawn once for both
            written += write_report(args, tmp, out.resolve().name, plots=not args.no_plots)
        elif not args.no_plots:
            from ..reports.characterisation import write_plots
            written += write_plots(result, tmp)
        names = sorted(str(Path(w).relative_to(tmp)) for w in written)
    summary = {"out": str(out), "files_written": names, "parameters": str(out / "parameters.json"),
               "flags": list(result.flags)}
    emit(args, summary, lambda: f"{result.summary()}\n\nwrote {len(names)} files to {out}")
    return 0
