"""Segmentation of a cycler record into steps (the protocol they form: :mod:`.protocol`).

A *step* is a contiguous run of rows during which the cell is under one
operating mode: rest, constant current (CC), constant voltage (CV), a short
constant-current *pulse*, or a *dynamic* profile (current varying a lot).

Boundaries come from the cycler's own step columns where the record has them
(``step_count``, else ``step_id``); otherwise they are detected from changes in
current (everything is vectorised: a 1,000,000-row record segments in about half
a second).  In both cases a boundary is also forced at a *time gap across which
the charge counter moved* (Panasonic 18650PF HPPC files omit the SOC-decrement
discharges: the rest before and after such a gap are different states).

Detection from current (no step columns): a boundary where the current jumps
by more than the step tolerance (``max(2 % of the current range, 5 x
resolution, 6 x noise)``, the last two capped at 10 %) or enters / leaves rest.
Then: a drop of |current| at constant voltage (a CV decay logged coarsely) is
not a boundary; a single sample above the rest threshold between resting
neighbours is noise; inside a burst of changes (others within 5 samples on both
sides: a drive cycle) there are no boundaries, so the profile becomes one
``dynamic`` step, except where a real rest (>= 5 samples) starts or ends; runs
of segments shorter than 3 samples are merged, and an edge caught mid-ramp
joins the neighbour of the same (loaded / resting) kind; neighbouring rests
are merged.  A CC charge running into CV without a current jump is one
``cv_charge`` step.

Classification rules (``kind``)
-------------------------------
``rest``
    mean ``|current|`` below the rest threshold (``rest_current_A``; default
    ``max(0.5 % of the largest |current|, min(3 x the current resolution, 2 %),
    min(4 x the current noise at rest, 2 %))``).
``cv_charge`` / ``cv_discharge``
    the current decays to below 70 % of its peak while the voltage is nearly
    constant (standard deviation below ``max(3 mV, 0.1 %)`` over the rows where
    |current| is below 95 % of the peak).  A CC-CV charge logged by the cycler
    as one step is labelled ``cv_charge`` (its end is the fully charged state).
``dynamic``
    more than 25 % of the rows differ from the step's median current by more
    than 10 %, or more than 2 % of the rows carry a clear current of the other
    sign.
``pulse_charge`` / ``pulse_discharge``
    constant current for less than ``pulse_max_s`` (default 300 s = 5 min) or
    moving less than ``pulse_max_fraction`` (default 2 %) of the charge span of
    the record (the span of the cumulative charge, a stand-in for the capacity
    that works for a record that goes from full to empty).
``cc_charge`` / ``cc_discharge``
    any other constant-current step.

Sign convention: ``current_ampere > 0`` charges the cell.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..errors import DataError

#: Step kinds produced by :func:`segment_steps`.
KINDS = ("rest", "cc_charge", "cc_discharge", "cv_charge", "cv_discharge",
         "pulse_charge", "pulse_discharge", "dynamic")

LOAD_CC_KINDS = ("cc_charge", "cc_discharge", "pulse_charge", "pulse_discharge")

#: Capacity columns used (in this order) to bridge time gaps.
_CUMULATIVE_NET = ("net_capacity_ah",)


def _arrays(df: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    for c in ("test_time_second", "voltage_volt", "current_ampere"):
        if c not in df.columns:
            raise DataError(f"the record has no column {c!r}: segmentation needs time, voltage and current")
    t = df["test_time_second"].to_numpy(dtype=float)
    v = df["voltage_volt"].to_numpy(dtype=float)
    i = df["current_ampere"].to_numpy(dtype=float)
    if len(t) < 2:
        raise DataError(f"the record has {len(t)} row(s): segmentation needs at least 2")
    return t, v, i


def current_resolution_A(current_A: np.ndarray) -> float:
    """Smallest non-zero spacing between logged current values (A), an estimate
    of the logging resolution; 0 if the current is constant."""
    sample = np.asarray(current_A[: 200_000], dtype=float)
    u = np.unique(np.round(sample[np.isfinite(sample)], 9))
    if len(u) < 2:
        return 0.0
    d = np.diff(u)
    d = d[d > 1e-9]
    return float(d.min()) if len(d) else 0.0


def current_noise_A(current_A: np.ndarray, max_abs_A: float | None = None) -> float:
    """Robust estimate of the current noise (A, one sigma) from consecutive
    differences of the near-zero samples (|I| < 5 % of the largest):
    ``1.4826 * median(|dI|) / sqrt(2)``; 0 when there are too few."""
    x = np.asarray(current_A[: 200_000], dtype=float)
    m = float(np.max(np.abs(x))) if max_abs_A is None else float(max_abs_A)
    low = np.abs(x) < 0.05 * m
    both = low[1:] & low[:-1]
    d = np.abs(np.diff(x))[both]
    if len(d) < 20:
        return 0.0
    return float(1.4826 * np.median(d) / np.sqrt(2.0))


def gap_mask(time_s: np.ndarray, *, gap_factor: float = 20.0, gap_min_s: float = 30.0) -> np.ndarray:
    """Boolean per interval (length n-1): True where the time step is a gap,
    i.e. longer than ``max(gap_min_s, gap_factor x median time step)``."""
    dt = np.diff(time_s)
    pos = dt[dt > 0]
    med = float(np.median(pos)) if len(pos) else 1.0
    return dt > max(gap_min_s, gap_factor * med)


def interval_charge_Ah(df: pd.DataFrame, *, gap_factor: float = 20.0, gap_min_s: float = 30.0,
                       step_starts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, str]:
    """Charge moved in each sampling interval (Ah, signed, + = charge).

    Ordinary intervals are integrated with the trapezoidal rule.  With
    *step_starts* (first row of each step), the interval that ends at a step's
    first row carries that step's current: cyclers log the last sample of a
    step at its end, so the new current flows from there (a rest logged every
    60 s after a CC step starts right after the last loaded sample; the
    trapezoid would count half a minute of load current it never carried).  A *charge
    gap* is a long interval (see :func:`gap_mask`) across which a capacity
    counter of the record moved by clearly more than the trapezoid of the logged
    current says (by > 5 % and > 3 counter resolutions): data are missing
    there (e.g. the Panasonic HPPC files omit the SOC-decrement discharges), so
    the counter's change is used instead.  Counters, in order of preference:

    1. ``net_capacity_ah`` (cumulative, signed),
    2. ``charging_capacity_ah`` - ``discharging_capacity_ah`` (cumulative; an
       interval where either counter drops, i.e. was reset, is not used),
    3. ``step_net_capacity_ah`` when both samples are in the same step (needs
       ``step_count`` or ``step_id``).

    A record without a capacity counter is integrated as logged everywhere
    (missing data cannot be detected then).

    Returns
    -------
    dq_Ah : ndarray, length n-1
    gaps : ndarray of bool, length n-1
        Intervals bridged by the counter.
    source : str
        Which counter bridged the gaps ("none" when there are no gaps).
    """
    t = df["test_time_second"].to_numpy(dtype=float)
    i = df["current_ampere"].to_numpy(dtype=float)
    i = np.where(np.isfinite(i), i, 0.0)
    dt = np.diff(t)
    dq = 0.5 * (i[1:] + i[:-1]) * dt / 3600.0
    if step_starts is not None:
        st = np.asarray(step_starts, int)
        st = st[(st >= 1) & (st < i.size)]
        dq[st - 1] = i[st] * dt[st - 1] / 3600.0
    long_dt = gap_mask(t, gap_factor=gap_factor, gap_min_s=gap_min_s)
    none = np.zeros(len(dq), dtype=bool)
    if not long_dt.any():
        return dq, none, "none"
    cap = None
    source = "none"
    counter = None
    if "net_capacity_ah" in df.columns:
        counter = df["net_capacity_ah"].to_numpy(dtype=float)
        cap = np.diff(counter)
        source = "net_capacity_ah"
    elif "charging_capacity_ah" in df.columns and "discharging_capacity_ah" in df.columns:
        c1 = df["charging_capacity_ah"].to_numpy(dtype=float)
        c2 = df["discharging_capacity_ah"].to_numpy(dtype=float)
        dc, dd = np.diff(c1), np.diff(c2)
        cap = np.where((dc < -1e-9) | (dd < -1e-9), np.nan, dc - dd)
        counter = c1
        source = "charging_capacity_ah - discharging_capacity_ah"
    elif "step_net_capacity_ah" in df.columns and ("step_count" in df.columns or "step_id" in df.columns):
        # a per-step counter is usable only inside a step: its resets are unknown otherwise
        counter = df["step_net_capacity_ah"].to_numpy(dtype=float)
        s = df["step_count" if "step_count" in df.columns else "step_id"].to_numpy()
        cap = np.where(s[1:] == s[:-1], np.diff(counter), np.nan)
        source = "step_net_capacity_ah"
    if cap is None:
        return dq, none, "none"
    res = current_resolution_A(counter) if counter is not None else 0.0
    # (a counter with few distinct values makes "resolution" their spacing: cap that term)
    res_term = min(3 * res, 0.01 * float(np.nanmax(np.abs(counter))) if counter is not None else 0.0)
    disagree = np.abs(cap - dq) > np.maximum(0.05 * np.abs(cap), res_term + 1e-9)
    gaps = long_dt & np.isfinite(cap) & disagree
    if not gaps.any():
        return dq, none, "none"
    dq = np.where(gaps, cap, dq)
    return dq, gaps, source


@dataclass
class SegmentConfig:
    """Tunable thresholds of :func:`segment_steps` (defaults documented in the module)."""

    rest_current_A: float | None = None
    step_tol_fraction: float = 0.02
    pulse_max_s: float = 300.0
    pulse_max_fraction: float = 0.02
    dynamic_fraction: float = 0.25
    min_samples: int = 3
    gap_factor: float = 20.0
    gap_min_s: float = 30.0


def _boundaries_from_current(i: np.ndarray, v: np.ndarray, rest_tol: float, step_tol: float,
                             v_flat_V: float = 2e-3) -> np.ndarray:
    """Row indices where a new step starts (always includes 0), from jumps in
    current and from entering/leaving rest.  A drop of |current| at constant
    voltage (a CV decay logged coarsely) is not a boundary."""
    di = np.abs(np.diff(i))
    # a single sample above the rest threshold between resting neighbours is noise, not a step;
    # edges stay on their sample
    loaded = np.abs(i) > rest_tol
    if len(loaded) >= 3:
        nb = np.r_[False, loaded[:-1]] | np.r_[loaded[1:], False]
        loaded &= nb
    resting = ~loaded
    cv_decay = (np.sign(i[1:]) == np.sign(i[:-1])) & (np.abs(i[1:]) < np.abs(i[:-1])) & \
        (np.abs(np.diff(v)) < v_flat_V)
    change = ((di > step_tol) & ~cv_decay) | (resting[1:] != resting[:-1])
    # a dynamic profile changes current every few samples: a change with other changes within
    # 5 samples on both sides is inside such a burst and is not a boundary (the burst's first
    # and last changes are), so the profile is one (dynamic) step, not many tiny ones
    c = np.concatenate(([0], np.cumsum(change)))
    w = 5
    n = len(change)
    k = np.arange(n)
    before_n = c[k] - c[np.clip(k - w, 0, n)]
    after_n = c[np.clip(k + 1 + w, 0, n)] - c[k + 1]
    inside = (before_n > 0) & (after_n > 0) & ((before_n + after_n) >= 2)
    # ... but entering or leaving a real rest (>= 5 resting samples) stays a boundary
    r = np.concatenate(([0], np.cumsum(resting)))
    m = len(resting)                       # change k is between rows k and k+1
    after = (r[np.clip(k + 1 + w, 0, m)] - r[k + 1]) == np.clip(k + 1 + w, 0, m) - (k + 1)
    before = (r[k + 1] - r[np.clip(k + 1 - w, 0, m)]) == (k + 1) - np.clip(k + 1 - w, 0, m)
    keep_rest_edge = (resting[1:] != resting[:-1]) & ((after & resting[1:]) | (before & resting[:-1]))
    change &= ~inside | keep_rest_edge
    return np.concatenate(([0], np.flatnonzero(change) + 1))


def _merge_fragments(starts: np.ndarray, n: int, i: np.ndarray, t: np.ndarray,
                     min_samples: int, rest_tol: float, ramp_max_samples: int = 6) -> np.ndarray:
    """Merge detected segments shorter than ``min_samples`` rows: runs of such
    fragments become one (dynamic) segment; a lone fragment (an edge sample
    caught mid-ramp) joins the neighbour whose current is closest."""
    if len(starts) < 2:
        return starts
    stops = np.append(starts[1:], n)
    nseg = stops - starts
    frag = nseg < min_samples
    if not frag.any():
        return starts
    # 1. join consecutive fragments: drop boundary j when segments j-1 and j are both fragments
    keep = np.ones(len(starts), dtype=bool)
    keep[1:] = ~(frag[1:] & frag[:-1])
    starts2 = starts[keep]
    stops2 = np.append(starts2[1:], n)
    nseg2 = stops2 - starts2
    group_frag = np.add.reduceat(frag.astype(int), np.flatnonzero(keep))
    # a short run of fragments (an edge caught mid-ramp) joins a neighbour; long runs stay (dynamic)
    is_frag_group = group_frag >= 1
    lone = is_frag_group & (nseg2 <= ramp_max_samples)
    nb_ok = np.ones(len(starts2), dtype=bool)
    nb_ok[1:] &= ~is_frag_group[:-1]
    nb_ok[:-1] &= ~is_frag_group[1:]
    lone &= nb_ok
    if not lone.any() or len(starts2) < 2:
        return starts2
    csum = np.concatenate(([0.0], np.cumsum(i)))
    mean_i = (csum[stops2] - csum[starts2]) / nseg2
    keep2 = np.ones(len(starts2), dtype=bool)
    idx = np.flatnonzero(lone)
    prev_d = np.where(idx > 0, np.abs(mean_i[idx] - mean_i[np.maximum(idx - 1, 0)]), np.inf)
    next_d = np.where(idx < len(starts2) - 1,
                      np.abs(mean_i[idx] - mean_i[np.minimum(idx + 1, len(starts2) - 1)]), np.inf)
    # a loaded ramp sample belongs with the loaded neighbour, a near-zero one with the rest
    is_rest = np.abs(mean_i) <= rest_tol
    prev_other = is_rest[np.maximum(idx - 1, 0)] != is_rest[idx]
    next_other = is_rest[np.minimum(idx + 1, len(starts2) - 1)] != is_rest[idx]
    prev_d = prev_d + np.where(prev_other, 1e12, 0.0)
    next_d = next_d + np.where(next_other, 1e12, 0.0)
    to_prev = prev_d <= next_d
    # a short loaded step between two rests (or a short rest between loads) is a real step
    stay = prev_other & next_other & (idx > 0) & (idx < len(starts2) - 1)
    idx, to_prev = idx[~stay], to_prev[~stay]
    keep2[idx[to_prev & (idx > 0)]] = False           # drop own start: joins previous
    nxt = idx[~to_prev] + 1
    keep2[nxt[nxt < len(starts2)]] = False             # drop next start: joins next
    keep2[0] = True
    return starts2[keep2]


def segment_steps(df: pd.DataFrame, *, rest_current_A: float | None = None,
                  config: SegmentConfig | None = None) -> pd.DataFrame:
    """Split a canonical record into steps and classify each one.

    Parameters
    ----------
    df : DataFrame
        Canonical cyclerkit record (``test_time_second``, ``voltage_volt``,
        ``current_ampere`` > 0 = charge; optionally ``step_count``/``step_id``
        and capacity columns).
    rest_current_A : float, optional
        |current| (A) below which a step is a rest.  Default: ``max(0.5 % of
        max |current|, 3 x current resolution, 4 x current noise)`` (the last
        two capped at 2 %).
    config : SegmentConfig, optional
        Other thresholds (pulse length, tolerances).

    Returns
    -------
    DataFrame
        One row per step: ``step`` (0..), ``start_row``, ``stop_row``
        (exclusive), ``kind`` (see :data:`KINDS`), ``t_start_s``, ``t_end_s``,
        ``duration_s``, ``current_mean_A``, ``current_std_A``, ``charge_Ah``
        (signed, + = charge; integrated within the step), ``v_start_V``,
        ``v_end_V``, ``n_samples``, ``dt_median_s``, plus ``current_max_abs_A``, ``current_median_A``,
        ``gap_before`` (a time gap precedes the step), ``gap_charge_Ah``
        (charge moved across that gap, from the capacity counter) and
        ``source_step`` (cycler step number, or -1 when detected).

    Raises
    ------
    DataError
        If the record lacks time, voltage or current, or has fewer than 2 rows.
    """
    cfg = config or SegmentConfig()
    if rest_current_A is not None:
        cfg = SegmentConfig(**{**cfg.__dict__, "rest_current_A": rest_current_A})
    t, v, i = _arrays(df)
    n = len(t)
    finite_i = np.where(np.isfinite(i), i, 0.0)
    max_abs = float(np.max(np.abs(finite_i))) if n else 0.0
    res = current_resolution_A(finite_i)
    # the resolution term matters only when it is small (a current logged in few distinct levels
    # makes the "resolution" the spacing of those levels)
    noise = current_noise_A(finite_i, max_abs)
    rest_tol = cfg.rest_current_A if cfg.rest_current_A is not None else \
        max(0.005 * max_abs, min(3 * res, 0.02 * max_abs), min(4 * noise, 0.02 * max_abs), 1e-9)
    i_range = float(finite_i.max() - finite_i.min())
    step_tol = max(cfg.step_tol_fraction * i_range, min(5 * res, 0.1 * i_range), min(6 * noise, 0.1 * i_range),
                   1e-9)

    dq, gaps, _src = interval_charge_Ah(df, gap_factor=cfg.gap_factor, gap_min_s=cfg.gap_min_s)
    charge_span = float(np.ptp(np.concatenate(([0.0], np.cumsum(dq))))) if n > 1 else 0.0
    gap_with_charge = gaps

    step_col = next((c for c in ("step_count", "step_id") if c in df.columns), None)
    if step_col is not None:
        s = df[step_col].to_numpy()
        starts = np.concatenate(([0], np.flatnonzero(s[1:] != s[:-1]) + 1))
    else:
        starts = _boundaries_from_current(finite_i, v, rest_tol, step_tol)
        starts = _merge_fragments(starts, n, finite_i, t, cfg.min_samples, rest_tol)
        # neighbouring detected segments that are both rests are one rest
        if len(starts) > 1:
            stops_ = np.append(starts[1:], n)
            c_ = np.concatenate(([0.0], np.cumsum(np.abs(finite_i))))
            is_rest = (c_[stops_] - c_[starts]) / (stops_ - starts) <= rest_tol
            keep = np.ones(len(starts), dtype=bool)
            keep[1:] = ~(is_rest[1:] & is_rest[:-1])
            starts = starts[keep]
    forced = np.flatnonzero(gap_with_charge) + 1
    starts = np.unique(np.concatenate((starts, forced)))
    stops = np.append(starts[1:], n)
    nseg = stops - starts

    # per-step aggregates via cumulative sums (vectorised)
    def seg_sum(x: np.ndarray) -> np.ndarray:
        c = np.concatenate(([0.0], np.cumsum(x)))
        return c[stops] - c[starts]

    mean_i = seg_sum(finite_i) / nseg
    var_i = np.maximum(seg_sum(finite_i ** 2) / nseg - mean_i ** 2, 0.0)
    std_i = np.sqrt(var_i)
    max_abs_i = np.maximum.reduceat(np.abs(finite_i), starts)
    min_i = np.minimum.reduceat(finite_i, starts)
    max_i = np.maximum.reduceat(finite_i, starts)
    # charge within each step: intervals whose both ends are inside the step
    dq_in = np.concatenate((dq, [0.0]))          # dq_in[k] = interval k -> k+1
    inside = np.ones(n, dtype=bool)
    inside[stops - 1] = False                     # interval leaving the step
    charge = seg_sum(np.where(inside, dq_in, 0.0))
    gap_before = np.zeros(len(starts), dtype=bool)
    gap_charge = np.zeros(len(starts))
    has_prev = starts > 0
    gap_before[has_prev] = gaps[starts[has_prev] - 1]
    gap_charge[has_prev] = np.where(gap_before[has_prev], dq[starts[has_prev] - 1], 0.0)

    # CV: over the rows where |I| has decayed below 95 % of the step's peak, the
    # voltage is flat (works for a CC-CV charge logged as one cycler step)
    step_of_row = np.repeat(np.arange(len(starts)), nseg)
    decayed = np.abs(finite_i) < 0.95 * max_abs_i[step_of_row]
    nd = seg_sum(decayed.astype(float))
    md = seg_sum(np.where(decayed, v, 0.0)) / np.maximum(nd, 1)
    sd = np.sqrt(np.maximum(seg_sum(np.where(decayed, v * v, 0.0)) / np.maximum(nd, 1) - md ** 2, 0.0))
    i_end = np.abs(finite_i[stops - 1])
    # robust spread of the current: fraction of rows far from the step's median current
    med_i = _group_median(finite_i, step_of_row, len(starts))
    far = np.abs(finite_i - med_i[step_of_row]) > np.maximum(0.1 * np.abs(med_i[step_of_row]), 3 * res + 1e-12)
    frac_far = seg_sum(far.astype(float)) / nseg

    # median dt within each step (rows sorted by step then dt)
    dt_rows = np.concatenate((np.diff(t), [np.nan]))
    dt_rows[stops - 1] = np.nan
    dt_med = _group_median(dt_rows, step_of_row, len(starts))

    duration = t[stops - 1] - t[starts]
    kind = np.empty(len(starts), dtype=object)
    rest = np.abs(mean_i) <= rest_tol
    charge_sign = mean_i > 0
    # a sign change counts when more than 2 % of the rows carry a clear current of the other sign
    # (one noisy sample at an edge is not a reversal)
    med_row = med_i[step_of_row]
    opposite = (np.sign(finite_i) == -np.sign(med_row)) & \
        (np.abs(finite_i) > np.maximum(rest_tol, 0.1 * np.abs(med_row)))
    sign_change = (min_i < -rest_tol) & (max_i > rest_tol) & (seg_sum(opposite.astype(float)) / nseg > 0.02)
    v_tol = np.maximum(3e-3, 1e-3 * np.abs(md))
    cv = (~rest) & (nd >= cfg.min_samples) & (sd < v_tol) & (i_end < 0.7 * max_abs_i) & ~sign_change
    dynamic = (~rest) & (~cv) & ((frac_far > cfg.dynamic_fraction) | sign_change)
    cc = (~rest) & (~cv) & (~dynamic)
    pulse = cc & ((duration < cfg.pulse_max_s) |
                  (np.abs(charge) < cfg.pulse_max_fraction * max(charge_span, 1e-12)))
    kind[rest] = "rest"
    kind[cv & charge_sign] = "cv_charge"
    kind[cv & ~charge_sign] = "cv_discharge"
    kind[dynamic] = "dynamic"
    kind[cc & ~pulse & charge_sign] = "cc_charge"
    kind[cc & ~pulse & ~charge_sign] = "cc_discharge"
    kind[pulse & charge_sign] = "pulse_charge"
    kind[pulse & ~charge_sign] = "pulse_discharge"

    src = df[step_col].to_numpy()[starts].astype("int64") if step_col else np.full(len(starts), -1, dtype="int64")
    out = pd.DataFrame({
        "step": np.arange(len(starts), dtype="int64"),
        "start_row": starts.astype("int64"),
        "stop_row": stops.astype("int64"),
        "kind": pd.Series(kind, dtype=object).astype(str).to_numpy(),
        "t_start_s": t[starts],
        "t_end_s": t[stops - 1],
        "duration_s": duration,
        "current_mean_A": mean_i,
        "current_std_A": std_i,
        "charge_Ah": charge,
        "v_start_V": v[starts],
        "v_end_V": v[stops - 1],
        "n_samples": nseg.astype("int64"),
        "dt_median_s": dt_med,
        "current_max_abs_A": max_abs_i,
        "current_median_A": med_i,
        "gap_before": gap_before,
        "gap_charge_Ah": gap_charge,
        "source_step": src,
    })
    out.attrs["rest_current_A"] = rest_tol
    out.attrs["step_tol_A"] = step_tol
    out.attrs["current_resolution_A"] = res
    out.attrs["charge_span_Ah"] = charge_span
    out.attrs["boundaries_from"] = step_col or "current changes"
    return out


def _group_median(x: np.ndarray, group: np.ndarray, ngroups: int) -> np.ndarray:
    """Median of *x* per group ignoring NaN.

    Rows of one group are usually contiguous (*group* non-decreasing, as the step of each
    row is): then each group's two middle values are found by partitioning its slice,
    O(n) overall; otherwise one lexsort of all rows."""
    ok = np.isfinite(x)
    xs, gs = x[ok], group[ok]
    out = np.full(ngroups, np.nan)
    if len(xs) == 0:
        return out
    if np.all(gs[1:] >= gs[:-1]):
        counts = np.bincount(gs, minlength=ngroups)
        first = np.concatenate(([0], np.cumsum(counts)[:-1]))
        for g in np.flatnonzero(counts):
            n, a = int(counts[g]), int(first[g])
            lo, hi = (n - 1) // 2, n // 2
            part = np.partition(xs[a:a + n], (lo, hi)) if n > 2 else np.sort(xs[a:a + n])
            out[g] = 0.5 * (part[lo] + part[hi])
        return out
    order = np.lexsort((xs, gs))
    xs, gs = xs[order], gs[order]
    counts = np.bincount(gs, minlength=ngroups)
    first = np.concatenate(([0], np.cumsum(counts)[:-1]))
    has = counts > 0
    lo = first[has] + (counts[has] - 1) // 2
    hi = first[has] + counts[has] // 2
    out[has] = 0.5 * (xs[lo] + xs[hi])
    return out
