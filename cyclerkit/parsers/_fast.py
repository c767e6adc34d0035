"""The fast path for a large, undamaged body: polars' CSV reader.

polars reads delimited text 1.3-1.5x faster than pyarrow's reader on two
cores, but it is lenient where :mod:`._body` must not be: a row with too
few fields is padded with nulls, a blank line becomes a row of nulls, and a
lone carriage return (which pyarrow, like the cycler software, takes for a
line break) is kept inside a field.  So polars is used only where its
result is provably the one pyarrow's reader gives, and the body is otherwise
read by the safe path:

* no quotes in the data, a ``.`` decimal point, UTF-8 (ASCII) text, the
  body is the file's own bytes (not transcoded or filtered);
* every carriage return in the body ends a line (``\\r\\n``);
* every row has the header's field count: a row with fewer has a null in
  the last column, so a last column without nulls shows that none is short,
  and then the delimiter count (field count x rows) that none is long
  (polars does not refuse a long row when it reads only some columns);
  otherwise the delimiters are counted line by line;
* polars raises on anything it cannot parse (a bad number, a byte that is
  not UTF-8): the safe path then reads the file and reports it;
* the last column is read to prove that no row is short: where it is an
  unmapped text column (Maccor's ``DPt Time``), building its millions of
  strings costs more than polars' faster parse saves, and pyarrow reads.

Step, cycle and record counters are parsed as integers (about twice as fast
as decimals) where the sample shows integers, and stay ``int64``: the record
holds them so (``-0`` and ``0`` alike); a cell that is not an integer makes
polars read them as decimals after all.

Both cores work throughout: the byte scan (delimiters, lone carriage
returns) starts in a thread before polars is imported (an import runs on
one core), polars parses on all of them, and two threads take the columns
out of its frame (joining its chunks is a copy that releases the GIL).

Numbers are parsed to the same doubles as pyarrow's (both round correctly;
``benchmarks/parse_identity.py --fast`` compares the two readers bit for bit
on the real files and on damaged ones).
"""
from __future__ import annotations

import os
import sys
import threading

import numpy as np
import pyarrow as pa

from ._arrow import from_numpy, string_array
from ._source import Body
from ._threads import run_all

#: Bodies smaller than this are read by pyarrow: polars' import (~0.1 s)
#: would cost more than its faster parse saves.  Tests set it to 0.
FAST_MIN_BYTES = 16 << 20

#: Bytes read at a time by the byte-level checks (bounded memory: the
#: file's pages are never mapped into the process).
_BLOCK = 1 << 22


def _float_like(text: str) -> bool:
    if text == "":
        return True
    try:
        float(text)
    except ValueError:
        return False
    return True


def _blocks(path: str, offset: int, end: int | None = None):
    """The file's bytes from *offset* to *end* (the end of the file), a block at a time."""
    with open(path, "rb", buffering=0) as fh:
        fh.seek(offset)
        buf = bytearray(_BLOCK)
        left = None if end is None else end - offset
        while left is None or left > 0:
            n = fh.readinto(buf)
            if not n:
                return
            if left is not None:
                n = min(n, left)
                left -= n
            yield buf if n == _BLOCK else buf[:n]


class _Scan:
    """One pass over the body, run beside polars' parse (numpy and file reads
    release the GIL: on two cores it costs next to nothing): how many
    delimiters it holds, and whether a carriage return stands alone."""

    def __init__(self, path: str, offset: int, delimiter: int):
        self.delimiters = 0
        self.lone_cr = False
        self.error: BaseException | None = None
        self._args = (path, offset, delimiter)

    def run(self) -> None:
        path, offset, delimiter = self._args
        try:
            prev_cr = False
            for block in _blocks(path, offset):
                arr = np.frombuffer(block, dtype=np.uint8)
                self.delimiters += int(np.count_nonzero(arr == delimiter))
                if prev_cr and arr[0] != 10:
                    self.lone_cr = True
                prev_cr = False
                if block.find(b"\r") >= 0:  # memchr: nothing more to do on LF-only files
                    cr = np.flatnonzero(arr == 13)
                    inner = cr[cr + 1 < len(arr)]
                    if inner.size and not (arr[inner + 1] == 10).all():
                        self.lone_cr = True
                    prev_cr = bool(cr.size) and int(cr[-1]) == len(arr) - 1
            if prev_cr:
                self.lone_cr = True
        except BaseException as exc:  # noqa: BLE001 - reported to the reader, which then declines
            self.error = exc


def every_line_has(path: str, offset: int, end: int, delimiter: int, expected: int) -> bool:
    """True when every line of the file between *offset* and *end* holds
    exactly *expected* delimiters (a blank line holds none)."""
    carry = 0  # delimiters of the line that runs on into the next block
    for block in _blocks(path, offset, end):
        arr = np.frombuffer(block, dtype=np.uint8)
        nl = np.flatnonzero(arr == 10)
        dl = np.flatnonzero(arr == delimiter)
        if nl.size:
            before = np.searchsorted(dl, nl)
            per = np.diff(before, prepend=0)
            per[0] += carry
            if (per != expected).any():
                return False
            carry = len(dl) - int(before[-1])
        else:
            carry += len(dl)
    return carry == expected


def _content_end(body: Body) -> tuple[int, int]:
    """``(end, blank)``: where the body's last non-empty line ends, and how
    many empty lines follow it (polars makes null rows of them, pyarrow
    skips them)."""
    size = body.source.size
    tail = body.source.tail(4096, start=body.offset)
    rest = tail[len(tail.rstrip(b"\r\n")):]
    return size - len(rest), max(rest.count(b"\n") - 1, 0)


def _polars():
    """polars, or None where it is not installed.

    polars' allocator (jemalloc) keeps freed memory for ~10 s before giving
    it back to the system: joining the chunks of one column after another
    then holds the whole frame twice.  Unless the user configured it, it is
    told to give memory back at once (read when polars is first imported;
    peak memory of a 2M-row Arbin read 537 -> 376 MiB)."""
    if "polars" not in sys.modules:
        os.environ.setdefault("_RJEM_MALLOC_CONF", "dirty_decay_ms:0,muzzy_decay_ms:0")
    try:
        import polars as pl
    except ImportError:
        return None
    return pl


def _polars_installed() -> bool:
    import importlib.util
    return "polars" in sys.modules or importlib.util.find_spec("polars") is not None


def _dictionary(pl, s, null_words: list[str], max_labels: int = 4096) -> pa.DictionaryArray | None:
    """*s* dictionary-encoded like pyarrow's ``dictionary_encode`` (labels in
    order of first appearance, null words and empty cells null), or None for
    a column of many distinct values."""
    labels = s.unique(maintain_order=True).drop_nulls()
    if len(labels) > max_labels:
        return None
    labels = labels.to_list()
    nulls = [w for w in labels if w in null_words]
    if nulls:
        s = s.set(s.is_in(nulls), None)
        labels = [w for w in labels if w not in nulls]
    codes = s.cast(pl.Enum(labels)).to_physical().cast(pl.Int32).rechunk()
    return dictionary_codes(codes.to_arrow(), labels)


def _quietly(job) -> None:
    """Run *job*, a warm-up whose failure the caller meets again (and reports) when it does the work itself."""
    try:
        job()
    except Exception:  # noqa: BLE001
        pass


def start_prefetch(job) -> None:
    """Run the warm-up *job* (an import) in a thread of its own, while a reader parses without the GIL."""
    threading.Thread(target=_quietly, args=(job,), name="cyclerkit-prefetch", daemon=True).start()


def _int_like(text: str) -> bool:
    return text.isascii() and (text[1:] if text[:1] == "-" else text).isdigit()


def _polars_read(pl, src, pre: bytes, schema: dict, names: list[str], wanted: list[str], delimiter: str):
    """polars' read of the *wanted* columns; raises where polars cannot parse a cell."""
    return pl.read_csv(src.path, has_header=False, skip_lines=pre.count(b"\n"), schema=schema,
                       columns=[names.index(c) for c in wanted], separator=delimiter, quote_char=None,
                       encoding="utf8", raise_if_empty=False)


def read_fast(body: Body, sample: bytes, names: list[str], include: list[str], types: dict, delimiter: str,
              nulls: list[str], encoded: frozenset = frozenset(), views: frozenset = frozenset(),
              counters: frozenset = frozenset(), prefetch=None) -> pa.Table | None:
    """The *include* columns of *body* as pyarrow's reader would give them
    (``float64`` and ``string`` columns named as in *names*), or None where
    polars cannot be shown to give the same (the caller reads the body
    with pyarrow).

    Text columns named in *encoded* (state columns: a handful of distinct
    words) come dictionary-encoded, as ``pyarrow.compute.dictionary_encode``
    would encode them: labels in the order of their first row.  Text
    columns named in *views* (durations, read by
    :func:`~._durations.hms_seconds`) come as polars' own string views.

    Number columns named in *counters* (step, cycle and record counters: the
    record keeps them as integers, so ``-0`` and ``0`` are the same) are
    parsed as integers where the sample shows integers - polars reads
    integers about twice as fast as decimals - and handed on as the same
    ``int64`` values the record makes of them (``float64`` with NaN where a
    cell is empty); a cell that is not an integer makes polars read them as
    decimals after all.

    *prefetch*, a callable, runs in a thread of its own while polars parses
    (the caller's next import: ``pyarrow.parquet`` for ``convert``)."""
    src = body.source
    if (src.in_memory or not body.plain or len(delimiter) != 1 or delimiter in "\r\n\"" or not names
            or src.size - body.offset < FAST_MIN_BYTES):
        return None
    nf = len(names)
    canary = names[-1]
    if canary not in types:
        # the last column shows that no row is short: read as a number where it holds numbers; an
        # unmapped text column (Maccor's DPt Time) would cost polars more strings than its faster parse
        # saves (measured again with the column work on two threads: still slower): pyarrow's reader
        # then reads the body
        first = [ln.rstrip(b"\r").split(delimiter.encode()) for ln in sample.split(b"\n")[:50] if ln.strip()]
        cells = [f[-1].decode("utf-8", "replace") for f in first[:-1] if len(f) == nf]
        if not (cells and all(_float_like(c) for c in cells)):
            return None
    if not _polars_installed():
        return None
    pre = src.read(0, body.offset)
    if body.offset and not pre.endswith(b"\n"):
        return None  # a byte-order mark before the first data row of a header-less file
    # the byte scan starts first: it runs on the second core while polars is imported (~0.2 s on one)
    scan = _Scan(src.path, body.offset, ord(delimiter))
    worker = threading.Thread(target=scan.run, name="cyclerkit-scan", daemon=True)
    worker.start()
    try:
        pl = _polars()
    except BaseException:
        worker.join()
        raise
    if pl is None:
        worker.join()
        return None
    schema = {name: pl.Float64 if types.get(name) == pa.float64() else pl.String for name in names}
    schema[canary] = schema[canary] if canary in types else pl.Float64
    wanted = list(dict.fromkeys(include + [canary]))
    rows = [ln.rstrip(b"\r").split(delimiter.encode()) for ln in sample.split(b"\n")[:50] if ln.strip()][:-1]
    as_int = {name for name in counters if schema.get(name) == pl.Float64 and rows and all(
        len(f) == nf and _int_like(f[names.index(name)].decode("latin-1").strip()) for f in rows)}
    if prefetch is not None:
        start_prefetch(prefetch)
    try:
        # no null_values: matching 13 null words on every field costs polars half its read time.  A
        # number column then fails on a null word (the safe path reads it) except for nan/NaN (NaN
        # either way) and inf/-inf (pyarrow makes them null = NaN: refused below); in text columns
        # the null words are made null afterwards
        try:
            df = _polars_read(pl, src, pre, {**schema, **{c: pl.Int64 for c in as_int}}, names, wanted, delimiter)
        except Exception:  # noqa: BLE001 - a counter cell that is not an integer (or damage): as decimals
            if not as_int:
                raise
            as_int = set()
            df = _polars_read(pl, src, pre, schema, names, wanted, delimiter)
    except Exception:  # noqa: BLE001 - any refusal (a bad number, bad UTF-8): the safe path decides
        return None
    finally:
        worker.join()
    if scan.error is not None or scan.lone_cr or df.width != len(wanted):
        return None
    end, blank = _content_end(body)
    if blank:
        if df.height < blank or df[canary].tail(blank).null_count() != blank:
            return None
        df = df.head(df.height - blank)
    if df.height == 0:
        return None
    # every row has the header's field count: none is short (its last field would be null) and the
    # delimiters add up; or, where last fields are empty, line by line
    if df[canary].null_count() or scan.delimiters != (nf - 1) * df.height:
        if not every_line_has(src.path, body.offset, end, ord(delimiter), nf - 1):
            return None
    words = [w for w in nulls if w]
    longest_word = max(len(w.encode()) for w in words)
    # polars' columns come in many chunks: each is joined into one array by polars as it is taken out
    # (the chunks are freed at once and reused for the next column; numpy then views the joined array):
    # the frame is never held twice.  Two threads take the columns out (polars and numpy release the GIL)
    series = {name: df.get_column(name) for name in include}
    del df

    def take(name: str):
        s = series.pop(name).rechunk()
        if name in as_int:
            # integers without a gap stay integers (the record's type for them); gaps are NaN in float64
            return from_numpy(s.to_numpy() if not s.null_count() else s.cast(pl.Float64).to_numpy())
        if schema[name] == pl.Float64:
            values = s.to_numpy()
            if np.isinf(values).any():
                raise _Decline  # 'inf' is null (NaN) for pyarrow, 'Inf' infinite: polars cannot tell them apart
            return from_numpy(values)
        if name in encoded and (enc := _dictionary(pl, s, words)) is not None:
            return enc
        shortest = s.str.len_bytes().min()
        if shortest is not None and shortest <= longest_word:  # only short cells can be null words
            is_null_word = s.is_in(words)
            if is_null_word.any():
                s = s.set(is_null_word, None)
        # durations stay polars' string views (no copy); other text as pyarrow's reader types it
        return s.to_arrow(compat_level=pl.CompatLevel.newest()) if name in views else s.to_arrow().cast(pa.string())

    halves = [include[0::2], include[1::2]] if len(include) > 1 else [include]
    try:
        taken = run_all([lambda names=names: [(n, take(n)) for n in names] for names in halves])
    except _Decline:
        return None
    cols = dict(pair for half in taken for pair in half)
    return pa.table({name: cols[name] for name in include})


class _Decline(Exception):
    """A column polars cannot be shown to read as pyarrow does: the safe path reads the body."""


def dictionary_codes(indices: pa.Array, labels: list[str]) -> pa.DictionaryArray:
    return pa.DictionaryArray.from_arrays(indices, string_array(labels))


__all__ = ["read_fast", "FAST_MIN_BYTES", "every_line_has"]
