"""Readers for cycler exports, detected from content.

>>> from cyclerkit.parsers import read            # doctest: +SKIP
>>> df, meta = read("run.csv")                     # doctest: +SKIP

Every reader returns the canonical record (see :mod:`cyclerkit.schema`):
BDF column names and units, ``current_ampere > 0`` on charge.

Detection works in stages, like the Battery Data Format's reader:

1. binary magic bytes (Parquet, XLSX zip, MATLAB, Access ``.res``,
   BioLogic ``.mpr``, Neware ``.nda`` / ``.ndax``);
2. the text is decoded (UTF-8 ± BOM, UTF-16 ± BOM, GB18030, cp1252) and the
   preamble tokens of text layouts searched (``EC-Lab ASCII FILE``,
   ``Today's Date``, ``~Resultfile from Basytec``, ``[Summary]`` ...);
3. header scores: every remaining layout scores the header lines; the best
   wins, a tie is broken by layout priority and otherwise reported;
4. a file whose first line is data: a vendor's column order that the
   content fits, else columns inferred from content (warned, uncertain
   roles marked).

``docs/formats.md`` lists every format with its sign rule and quirks.

``format=`` skips detection.  An unknown file raises
:class:`~cyclerkit.errors.UnknownFormatError` saying what was seen and which
formats were considered.
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, Iterator

from ..errors import CyclerkitError, ParseError, UnknownFormatError, UsageError
from ..schema import RecordMetadata
from . import arbin, basytec, bdf, biologic, bitrode, digatron, generic, landt, maccor, neware, novonix, pec, plain
from ._layout import Column, Layout, StateSign, with_unit  # noqa: F401  (re-exported for layout authors)
from ._detect import best_layout
from ._head import looks_binary, read_head
from ._sign import SIGN_CHOICES
from ._text import read_delimited

if TYPE_CHECKING:
    import pandas as pd

#: Every delimited-text layout, by name.
TEXT_LAYOUTS: dict[str, Layout] = {
    lay.name: lay
    for mod in (arbin, bitrode, maccor, biologic, neware, basytec, novonix, pec, digatron, landt, bdf, plain)
    for lay in mod.LAYOUTS
}

#: Readers of non-text formats: name -> (module attribute path, description).
BINARY_FORMATS = {
    "parquet": "cyclerkit Parquet / BDF Parquet (metadata in the file)",
    "xlsx": "Excel workbook: Arbin Channel_* sheets, Neware record sheet",
    "matlab": "MATLAB .mat struct of measurement vectors (Panasonic 18650PF, LG M50, ...)",
    "arbin_res": "Arbin .res (MS Access); needs the optional 'galvani' package and mdbtools",
    "biologic_mpr": "BioLogic .mpr binary; needs the optional 'galvani' package",
    "neware_ndax": "Neware .nda/.ndax binary; needs the optional 'fastnda' package",
}

MAGIC = (
    (b"PAR1", "parquet"),
    (b"MATLAB 5.0 MAT-file", "matlab"),
    (b"\x00\x01\x00\x00Standard Jet DB", "arbin_res"),
    (b"\x00\x01\x00\x00Standard ACE DB", "arbin_res"),
    (b"BIO-LOGIC MODULAR FILE", "biologic_mpr"),
    # .nda: 'NEWARE' then the format year ('NEWARE2024...' in the newest software)
    (b"NEWARE", "neware_ndax"),
)



@contextlib.contextmanager
def _as_parse_error(p: Path) -> Iterator[None]:
    """A reader bug or a library error on damaged input becomes a :class:`ParseError` naming the
    file, never a raw traceback; cyclerkit's own errors and MemoryError pass as they are."""
    try:
        yield
    except (CyclerkitError, MemoryError):
        raise
    except Exception as exc:
        raise ParseError(str(p), f"could not be read ({type(exc).__name__}: {exc})") from exc

def formats() -> dict[str, str]:
    """All format names cyclerkit can read, with a one-line description."""
    out = {name: lay.description or lay.vendor for name, lay in TEXT_LAYOUTS.items()}
    out["generic_csv"] = "any delimited text with a column map (--map current=I_mA,...)"
    out["headerless_csv"] = "delimited text without a header line: columns inferred from content (warned)"
    out.update(BINARY_FORMATS)
    return out


def _binary_kind(path: Path, raw: bytes) -> str | None:
    for magic, name in MAGIC:
        if raw.startswith(magic):
            return name
    if raw.startswith(b"\x89HDF"):
        raise UnknownFormatError(str(path), "HDF5 file (MATLAB v7.3 or Arbin h5): not supported; "
                                 "re-save MATLAB data with save(..., '-v7') or export to CSV")
    if raw.startswith(b"PK\x03\x04"):
        import zipfile
        try:
            with zipfile.ZipFile(path) as zf:
                names = zf.namelist()
        except zipfile.BadZipFile as exc:
            raise ParseError(str(path), f"looks like a zip/XLSX file but cannot be opened: {exc}") from exc
        if any(n.startswith("xl/") for n in names):
            return "xlsx"
        if any(n.endswith(".ndc") for n in names):
            return "neware_ndax"
        raise UnknownFormatError(str(path), f"zip archive with members {names[:5]}: not a known export")
    return None


def detect(path: str | Path, *, candidates: Iterable[str] | None = None) -> str:
    """Name of the format of *path*, decided from its content.

    Raises
    ------
    UnknownFormatError
        With what was seen and which formats were considered.
    """
    name, _, _ = _detect(Path(path), candidates)
    return name


def _detect(path: Path, candidates: Iterable[str] | None = None):
    """``(format name, head, header match)``; the header match carries the
    layout of text formats (a header-less file's layout is made for it)."""
    if path.is_dir():
        raise ParseError(str(path), "is a folder, not a file")
    if not path.exists():
        raise ParseError(str(path), "no such file")
    head = read_head(path)
    if not head.raw.strip():
        raise ParseError(str(path), "file is empty")
    kind = None if head.transcoded_from else _binary_kind(path, head.raw)
    if kind is not None:
        return kind, head, None
    if looks_binary(head):
        raise UnknownFormatError(str(path), "binary content that is not a known cycler format "
                                 f"(first bytes {head.raw[:16]!r}); text formats (UTF-8, UTF-16, cp1252) and "
                                 f"{sorted(BINARY_FORMATS)} were considered")
    unknown = [c for c in (candidates or ()) if c not in TEXT_LAYOUTS]
    if unknown:
        raise UsageError(f"unknown candidate format(s) {unknown}; text formats: {sorted(TEXT_LAYOUTS)}")
    pool = [TEXT_LAYOUTS[c] for c in candidates] if candidates else list(TEXT_LAYOUTS.values())
    lay, hm = best_layout(path, head, pool)
    return lay.name, head, hm


def read(path: str | Path, format: str | None = None, *, tz: str = "UTC",
         column_map: dict[str, str] | None = None, record: str | None = None,
         sheet: str | None = None, candidates: Iterable[str] | None = None,
         cache: bool | str | Path = False, sign: str | None = None) -> tuple["pd.DataFrame", RecordMetadata]:
    """Read a cycler export into the canonical record.

    Parameters
    ----------
    path
        File to read.
    format
        Force a format (see :func:`formats`); default: detect from content.
    tz
        IANA time zone in which naive wall-clock timestamps are interpreted
        (default UTC; stated in the metadata).
    column_map
        For ``generic_csv``: canonical quantity -> source header, e.g.
        ``{"current": "I_mA", "voltage": "U", "time": "t_h"}`` (units from
        the header or given as ``"I [mA]"``).
    record
        For files holding several records (MATLAB structs with many cells /
        temperatures): which one, e.g. ``"T25/Cell1"``, or a glob
        (``"T25/*/Cell1"``) whose matches are joined in time order; see
        :func:`list_records`.  ``path`` may also name it: ``"file.mat#T25/Cell1"``.
    sheet
        For workbooks with several channel sheets: which one.
    cache
        Keep the parsed record as Parquet and reuse it while the file is
        unchanged (same size and modification time, same options):
        ``True`` uses ``$CYCLERKIT_CACHE`` or ``~/.cache/cyclerkit``; a
        path names the cache folder.
    sign
        ``"charge-positive"`` or ``"discharge-positive"``: how the source
        signs its current, overriding the vendor rule and the inference from
        the voltage response (the default, ``None``, decides from the file).

    Returns
    -------
    (pandas.DataFrame, RecordMetadata)
        The frame also carries the metadata as plain JSON types in
        ``df.attrs["cyclerkit"]`` (kept by pandas operations that keep attrs).

    Raises
    ------
    CyclerkitError
        Every error the input can cause (a :class:`ParseError` naming the
        file, and the line / column where known; :class:`UsageError` for a bad
        option).  Nothing else escapes.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise UsageError(f"read: expected a file path, got {type(path).__name__} {str(path)[:60]!r}")
    p = Path(path)
    if record is None and not p.exists() and "#" in str(path):
        # 'file.mat#T25/Cell1': the record named after the file
        base, _, rec = str(path).partition("#")
        if Path(base).exists():
            p, record = Path(base), rec or None
    if sign is not None and sign not in SIGN_CHOICES:
        raise UsageError(f"sign must be one of {list(SIGN_CHOICES)}, not {sign!r}")
    with _as_parse_error(p):
        if cache:
            df, meta = _read_cached(p, cache, format=format, tz=tz, column_map=column_map, record=record,
                                    sheet=sheet, candidates=candidates, sign=sign)
        else:
            df, meta = _read(p, format, tz=tz, column_map=column_map, record=record, sheet=sheet,
                             candidates=candidates, sign=sign)
    df.attrs["cyclerkit"] = meta.to_dict()
    return df, meta


def read_table(path: str | Path, format: str | None = None, **kwargs):
    """:func:`read`, returning a :class:`pyarrow.Table` instead of a DataFrame.

    For writers (``cyclerkit convert``): text exports are read and converted
    without pandas, so a large file is not copied into a frame only to be
    written again.  Same arguments, same values, same errors as :func:`read`.

    Returns
    -------
    (pyarrow.Table, RecordMetadata)
    """
    p = Path(path)
    kw = {k: kwargs.get(k) for k in ("column_map", "record", "sheet", "candidates", "sign")}
    tz = kwargs.get("tz", "UTC")
    if kwargs.get("cache") or (kw["record"] is None and not p.exists() and "#" in str(path)):
        import pyarrow as pa
        df, meta = read(path, format, **kwargs)
        return pa.Table.from_pandas(df, preserve_index=False), meta
    if kw["sign"] is not None and kw["sign"] not in SIGN_CHOICES:
        raise UsageError(f"sign must be one of {list(SIGN_CHOICES)}, not {kw['sign']!r}")
    with _as_parse_error(p):
        return _read(p, format, tz=tz, as_table=True, **kw)


def _read(p: Path, format: str | None, *, tz: str, column_map, record, sheet, candidates, sign,
          as_table: bool = False):
    if as_table:
        out = _read(p, format, tz=tz, column_map=column_map, record=record, sheet=sheet, candidates=candidates,
                    sign=sign, as_table=None)
        if not hasattr(out[0], "column_names"):  # a reader that makes a DataFrame
            import pyarrow as pa
            return pa.Table.from_pandas(out[0], preserve_index=False), out[1]
        return out
    text_table = as_table is None
    from ._record import zone
    try:
        zone(tz)
    except ParseError as exc:
        raise ParseError(str(p), exc.reason) from None
    if column_map is not None or format == "generic_csv":
        return generic.read_generic_csv(p, column_map or {}, tz=tz, sheet=sheet, sign=sign)
    if format == "headerless_csv":
        return _read_headerless(p, tz=tz, sign=sign)
    if format is not None:
        if format in TEXT_LAYOUTS:
            if not p.exists():
                raise ParseError(str(p), "no such file")
            return read_delimited(p, TEXT_LAYOUTS[format], tz=tz, sign=sign, as_table=text_table)
        kind = format
        if format not in BINARY_FORMATS:
            raise UnknownFormatError(str(p), f"unknown format {format!r}; known: {sorted(formats())}")
    else:
        kind, head, hm = _detect(p, candidates)
        if hm is not None:
            return read_delimited(p, hm.layout, tz=tz, head=head, header=hm, sign=sign, as_table=text_table)
    return _read_binary(p, kind, tz=tz, record=record, sheet=sheet, sign=sign)


def _read_headerless(p: Path, *, tz: str, sign: str | None):
    from ._infer import infer_headerless
    if not p.is_file():
        raise ParseError(str(p), "no such file")
    head = read_head(p)
    hm = infer_headerless(head, [])
    if hm is None:
        raise ParseError(str(p), "not a header-less table of numbers: no time, voltage and current columns "
                         "could be told from the content (use --map)")
    return read_delimited(p, hm.layout, tz=tz, head=head, header=hm, sign=sign)


def _read_cached(p: Path, cache, **kwargs):
    import hashlib
    import json
    import os

    from .. import __version__
    from .parquet import read_parquet, write_parquet
    folder = Path(cache) if not isinstance(cache, bool) else Path(
        os.environ.get("CYCLERKIT_CACHE", Path.home() / ".cache" / "cyclerkit"))
    try:
        st = p.stat()
    except OSError:
        raise ParseError(str(p), "no such file") from None
    key = json.dumps([str(p.resolve()), st.st_size, st.st_mtime_ns, __version__,
                      {k: (sorted(v) if isinstance(v, (list, tuple)) else v) for k, v in kwargs.items()}],
                     default=str)
    target = folder / f"{p.name}.{hashlib.sha1(key.encode()).hexdigest()[:16]}.parquet"
    if target.exists():
        try:
            df, meta = read_parquet(target)
            meta.extra["cache"] = str(target)
            return df, meta
        except ParseError:
            pass  # a damaged cache entry is re-made below
    df, meta = _read(p, **kwargs)
    try:
        write_parquet(df, meta, target)
    except OSError as exc:
        meta.warn(f"could not write the Parquet cache {target}: {exc}")
    return df, meta


def _read_binary(p: Path, kind: str, *, tz: str, record: str | None, sheet: str | None, sign: str | None):
    if not p.is_file():
        raise ParseError(str(p), "no such file" if not p.exists() else "is a folder, not a file")
    if kind == "parquet":
        from .parquet import read_parquet
        return read_parquet(p)
    if kind == "xlsx":
        from .excel import read_xlsx
        return read_xlsx(p, tz=tz, sheet=sheet, sign=sign)
    if kind == "matlab":
        from .matlab import read_mat
        return read_mat(p, record=record, sign=sign)
    from .optional import read_optional
    return read_optional(p, kind, tz=tz, sign=sign)


def iter_records(path: str | Path, record: str | None = None, *, tz: str = "UTC", sign: str | None = None,
                 **kwargs):
    """Yield ``(record name, DataFrame, RecordMetadata)`` for each record of
    *path*: every record of a MATLAB file (or those *record* selects, a name
    or a glob; the file is loaded once), else the file's one record named
    ``""``.  Other keyword arguments go to :func:`read`."""
    p = Path(path)
    kind, _, _ = _detect(p)
    if kind != "matlab":
        df, meta = read(p, tz=tz, sign=sign, record=record, **kwargs)
        yield "", df, meta
        return
    from .matlab import iter_mat_records
    with _as_parse_error(p):
        for name, df, meta in iter_mat_records(p, record, sign=sign):
            df.attrs["cyclerkit"] = meta.to_dict()
            yield name, df, meta


def list_records(path: str | Path) -> list[dict]:
    """The records a file holds: one dict per record with ``name``, ``rows``
    and ``duration_s`` (and ``start_s``, the record's first test time).

    MATLAB files may hold many (the LG M50 pulse file holds 216, named like
    ``T25/SoC5/Cell1``); any name, or a glob of names, is a valid ``record=``
    for :func:`read`.  Every other file holds one record, named ``""``.
    """
    p = Path(path)
    with _as_parse_error(p):
        kind, _, _ = _detect(p)
        if kind == "matlab":
            from .matlab import list_mat_records
            return list_mat_records(p)
        df, _ = read(p)
    t = df["test_time_second"].to_numpy()
    import numpy as np
    fin = t[np.isfinite(t)]
    return [{"name": "", "rows": int(len(df)), "start_s": float(fin[0]) if fin.size else None,
             "duration_s": float(fin.max() - fin.min()) if fin.size else 0.0}]


__all__ = ["read", "read_table", "detect", "formats", "list_records", "iter_records", "TEXT_LAYOUTS", "SIGN_CHOICES", "Layout", "Column",
           "StateSign", "with_unit"]
