"""``cyclerkit convert FILE|FOLDER ... -o OUT``: to BDF Parquet (with metadata)
or BDF CSV.

Output names follow the Battery Data Format's convention, which its validator
checks: ``run.csv`` becomes ``run.bdf.parquet`` (or ``run.bdf.csv``).  A vendor
extension that carries information (Maccor's channel number ``.034``) is kept:
``PreDiag_000229.034.bdf.parquet``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import CyclerkitError, UsageError
from ._common import add_read_options, emit, read_kwargs, warn_all

HELP = "convert cycler exports to BDF Parquet (with metadata) or BDF CSV; folders convert every export in them"

#: Extensions that only say "text" or name the container, dropped from output names.
_PLAIN_EXTENSIONS = {".csv", ".txt", ".tsv", ".dat", ".mpt", ".mpr", ".xlsx", ".xls", ".res", ".mat", ".nda",
                     ".ndax", ".parquet"}
_OUTPUT_SUFFIXES = (".bdf.parquet", ".parquet", ".bdf.csv")


def _log():
    import logging
    return logging.getLogger("cyclerkit")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", nargs="+", help="files or folders to convert")
    p.add_argument("-o", "--out", required=True,
                   help="output file ending .bdf.parquet, .parquet or .bdf.csv (one input), or an output folder")
    p.add_argument("-r", "--recursive", action="store_true", help="also convert the exports in sub-folders "
                   "(the folder tree is mirrored in OUT)")
    p.add_argument("--to", choices=("parquet", "bdf.csv"), default="parquet",
                   help="output type when OUT is a folder (default parquet, named NAME.bdf.parquet)")
    p.add_argument("--labels", choices=("machine", "preferred"), default="machine",
                   help="BDF CSV header style (default machine names)")
    p.add_argument("--compression", choices=("none", "zstd", "lz4", "snappy"), default="none",
                   help="Parquet codec: none (default) re-reads fastest, zstd gives ~4x smaller files")
    p.add_argument("--no-clobber", action="store_true", help="refuse to overwrite an existing output file")
    add_read_options(p)


def output_name(src: Path, ext: str) -> str:
    """``run.csv`` -> ``run.bdf.parquet``; ``PreDiag_000229.034`` -> ``PreDiag_000229.034.bdf.parquet``."""
    name = src.name
    if src.suffix.lower() in _PLAIN_EXTENSIONS:
        name = src.stem
    return name + ext


def _candidates(folder: Path, recursive: bool, skip: Path) -> list[Path]:
    """The cycler exports in *folder*, found as ``cyclerkit batch`` finds them (a content
    sniff skips documents, pictures and a README that quotes a header line; link loops
    are not followed); nothing under the output folder *skip*."""
    from ..archive.discover import iter_exports
    skip = skip.resolve()
    return sorted(f.path for f in iter_exports([folder], recursive=recursive)
                  if not f.path.resolve().is_relative_to(skip))


def _outputs(args) -> list[tuple[Path, Path]]:
    out = Path(args.out)
    is_file_name = out.name.endswith(_OUTPUT_SUFFIXES)
    ext = ".bdf.parquet" if args.to == "parquet" else ".bdf.csv"
    inputs = [Path(i) for i in args.inputs]
    for p in inputs:
        if not p.exists():
            raise CyclerkitError(f"{p}: no such file or folder")
    if len(inputs) == 1 and inputs[0].is_file():
        if is_file_name:
            return [(inputs[0], out)]
        if out.suffix and not out.is_dir():
            raise UsageError(f"{out}: an output file must end in .bdf.parquet, .parquet or .bdf.csv "
                             "(or name a folder without an extension)")
        return [(inputs[0], out / output_name(inputs[0], ext))]
    if is_file_name:
        raise UsageError(f"{out}: several inputs need an output folder, not a file name")
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is a file; several inputs need an output folder")
    pairs: list[tuple[Path, Path]] = []
    for p in inputs:
        if p.is_dir():
            files = _candidates(p, args.recursive, skip=out)
            if not files:
                _log().warning(f"warning: {p}: no cycler exports in this folder"
                             + ("" if args.recursive else " (sub-folders are converted with -r)"))
            pairs += [(f, out / f.relative_to(p).parent / output_name(f, ext)) for f in files]
        else:
            pairs.append((p, out / output_name(p, ext)))
    seen: dict[Path, Path] = {}
    for i, (src, dst) in enumerate(pairs):  # run.csv and run.txt side by side keep both outputs
        if dst in seen:
            pairs[i] = (src, dst.with_name(src.name + ext))
        seen[pairs[i][1]] = src
    if not pairs:
        raise CyclerkitError(f"no cycler exports found in {', '.join(map(str, inputs))}")
    return pairs


def _write(df, meta, src, dst: Path, args) -> dict:
    """Write one record (a DataFrame or an Arrow table) and say what was done."""
    from ..errors import OutputError
    if args.no_clobber and dst.exists():
        raise OutputError(f"{dst}: exists; --no-clobber refuses to overwrite it")
    if dst.name.endswith(".parquet"):
        from ..parsers.parquet import write_parquet
        write_parquet(df, meta, dst, compression=args.compression)  # a DataFrame or an Arrow table
    else:
        from ..parsers.writers import write_bdf_csv
        if hasattr(df, "column_names"):
            df = df.to_pandas()
        write_bdf_csv(df, dst, labels=args.labels)
    warn_all(meta.warnings, source=str(src))
    rows = df.num_rows if hasattr(df, "num_rows") else len(df)
    return {"input": str(src), "output": str(dst), "rows": rows, "format": meta.format,
            "warnings": list(meta.warnings)}


def _per_record(src: Path, out_dir: Path, args) -> list[dict] | None:
    """A MATLAB file of several records without one named: one output per
    record, in the output folder (a glob --record selects several)."""
    from .. import parsers
    rec = args.record
    if "#" in src.name or parsers.detect(src) != "matlab" or (rec and not any(ch in rec for ch in "*?[")):
        return None
    records = parsers.list_records(src)
    if len(records) < 2 and not rec:
        return None
    if out_dir.name.endswith(_OUTPUT_SUFFIXES):
        raise UsageError(f"{src} holds {len(records)} records: give an output folder (one file per record), or "
                         "name one record with --record NAME or FILE#RECORD")
    ext = ".bdf.parquet" if args.to == "parquet" else ".bdf.csv"
    kwargs = {k: v for k, v in read_kwargs(args).items() if k not in ("record", "sign", "tz")}
    done = []
    for name, df, meta in parsers.iter_records(src, rec, tz=args.tz, sign=args.sign, **kwargs):
        parts = name.split("/")
        parts = parts[1:] if len(parts) > 1 and parts[0] == src.stem else parts  # the struct named like the file
        done.append(_write(df, meta, f"{src}#{name}", out_dir / (f"{src.stem}__{'_'.join(parts)}" + ext), args))
    return done


def convert_one(src: Path, dst: Path, args) -> list[dict]:
    """Read *src* and write *dst* (or one file per record of a many-record file);
    returns what was done, one entry per output."""
    from ..parsers import read, read_table
    if src.suffix.lower() == ".mat":
        folder = dst.parent if dst.name == output_name(src, ".bdf.parquet" if args.to == "parquet" else ".bdf.csv") \
            else dst
        done = _per_record(src, folder, args)
        if done is not None:
            return done
    # Parquet needs no DataFrame: text exports go from the CSV reader to the file in Arrow
    df, meta = read_table(src, **read_kwargs(args)) if dst.name.endswith(".parquet") else read(src, **read_kwargs(args))
    return [_write(df, meta, src, dst, args)]


def run(args: argparse.Namespace) -> int:
    pairs = _outputs(args)
    done, failed = [], []
    for src, dst in pairs:
        try:
            recs = convert_one(src, dst, args)
        except CyclerkitError as exc:
            if len(pairs) == 1:
                raise
            failed.append({"input": str(src), "error": str(exc)})
            _log().error(f"error: {exc}")
            continue
        done += recs
        if not args.json:
            for rec in recs:
                note = f", {len(rec['warnings'])} warning(s) above" if rec["warnings"] else ""
                print(f"{rec['input']} -> {rec['output']}: {rec['rows']} rows, {rec['format']}{note}")
    summary = {"converted": done, "failed": failed}
    emit(args, summary, f"{len(done)} of {len(pairs)} files converted" if len(pairs) > 1 else None)
    return 1 if failed else 0
