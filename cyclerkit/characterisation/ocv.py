"""Open-circuit voltage (OCV) versus SOC from the long rests of a test.

Each rest of at least ``min_rest_s`` gives one OCV point: the voltage at the end
of the rest (mean over its last 1 %, which averages the noise of a fast-logged
rest without seeing the relaxation), plus, optionally, the infinite-rest value
``V_inf`` of a 2-RC relaxation fit (:func:`cyclerkit.characterisation.rc_fit.fit_relaxation`).
The point belongs to the *discharge* branch when the last current-carrying
event before the rest (the previous non-rest step, or a time gap across which
the capacity counter moved) discharged the cell, else to the *charge* branch
(METHOD.md section 3; the branches differ by the hysteresis).
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.interpolate import PchipInterpolator

from ..errors import DataError
from ..schema import TEMPERATURE_PREFERENCE

#: Resolution (SOC fraction) to which default-grid SOC points are rounded and merged.
SOC_GRID_RESOLUTION = 0.01


def temperature_column(df: pd.DataFrame) -> str | None:
    """First temperature column of *df* in :data:`cyclerkit.schema.TEMPERATURE_PREFERENCE`
    order that holds data, else None."""
    for c in TEMPERATURE_PREFERENCE:
        if c in df.columns and np.isfinite(df[c].to_numpy(dtype=float)).any():
            return c
    for c in ("temperature_t3_celsius", "temperature_t4_celsius"):
        if c in df.columns and np.isfinite(df[c].to_numpy(dtype=float)).any():
            return c
    return None


def previous_event_sign(steps: pd.DataFrame) -> np.ndarray:
    """For every step, the sign (+1 charge, -1 discharge, 0 none) of the last
    current-carrying event before it: the previous non-rest step or a charge
    gap (counted from the capacity counter) at or before the step's start."""
    kinds = steps["kind"].to_numpy().astype(str)
    cur = steps["current_mean_A"].to_numpy(dtype=float)
    own_gap = np.zeros(len(steps))
    if "gap_charge_Ah" in steps.columns:
        own_gap = np.sign(steps["gap_charge_Ah"].to_numpy(dtype=float))
    ev = np.where(kinds != "rest", np.sign(cur), 0.0)
    # event of step j as seen by step j+1 (its current) and by step j itself (its gap)
    seen_after = np.where(ev != 0, ev, own_gap)
    before = pd.Series(np.concatenate(([np.nan], seen_after[:-1]))).replace(0.0, np.nan).ffill().to_numpy()
    out = np.where(own_gap != 0, own_gap, before)
    return np.nan_to_num(out, nan=0.0)


def ocv_points(df: pd.DataFrame, steps: pd.DataFrame, soc: np.ndarray, *, min_rest_s: float = 600.0,
               extrapolate: bool = True, end_fraction: float = 0.01) -> pd.DataFrame:
    """OCV points from the ends of the long rests.

    Parameters
    ----------
    df : DataFrame
        Canonical record.
    steps : DataFrame
        :func:`cyclerkit.characterisation.segment.segment_steps` of *df*.
    soc : ndarray
        SOC per row (:func:`cyclerkit.characterisation.soc.soc_trace`).
    min_rest_s : float
        Shortest rest taken as relaxed (s); a rest shorter by up to one logging interval or 1 %
        (a programmed 10 min rest logged from its first to its last sample) counts.
    extrapolate : bool
        Fit a 2-RC relaxation to rests that directly follow a CC step or pulse
        and report its infinite-rest voltage as ``ocv_extrapolated_V`` (NaN when
        not fitted, without standard errors, or when the slowest RC pair hit
        a bound: then the rest does not show where the voltage is going).
    end_fraction : float
        Fraction of the rest at its end averaged for ``ocv_V``.

    Returns
    -------
    DataFrame
        ``step``, ``soc``, ``ocv_V``, ``ocv_extrapolated_V``, ``branch``
        ('discharge'/'charge'), ``rest_s``, ``dvdt_end_mV_per_h``,
        ``temperature_C`` (NaN without a temperature column), ``t_end_s``.

    Raises
    ------
    DataError
        If no rest is at least ``min_rest_s`` long.
    """
    kinds = steps["kind"].to_numpy().astype(str)
    dur = steps["duration_s"].to_numpy(dtype=float)
    rest_idx = np.flatnonzero(kinds == "rest")
    if not len(rest_idx):
        raise DataError(f"no rest found in the record: OCV needs rests of at least {min_rest_s / 60:.0f} min "
                        "(current ~0) at several SOC")
    # a step's duration runs from its first to its last sample: a programmed 10 min rest logged
    # every dt (or on a coarser clock, or with a step change a sample late) lasts a little under
    # 600 s, so one logging interval, at least 1 % of min_rest_s, is allowed for
    dt = steps["dt_median_s"].to_numpy(dtype=float) if "dt_median_s" in steps else np.zeros(len(steps))
    slack = np.maximum(np.nan_to_num(dt[rest_idx]), 0.01 * min_rest_s)
    long_idx = rest_idx[dur[rest_idx] + slack >= min_rest_s]
    if not len(long_idx):
        raise DataError(f"no rest of >= {min_rest_s:.0f} s found (longest rest {dur[rest_idx].max():.0f} s): "
                        f"OCV needs rests of at least {min_rest_s / 60:.0f} min")
    t = df["test_time_second"].to_numpy(dtype=float)
    v = df["voltage_volt"].to_numpy(dtype=float)
    tcol = temperature_column(df)
    temp = df[tcol].to_numpy(dtype=float) if tcol else None
    sign = previous_event_sign(steps)
    gap = steps["gap_before"].to_numpy() if "gap_before" in steps.columns else np.zeros(len(steps), bool)
    starts = steps["start_row"].to_numpy()
    stops = steps["stop_row"].to_numpy()
    rows = []
    prev_fit = None
    for k in long_idx:
        a, b = int(starts[k]), int(stops[k])
        tt, vv = t[a:b], v[a:b]
        rest_s = float(tt[-1] - tt[0])
        sel = tt >= tt[-1] - end_fraction * rest_s
        ocv_end = float(np.mean(vv[sel]))
        tail = tt >= tt[-1] - 0.1 * rest_s
        slope = np.nan
        if tail.sum() >= 3 and np.ptp(tt[tail]) > 0:
            slope = float(np.polyfit(tt[tail] - tt[tail][0], vv[tail], 1)[0]) * 3.6e6
        ocv_x = np.nan
        if extrapolate and k > 0 and kinds[k - 1] in ("cc_charge", "cc_discharge", "pulse_charge",
                                                          "pulse_discharge") and not gap[k]:
            ocv_x, prev_fit = _extrapolated_ocv(df, steps, k, prev_fit)
        rows.append({
            "step": int(steps["step"].iloc[k]),
            "soc": float(soc[b - 1]),
            "ocv_V": ocv_end,
            "ocv_extrapolated_V": ocv_x,
            "branch": "discharge" if sign[k] < 0 else "charge",
            "rest_s": rest_s,
            "dvdt_end_mV_per_h": slope,
            "temperature_C": float(np.nanmean(temp[a:b])) if temp is not None else np.nan,
            "t_end_s": float(tt[-1]),
        })
    return pd.DataFrame(rows)


def _extrapolated_ocv(df: pd.DataFrame, steps: pd.DataFrame, k: int, prev_fit):
    from .rc_fit import fit_relaxation, relaxation_window
    try:
        w = relaxation_window(df, steps, k)
        fit = fit_relaxation(w["time_s"], w["voltage_V"], current_A=w["current_A"],
                             pulse_duration_s=w["pulse_duration_s"], n_rc=2, t_edge_s=w["t_edge_s"],
                             warm_start=prev_fit, max_points=400)
    except DataError:
        return np.nan, prev_fit
    # V_inf needs the slowest time constant resolved; a fast one at its lower bound does not matter
    slow_ok = f"tau{fit.n_rc}" not in fit.at_bound and f"r{fit.n_rc}" not in fit.at_bound
    if not (slow_ok and fit.stderr is not None and np.isfinite(fit.stderr.get("ocv", np.nan))):
        return np.nan, prev_fit
    return float(fit.ocv_V), fit


def ocv_table(points: pd.DataFrame, soc_grid: np.ndarray | None = None) -> pd.DataFrame:
    """OCV-SOC table for both branches, their mean and the hysteresis.

    Parameters
    ----------
    points : DataFrame
        :func:`ocv_points` output (columns ``soc``, ``ocv_V``, ``branch``).
    soc_grid : array, optional
        SOC values (fraction) of the table.  Default: the measured SOC points
        of both branches rounded to :data:`SOC_GRID_RESOLUTION` and merged.

    Returns
    -------
    DataFrame
        ``soc``, ``ocv_discharge_V``, ``ocv_charge_V``, ``ocv_V`` (mean of the
        branches where both exist, else the one there is), ``hysteresis_mV``
        (charge - discharge; NaN where a branch is missing).  Each branch is
        interpolated monotonically (PCHIP) through its points (points at the
        same rounded SOC averaged) and is NaN outside its measured SOC range:
        no extrapolation.
    """
    if points is None or len(points) == 0:
        raise DataError("no OCV points: OCV-SOC needs long rests at several SOC")
    pts = points[np.isfinite(points["soc"].to_numpy(dtype=float)) &
                 np.isfinite(points["ocv_V"].to_numpy(dtype=float))]
    res = SOC_GRID_RESOLUTION
    if soc_grid is None:
        soc_grid = np.unique(np.round(pts["soc"].to_numpy(dtype=float) / res) * res)
    soc_grid = np.asarray(soc_grid, dtype=float)
    out = {"soc": soc_grid}
    for br in ("discharge", "charge"):
        sub = pts[pts["branch"].astype(str) == br]
        col = np.full(len(soc_grid), np.nan)
        if len(sub):
            key = np.round(sub["soc"].to_numpy(dtype=float) / (res / 10)) * (res / 10)
            g = pd.DataFrame({"k": key, "soc": sub["soc"].to_numpy(dtype=float),
                              "v": sub["ocv_V"].to_numpy(dtype=float)}).groupby("k").mean()
            x, y = g["soc"].to_numpy(), g["v"].to_numpy()
            lo, hi = x.min() - res / 2, x.max() + res / 2
            inside = (soc_grid >= lo) & (soc_grid <= hi)
            if len(x) == 1:
                col[inside] = y[0]
            else:
                f = PchipInterpolator(x, y, extrapolate=True)
                col[inside] = f(np.clip(soc_grid[inside], x.min(), x.max()))
        out[f"ocv_{br}_V"] = col
    d, c = out["ocv_discharge_V"], out["ocv_charge_V"]
    out["ocv_V"] = np.where(np.isfinite(d) & np.isfinite(c), 0.5 * (d + c), np.where(np.isfinite(d), d, c))
    out["hysteresis_mV"] = (c - d) * 1000.0
    return pd.DataFrame(out)
