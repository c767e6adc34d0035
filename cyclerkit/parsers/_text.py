"""Delimited-text engine: the head (:mod:`._head`) gives the header line and
separator for a :class:`~cyclerkit.parsers._layout.Layout`, the body
(:mod:`._body`) is read with pyarrow's multithreaded CSV reader (only the
mapped columns are converted), and :func:`~._record.build_record` makes the
canonical frame."""
from __future__ import annotations

import datetime as _dt
import re
from pathlib import Path
from typing import TYPE_CHECKING

import pyarrow as pa

from ..errors import ParseError
from ..schema import RecordMetadata
from . import _threads
from ._arrow import single, to_numpy
from ._body import LazyLineMapper, field_count, prefilter, read_body
from ._head import (HEAD_BYTES, MAX_HEADER_LINE, PREAMBLE_DATE_FORMATS, Head, HeaderMatch, closest_layout,  # noqa: F401
                    find_header, looks_binary, parse_start, preamble_meta, read_head, split_fields, unique_names)
from ._layout import Layout
from ._record import SourceColumn, build_record, parse_datetime  # noqa: F401
from ._source import Body

if TYPE_CHECKING:
    import pandas as pd


def _no_header(path: str, head: Head, layout: Layout):
    closest = closest_layout(head, [layout])
    wanted = ", ".join(repr(c.label) for c in (layout.required or layout.columns[:4]))
    if closest:
        raise ParseError(path, f"not readable as format '{layout.name}'"
                         + closest.replace("; closest: " + layout.name, ":"))
    raise ParseError(path, f"no header line for format '{layout.name}' in the first "
                     f"{min(len(head.lines), MAX_HEADER_LINE)} lines (expected columns like {wanted})")


def _preamble(meta: RecordMetadata, head: Head, layout: Layout, header: HeaderMatch):
    """Preamble metadata into *meta*; returns the test date for time-only stamps."""
    if header.line_index < 0:
        return None
    date_hint = None
    for key, value in preamble_meta(head, layout, header.line_index).items():
        if key in ("channel", "cell_id", "software_version"):
            setattr(meta, key, value)
        elif key == "start_time":
            start = parse_start(value, layout.datetime_formats + PREAMBLE_DATE_FORMATS)
            if start is not None:
                date_hint = start.date()
                meta.extra["start_time_local"] = start.isoformat()
        else:
            meta.extra[key] = value
    return date_hint


def read_delimited(path: str | Path, layout: Layout, *, tz: str = "UTC", head: Head | None = None,
                   header: HeaderMatch | None = None, lazy_clock: bool = True, sign: str | None = None,
                   as_table: bool = False) -> tuple["pd.DataFrame", RecordMetadata]:
    """Read a delimited-text export described by *layout*.

    Parameters
    ----------
    sign
        ``"charge-positive"`` / ``"discharge-positive"``: how the source signs
        its current, overriding the layout's rule and any inference.

    Returns the canonical DataFrame and its metadata; raises
    :class:`~cyclerkit.errors.ParseError` naming the file and line.
    """
    path = str(path)
    head = head or read_head(path)
    if not head.raw.strip():
        raise ParseError(path, "file is empty")
    if header is None:
        header = find_header(head, layout)
    if header is None:
        from ._infer import infer_headerless
        header = infer_headerless(head, [layout], forced=True)
        if header is None:
            _no_header(path, head, layout)
    meta = RecordMetadata(source_path=path, format=layout.name)
    meta.extra["encoding"] = head.transcoded_from or head.encoding
    if head.transcoded_from:
        meta.conversions.append(f"file is {head.transcoded_from} text: transcoded to UTF-8 to read it")
    meta.extra["header_line"] = header.line_index + 1 if header.line_index >= 0 else None
    if header.inferred is not None:
        header.inferred.describe(meta)
    date_hint = _preamble(meta, head, layout, header)

    mapping = layout.match_header(header.headers)
    names = unique_names(header.headers)

    data_start = header.line_index + 1
    if layout.units_row and data_start < len(head.lines) and re.match(layout.units_row, head.lines[data_start]):
        meta.conversions.append(f"line {data_start + 1} holds the units ({head.lines[data_start].strip(' ,')[:60]}): "
                                "skipped")
        data_start += 1
    first_line = data_start + 1  # 1-based
    offset = head.offsets[data_start] if data_start < len(head.offsets) else len(head.raw)
    if head.source.in_memory and data_start >= len(head.offsets):
        offset = head.source.size
    if data_start == 0 and head.raw.startswith(b"\xef\xbb\xbf"):
        offset = 3  # a header-less file with a BOM: the data start after it
    sample = head.source.read(offset, 1 << 16)
    line_numbers = None
    body = Body(head.source, offset)
    if layout.strip_line_quotes or layout.line_filter:
        data, line_numbers, unexpected = prefilter(body.bytes, layout, first_line)
        if unexpected:
            shown = ", ".join(str(k) for k in unexpected[:5]) + (", ..." if len(unexpected) > 5 else "")
            meta.warn(f"{len(unexpected)} line(s) are neither record rows nor the export's other rows "
                      f"(line {shown}): skipped")
        body = body.replaced(data)
        sample = data[: 1 << 16]
    # The data rows decide the real field count (trailing delimiters), by
    # majority: a bad first row must not shift every other row.
    nfields = field_count(sample, header.delimiter, len(names)) if sample.strip() else len(names)
    if nfields > len(names):
        names = names + [f"_extra{k}" for k in range(nfields - len(names))]
    elif 0 < nfields < len(names):
        # rows stop before the header's trailing (empty) columns
        lost = [t for t, (i, _, _) in mapping.items() if i >= nfields]
        mapping = {t: v for t, v in mapping.items() if v[0] < nfields}
        names = names[:nfields]
        meta.conversions.append(f"data rows have {nfields} of {len(header.headers)} header fields: the trailing "
                                "header columns are empty" + (f" (lost: {lost})" if lost else ""))

    # The wall-clock column of a file that also has a test time is usually
    # needed only at its two ends (unix time = first stamp + test time): leave
    # it out of the bulk read - millions of strings - and read it only if the
    # two clocks disagree.  Files with row problems take the plain path.
    dt_spec = mapping.get("_datetime")
    lazy = (lazy_clock and dt_spec is not None and dt_spec[2].kind == "datetime" and "test_time_second" in mapping
            and body.plain and (layout.fixup is None or not layout.fixup_uses_clock))
    bulk = {t: v for t, v in mapping.items() if not (lazy and t == "_datetime")}
    ascii_head = head.raw.isascii()
    # a conversion writes Parquet next: its import (~0.1 s) is made while polars parses, on the free core
    table, dropped, line_of = read_body(body, sample, names, bulk, layout, header.delimiter, first_line,
                                        head.encoding, line_numbers, header.headers, ascii_head=ascii_head,
                                        prefetch=_import_parquet if as_table else None)
    if lazy and not isinstance(line_of, LazyLineMapper):
        # the slow path removed rows (repeated headers, bad cells): a separate
        # read of the clock column would not line up with them
        return read_delimited(path, layout, tz=tz, head=head, header=header, lazy_clock=False, sign=sign,
                              as_table=as_table)
    for msg in dropped:
        meta.warn(msg)
    if table.num_rows == 0:
        where = f"the header on line {header.line_index + 1}" if header.line_index >= 0 else "the start"
        raise ParseError(path, f"no data rows after {where}")
    cols: dict[str, SourceColumn] = {}
    if lazy:
        idx, unit, spec = dt_spec
        clock = _lazy_clock(body, sample, names, idx, dt_spec, layout, header, first_line, head, table.num_rows,
                            meta, last_line_kept=not dropped)  # noqa: E501
        cols["_datetime"] = SourceColumn(clock, header.headers[idx], unit, spec)
    n_rows = table.num_rows
    arrow = {target: table.column(names[idx]) for target, (idx, _, _) in bulk.items()}
    del table  # each Arrow column is released once it is converted (peak memory: one copy, not two)

    def convert(target: str):
        idx, unit, spec = bulk[target]
        arr = arrow.pop(target)
        if spec.kind in ("float", "int", "epoch", "excel"):
            values = _numbers(arr)
            del arr
        elif target == "_state" and spec.kind == "str" and pa.types.is_string(arr.type):
            # the state words dictionary-encoded here, on the column threads, as the sign rule would
            # encode them (and as polars' fast path hands them on)
            import pyarrow.compute as pc
            values = pc.dictionary_encode(single(arr))
            del arr
        else:
            values = arr  # Arrow strings: converted lazily and vectorised downstream
        # the parser's many small chunks were freed: hand them back to the system, or a large
        # export holds its table twice (Arrow's allocator keeps freed blocks for later)
        pa.default_memory_pool().release_unused()
        return SourceColumn(values, header.headers[idx], unit, spec)
    targets = list(bulk)
    if n_rows >= _threads.THREAD_MIN_ROWS and len(targets) > 1:
        # joining the reader's chunks is a copy per column that releases the GIL: two threads share them
        parts = (targets[0::2], targets[1::2])
        halves = _threads.run_all([lambda part=part: [(t, convert(t)) for t in part] for part in parts])
        done = dict(pair for half in halves for pair in half)
        cols.update((t, done[t]) for t in targets)
    else:
        cols.update((t, convert(t)) for t in targets)
    if line_numbers is not None and len(line_numbers) != n_rows:
        line_numbers = None
    if layout.fixup is not None:
        layout.fixup(cols, meta)
    df = build_record(cols, layout, meta, tz=tz, first_line=first_line, line_numbers=line_numbers,
                      date_hint=date_hint, line_of=None if line_numbers is not None else line_of, sign=sign,
                      as_table=as_table, consume=True)
    df = _start_from_preamble(df, meta, tz)
    if dropped and any("truncated" in d for d in dropped):
        meta.extra["truncated"] = True
    return df, meta


def _import_parquet() -> None:
    import pyarrow.parquet  # noqa: F401


def _numbers(arr) -> "np.ndarray":
    """A float column as numpy, viewing Arrow's own buffer where it has no
    nulls (the chunks are joined first); nulls become NaN in a copy."""
    import numpy as np
    arr = single(arr)
    if pa.types.is_floating(arr.type) or (pa.types.is_integer(arr.type) and not arr.null_count):
        # (integers: the counters of the fast path, kept as integers)
        # through the buffers: pyarrow's own to_numpy() imports pandas (0.3 s)
        return to_numpy(arr)
    values = arr.to_numpy(zero_copy_only=False)
    if values.dtype == object:
        import pandas as pd
        values = pd.to_numeric(pd.Series(values), errors="coerce").to_numpy("float64")
    return values


def _start_from_preamble(df, meta: RecordMetadata, tz: str):
    """Unix time from the preamble's start time where no column gave it;
    returns the frame (or table) with ``unix_time_second`` added."""
    if meta.start_time_utc is not None or "start_time_local" not in meta.extra:
        return df
    import pandas as pd

    from ._record import to_unix
    local = pd.DatetimeIndex([pd.Timestamp(meta.extra["start_time_local"])])
    meta.start_time_utc = _dt.datetime.fromtimestamp(float(to_unix(local, tz)[0]), tz=_dt.timezone.utc)
    meta.timezone = tz
    names = list(df.column_names) if isinstance(df, pa.Table) else list(df.columns)
    if "unix_time_second" not in names:
        t = df["test_time_second"].to_numpy()
        unix = meta.start_time_utc.timestamp() + t
        if isinstance(df, pa.Table):
            df = df.add_column(min(3, df.num_columns), "unix_time_second", pa.array(unix))
        else:
            df.insert(min(3, df.shape[1]), "unix_time_second", unix)
        meta.conversions.append(f"unix_time_second = preamble start time ({tz}) + test time")
    return df


def _lazy_clock(body: Body, sample, names, idx, spec, layout, header, first_line, head, n_rows, meta,
                last_line_kept: bool = True):
    """The wall-clock column as a :class:`~cyclerkit.parsers._record.LazyText`:
    its first and last values from the first and last data lines, the whole
    column read on demand with the same parser settings."""
    from ._record import LazyText
    d = header.delimiter.encode()

    def field(line: bytes) -> str | None:
        parts = line.rstrip(b"\r").split(d)
        if len(parts) < len(names) - 1 or idx >= len(parts):
            return None
        text = parts[idx].decode("utf-8" if head.encoding.startswith("utf") else "latin-1", "replace")
        text = text.strip(" \t\r\"'")
        return text or None

    first = next((ln for ln in sample.split(b"\n", 50)[:50] if ln.strip()), b"")
    tail = body.source.tail(1 << 16, start=body.offset)
    last = next((ln for ln in reversed(tail.split(b"\n")) if ln.strip()), b"")

    def load() -> pa.Array:
        t, warnings, _ = read_body(body, sample, names, {"_datetime": spec}, layout, header.delimiter, first_line,
                                   head.encoding, None, header.headers, ascii_head=head.raw.isascii())
        for w in warnings:
            if "UTF-8" in w:
                meta.warn(w)
        return t.column(names[idx]).combine_chunks()
    # a dropped last row makes the file's last line the wrong end: read the column
    return LazyText(n_rows, field(first), field(last) if last_line_kept else None, load, path=body.path)


__all__ = ["Head", "read_head", "find_header", "read_delimited", "looks_binary", "parse_datetime", "HeaderMatch",
           "closest_layout"]
