"""Per-cycle summary of one record: capacity, energy, efficiencies, mean
voltages, duration, temperature and capacity retention per cycle.

>>> from cyclerkit import read, cycles                  # doctest: +SKIP
>>> df, meta = read("cell_A1.res")                      # doctest: +SKIP
>>> cycles(df)[["cycle", "discharge_capacity_Ah", "capacity_retention"]]   # doctest: +SKIP

What a cycle is
---------------
``by="vendor"`` keeps the cycler's own counter (``cycle_count``; BDF:
converters must not renumber).  ``by="steps"`` starts a new cycle wherever
the program loops back (the vendor step number ``step_id`` decreases, as
PyProBE does) or the vendor counter changes.  ``by="current"`` (for records
without step numbers) starts one at every charge that follows a discharge.
``by="auto"`` (default) takes the vendor counter unless the program loops
back more than twice as often as the counter advances: Maccor increments
``Cyc#`` only at an *Adv Cycle* step, so a looping procedure can run 30
charge/discharge loops in one vendor cycle (cycler_formats.md §4,
``maccor/xTESLADIAG_000019_CH70.070``).

Where the charge comes from
---------------------------
The cycler's own counters integrate at its internal sampling rate, so they
are preferred to integrating the logged current: cumulative charge /
discharge counters (``charging_capacity_ah``, ``schedule_*``,
``step_charging_*``), then the unsigned per-step counter
(``step_cumulative_capacity_ah``: Maccor ``Amp-hr``, Neware ``Capacity``,
split into charge and discharge by the sign of the current), and only
without any counter the trapezoidal integral of the current (and of
current x voltage for energy).  Counters may restart (per step, per
cycle): only their increases are summed, a drop towards zero is a restart
(PyProBE's ``CapacityFromChDchMap`` idea), a small drop is noise.  The
sources used are in ``result.attrs``.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import DataError
from ..schema import TEMPERATURE_PREFERENCE

#: Columns of the table returned by :func:`cycles` (units in the names).
CYCLE_COLUMNS = (
    "cycle", "start_s", "duration_s", "n_rows",
    "charge_capacity_Ah", "discharge_capacity_Ah", "charge_energy_Wh", "discharge_energy_Wh",
    "coulombic_efficiency", "energy_efficiency", "mean_charge_voltage_V", "mean_discharge_voltage_V",
    "min_voltage_V", "max_voltage_V", "charge_time_s", "discharge_time_s", "max_temperature_C",
    "capacity_retention",
)

_CAPACITY_PAIRS = (("charging_capacity_ah", "discharging_capacity_ah"),
                   ("schedule_charging_capacity_ah", "schedule_discharging_capacity_ah"),
                   ("step_charging_capacity_ah", "step_discharging_capacity_ah"))
_ENERGY_PAIRS = (("charging_energy_wh", "discharging_energy_wh"),
                 ("schedule_charging_energy_wh", "schedule_discharging_energy_wh"))

#: Below this fraction of the largest |current| of the record a sample counts as rest
#: (for the charge / discharge times and the integrated fallback): cycler current
#: channels read a few tenths of a per mille of full scale at open circuit.
REST_FRACTION = 2e-3


def counter_increments(x: np.ndarray) -> np.ndarray:
    """Per-row increase of a cycler counter that may restart.

    Row 0 gets 0.  A rise counts in full; a drop to below the size of the drop
    is a restart (the counter went to zero and re-accumulated the new value);
    a smaller drop is read-out noise and counts as 0.  NaN (e.g. Maccor
    ``N/A``) carries the last valid value.

    Parameters
    ----------
    x : ndarray
        Counter values (Ah or Wh), one per row.

    Returns
    -------
    ndarray
        Increment per row, same unit, >= 0.
    """
    x = np.asarray(x, dtype="float64")
    if x.size == 0:
        return x.copy()
    if np.isnan(x).any():
        x = pd.Series(x).ffill().fillna(0.0).to_numpy()
    d = np.empty_like(x)
    d[0] = 0.0
    d[1:] = np.diff(x)
    drop = d < 0
    restart = drop & (np.abs(x) < -d)
    d[drop] = 0.0
    d[restart] = np.maximum(x[restart], 0.0)
    return d


def _trapezoid_parts(t: np.ndarray, y: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-row positive and negative parts of the trapezoidal integral of *y* dt / *scale*."""
    inc = np.zeros_like(y)
    if y.size > 1:
        inc[1:] = 0.5 * (y[1:] + y[:-1]) * np.diff(t) / scale
    return np.where(inc > 0, inc, 0.0), np.where(inc < 0, -inc, 0.0)


def _row_direction(i: np.ndarray, eps_A: float) -> np.ndarray:
    """+1 charge, -1 discharge, 0 rest per row; a rest sample that closes an
    active interval (current cut at a step end) takes the previous row's sign."""
    s = np.where(i > eps_A, 1, np.where(i < -eps_A, -1, 0))
    if s.size > 1:
        prev = np.r_[0, s[:-1]]
        s = np.where(s == 0, prev, s)
    return s


def _split_unsigned(inc: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.where(direction > 0, inc, 0.0), np.where(direction < 0, inc, 0.0)


def _usable(df: pd.DataFrame, col: str) -> bool:
    return col in df and np.isfinite(df[col].to_numpy(dtype="float64")).mean() > 0.5


def charge_increments(df: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, str]:
    """Per-row charge (Ah) into and out of the cell, and the source used."""
    t = df["test_time_second"].to_numpy(dtype="float64")
    i = df["current_ampere"].to_numpy(dtype="float64")
    for chg, dch in _CAPACITY_PAIRS:
        if _usable(df, chg) and _usable(df, dch):
            return counter_increments(df[chg].to_numpy()), counter_increments(df[dch].to_numpy()), chg
    eps = REST_FRACTION * float(np.nanmax(np.abs(i))) if i.size else 0.0
    if _usable(df, "step_cumulative_capacity_ah"):
        inc = counter_increments(df["step_cumulative_capacity_ah"].to_numpy())
        return (*_split_unsigned(inc, _row_direction(i, eps)), "step_cumulative_capacity_ah")
    qc, qd = _trapezoid_parts(t, np.where(np.abs(i) > eps, i, 0.0), 3600.0)
    return qc, qd, "integrated current"


def energy_increments(df: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, str]:
    """Per-row energy (Wh) into and out of the cell, and the source used."""
    t = df["test_time_second"].to_numpy(dtype="float64")
    i = df["current_ampere"].to_numpy(dtype="float64")
    v = df["voltage_volt"].to_numpy(dtype="float64")
    for chg, dch in _ENERGY_PAIRS:
        if _usable(df, chg) and _usable(df, dch):
            return counter_increments(df[chg].to_numpy()), counter_increments(df[dch].to_numpy()), chg
    eps = REST_FRACTION * float(np.nanmax(np.abs(i))) if i.size else 0.0
    if _usable(df, "step_cumulative_energy_wh"):
        inc = counter_increments(df["step_cumulative_energy_wh"].to_numpy())
        return (*_split_unsigned(inc, _row_direction(i, eps)), "step_cumulative_energy_wh")
    p = np.where(np.abs(i) > eps, i, 0.0) * v
    ec, ed = _trapezoid_parts(t, p, 3600.0)
    return ec, ed, "integrated current x voltage"


def cycle_labels(df: pd.DataFrame, by: str = "auto") -> tuple[np.ndarray, str]:
    """Cycle number of every row and how it was decided (``"vendor"``,
    ``"steps"`` or ``"current"``); see the module docstring."""
    if by not in ("auto", "vendor", "steps", "current"):
        raise DataError(f"cycles(by={by!r}): expected 'auto', 'vendor', 'steps' or 'current'")
    n = len(df)
    vendor = df["cycle_count"].to_numpy() if "cycle_count" in df else None
    step = df["step_id"].to_numpy() if "step_id" in df else None
    if by == "vendor":
        if vendor is None:
            raise DataError("cycles(by='vendor'): the record has no cycle_count column")
        return vendor.astype("int64"), "vendor"
    vendor_change = np.zeros(n, dtype=bool) if vendor is None else np.r_[False, vendor[1:] != vendor[:-1]]
    loop = np.zeros(n, dtype=bool) if step is None else np.r_[False, step[1:] < step[:-1]]
    if by == "auto" and vendor is not None and loop.sum() <= 2 * (vendor_change.sum() + 1):
        return vendor.astype("int64"), "vendor"
    if by in ("auto", "steps") and (step is not None or vendor is not None):
        return 1 + np.cumsum(loop | vendor_change), "steps"
    if by == "steps":
        raise DataError("cycles(by='steps'): the record has neither step_id nor cycle_count")
    i = df["current_ampere"].to_numpy(dtype="float64")
    eps = REST_FRACTION * float(np.nanmax(np.abs(i))) if n else 0.0
    s = np.where(i > eps, 1, np.where(i < -eps, -1, 0))
    active = pd.Series(np.where(s != 0, s, np.nan)).ffill().to_numpy()
    start = np.r_[False, (active[1:] == 1) & (active[:-1] == -1)]
    return 1 + np.cumsum(start), "current"


def _temperature(df: pd.DataFrame) -> np.ndarray | None:
    for c in TEMPERATURE_PREFERENCE:
        if c in df:
            return df[c].to_numpy(dtype="float64")
    return None


def cycles(df: pd.DataFrame, *, by: str = "auto", reference_cycle: int | None = None) -> pd.DataFrame:
    """Per-cycle summary of one canonical record.

    Parameters
    ----------
    df : DataFrame
        Canonical record (:func:`cyclerkit.read`): ``test_time_second``,
        ``current_ampere`` (> 0 charges), ``voltage_volt``, and where present
        ``cycle_count``, ``step_id``, charge / energy counters, temperatures.
    by : {"auto", "vendor", "steps", "current"}
        What a cycle is (module docstring).
    reference_cycle : int, optional
        Cycle whose discharge capacity is 100 % for ``capacity_retention``;
        default: the first cycle that discharges at least 1 % of the largest
        cycle discharge (a formation cycle that only charges, or a cycle 0 of
        rest, is not a reference).

    Returns
    -------
    DataFrame
        One row per cycle (contiguous rows with one label), columns
        :data:`CYCLE_COLUMNS`: ``cycle`` (index), ``start_s`` (test time at its
        first row, s), ``duration_s`` (from the end of the previous cycle, s),
        ``n_rows``, ``charge_capacity_Ah`` / ``discharge_capacity_Ah`` (Ah, both
        >= 0), ``charge_energy_Wh`` / ``discharge_energy_Wh`` (Wh),
        ``coulombic_efficiency`` (discharge / charge capacity, NaN without a
        charge), ``energy_efficiency`` (discharge / charge energy),
        ``mean_charge_voltage_V`` / ``mean_discharge_voltage_V``
        (energy / capacity, V), ``min_voltage_V`` / ``max_voltage_V``,
        ``charge_time_s`` / ``discharge_time_s`` (time under current, s),
        ``max_temperature_C`` (cell temperature, first of
        :data:`~cyclerkit.schema.TEMPERATURE_PREFERENCE` present; NaN without
        one), ``capacity_retention`` (discharge capacity / that of the
        reference cycle).  ``attrs`` holds ``cycle_source``,
        ``capacity_source``, ``energy_source`` and ``reference_cycle``.

    Raises
    ------
    DataError
        A required column is missing, or ``by`` asks for a counter the record lacks.
    """
    missing = [c for c in ("test_time_second", "current_ampere", "voltage_volt") if c not in df]
    if missing:
        raise DataError(f"cycles() needs the canonical columns {missing}")
    n = len(df)
    if n == 0:
        out = pd.DataFrame({c: pd.Series(dtype="float64") for c in CYCLE_COLUMNS})
        out.attrs.update(cycle_source=None, capacity_source=None, energy_source=None, reference_cycle=None)
        return out
    labels, source = cycle_labels(df, by)
    t = df["test_time_second"].to_numpy(dtype="float64")
    i = df["current_ampere"].to_numpy(dtype="float64")
    v = df["voltage_volt"].to_numpy(dtype="float64")
    qc, qd, qsrc = charge_increments(df)
    ec, ed, esrc = energy_increments(df)
    dt = np.r_[0.0, np.diff(t)]
    dt = np.where(np.isfinite(dt) & (dt > 0), dt, 0.0)
    eps = REST_FRACTION * float(np.nanmax(np.abs(i)))
    direction = _row_direction(i, eps)
    starts = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
    counts = np.diff(np.r_[starts, n])

    def add(x):
        return np.add.reduceat(np.nan_to_num(np.asarray(x, dtype="float64")), starts)

    with np.errstate(invalid="ignore", divide="ignore"):
        Qc, Qd, Ec, Ed = add(qc), add(qd), add(ec), add(ed)
        tiny_q = 1e-9 + 1e-6 * max(float(np.max(Qc)), float(np.max(Qd)), 0.0)
        tiny_e = 1e-9 + 1e-6 * max(float(np.max(Ec)), float(np.max(Ed)), 0.0)
        temp = _temperature(df)
        vmin = np.fmin.reduceat(v, starts)
        vmax = np.fmax.reduceat(v, starts)
        out = pd.DataFrame({
            "cycle": labels[starts].astype("int64"),
            "start_s": t[starts],
            "duration_s": add(dt),
            "n_rows": counts.astype("int64"),
            "charge_capacity_Ah": Qc,
            "discharge_capacity_Ah": Qd,
            "charge_energy_Wh": Ec,
            "discharge_energy_Wh": Ed,
            "coulombic_efficiency": np.where(Qc > tiny_q, Qd / Qc, np.nan),
            "energy_efficiency": np.where(Ec > tiny_e, Ed / Ec, np.nan),
            "mean_charge_voltage_V": np.where(Qc > tiny_q, Ec / Qc, np.nan),
            "mean_discharge_voltage_V": np.where(Qd > tiny_q, Ed / Qd, np.nan),
            "min_voltage_V": vmin,
            "max_voltage_V": vmax,
            "charge_time_s": add(np.where(direction > 0, dt, 0.0)),
            "discharge_time_s": add(np.where(direction < 0, dt, 0.0)),
            "max_temperature_C": (np.fmax.reduceat(temp, starts) if temp is not None
                                  else np.full(starts.size, np.nan)),
        })
    ref = _reference(out, reference_cycle)
    out["capacity_retention"] = (out["discharge_capacity_Ah"] / out.loc[ref, "discharge_capacity_Ah"]
                                 if ref is not None else np.nan)
    out.attrs.update(cycle_source=source, capacity_source=qsrc, energy_source=esrc,
                     reference_cycle=None if ref is None else int(out.loc[ref, "cycle"]))
    return out


def _reference(out: pd.DataFrame, reference_cycle: int | None) -> int | None:
    """Row index of the reference cycle for the retention (None: no discharge at all)."""
    qd = out["discharge_capacity_Ah"].to_numpy()
    if reference_cycle is not None:
        rows = np.flatnonzero(out["cycle"].to_numpy() == int(reference_cycle))
        if rows.size == 0:
            raise DataError(f"reference cycle {reference_cycle} is not in the record "
                            f"(cycles {out['cycle'].min()}..{out['cycle'].max()})")
        return int(rows[0]) if qd[rows[0]] > 0 else None
    if qd.size == 0 or not np.nanmax(qd) > 0:
        return None
    return int(np.argmax(qd >= 0.01 * np.nanmax(qd)))


__all__ = ["cycles", "cycle_labels", "charge_increments", "energy_increments", "counter_increments",
           "CYCLE_COLUMNS"]
