"""Which rests of a record an RC fit can use, and the samples and pulse of each.

:func:`analysable_rests` picks the rest steps that directly follow a
constant-current step or pulse (no logging gap); :func:`relaxation_window`
cuts one out with the time of its current edge, the pulse current and
duration, and the sampling interval, skipping samples caught mid-transition.
Used by both RC identifications (:mod:`.rc_fit`, :mod:`.arx`).
"""
from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ..errors import DataError

_LOAD = ("cc_charge", "cc_discharge", "pulse_charge", "pulse_discharge")


def relaxation_window(df: pd.DataFrame, steps: pd.DataFrame, k: int) -> dict[str, Any]:
    """Samples and pulse description of rest step *k* (which must follow a CC
    step or pulse).

    The edge time is ``min(first rest sample, last loaded sample + the loaded
    step's sampling interval)`` (so a rest first logged a minute after the edge
    is not shifted); leading rest samples still logged with the load current
    (misaligned logging) are dropped.  The pulse duration runs from the on-edge
    (defined the same way) to the off-edge.  Leading rest samples whose
    current is still above the rest threshold (2 % of the pulse at least: a
    current ramp-down) are not used, nor a first sample logged within half a
    sampling interval of the edge (caught mid-transition).
    """
    kinds = steps["kind"].to_numpy().astype(str)
    if kinds[k] != "rest" or k == 0 or kinds[k - 1] not in _LOAD:
        raise DataError(f"step {k} is not a rest directly after a CC step or pulse")
    t = df["test_time_second"].to_numpy(dtype=float)
    v = df["voltage_volt"].to_numpy(dtype=float)
    a_l, b_l = int(steps["start_row"].iloc[k - 1]), int(steps["stop_row"].iloc[k - 1])
    a_r, b_r = int(steps["start_row"].iloc[k]), int(steps["stop_row"].iloc[k])
    # current of the pulse and its rest only (rows a_l ..), NaN as 0: not a copy of the whole record
    i_w = np.nan_to_num(df["current_ampere"].to_numpy(dtype=float)[a_l:b_r])
    med = float(np.median(i_w[:b_l - a_l]))
    dt_l = float(steps["dt_median_s"].iloc[k - 1])
    if not np.isfinite(dt_l):
        dt_l = float(t[a_r] - t[b_l - 1])
    t_off = min(float(t[a_r]), float(t[b_l - 1]) + dt_l)
    if a_l > 0:
        dt_before = float(steps["dt_median_s"].iloc[k - 2]) if k >= 2 else np.nan
        if not np.isfinite(dt_before):
            dt_before = float(t[a_l] - t[a_l - 1])
        t_on = min(float(t[a_l]), float(t[a_l - 1]) + dt_before)
    else:
        t_on = float(t[a_l])
    # skip rest samples still carrying part of the load current (ramp-down or late current logging)
    rest_tol = max(float(steps.attrs.get("rest_current_A", 0.0)), 0.02 * abs(med))
    first = a_r
    while first < b_r - 1 and abs(i_w[first - a_l]) > rest_tol:
        first += 1
    dt_first = np.diff(t[first:min(first + 6, b_r)])
    dt_first = dt_first[dt_first > 0]
    # a sample logged within half a sampling interval of the edge is caught mid-transition
    if len(dt_first) and first < b_r - 1 and t[first] - t_off < 0.5 * float(np.median(dt_first)):
        first += 1
    return {
        "time_s": t[first:b_r], "voltage_V": v[first:b_r], "current_A": med,
        "pulse_duration_s": max(t_off - t_on, 1e-9), "t_edge_s": t_off, "t_on_s": t_on,
        "dt_s": float(np.median(dt_first)) if len(dt_first) else np.nan,
        "rest_s": float(t[b_r - 1] - t_off), "load_step": k - 1,
    }



def analysable_rests(steps: pd.DataFrame, *, min_rest_samples: int = 10) -> np.ndarray:
    """Indices of rest steps directly after a CC step or pulse (no gap)."""
    kinds = steps["kind"].to_numpy().astype(str)
    prev = np.concatenate(([""], kinds[:-1]))
    gap = steps["gap_before"].to_numpy() if "gap_before" in steps.columns else np.zeros(len(steps), bool)
    ok = (kinds == "rest") & np.isin(prev, _LOAD) & ~gap & (steps["n_samples"].to_numpy() >= min_rest_samples)
    return np.flatnonzero(ok)


