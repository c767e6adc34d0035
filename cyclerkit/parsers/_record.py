"""From source columns (already split into arrays) to the canonical record.

Shared by every reader (delimited text, Excel sheets, MATLAB structs): unit
conversion, durations and timestamps, the sign rule, step counters and the
sanity checks that turn into warnings with line numbers.
"""
from __future__ import annotations

import datetime as _dt
import re
from dataclasses import dataclass
from typing import Callable
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import numpy as np
import pyarrow as pa

from ..errors import ParseError
from ..schema import COLUMNS, RecordMetadata, frame_from_arrays, step_count_from, table_from_arrays
from . import _threads, _units
from ._arrow import dictionary, from_numpy
from ._durations import hms_seconds
from ._layout import Column, Layout
from ._sanity import check_values
from ._sign import Response, apply_sign, encode_text, step_type_from_states

#: Canonical targets whose values are plain numbers converted by quantity.
_NUMERIC_KINDS = {"float", "int"}
#: Canonical counters: the record holds them as int64.
COUNTERS = ("step_id", "cycle_count", "record_index", "step_count")


class LazyText:
    """A text column whose first and last values are known and whose whole
    content is read only when asked for (the wall clock of a large export)."""

    def __init__(self, n_rows: int, first: str | None, last: str | None, loader: Callable[[], pa.Array],
                 path: str | None = None):
        self.n_rows, self.first, self.last, self.path = n_rows, first, last, path
        self._loader = loader
        self._array: pa.Array | None = None

    def __len__(self) -> int:
        return self.n_rows

    def load(self) -> pa.Array:
        if self._array is None:
            self._array = self._loader()
            if len(self._array) != self.n_rows:
                raise ParseError(self.path, "the wall-clock column re-read with a different row count: the file "
                                 "changed while it was read?")
        return self._array


@dataclass
class SourceColumn:
    """One source column ready for conversion."""

    values: np.ndarray  # numeric float64 or object/str
    header: str
    unit: str | None
    spec: Column


def _line_mapper(first_line: int, line_numbers: np.ndarray | None) -> Callable[[int], int]:
    if line_numbers is not None:
        return lambda row: int(line_numbers[row])
    return lambda row: int(first_line + row)


def as_text(values) -> pa.Array:
    """Arrow string array of *values* (Arrow arrays pass through), trimmed of
    whitespace, tabs and quotes; empty cells become null."""
    import pyarrow.compute as pc  # here: its import (~0.1 s) is not needed on the fast paths
    if isinstance(values, pa.ChunkedArray):
        arr = values.combine_chunks()
    elif isinstance(values, pa.Array):
        arr = values
    else:
        arr = pa.array(np.asarray(values, dtype=object), type=pa.string(), from_pandas=True)
    if not pa.types.is_string(arr.type) and not pa.types.is_large_string(arr.type):
        arr = pc.cast(arr, pa.string())
    arr = pc.utf8_trim(arr, characters=" \t\r\"'")
    return pc.if_else(pc.equal(arr, ""), pa.scalar(None, pa.string()), arr)


def parse_duration(values) -> np.ndarray:
    """Seconds from duration strings.

    Accepts ``1d 02:18:47.4``, ``  0d 00:00:5.05000019073486``,
    ``130:57:00`` (hours above 24), ``02:18:47``, ``18:47.5`` and plain
    numbers (taken as seconds).  Unparseable cells become NaN.
    """
    fast = hms_seconds(values)
    if fast is not None and not np.isnan(fast).any():
        return fast  # every cell 'H:MM:SS[.f]': no regex needed
    import pyarrow.compute as pc
    arr = as_text(values)
    arr = pc.replace_substring(arr, ",", ".")
    parts = pc.extract_regex(arr, r"^(?:(?P<d>\d+)\s*d\s*)?(?:(?P<h>\d+):)?(?P<m>\d+):(?P<s>\d+(?:\.\d*)?)$")
    def field(name):
        f = pc.struct_field(parts, name)
        f = pc.if_else(pc.equal(f, ""), pa.scalar(None, pa.string()), f)
        return pc.cast(f, pa.float64()).to_numpy(zero_copy_only=False)
    d, h, m, sec = (field(k) for k in ("d", "h", "m", "s"))
    out = np.nan_to_num(d) * 86400 + np.nan_to_num(h) * 3600 + m * 60 + sec
    plain = np.isnan(m)
    if plain.any():
        import pandas as pd
        num = pd.to_numeric(pd.Series(arr.to_pandas()[plain]), errors="coerce").to_numpy("float64", na_value=np.nan)
        out[plain] = num
    return out


def parse_datetime(values, formats: tuple[str, ...], *, path: str, column: str):
    """Parse wall-clock strings with the first of *formats* that parses the
    first non-empty values; returns naive timestamps (a pandas
    ``DatetimeIndex``) and the format used."""
    import pandas as pd
    arr = as_text(values)
    s = pd.Series(arr.to_pandas(), dtype=object)
    first = s.dropna()
    if first.empty:
        return pd.DatetimeIndex([pd.NaT] * len(s)), ""
    sample = first.iloc[: min(len(first), 50)]
    for fmt in formats:
        try:
            pd.to_datetime(sample, format=fmt)
        except (ValueError, TypeError):
            continue
        return pd.DatetimeIndex(pd.to_datetime(s, format=fmt, errors="coerce")), fmt
    raise ParseError(path, f"timestamp {first.iloc[0]!r} matches none of the formats {list(formats)}",
                     column=column)


def zone(tz: str) -> ZoneInfo:
    try:
        return ZoneInfo(tz)
    except (ZoneInfoNotFoundError, ValueError) as exc:
        raise ParseError(None, f"unknown time zone {tz!r} (use an IANA name such as 'Europe/Berlin' or 'UTC')") from exc


def to_unix(naive, tz: str) -> np.ndarray:
    """Unix seconds from naive wall-clock timestamps (a pandas
    ``DatetimeIndex``) interpreted in *tz*."""
    z = zone(tz)
    try:
        idx = naive.tz_localize(z, ambiguous="raise", nonexistent="shift_forward")
    except Exception:  # pytz/pandas AmbiguousTimeError: a fall-back hour
        try:
            # a monotonic sequence through the repeated hour can be resolved
            idx = naive.tz_localize(z, ambiguous="infer", nonexistent="shift_forward")
        except Exception:
            # isolated stamps in the repeated hour: take the first occurrence (summer time)
            idx = naive.tz_localize(z, ambiguous=np.ones(len(naive), dtype=bool), nonexistent="shift_forward")
    idx = idx.as_unit("ns")
    ns = idx.asi8.astype("float64")
    ns[idx.isna()] = np.nan
    return ns / 1e9


def categorical(values) -> pa.DictionaryArray:
    """Dictionary-encoded trimmed text values (a pandas ``category`` once in a frame)."""
    codes, labels = encode_text(values)
    return dictionary(codes, labels)


def _strptime_ns(value: str, formats: tuple[str, ...]) -> tuple[int, str] | None:
    """``(naive nanoseconds since the epoch, format)`` of the first format that
    parses *value* with the standard library, else None (the caller then
    asks pandas, whose rules are the reference)."""
    for fmt in formats:
        try:
            d = _dt.datetime.strptime(value, fmt)
        except ValueError:
            continue
        days = (d.date() - _dt.date(1970, 1, 1)).days
        return ((days * 86400 + d.hour * 3600 + d.minute * 60 + d.second) * 10**9 + d.microsecond * 1000), fmt
    return None


def _two_stamps_unix(v0: str, v1: str, formats: tuple[str, ...], tz: str) -> tuple[np.ndarray, str] | None:
    """Unix seconds of two wall-clock stamps without pandas, exactly as
    :func:`to_unix` computes them, or None where the standard library cannot
    say it the same way (unparsed, or a stamp in a DST gap or fold)."""
    first = _strptime_ns(v0, formats)
    if first is None:
        return None
    last = _strptime_ns(v1, (first[1],))
    if last is None:
        return None
    z = zone(tz)
    out = []
    for ns in (first[0], last[0]):
        if tz != "UTC":
            naive = _dt.datetime(1970, 1, 1) + _dt.timedelta(microseconds=ns // 1000)
            off0 = naive.replace(tzinfo=z, fold=0).utcoffset()
            off1 = naive.replace(tzinfo=z, fold=1).utcoffset()
            if off0 != off1:
                return None  # ambiguous or nonexistent local time: pandas' rules decide
            ns -= int(off0.total_seconds()) * 10**9
        out.append(np.float64(ns) / 1e9)
    return np.array(out), first[1]


def build_record(cols: dict[str, SourceColumn], layout: Layout, meta: RecordMetadata, *,
                 tz: str = "UTC", first_line: int = 1, line_numbers: np.ndarray | None = None,
                 date_hint: _dt.date | None = None, line_of: Callable[[int], int] | None = None,
                 sign: str | None = None, as_table: bool = False, consume: bool = False):
    """Convert mapped source columns to the canonical DataFrame (a pyarrow
    Table with *as_table*, for writers that need no pandas).

    Parameters
    ----------
    cols
        Canonical target -> :class:`SourceColumn`.
    layout
        Layout that produced the mapping (sign rule, datetime formats).
    meta
        Metadata to complete (units, conversions, warnings).
    tz
        IANA zone of naive wall-clock timestamps.
    first_line, line_numbers
        1-based file line of the first data row, or of every row, for
        messages.
    date_hint
        Date of the test from the preamble, for time-only timestamps.
    sign
        ``"charge-positive"`` / ``"discharge-positive"``: the user's statement
        of how the source signs its current (overrides every rule).
    consume
        Release each number and duration column of *cols* once it is
        converted (``values`` set to None): a large export is then not held
        twice.
    """
    path = meta.source_path
    line_of = line_of or _line_mapper(first_line, line_numbers)
    out: dict[str, object] = {}

    missing = [t for t in ("voltage_volt", "current_ampere") if t not in cols]
    if "test_time_second" not in cols and "_datetime" not in cols and "unix_time_second" not in cols:
        missing.insert(0, "test_time_second")
    if missing:
        wanted = []
        for t in missing:
            words = t.split("_")[0] if t != "test_time_second" else "test time"
            has = any(c.target == t for c in layout.columns)
            wanted.append(f"{words} (a column like {layout.labels_for(t)})" if has else words)
        raise ParseError(path, f"missing required column(s) for format '{layout.name}': " + ", ".join(wanted))

    # numbers with units ------------------------------------------------------
    unlabelled: set[str] = set()
    for target, sc in cols.items():
        if target.startswith("_") or sc.spec.kind not in _NUMERIC_KINDS:
            continue
        q = sc.spec.quantity
        # a counter read as integers (the fast path) stays integer: its int64 copy below is then not needed
        keep_int = (q is None and target in COUNTERS and isinstance(sc.values, np.ndarray)
                    and sc.values.dtype.kind == "i")
        v = sc.values if keep_int else np.asarray(sc.values, dtype="float64")
        if q == "temperature":
            unit = sc.unit or sc.spec.unit or "degC"
            conv = _units.to_celsius(v, unit)
            if conv is None:
                meta.warn(f"unknown temperature unit {unit!r} in column '{sc.header}': taken as degC")
                conv = v
            v = conv
            meta.units[target] = unit
        elif q is not None:
            unit = sc.unit or sc.spec.unit
            if sc.unit is None or sc.unit.strip().lower() == sc.header.strip().lower():
                unlabelled.add(target)  # no unit, or the header is a bare unit word ('Volts')
            if unit is None:
                unit = _units.CANONICAL_UNIT[q]
                meta.conversions.append(f"'{sc.header}': no unit in header, {unit} assumed")
            elif sc.unit is None:
                meta.conversions.append(f"'{sc.header}': no unit in header, {unit} assumed for this layout")
            f = _units.factor(q, unit)
            if f is None:
                raise ParseError(path, f"unknown {q} unit {unit!r} (expected one of "
                                 f"{sorted(_units.FACTORS[q])[:8]}...)", column=sc.header)
            if f != 1.0:
                v = v * f
                meta.conversions.append(f"'{sc.header}' {unit} -> {_units.CANONICAL_UNIT[q]}")
            meta.units[target] = unit
        out[target] = v
        meta.column_map[target] = sc.header
        if consume:
            sc.values = None  # the source array is released as soon as it is converted

    # the voltage response (sign evidence) is counted in a worker thread while the rest is built
    response = None
    if "voltage_volt" in out and "current_ampere" in out:
        out["voltage_volt"] = np.asarray(out["voltage_volt"], dtype="float64")
        out["current_ampere"] = np.asarray(out["current_ampere"], dtype="float64")
        response = Response.early(out["voltage_volt"], out["current_ampere"],
                                  cols["_state"].values if "_state" in cols else None, layout, sign)

    # durations ------------------------------------------------------------------
    durations = [t for t, sc in cols.items() if sc.spec.kind == "duration"]
    if len(durations) > 1 and min(len(cols[t].values) for t in durations) >= _threads.THREAD_MIN_ROWS:
        # Neware's step and total time: parsed side by side
        jobs = [lambda sc=cols[t]: parse_duration(sc.values) for t in durations]
        parsed = dict(zip(durations, _threads.run_all(jobs)))
    else:
        parsed = {}
    for target, sc in cols.items():
        if sc.spec.kind == "duration":
            out[target] = parsed.pop(target) if target in parsed else parse_duration(sc.values)
            if consume:
                sc.values = None
            meta.column_map[target] = sc.header
            meta.units[target] = "duration string"
            meta.conversions.append(f"'{sc.header}' duration strings -> s")
        elif sc.spec.kind == "epoch" and target != "_datetime":
            out[target] = np.asarray(sc.values, dtype="float64")
            meta.column_map[target] = sc.header

    # timestamps -----------------------------------------------------------------
    unix = None
    if "unix_time_second" in out:
        unix = np.asarray(out["unix_time_second"], dtype="float64")
    if "_datetime" in cols:
        sc = cols["_datetime"]
        meta.column_map["unix_time_second"] = sc.header
        if sc.spec.kind == "epoch":
            unix = np.asarray(sc.values, dtype="float64")
        elif sc.spec.kind == "excel":
            import pandas as pd
            days = np.asarray(sc.values, dtype="float64")
            naive = pd.DatetimeIndex(pd.Timestamp("1899-12-30") + pd.to_timedelta(days, unit="D"))
            unix = to_unix(naive.round("ms"), tz)
            meta.conversions.append(f"'{sc.header}' Excel serial days, wall clock in {tz} -> Unix s")
            meta.timezone = tz
        else:
            unix = _datetime_to_unix(sc, layout, meta, tz, out.get("test_time_second"), date_hint, line_of)
    if unix is not None:
        out["unix_time_second"] = unix
    scale = meta.extra.pop("time_scale", None)
    if scale:
        out["test_time_second"] = out["test_time_second"] * scale
    if scale and "step_time_second" in out and meta.units.get("step_time_second") in ("duration string", None):
        out["step_time_second"] = out["step_time_second"] * scale
        meta.conversions.append(f"'{meta.column_map.get('step_time_second')}' scaled like the test time")
    if "test_time_second" not in out:
        if unix is None:
            raise ParseError(path, "no test time and no timestamp column")
        out["test_time_second"] = unix - unix[np.isfinite(unix)][0] if np.isfinite(unix).any() else unix
        meta.conversions.append("test_time_second derived from timestamps")
    if unix is not None and np.isfinite(unix).any() and meta.start_time_utc is None:
        t0 = unix[np.isfinite(unix)][0] - (out["test_time_second"][0] if np.isfinite(out["test_time_second"][0]) else 0)
        meta.start_time_utc = _dt.datetime.fromtimestamp(float(t0), tz=_dt.timezone.utc)

    # current sign ---------------------------------------------------------------
    states = None
    state_header = None
    if "_state" in cols:
        states = cols["_state"].values
        state_header = cols["_state"].header
    cur_sc = cols["current_ampere"]
    out["current_ampere"] = apply_sign(np.asarray(out["current_ampere"], dtype="float64"), states, layout,
                                       meta, cur_sc.header, state_header, override=sign,
                                       voltage=np.asarray(out["voltage_volt"], dtype="float64"), response=response)
    code = meta.extra.pop("_state_code", None)
    if code is not None and "step_type" not in cols:
        out["step_type"] = step_type_from_states(code)
    for target, sc in cols.items():
        if sc.spec.kind == "str" and not target.startswith("_"):
            out[target] = categorical(sc.values)
            meta.column_map[target] = sc.header

    arrays = {k: v for k, v in out.items() if not k.startswith("_")}
    out.clear()  # a counter's float array is freed once its integer copy is made
    for c in COUNTERS:
        if c in arrays:
            if isinstance(arrays[c], np.ndarray) and arrays[c].dtype.kind == "i":
                arrays[c] = arrays[c].astype("int64", copy=False)
                continue
            v = np.asarray(arrays[c], dtype="float64")
            if len(v) and np.isnan(v).all():
                # an empty counter column is not a column of zeros
                meta.warn(f"column '{meta.column_map.get(c, c)}' is empty in every row: no {c} in the record")
                del arrays[c]
                meta.column_map.pop(c, None)
                continue
            if np.isnan(v).any():
                v = _fill_gaps(v)
            arrays[c] = v.astype("int64")
    if "step_count" in arrays:
        # a vendor running step counter (Neware 'Step Number'): renumber from 1
        # on its changes, so two executions of one program step stay apart
        arrays["step_count"] = step_count_from(arrays["step_count"])
    else:
        key = arrays.get("step_id")
        if key is None and "step_type" in arrays:
            st = arrays["step_type"]
            key = st.indices.fill_null(-1).to_numpy() if isinstance(st, pa.DictionaryArray) else np.asarray(st.codes)
        if key is not None:
            arrays["step_count"] = step_count_from(np.asarray(key))
    check_values(arrays, meta, line_of, unlabelled)
    if response is not None:
        response.finish()
    return table_from_arrays(_as_arrow(arrays)) if as_table else frame_from_arrays(arrays)


def _as_arrow(arrays: dict) -> dict:
    """Numeric numpy columns as Arrow arrays (no copy) in their canonical
    dtype: what :func:`~cyclerkit.schema.table_from_arrays` would make of
    them, without ``pa.array``, which imports pandas."""
    out = {}
    for name, v in arrays.items():
        if isinstance(v, np.ndarray) and v.dtype.kind in "fiub":
            want = COLUMNS.get(name)
            if want in ("float64", "int64") and v.dtype != want:
                v = v.astype(want)
            v = from_numpy(v)
        out[name] = v
    return out


def _fill_gaps(v: np.ndarray) -> np.ndarray:
    """NaN counter values filled from the row before (after, at the start; 0 if all NaN)."""
    ok = ~np.isnan(v)
    if not ok.any():
        return np.zeros_like(v)
    idx = np.where(ok, np.arange(len(v)), -1)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.flatnonzero(ok)[0])
    idx[idx < 0] = first
    return v[idx]


def _datetime_to_unix(sc: SourceColumn, layout: Layout, meta: RecordMetadata, tz: str,
                      test_time: np.ndarray | None, date_hint: _dt.date | None,
                      line_of: Callable[[int], int]) -> np.ndarray:
    """Unix seconds from a wall-clock column.

    Where a test-time column exists, only the first and last timestamps are
    parsed and the rest derived from the test time (wall-clock columns are
    often logged at coarser resolution); the full column is parsed only when
    the two disagree.
    """
    path = meta.source_path
    formats = layout.datetime_formats or ("%Y-%m-%d %H:%M:%S", "%Y-%m-%dT%H:%M:%S")
    meta.timezone = tz
    lazy = sc.values if isinstance(sc.values, LazyText) else None
    if lazy is not None and (lazy.first is None or lazy.last is None or test_time is None):
        sc = SourceColumn(lazy.load(), sc.header, sc.unit, sc.spec)
        lazy = None
    if lazy is not None:
        n = len(lazy)
        ends = {0: lazy.first, n - 1: lazy.last}
        idx = np.array([0, n - 1])
        raw = None

        def value(k: int) -> str:
            return ends[k]
    else:
        raw = sc.values.combine_chunks() if isinstance(sc.values, pa.ChunkedArray) else sc.values
        if not isinstance(raw, pa.Array):
            raw = pa.array(np.asarray(raw, dtype=object), type=pa.string(), from_pandas=True)
        n = len(raw)
        valid_mask = raw.is_valid().to_numpy(zero_copy_only=False)
        if not valid_mask.any():
            return np.full(n, np.nan)
        idx = np.flatnonzero(valid_mask)

        def value(k: int) -> str:
            return str(raw[k].as_py()).strip(" \t\r\"'")
    first_val = value(int(idx[0]))
    time_only = bool(re.fullmatch(r"\d{1,2}:\d{2}:\d{2}(?:\.\d+)?(?:\s*[AP]M)?", first_val, re.I))
    if time_only:
        if date_hint is None:
            meta.warn(f"column '{sc.header}' holds times without a date and the preamble has no test date: "
                      "no Unix time")
            return np.full(n, np.nan)
        prefix = date_hint.strftime("%m/%d/%Y ")
        value_plain = value
        value = lambda k: prefix + value_plain(k)  # noqa: E731
        formats = ("%m/%d/%Y %H:%M:%S", "%m/%d/%Y %H:%M:%S.%f", "%m/%d/%Y %I:%M:%S %p")
        meta.conversions.append(f"'{sc.header}' holds times only: date {date_hint.isoformat()} taken from the preamble")
    if test_time is not None and np.isfinite(test_time).any():
        i0, i1 = int(idx[0]), int(idx[-1])
        quick = _two_stamps_unix(value(i0), value(i1), formats, tz)
        if quick is not None:
            u, fmt = quick
        else:
            import pandas as pd
            first, fmt = parse_datetime(np.array([value(i0)], dtype=object), formats, path=path, column=sc.header)
            last = pd.to_datetime(pd.Series([value(i1)]), format=fmt, errors="coerce")
            if last.isna().any():
                raise ParseError(path, f"timestamp {value(i1)!r} does not match the format {fmt!r} of the first "
                                 f"timestamp {value(i0)!r}", line=line_of(i1), column=sc.header)
            u = to_unix(pd.DatetimeIndex([first[0], last.iloc[0]]), tz)
        t0 = u[0] - test_time[i0]
        drift = (u[1] - u[0]) - (test_time[i1] - test_time[i0])
        span = abs(test_time[i1] - test_time[i0])
        if time_only and drift < -43200:  # midnight roll-over of a time-only column
            drift += 86400 * np.ceil(-drift / 86400)
        if np.isfinite(drift) and abs(drift) <= 2.0 + 1e-4 * span:
            meta.conversions.append(f"unix_time_second = first '{sc.header}' ({fmt}, {tz}) + test time")
            return t0 + test_time
        wall = u[1] - u[0]
        for scale, unit in ((60.0, "minutes"), (3600.0, "hours"), (1e-3, "milliseconds")):
            # only a long, consistent wall-clock span is evidence of a unit
            if span > 0 and wall >= 60.0 and abs(wall - scale * span) <= 2.0 + 0.01 * wall:
                # the "seconds" column holds another unit: the wall clock says which
                meta.extra["time_scale"] = scale
                hdr = meta.column_map.get("test_time_second", "test time")
                meta.warn(f"column '{hdr}' holds {unit}, not seconds (wall clock '{sc.header}' spans "
                          f"{wall:.0f} s over {span:g} units); converted")
                meta.conversions.append(f"'{hdr}' {unit} -> s (unit inferred from the wall clock)")
                meta.conversions.append(f"unix_time_second = first '{sc.header}' ({fmt}, {tz}) + test time")
                return u[0] + (test_time - test_time[i0]) * scale
        meta.warn(f"wall clock '{sc.header}' and test time disagree by {drift:.1f} s over the test "
                  f"({'the test was paused or suspended' if drift > 0 else 'the test clock ran ahead'}?): "
                  "unix_time_second taken from every timestamp")
    if raw is None:  # lazily read clock: the whole column is needed after all
        raw = lazy.load()
        valid_mask = raw.is_valid().to_numpy(zero_copy_only=False)
    import pyarrow.compute as pc
    arr = pc.binary_join_element_wise(prefix, as_text(raw), "") if time_only else as_text(raw)
    naive, fmt = parse_datetime(arr, formats, path=path, column=sc.header)
    if time_only:
        import pandas as pd
        # a time-only column rolls over at midnight: add a day at every backwards jump
        ns = naive.as_unit("ns").asi8.astype("float64")
        jumps = np.r_[0, np.diff(ns)] < -12 * 3600e9
        naive = pd.DatetimeIndex(naive + pd.to_timedelta(np.cumsum(jumps), unit="D"))
    bad = naive.isna() & valid_mask
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        meta.warn(f"{int(bad.sum())} timestamps in '{sc.header}' could not be parsed with {fmt!r} "
                  f"(first at line {line_of(k)}: {arr[k].as_py()!r})")
    meta.conversions.append(f"'{sc.header}' parsed with {fmt!r} as wall clock in {tz} -> Unix s")
    return to_unix(naive, tz)
