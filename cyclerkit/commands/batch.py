"""``cyclerkit batch ROOT... -o CATALOGUE_DIR``: catalogue a lab's archive."""
from __future__ import annotations

import argparse

HELP = "catalogue every cycler export under some folders (BDF Parquet records, Parquet + DuckDB catalogue)"
DESCRIPTION = (
    "Walk the folders, skip what is not a cycler export, read each new or changed file once (in parallel), "
    "write it as <name>.bdf.parquet and catalogue it: one row per file (files), one per cycle (cycles), "
    "as Parquet tables and a DuckDB database in CATALOGUE_DIR. A rerun only reads new or changed files; a "
    "killed run resumes where it stopped. Query with 'cyclerkit query CATALOGUE_DIR \"SQL\"'. "
    "See docs/batch.md (Dask clusters, catalogue schema, example SQL).")


def _jobs(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of workers, got {text!r}") from None
    if not 1 <= n <= 4096:
        raise argparse.ArgumentTypeError(f"--jobs must be between 1 and 4096 (got {n})")
    return n


def _scheduler(text: str) -> str:
    if text != "local" and not text.startswith(("tcp://", "tls://", "ucx://", "ws://", "wss://", "inproc://")):
        raise argparse.ArgumentTypeError(f"expected tcp://HOST:PORT of a Dask scheduler or 'local', got {text!r}")
    return text


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("roots", nargs="+", metavar="ROOT", help="folders to walk (recursively) or files")
    p.add_argument("-o", "--out", required=True, metavar="CATALOGUE_DIR", help="catalogue folder (created)")
    p.add_argument("-j", "--jobs", type=_jobs, default=None, metavar="N",
                   help="worker processes (default: the machine's cores; 1 = in this process)")
    p.add_argument("--scheduler", type=_scheduler, default=None, metavar="ADDRESS",
                   help="run on a Dask cluster: tcp://HOST:PORT of 'dask scheduler', or 'local' for a "
                        "LocalCluster of --jobs workers (needs dask[distributed])")
    p.add_argument("--include", action="append", default=None, metavar="GLOB",
                   help="only files whose path below a root or name matches (repeatable)")
    p.add_argument("--exclude", action="append", default=None, metavar="GLOB",
                   help="skip files and folders whose path below a root or name matches (repeatable)")
    p.add_argument("--no-recursive", dest="recursive", action="store_false",
                   help="only the files directly in each ROOT")
    p.add_argument("--characterise", default=None, metavar="auto|CELLS.toml|CELLS.csv",
                   help="group files into cells (by the cell id in their metadata, or your table) and "
                        "characterise each; parameters.json paths in the 'cells' table")
    p.add_argument("--tz", default="UTC", help="IANA time zone of naive timestamps in the files (default UTC)")
    p.add_argument("--compression", choices=("zstd", "none", "lz4", "snappy"), default="zstd",
                   help="Parquet codec of the records (default zstd)")
    p.add_argument("--retry-failed", action="store_true",
                   help="read again the files that failed in an earlier run (e.g. after an upgrade)")


def run(args: argparse.Namespace) -> int:
    from .._progress import Progress
    from ..archive import batch
    from ._common import emit
    with Progress("batch", quiet=args.quiet, unit="file") as progress:
        cat = batch(args.roots, args.out, jobs=args.jobs, scheduler=args.scheduler, include=args.include,
                    exclude=args.exclude, recursive=args.recursive, characterise=args.characterise, tz=args.tz,
                    compression=args.compression, retry_failed=args.retry_failed, progress=progress)
    summary = {"catalogue": str(cat.folder), "done": cat.done, "skipped": cat.skipped, "failed": cat.failed,
               "ignored": cat.ignored, "cells_done": cat.cells_done, "cells_failed": cat.cells_failed,
               "seconds": round(cat.seconds, 3)}
    emit(args, summary, lambda: f"batch: {cat.summary_line()} -> {cat.folder}")
    return 0
