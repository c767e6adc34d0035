"""Sanity of a record: fix what is certain, warn about what is implausible,
with the first line and the count, never reorder rows.

* a voltage column without a stated unit whose values are millivolts is
  converted (with a warning); a unit stated in the header is believed;
* absurd values (beyond +-2 kV, +-100 kA) are set to NaN with a warning;
* implausible but possible values are kept and warned about: voltages outside
  0-10 V (a module or pack file, or a wrong unit), currents beyond 10 kA, a
  test longer than 10 years, sampling gaps longer than a day, test time
  going backwards or repeating.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from ..schema import RecordMetadata

#: Values beyond these are not measurements: set to NaN.
ABSURD = {"voltage_volt": (2000.0, "V"), "current_ampere": (1e5, "A")}
#: A cell's voltage window; outside it a warning (modules and packs are fine).
CELL_VOLTAGE_V = (-0.05, 10.0)
PLAUSIBLE_CURRENT_A = 1e4
MAX_TEST_S = 10 * 365.25 * 86400
MAX_GAP_S = 86400.0


def median(x: np.ndarray, overwrite: bool = False) -> float:
    """``np.median`` of a 1-D float array, the same value, without the import
    of ``numpy.ma`` (~35 ms of a conversion's run) that ``np.median`` makes to
    check for NaN: NaN sorts last, so the partition's last element shows it.
    With *overwrite*, *x* (a temporary) is partitioned in place: no copy."""
    x = np.asarray(x, dtype="float64")
    n = len(x)
    if n == 0:
        return float(np.median(x))
    half = n // 2
    kth = [half - 1, half, n - 1] if n % 2 == 0 else [half, n - 1]
    if overwrite:
        x.partition(kth)
        part = x
    else:
        part = np.partition(x, kth)
    if np.isnan(part[-1]):
        return float("nan")
    # np.median takes the mean of the middle pair (or element): a sum from 0.0 (so -0.0 becomes 0.0), halved
    zero = np.float64(0.0)
    return float((zero + part[half - 1] + part[half]) / 2.0) if n % 2 == 0 else float(zero + part[half])


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def check_values(arrays: dict, meta: RecordMetadata, line_of: Callable[[int], int],
                 unlabelled: set[str] | frozenset = frozenset()) -> None:
    """Check and fix the column arrays of a record in place.

    Parameters
    ----------
    arrays
        Canonical column -> array (modified in place).
    meta
        Receives warnings and conversions.
    line_of
        Row index -> file line, for messages.
    unlabelled
        Targets whose source header states no unit (the unit was assumed).
    """
    v = np.asarray(arrays["voltage_volt"], dtype="float64")
    if not len(v):
        return
    hdr_v = meta.column_map.get("voltage_volt", "voltage")
    finite = np.isfinite(v)
    if finite.any():
        med = median(np.abs(v[finite][:: max(1, finite.sum() // 100_000)]))
        if med > 100.0 and "voltage_volt" in unlabelled:
            arrays["voltage_volt"] = v / 1000.0
            meta.conversions.append(f"'{hdr_v}' has no unit in its header and holds millivolts: divided by 1000")
            meta.warn(f"column '{hdr_v}' states no unit and its values look like millivolts (median {med:.0f}): "
                      "divided by 1000 (if they are volts of a module or pack, read with --map voltage='"
                      f"{hdr_v}:V')")
    for col, (limit, unit) in ABSURD.items():
        x = np.asarray(arrays[col], dtype="float64")
        with np.errstate(invalid="ignore"):
            bad = ~(np.abs(x) <= limit)
        if bad.any():
            k = _first(bad)
            nan_count = int((~np.isfinite(x)).sum())
            absurd = int(bad.sum()) - nan_count
            what = []
            if nan_count:
                what.append(f"{nan_count} missing/NaN")
            if absurd:
                what.append(f"{absurd} beyond +-{limit:g} {unit}")
            meta.warn(f"column '{meta.column_map.get(col, col)}': {' and '.join(what)} values "
                      f"(first at line {line_of(k)}: {float(x[k])!r}); set to NaN")
            x = x.copy()
            x[bad] = np.nan
            arrays[col] = x
    _plausible(arrays, meta, line_of)
    _time_order(arrays, meta, line_of)


def _plausible(arrays: dict, meta: RecordMetadata, line_of) -> None:
    v = np.asarray(arrays["voltage_volt"], dtype="float64")
    with np.errstate(invalid="ignore"):
        out = (v < CELL_VOLTAGE_V[0]) | (v > CELL_VOLTAGE_V[1])
    if out.any():
        k = _first(out)
        hdr = meta.column_map.get("voltage_volt", "voltage")
        meta.warn(f"column '{hdr}': {int(out.sum())} voltages outside 0-10 V (first at line {line_of(k)}: "
                  f"{float(v[k]):g} V; range {np.nanmin(v):g} .. {np.nanmax(v):g} V): kept - a module or pack, "
                  "or a wrong unit?")
        meta.extra["voltage_outside_cell_window"] = int(out.sum())
    i = np.asarray(arrays["current_ampere"], dtype="float64")
    with np.errstate(invalid="ignore"):
        big = np.abs(i) > PLAUSIBLE_CURRENT_A
    if big.any():
        k = _first(big)
        meta.warn(f"column '{meta.column_map.get('current_ampere', 'current')}': {int(big.sum())} currents beyond "
                  f"10 kA (first at line {line_of(k)}: {float(i[k]):g} A): kept - check the unit")


def _time_order(arrays: dict, meta: RecordMetadata, line_of) -> None:
    hdr = meta.column_map.get("test_time_second", "test time")
    t_all = np.asarray(arrays["test_time_second"], dtype="float64")
    nan_t = ~np.isfinite(t_all)
    rows = None  # row of each kept time: all of them unless some are NaN (no index array, no copy then)
    t = t_all
    if nan_t.any():
        k = _first(nan_t)
        meta.warn(f"column '{hdr}': {int(nan_t.sum())} missing/NaN test times (first at line {line_of(k)}); kept "
                  "as NaN, time-order checks skip them")
        rows = np.flatnonzero(~nan_t)
        t = t_all[rows]
    del nan_t

    def row(k: int) -> int:
        return int(k) if rows is None else int(rows[k])
    if len(t) < 2:
        return
    span = float(t.max() - t.min())
    if span > MAX_TEST_S:
        k = row(int(np.argmax(t)))
        meta.warn(f"column '{hdr}': the test spans {span / (365.25 * 86400):.1f} years (largest time at line "
                  f"{line_of(k)}: {float(t_all[k]):g} s): implausible - a wrong time unit?")
    dt = np.diff(t)
    back = np.flatnonzero(dt < 0)
    same = np.flatnonzero(dt == 0)
    gaps = np.flatnonzero(dt > MAX_GAP_S)
    if back.size:
        k = row(back[0] + 1)
        meta.warn(f"test time goes backwards {back.size} times (first at line {line_of(k)}: "
                  f"{t[back[0]]:g} s -> {t[back[0] + 1]:g} s); rows kept in file order")
    if same.size:
        meta.warn(f"test time repeats on {same.size} rows (first at line {line_of(row(same[0] + 1))}); "
                  "rows kept in file order")
    if gaps.size:
        k = row(gaps[0] + 1)
        meta.warn(f"{gaps.size} sampling gap(s) longer than a day (first at line {line_of(k)}: "
                  f"{float(dt[gaps[0]]) / 86400:.1f} days without data)")


__all__ = ["check_values"]
