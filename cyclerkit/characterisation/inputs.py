"""Reading the inputs of a characterisation and grouping them into tests.

Each input (a path, ``"file.mat#record"`` / ``(path, record)`` for
multi-record files, or an already-read ``DataFrame`` /
``(DataFrame, RecordMetadata)``) is read with :func:`cyclerkit.read`.  Its
temperature is the mean of the measured cell temperature over the test (first
column present of :data:`cyclerkit.schema.TEMPERATURE_PREFERENCE`), or the
user's.  Inputs within ``group_tolerance_K`` of each other are one test:
concatenated in time (ordered by start time where known; time, step numbers
and charge counters continued), one :class:`.analysis.TestAnalysis` each.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from ..errors import DataError
from ..schema import TEMPERATURE_PREFERENCE, RecordMetadata
from .analysis import TestAnalysis

#: Counters continued across concatenated files of one test.
_COUNTERS = ("charging_capacity_ah", "discharging_capacity_ah", "charging_energy_wh",
             "discharging_energy_wh", "net_capacity_ah")


@dataclass
class InputRecord:
    """One input as read: the record, what the reader learnt, its name and temperature (degC)."""

    df: pd.DataFrame
    meta: RecordMetadata
    name: str
    temperature_C: float
    temperature_source: str
    temperature_column: str | None


def _finite(x) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


def check_arguments(*, capacity_Ah=None, soc0=None, soc_grid=None) -> None:
    """The rules the command line applies to its options, for Python callers:
    *capacity_Ah* > 0, *soc0* a fraction 0-1, *soc_grid* fractions 0-1 (or "measured")."""
    if capacity_Ah is not None and not ((_finite(capacity_Ah) or 0.0) > 0):
        raise DataError(f"capacity_Ah must be a finite number > 0 (Ah), got {capacity_Ah!r}")
    if soc0 is not None and not 0.0 <= (_finite(soc0) if _finite(soc0) is not None else -1.0) <= 1.0:
        raise DataError(f"soc0 must be a SOC fraction 0-1, got {soc0!r}")
    if soc_grid is not None and not (isinstance(soc_grid, str) and soc_grid == "measured"):
        vals = [_finite(g) for g in ([soc_grid] if isinstance(soc_grid, str) else soc_grid)]
        if not vals or any(v is None or not 0.0 <= v <= 1.0 for v in vals):
            raise DataError(f"soc_grid must be 'measured' or SOC fractions 0-1, got {soc_grid!r}")


def as_items(paths: Sequence | str | Path | pd.DataFrame) -> list:
    """The inputs of :func:`characterise` as a list (one path or frame becomes a list of one)."""
    if not isinstance(paths, (str, Path, pd.DataFrame, Iterable)):
        raise DataError(f"inputs: expected a path, a DataFrame or a list of them, got {type(paths).__name__}")
    items = [paths] if isinstance(paths, (str, Path, pd.DataFrame)) else list(paths)
    if not items:
        raise DataError("no input files given")
    return items


def per_input_temperatures(temperatures_C: Sequence[float] | float | None, n_inputs: int) -> list[float] | None:
    """One test temperature (degC) per input from the user's value(s), or None when not given."""
    if temperatures_C is None:
        return None
    try:
        tl = [float(temperatures_C)] * n_inputs if np.isscalar(temperatures_C) else [float(x) for x in temperatures_C]
    except (TypeError, ValueError):
        raise DataError(f"--temperature: expected numbers (degC), got {temperatures_C!r}") from None
    bad = [t for t in tl if not (np.isfinite(t) and -273.15 < t <= 200.0)]
    if bad:
        raise DataError(f"--temperature: {bad[0]} is not a test temperature (finite, -273.15 < T <= 200 degC)")
    if len(tl) == 1 and n_inputs > 1:
        tl = tl * n_inputs
    if len(tl) != n_inputs:
        raise DataError(f"--temperature: got {len(tl)} value(s) for {n_inputs} file(s); "
                        "give one per file or one for all")
    return tl


def temperature_column(df: pd.DataFrame) -> str | None:
    """The preferred temperature column with at least one finite value, or None."""
    for c in TEMPERATURE_PREFERENCE:
        if c in df.columns and np.isfinite(df[c].to_numpy(dtype=float)).any():
            return c
    return None


def read_input(item, tz: str) -> tuple[pd.DataFrame, RecordMetadata, str]:
    """Return (df, meta, name) for one input item."""
    if isinstance(item, pd.DataFrame):
        return item, RecordMetadata(source_path="<DataFrame>", format="dataframe"), "<DataFrame>"
    if isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], pd.DataFrame):
        df, meta = item
        meta = meta if isinstance(meta, RecordMetadata) else RecordMetadata(source_path=str(meta),
                                                                            format="dataframe")
        return df, meta, meta.source_path
    from ..parsers import read as _read
    if isinstance(item, tuple) and len(item) == 2:
        path, record = item
        df, meta = _read(path, tz=tz, record=record)
        return df, meta, f"{path}#{record}"
    path = str(item)
    if "#" in path and not Path(path).exists():
        p, rec = path.split("#", 1)
        df, meta = _read(p, tz=tz, record=rec)
        return df, meta, path
    df, meta = _read(path, tz=tz)
    return df, meta, path


def content_key(df: pd.DataFrame) -> str:
    """Hash of a record's time, current and voltage: equal for the same test read from two files."""
    import hashlib
    h = hashlib.blake2b(digest_size=16)
    for c in ("test_time_second", "current_ampere", "voltage_volt"):
        if c in df.columns:
            h.update(c.encode())
            h.update(np.ascontiguousarray(df[c].to_numpy(dtype=float)).tobytes())
    return h.hexdigest()


def read_inputs(items: list, temperatures_C: list[float] | None, tz: str, flags: list[str], *,
                on_read: Callable[[str], None] | None = None) -> list[InputRecord]:
    """Read every input and find its temperature (degC); *on_read(name)* after each.

    A single input without a temperature column is taken as 25 degC (flagged);
    several such inputs are a :class:`DataError` (their tests could not be told apart).
    """
    recs: list[InputRecord] = []
    seen: dict[str, str] = {}
    for k, it in enumerate(items):
        df, meta, name = read_input(it, tz)
        key = content_key(df)
        label = name if not name.startswith("<") else f"input {k + 1} ({name})"
        if key in seen:  # the same file twice (even under two names) fakes a second temperature: Ea = 0
            raise DataError(f"{seen[key]} and {label} hold the same data (identical time, current and voltage): "
                            "the same test given twice; give each test once")
        seen[key] = label
        col = temperature_column(df)
        if temperatures_C is not None:
            T, src = temperatures_C[k], "given"
        elif col is not None:
            T, src = float(np.nanmean(df[col].to_numpy(dtype=float))), f"mean of {col}"
        else:
            T, src = float("nan"), "unknown"
        recs.append(InputRecord(df, meta, name, T, src, col))
        if on_read is not None:
            on_read(name)
    unknown = [r.name for r in recs if not np.isfinite(r.temperature_C)]
    if unknown:
        if len(recs) == 1:
            recs[0] = dataclasses.replace(recs[0], temperature_C=25.0, temperature_column=None,
                                          temperature_source="assumed (no temperature column; give --temperature)")
            flags.append(f"{Path(recs[0].name).name}: no temperature measured; 25 degC assumed")
        else:
            raise DataError(f"{', '.join(unknown)}: no temperature column; with several files the test "
                            "temperature of each is needed: give --temperature C for each file")
    return recs


def concat_records(frames: list[pd.DataFrame], metas: list[RecordMetadata]
                   ) -> tuple[pd.DataFrame, np.ndarray, list[int]]:
    """Concatenate the records of one test in time order; returns (df, file_index, order)."""
    order = list(range(len(frames)))
    starts = [m.start_time_utc for m in metas]
    if all(s is not None for s in starts):
        order.sort(key=lambda k: starts[k])
    if len(frames) == 1:
        return frames[0], np.zeros(len(frames[0]), dtype=int), order
    parts = []
    t_end = None
    step_off = 0
    counter_off = {c: 0.0 for c in _COUNTERS}
    idx = []
    for k in order:
        d = frames[k].copy()
        t = d["test_time_second"].to_numpy(dtype=float)
        if t_end is not None:
            s_prev, s_this = starts[order[order.index(k) - 1]], starts[k]
            if s_prev is not None and s_this is not None:
                shift = (s_this - starts[order[0]]).total_seconds() - t[0]
                shift = max(shift, t_end - t[0] + 1.0)
            else:
                dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
                shift = t_end - t[0] + dt
            d["test_time_second"] = t + shift
        if "step_count" in d.columns:
            d["step_count"] = d["step_count"].to_numpy() + step_off
            step_off = int(d["step_count"].max())
        for c in _COUNTERS:
            if c in d.columns:
                vals = d[c].to_numpy(dtype=float)
                d[c] = vals + counter_off[c]
                fin = np.isfinite(vals)
                counter_off[c] = float(d[c].to_numpy()[fin][-1]) if fin.any() else counter_off[c]
        t_end = float(d["test_time_second"].to_numpy()[-1])
        parts.append(d)
        idx.append(np.full(len(d), k))
    common = set.intersection(*(set(p.columns) for p in parts))
    cols = [c for c in parts[0].columns if c in common]
    df = pd.concat([p[cols] for p in parts], ignore_index=True)
    return df, np.concatenate(idx), order


def group_tests(recs: list[InputRecord], group_tolerance_K: float) -> list[TestAnalysis]:
    """One test per temperature: inputs within *group_tolerance_K* (K) of a group's mean join it."""
    order = sorted(range(len(recs)), key=lambda k: recs[k].temperature_C)
    groups: list[list[int]] = []
    for k in order:
        if groups and abs(recs[k].temperature_C - np.mean([recs[j].temperature_C for j in groups[-1]])) \
                <= group_tolerance_K:
            groups[-1].append(k)
        else:
            groups.append([k])
    tests: list[TestAnalysis] = []
    for g in groups:
        g.sort()                      # files of one test keep the order given (or their start times)
        frames = [recs[k].df for k in g]
        metas = [recs[k].meta for k in g]
        df, fidx, _ = concat_records(frames, metas)
        col = temperature_column(df)
        if all(recs[k].temperature_source == "given" for k in g):
            T, src = float(np.mean([recs[k].temperature_C for k in g])), "given"
        elif col is not None:
            T, src = float(np.nanmean(df[col].to_numpy(dtype=float))), f"mean of {col}"
        else:
            T, src = float(np.mean([recs[k].temperature_C for k in g])), recs[g[0]].temperature_source
        tests.append(TestAnalysis(temperature_C=T, temperature_source=src, files=[recs[k].name for k in g],
                                  df=df, file_index=np.asarray(g)[np.asarray(fidx, dtype=int)], temperature_column=col,
                                  metadata=metas))
    return tests
