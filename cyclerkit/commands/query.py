"""``cyclerkit query CATALOGUE_DIR "SQL"``: SQL on a batch catalogue (DuckDB)."""
from __future__ import annotations

import argparse

HELP = "run SQL on a catalogue made by 'cyclerkit batch' (tables files, cycles, paths, cells)"
DESCRIPTION = (
    "Run a DuckDB SQL query on CATALOGUE_DIR/catalogue.duckdb and print the result as a table (or JSON with "
    "--json). Tables: files (one row per distinct file), cycles (one per cycle), paths (every path seen), "
    "cells (with --characterise). Example:\n"
    "  cyclerkit query cat \"select cell_id, max(cycle) as cycles, min(capacity_retention) as worst "
    "from cycles group by cell_id\"")


def _rows(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError("--max-rows must be >= 0 (0 = all)")
    return n


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("catalogue", metavar="CATALOGUE_DIR", help="folder written by 'cyclerkit batch'")
    p.add_argument("sql", metavar="SQL", help="the query (DuckDB SQL)")
    p.add_argument("--max-rows", type=_rows, default=50, metavar="N",
                   help="rows to print as a table (default 50, 0 = all; --json prints all)")
    p.add_argument("-o", "--out", default=None, metavar="FILE",
                   help="also write the whole result to FILE (.csv or .parquet)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .._io import atomic_path
    from ..archive import query
    from ..errors import UsageError
    from ._common import emit
    df = query(args.catalogue, args.sql)
    if args.out:
        out = Path(args.out)
        if out.suffix.lower() not in (".csv", ".parquet"):
            raise UsageError(f"-o {out}: expected a .csv or .parquet file name")
        with atomic_path(out) as tmp:
            if out.suffix.lower() == ".csv":
                df.to_csv(tmp, index=False)
            else:
                df.to_parquet(tmp, index=False)

    def table() -> str:
        import pandas as pd
        shown = df if args.max_rows == 0 else df.head(args.max_rows)
        with pd.option_context("display.width", 200, "display.max_columns", 50, "display.max_colwidth", 60):
            text = shown.to_string(index=False) if len(shown.columns) else "(no columns)"
        if len(shown) < len(df):
            text += f"\n... {len(df) - len(shown)} more rows ({len(df)} in all; --max-rows 0 shows all)"
        return text
    emit(args, {"columns": list(df.columns), "rows": df.astype(object).where(df.notna(), None).to_dict("records")},
         table)
    return 0
