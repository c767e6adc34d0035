"""The body of a text export: read the mapped columns with pyarrow's
multithreaded CSV reader, and survive what real files do to it.

* rows with the wrong number of fields (a truncated last line, a field lost
  to a flipped byte, a row split by a stray newline) are dropped, each with
  its true line number; the row count of the data is the most common count
  of the first rows, so a bad *first* row cannot shift every other row;
* repeated header blocks inside the data are skipped;
* a byte that is not UTF-8 deep in the file is either the vendor's legacy
  Windows encoding (the whole body is then decoded with it) or damage
  (replaced by U+FFFD); either way a warning names the lines.
"""
from __future__ import annotations

import contextlib
import csv
import io
import re
import sys
from collections import Counter
from typing import Iterator

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from ..errors import ParseError
from ._fast import FAST_MIN_BYTES, read_fast, start_prefetch
from ._layout import Layout
from ._record import COUNTERS
from ._source import Body

NULLS = ["", "N/A", "NA", "nan", "NaN", "NAN", "null", "NULL", "-", "--", "#N/A", "inf", "-inf"]

#: How many dropped rows are named one by one before a summary line.
MAX_NAMED_ROWS = 20


class _NotUtf8(Exception):
    """pyarrow found bytes that are not UTF-8 in a string column."""


def field_count(sample: bytes, delimiter: str, n_header: int) -> int:
    """Fields per data row: the most common count among the first non-empty
    lines of *sample*, so one short or split first row does not decide it.
    A tie goes to the header's count, else to the larger count."""
    lines = [ln.rstrip(b"\r") for ln in sample.split(b"\n", 60)[:60] if ln.strip()]
    if len(lines) > 1 and not sample.endswith(b"\n") and len(sample) >= (1 << 16) - 1:
        lines = lines[:-1]  # the sample may end mid-line
    if not lines:
        return n_header
    text = b"\n".join(lines).decode("latin-1")
    counts = Counter(len(row) for row in csv.reader(io.StringIO(text), delimiter=delimiter, quotechar='"'))
    if not counts:
        return n_header
    top = max(counts.values())
    best = [n for n, c in counts.items() if c == top]
    return n_header if n_header in best else max(best)


def sniff_decimal(sample: bytes, delimiter: str) -> str:
    """``","`` for a body written with decimal commas (German locale), else ``"."``."""
    if delimiter == ",":
        return "."
    commas = len(re.findall(rb"\d,\d", sample))
    dots = len(re.findall(rb"\d\.\d", sample))
    return "," if commas > 2 * dots and commas > 5 else "."


def read_body(body: Body, sample: bytes, names: list[str], mapping: dict, layout: Layout, delimiter: str,
              first_line: int, encoding: str, line_numbers, headers: list[str], *, ascii_head: bool = True,
              prefetch=None):
    """Read the mapped columns of *body*.

    *prefetch* (a callable) is started in a thread while polars parses a
    large body (the GIL is free then): the caller's next import.

    Returns
    -------
    (pyarrow.Table, list of warnings, row -> file line callable)
    """
    try:
        return _read(body, sample, names, mapping, delimiter, first_line, encoding, line_numbers, headers,
                     prefetch=prefetch)
    except _NotUtf8:
        pass
    fixed, warnings = repair_utf8(body.bytes, first_line, line_numbers, layout, ascii_head)
    table, dropped, line_of = _read(body.replaced(fixed), sample, names, mapping, delimiter, first_line, "utf-8",
                                    line_numbers, headers)
    return table, warnings + dropped, line_of


def repair_utf8(data: bytes, first_line: int, line_numbers, layout: Layout, ascii_head: bool
                ) -> tuple[bytes, list[str]]:
    """UTF-8 bytes for a body holding bytes that are not UTF-8, and the warning.

    Where every byte above 127 in the body is invalid UTF-8 and the head was
    plain ASCII, the file is in the vendor's legacy encoding
    (:attr:`Layout.legacy_encoding`, cp1252 for the Windows cycler software)
    and is decoded with it; otherwise the invalid bytes are damage and are
    replaced by U+FFFD.  Line numbers stay exact: a newline byte is never
    part of a multi-byte sequence.
    """
    text = data.decode("utf-8", errors="surrogateescape")
    bad = [m.start() for m in re.finditer("[\udc80-\udcff]", text)]
    if not bad:
        return data, []
    lines, last, count = [], 0, 0
    for pos in bad[:5]:
        count += text.count("\n", last, pos)
        last = pos
        k = count
        lines.append(int(line_numbers[k]) if line_numbers is not None and k < len(line_numbers) else first_line + k)
    where = ", ".join(str(x) for x in dict.fromkeys(lines)) + (" ..." if len(bad) > 5 else "")
    first_byte = ord(text[bad[0]]) - 0xDC00
    high = int(np.count_nonzero(np.frombuffer(data, dtype=np.uint8) >= 0x80))
    legacy = layout.legacy_encoding
    if legacy and ascii_head and high == len(bad):
        fixed = data.decode(legacy, errors="replace").encode("utf-8")
        return fixed, [f"line {lines[0]}: byte 0x{first_byte:02X} is not UTF-8: the file was decoded as {legacy}, "
                       f"the {layout.vendor} software's Windows encoding ({len(bad)} such byte(s), on lines {where})"]
    fixed = re.sub("[\udc80-\udcff]", "\ufffd", text).encode("utf-8")
    return fixed, [f"line {lines[0]}: {len(bad)} byte(s) that are not UTF-8 (first 0x{first_byte:02X}, on lines "
                   f"{where}) replaced by U+FFFD; a number in such a cell cannot be read"]


@contextlib.contextmanager
def _rejected_rows_not_utf8(seen: list[BaseException]) -> Iterator[None]:
    """Collect into *seen* the UnicodeDecodeError pyarrow raises when it decodes a rejected row (one with
    the wrong field count) to hand it to the invalid-row handler: it cannot propagate, so pyarrow prints
    it as "Exception ignored ... Traceback" and fails with a column-count error.  The caller then reads
    the body as not UTF-8 (repaired, with the warning naming the line)."""
    previous = sys.unraisablehook

    def hook(u) -> None:
        if isinstance(u.exc_value, UnicodeDecodeError):
            seen.append(u.exc_value)
        else:
            previous(u)
    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous


def _is_utf8_error(exc: Exception) -> bool:
    msg = str(exc)
    return "UTF8" in msg or "UTF-8" in msg or "utf8" in msg


def _read(body: Body, sample, names, mapping, delimiter, first_line, encoding, line_numbers, headers, prefetch=None):
    include = [names[i] for i, _, _ in mapping.values()]
    types = {}
    for target, (idx, _, spec) in mapping.items():
        types[names[idx]] = pa.float64() if spec.kind in ("float", "int", "epoch", "excel") else pa.string()
    invalid: list[tuple[int | None, str]] = []

    def on_invalid(row):
        invalid.append((row.number, row.text))
        return "skip"

    decimal = sniff_decimal(sample, delimiter)
    # pyarrow's default 1 MB blocks: larger blocks parallelise worse on 2 cores
    read_opts = pacsv.ReadOptions(column_names=names, encoding="utf8" if encoding.startswith("utf") else "latin1")
    # quoting only where the data use it: in an export whose rows carry no
    # quotes, a stray '"' (a flipped byte) would swallow the rest of the file
    head = b"\n".join(sample.split(b"\n", 50)[:50])
    quote = '"' if re.search(rb'(?:^|[,\t;])"[^"\n]*"(?:$|[,\t;\r])', head, re.MULTILINE) else False
    parse_opts = pacsv.ParseOptions(delimiter=delimiter, quote_char=quote, invalid_row_handler=on_invalid,
                                    ignore_empty_lines=True, newlines_in_values=False)

    def convert(col_types):
        return pacsv.ConvertOptions(include_columns=include, column_types=col_types, null_values=NULLS,
                                    strings_can_be_null=True, decimal_point=decimal, quoted_strings_can_be_null=True)

    dropped: list[str] = []
    slow_line_of = None
    if not sample.strip():
        raise ParseError(body.path, f"no data rows after the header on line {first_line - 1}")
    # a large undamaged body: polars' faster reader where it provably gives pyarrow's columns
    encoded = frozenset(names[i] for t, (i, _, spec) in mapping.items() if t == "_state" and spec.kind == "str")
    views = frozenset(names[i] for i, _, spec in mapping.values() if spec.kind == "duration")
    counters = frozenset(names[i] for t, (i, _, _) in mapping.items() if t in COUNTERS)
    table = read_fast(body, sample, names, include, types, delimiter, NULLS, encoded, views, counters, prefetch) \
        if quote is False and decimal == "." and line_numbers is None and encoding.startswith("utf") else None
    undecodable: list[BaseException] = []
    try:
        if table is None:
            if prefetch is not None and body.source.size - body.offset >= FAST_MIN_BYTES:
                start_prefetch(prefetch)  # pyarrow's reader also parses without the GIL
            with _rejected_rows_not_utf8(undecodable):
                table = pacsv.read_csv(body.stream(), read_options=read_opts, parse_options=parse_opts,
                                       convert_options=convert(types))
            if undecodable:
                raise _NotUtf8()
    except pa.ArrowInvalid as exc:
        if _is_utf8_error(exc) or undecodable:
            raise _NotUtf8() from None
        if "Empty CSV" in str(exc):
            raise ParseError(body.path, f"no data rows after the header on line {first_line - 1}") from None
        # slow path: everything as text, then find the offending cells
        invalid.clear()
        try:
            with _rejected_rows_not_utf8(undecodable):
                table, dropped, slow_line_of = _read_as_text(body, names, include, types, read_opts, parse_opts,
                                                             convert, first_line, line_numbers, headers, decimal,
                                                             invalid)
            if undecodable:
                raise _NotUtf8()
        except pa.ArrowInvalid as exc2:
            if _is_utf8_error(exc2) or undecodable:
                raise _NotUtf8() from None
            raise ParseError(body.path, f"the data rows cannot be parsed ({exc2})", line=first_line) from None
    if invalid:
        table = _report_invalid(body, invalid, table, names, include, types, delimiter, decimal, first_line,
                                line_numbers, headers, dropped)
    last_dropped = any("last row is cut off" in d for d in dropped)
    if not body.ends_with_newline() and not last_dropped:
        data = body.bytes
        if data.strip() and _last_field_short(data, delimiter):
            lineno = _last_line_number(data, first_line, line_numbers)
            dropped.append(f"line {lineno}: the last line has no line terminator and its last field is shorter "
                           "than in the rows before: it may be cut off mid-row (its values were kept: check them)")
    if slow_line_of is not None:
        return table, dropped, slow_line_of
    return table, dropped, LazyLineMapper(lambda: body.bytes, first_line, list(invalid), line_numbers)


def _last_line_number(data: bytes, first_line: int, line_numbers) -> int:
    k = data.rstrip(b"\r\n").count(b"\n")
    if line_numbers is not None and 0 <= k < len(line_numbers):
        return int(line_numbers[k])
    return first_line + k


def _report_invalid(body: Body, invalid, table, names, include, types, delimiter, decimal, first_line,
                    line_numbers, headers, dropped) -> pa.Table:
    """One warning per row pyarrow rejected, with its file line; a complete
    last row that only lacks the trailing delimiter of the others is kept."""
    data = body.bytes
    stripped = data.rstrip()
    last_text = stripped.rsplit(b"\n", 1)[-1].rstrip(b"\r").decode("latin-1", "replace")
    last_start = stripped.rfind(b"\n") + 1
    cursor = 0
    for number, text in invalid[:MAX_NAMED_ROWS]:
        nf = len(text.split(delimiter))
        is_last = bool(text.strip()) and (last_text.strip() == text.strip() or
                                          last_text.strip().startswith(text.strip()[:40]))
        if is_last:
            lineno = _line_at(data, last_start, first_line, line_numbers)
        else:
            lineno, cursor = locate_line(data, number, text, first_line, line_numbers, cursor)
        where = f"line {lineno}" if lineno else "a line"
        if is_last and nf == len(headers) < len(names):
            # the other rows carry a trailing delimiter; this complete last row does not
            table = _append_row(table, text, delimiter, names, include, types, decimal)
            continue
        if is_last and not text.strip("\x00 \t\r\n"):
            # some exporters (Digatron) end the file with a line of NUL bytes: padding, not a row
            dropped.append(f"{where}: the file ends with a line of NUL bytes (padding, not data): ignored")
        elif is_last:
            dropped.append(f"{where}: last row is cut off ({nf} of {len(names)} fields); dropped "
                           "(file truncated?)")
        else:
            dropped.append(f"{where}: row has {nf} fields, expected {len(names)}; dropped")
    if len(invalid) > MAX_NAMED_ROWS:
        dropped.append(f"... {len(invalid) - MAX_NAMED_ROWS} more rows with a wrong number of fields dropped")
    return table


def _line_at(data: bytes, pos: int, first_line: int, line_numbers) -> int:
    k = data.count(b"\n", 0, pos)
    if line_numbers is not None and 0 <= k < len(line_numbers):
        return int(line_numbers[k])
    return first_line + k


def locate_line(data: bytes, number, text: str, first_line: int, line_numbers, start: int = 0
                ) -> tuple[int | None, int]:
    """File line of a row pyarrow rejected, and where to search on from.

    pyarrow's parallel reader does not know row numbers: the row's text is
    searched as a *whole line* (not as a prefix of a longer row, the cause of
    wrong line numbers for cut-off rows), from *start* on, so that identical
    rows get their own lines."""
    if number:
        lineno = first_line + number - 1
        if line_numbers is not None and 0 <= lineno - first_line < len(line_numbers):
            lineno = int(line_numbers[lineno - first_line])
        return lineno, start
    needle = text.encode("utf-8", "replace")
    if not needle:
        return None, start
    pos = data.find(needle, start)
    while pos >= 0:
        end = pos + len(needle)
        whole = (pos == 0 or data[pos - 1:pos] == b"\n") and (end == len(data) or data[end:end + 1] in (b"\r", b"\n"))
        if whole:
            return _line_at(data, pos, first_line, line_numbers), end
        pos = data.find(needle, pos + 1)
    return None, start


def _append_row(table: pa.Table, text: str, delimiter: str, names: list[str], include: list[str], types: dict,
                decimal: str) -> pa.Table:
    fields = text.rstrip("\r").split(delimiter)
    row = {}
    for name in include:
        k = names.index(name)
        raw = fields[k].strip().strip('"') if k < len(fields) else ""
        if types[name] == pa.float64():
            try:
                val = float(raw.replace(",", ".") if decimal == "," else raw)
            except ValueError:
                val = None
            row[name] = pa.array([val], type=pa.float64())
        else:
            row[name] = pa.array([raw or None], type=pa.string())
    extra = pa.table(row).select(table.column_names).cast(table.schema)
    return pa.concat_tables([table, extra]).combine_chunks()


def _last_field_short(data: bytes, delimiter: str) -> bool:
    """True when the unterminated last line's last field is shorter than the
    same field in every one of the rows before it (a number cut off)."""
    tail = data[-20000:].split(b"\n")
    lines = [ln.rstrip(b"\r") for ln in tail[1:] if ln.strip()]
    if len(lines) < 2:
        return False
    d = delimiter.encode()
    last = lines[-1].split(d)
    prev = [ln.split(d) for ln in lines[-21:-1]]
    prev = [p for p in prev if len(p) == len(last)]
    if not prev:
        return True  # field count differs: reported as a short row already, or cut
    return len(last[-1].strip()) < min(len(p[-1].strip()) for p in prev)


def _read_as_text(body: Body, names, include, types, read_opts, parse_opts, convert, first_line, line_numbers,
                  headers, decimal, invalid):
    """Slow path: every mapped column as text, then the rows whose numbers do
    not parse are found - a repeated header block is skipped, a cut-off last
    row dropped, any other bad cell is an error naming its line and column."""
    import pandas as pd
    data = body.bytes
    text_types = {k: pa.string() for k in types}
    table = pacsv.read_csv(io.BytesIO(data), read_options=read_opts, parse_options=parse_opts,
                           convert_options=convert(text_types))
    n = table.num_rows
    bad_rows = np.zeros(n, dtype=bool)
    header_rows = np.zeros(n, dtype=bool)
    first_bad: tuple[int, str, str] | None = None
    numeric = [k for k, t in types.items() if t == pa.float64()]
    hdr_set = set(h.lower() for h in headers)
    series = {}
    for k in numeric:
        s = pd.Series(table.column(k).to_numpy(zero_copy_only=False), dtype="string").str.strip()
        if decimal == ",":
            s = s.str.replace(",", ".", regex=False)
        num = pd.to_numeric(s, errors="coerce")
        bad = (num.isna() & s.notna() & ~s.isin(NULLS)).to_numpy()
        is_hdr = bad & s.str.lower().isin(hdr_set).fillna(False).to_numpy()
        header_rows |= is_hdr
        bad_rows |= bad & ~is_hdr
        if (bad & ~is_hdr).any() and first_bad is None:
            r = int(np.flatnonzero(bad & ~is_hdr)[0])
            first_bad = (r, k, str(s.iloc[r]))
        series[k] = num.to_numpy("float64", na_value=np.nan)
    skipped = _skipped_lines(data, invalid, first_line)
    line_of = (lambda r: int(line_numbers[r])) if line_numbers is not None else exact_line_mapper(
        data, first_line, skipped)
    dropped = []
    if header_rows.any():
        r = int(np.flatnonzero(header_rows)[0])
        dropped.append(f"line {line_of(r)}: repeated header block ({int(header_rows.sum())} header row(s) inside "
                       "the data); skipped")
    if bad_rows.any():
        r, col, val = first_bad
        only_last = bad_rows.sum() == 1 and bad_rows[-1]
        if only_last:
            dropped.append(f"line {line_of(r)}: last row is cut off (value {val!r} in column '{col}'); "
                           "dropped (file truncated?)")
        else:
            raise ParseError(body.path, f"non-numeric value {val!r} where a number was expected "
                             f"({int(bad_rows.sum())} such rows)", line=line_of(r), column=col.split("__")[0])
    keep = ~(bad_rows | header_rows)
    arrays = {}
    for k in include:
        if k in series:
            arrays[k] = pa.array(series[k][keep])
        else:
            arrays[k] = pa.array(table.column(k).to_numpy(zero_copy_only=False)[keep], type=pa.string())
    kept = np.flatnonzero(keep)
    return pa.table(arrays), dropped, (lambda r: line_of(int(kept[r])))


def _skipped_lines(data: bytes, invalid, first_line: int) -> set[int]:
    out, cursor = set(), 0
    for num, text in invalid:
        line, cursor = locate_line(data, num, text, first_line, None, cursor)
        if line is not None:
            out.add(line)
    return out


class LazyLineMapper:
    """Row index -> file line, exact even where blank lines or dropped rows
    sit above the row.  The body is scanned only when a message needs a line
    number (error and warning paths)."""

    def __init__(self, body_bytes, first_line: int, invalid, line_numbers=None):
        self._body_bytes, self.first_line, self._invalid = body_bytes, first_line, invalid
        self._line_numbers = line_numbers
        self._map = None

    def __call__(self, row: int) -> int:
        if self._line_numbers is not None and not self._invalid and 0 <= row < len(self._line_numbers):
            return int(self._line_numbers[row])
        if self._map is None:
            data = self._body_bytes()
            self._map = exact_line_mapper(data, self.first_line, _skipped_lines(data, self._invalid,
                                                                                 self.first_line))
        return self._map(row)


def exact_line_mapper(data: bytes, first_line: int, skipped: set | None = None):
    """Map a data-row index to its file line, skipping blank lines and rows
    the reader dropped (error path only)."""
    lines = data.split(b"\n")
    skipped = skipped or set()
    nonblank = np.array([k for k, ln in enumerate(lines) if ln.strip() and first_line + k not in skipped])
    return lambda r: int(first_line + nonblank[r]) if r < len(nonblank) else first_line + r


def prefilter(data: bytes, layout: Layout, first_line: int) -> tuple[bytes, np.ndarray, list[int]]:
    """Slow path for hierarchical / fully-quoted exports: keep the matching
    lines (quotes around a whole line removed); returns them, their file line
    numbers and the file line numbers of the lines that are neither data nor
    one of the layout's expected other lines (``Layout.line_skip``)."""
    lines = data.split(b"\n")
    keep = []
    numbers = []
    unexpected: list[int] = []
    pat = re.compile(layout.line_filter.encode()) if layout.line_filter else None
    other = re.compile(layout.line_skip.encode()) if pat is not None and layout.line_skip else None
    for k, ln in enumerate(lines):
        ln = ln.rstrip(b"\r")
        if not ln.strip():
            continue
        if layout.strip_line_quotes and ln.startswith(b'"') and ln.endswith(b'"') and len(ln) > 1:
            ln = ln[1:-1]
        if pat is not None:
            if not pat.match(ln):
                if other is not None and not other.match(ln):
                    unexpected.append(first_line + k)
                continue
            ln = pat.sub(b"", ln, count=1)
        keep.append(ln)
        numbers.append(first_line + k)
    return b"\n".join(keep) + b"\n", np.asarray(numbers, dtype=np.int64), unexpected


__all__ = ["read_body", "field_count", "sniff_decimal", "repair_utf8", "locate_line", "prefilter",
           "LazyLineMapper", "exact_line_mapper", "NULLS"]
