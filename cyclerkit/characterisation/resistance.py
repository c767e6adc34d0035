"""Ohmic resistance R0 from the voltage step at each current edge.

R0 = dV / dI over the edge, with current > 0 charging the cell, so that a
healthy cell gives R0 > 0 for both directions and both edges (a discharge
pulse switched on: dI < 0 and dV < 0).  The samples used are:

* before the edge: the last sample of the rest (edge 'on') or of the loaded
  step (edge 'off');
* after the edge: the first sample whose current has moved by more than half
  of the step (Panasonic ramps over ~0.3 s; LG M50 logs a sample with I = 0
  but the voltage already loaded).

Misaligned logging is detected from the voltage: if the "before" sample has
already moved by more than half of the edge's voltage step, the sample before
it is used instead; if the "after" sample has moved by less than a third of the
step (current logged, voltage not yet), the next sample is used.  The time
between the two samples is reported as ``sample_delay_s``: R0 measured with a
delay includes the part of the fast RC that charged in that time (METHOD.md
section 3).  Only edges between a rest and a constant-current step (CC or
pulse) are used; CV and dynamic steps have no clean edge.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import DataError

_LOAD = ("cc_charge", "cc_discharge", "pulse_charge", "pulse_discharge")


def _edge(t: np.ndarray, v: np.ndarray, i: np.ndarray, pre: int, post_lo: int, post_hi: int,
          i_from: float, i_to: float, lo_limit: int) -> tuple[int, int] | None:
    """Pick the (before, after) sample indices of one edge."""
    half = 0.5 * abs(i_to - i_from)
    seg = i[post_lo:post_hi]
    moved = np.flatnonzero(np.abs(seg - i_from) > half)
    if not len(moved):
        return None
    post = post_lo + int(moved[0])
    b = pre
    dv = v[post] - v[b]
    # "before" already loaded (current logged late)
    if b - 1 >= lo_limit and abs(v[b] - v[b - 1]) > 0.5 * abs(v[post] - v[b - 1]) and \
            abs(v[post] - v[b - 1]) > 0:
        b -= 1
        dv = v[post] - v[b]
    # "after" not yet moved (voltage logged late): some cyclers log one or two samples with the new
    # current but the old voltage (the LG M50 pulse files' off edges); the edge is where it moves
    for _ in range(3):
        ahead = v[post + 1:min(post + 3, post_hi)]
        if ahead.size and abs(v[post] - v[b]) < float(np.max(np.abs(ahead - v[b]))) / 3.0:
            post += 1
        else:
            break
    return b, post


def _line_at(t: np.ndarray, v: np.ndarray, idx: np.ndarray, t_eval: float) -> float:
    """Value at *t_eval* of a straight line through samples *idx* (their mean
    when fewer than 3 or no time spread): averages the voltage noise of the
    samples next to an edge without assuming the voltage is flat."""
    if len(idx) < 3 or np.ptp(t[idx]) <= 0:
        return float(np.mean(v[idx]))
    p = np.polyfit(t[idx] - t_eval, v[idx], 1)
    return float(p[1])


def r0_points(df: pd.DataFrame, steps: pd.DataFrame, soc: np.ndarray, *,
              min_delta_current_A: float | None = None, n_fit: int = 5) -> pd.DataFrame:
    """R0 at every rest/load current edge.

    Parameters
    ----------
    df : DataFrame
        Canonical record (current > 0 = charge).
    steps : DataFrame
        :func:`cyclerkit.characterisation.segment.segment_steps` of *df*.
    soc : ndarray
        SOC per row.
    min_delta_current_A : float, optional
        Smallest current step used (default: 5 x the rest threshold).
    n_fit : int
        Samples on each side of the edge (same step, same current level)
        through which a straight line is fitted to read the voltage at the
        before / after sample, for ``r0_fit_ohm``.

    Returns
    -------
    DataFrame
        One row per edge: ``step`` (the loaded step), ``soc`` (before the
        edge), ``r0_ohm`` (from the two raw samples: the conventional value),
        ``r0_fit_ohm`` (from line-fitted voltages on each side: less noisy
        where the voltage moves slowly over ``n_fit`` samples, biased where
        sub-second dynamics are visible, as in the Panasonic data), ``direction`` ('charge'/'discharge': sign of the
        loaded step's current), ``edge`` ('on' = rest to load, 'off' = load to
        rest), ``delta_current_A``, ``delta_voltage_V``, ``sample_delay_s``,
        ``current_A`` (median of the loaded step), ``t_edge_s``,
        ``pulse_duration_s``, ``kind`` (of the loaded step), ``flag``
        (``'long_sample_delay'`` when the edge was sampled more than 5 x later
        than the file's median edge: that value includes RC relaxation, so
        ``r0_ohm`` / ``r0_fit_ohm`` are NaN there and the value is kept in
        ``r0_delayed_ohm``; else ``''``).

    Raises
    ------
    DataError
        If there is no edge between a rest and a constant-current step.
    """
    t = df["test_time_second"].to_numpy(dtype=float)
    v = df["voltage_volt"].to_numpy(dtype=float)
    i = np.nan_to_num(df["current_ampere"].to_numpy(dtype=float))
    kinds = steps["kind"].to_numpy().astype(str)
    starts = steps["start_row"].to_numpy()
    stops = steps["stop_row"].to_numpy()
    gap = steps["gap_before"].to_numpy() if "gap_before" in steps.columns else np.zeros(len(steps), bool)
    med = steps["current_median_A"].to_numpy(dtype=float) if "current_median_A" in steps.columns \
        else steps["current_mean_A"].to_numpy(dtype=float)
    thr = min_delta_current_A if min_delta_current_A is not None else \
        5.0 * float(steps.attrs.get("rest_current_A", 0.0))
    rows = []
    for k in range(len(steps) - 1):
        a, b = kinds[k], kinds[k + 1]
        if gap[k + 1]:
            continue
        if a == "rest" and b in _LOAD:
            load, edge = k + 1, "on"
            i_from, i_to = float(np.median(i[max(stops[k] - 3, starts[k]):stops[k]])), med[k + 1]
            pre, lo_lim = stops[k] - 1, starts[k]
            post_lo, post_hi = starts[k + 1], stops[k + 1]
        elif a in _LOAD and b == "rest":
            load, edge = k, "off"
            i_from, i_to = med[k], float(np.median(i[starts[k + 1]:min(starts[k + 1] + 3, stops[k + 1])]))
            pre, lo_lim = stops[k] - 1, starts[k]
            # last sample still carrying the load current
            tail = np.flatnonzero(np.abs(i[starts[k]:stops[k]] - i_from) <= 0.5 * abs(i_to - i_from))
            if len(tail):
                pre = starts[k] + int(tail[-1])
            post_lo, post_hi = starts[k + 1], stops[k + 1]
        else:
            continue
        if abs(i_to - i_from) < max(thr, 1e-9):
            continue
        picked = _edge(t, v, i, int(pre), int(post_lo), int(post_hi), i_from, i_to, int(lo_lim))
        if picked is None:
            continue
        p0, p1 = picked
        di = i[p1] - i[p0]
        dv_raw = v[p1] - v[p0]
        if abs(di) < 1e-12:
            continue
        # noise-averaged voltages just before / after the edge: line fits over n_fit samples of the
        # same step and current level, read at the before / after sample times
        # (step k is the one before the edge for both edge kinds)
        idx0 = np.arange(max(int(starts[k]), p0 - n_fit + 1), p0 + 1)
        idx0 = idx0[np.abs(i[idx0] - i[p0]) <= 0.1 * abs(di)]
        idx1 = np.arange(p1, min(int(post_hi), p1 + max(n_fit, 1)))
        idx1 = idx1[np.abs(i[idx1] - i[p1]) <= 0.1 * abs(di)]
        if n_fit > 1 and len(idx0) and len(idx1):
            dv = _line_at(t, v, idx1, t[p1]) - _line_at(t, v, idx0, t[p0])
        else:
            dv = dv_raw
        rows.append({
            "step": int(steps["step"].iloc[load]),
            "soc": float(soc[p0]),
            "r0_ohm": float(dv_raw / di),
            "r0_fit_ohm": float(dv / di),
            "direction": "charge" if med[load] > 0 else "discharge",
            "edge": edge,
            "delta_current_A": float(di),
            "delta_voltage_V": float(dv_raw),
            "sample_delay_s": float(t[p1] - t[p0]),
            "current_A": float(med[load]),
            "t_edge_s": float(t[p0]),
            "pulse_duration_s": float(steps["duration_s"].iloc[load]),
            "kind": kinds[load],
        })
    if not rows:
        raise DataError("no current edge between a rest and a constant-current step (CC or pulse) was found: "
                        "R0 needs current steps from/to rest")
    out = pd.DataFrame(rows)
    # an edge sampled much later than the file's typical edge includes RC relaxation, not just R0
    typical = float(np.median(out["sample_delay_s"]))
    late = out["sample_delay_s"].to_numpy() > max(5.0 * typical, typical + 1.0)
    out["flag"] = np.where(late, "long_sample_delay", "")
    # such a value is not R0: keep it visible but out of r0_ohm so that no table averages it
    out["r0_delayed_ohm"] = np.where(late, out["r0_ohm"], np.nan)
    out.loc[late, ["r0_ohm", "r0_fit_ohm"]] = np.nan
    return out
