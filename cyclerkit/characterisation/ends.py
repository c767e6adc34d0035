"""Where the OCV reaches the voltage limits, and the SOC scale anchored there.

The coulomb count of a test runs between a fully charged state (end of a CV
charge, where the current is small but not zero) and a loaded cut-off (where
the over-potential leaves charge in the cell): neither is where the relaxed
voltage equals the limit.  :func:`voltage_limit_ends` extrapolates the charge
left at each end (the CV current tail at the top, the loaded slope at the
bottom); :func:`anchor_voltage_limits` rescales every test's SOC so that 1 and
0 sit there, and the capacity is the charge between them.
:func:`common_capacity` picks the capacity the SOC is counted with first.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError
from .analysis import TestAnalysis


def cv_tail_extension(test: TestAnalysis, rest_step: int, tail_fraction: float = 0.3) -> float | None:
    """SOC still to go from the end of the CV charge before *rest_step* to zero current
    (linear extrapolation of current vs counted charge over the last part of the CV), or None."""
    st = test.steps
    pos = np.nonzero(st["step"].astype(int).to_numpy() == rest_step)[0]
    if not pos.size or pos[0] == 0:
        return None
    k = int(pos[0]) - 1
    if str(st["kind"].iloc[k]) != "cv_charge":
        return None
    a, b = int(st["start_row"].iloc[k]), int(st["stop_row"].iloc[k])
    i = test.df["current_ampere"].to_numpy(float)[a:b]
    s = test.soc[a:b]
    if i.size < 10 or not np.all(np.isfinite(s)):
        return None
    # the decaying part: current below twice its final value, at least the last tail_fraction of the charge
    i_end = float(np.median(i[-max(3, i.size // 50):]))
    if i_end <= 0:
        return None
    m = (i <= 2.5 * i_end) | (s >= s[-1] - tail_fraction * (s[-1] - s[0]))
    m &= i > 0
    if m.sum() < 5 or np.ptp(s[m]) <= 0:
        return None
    slope = float(np.polyfit(s[m], i[m], 1)[0])          # A per unit SOC, negative
    if slope >= 0:
        return None
    return i_end / -slope


@dataclass
class LimitEnds:
    """Where the OCV reaches the voltage limits, in the SOC units of a coulomb-counted trace."""

    s_lo: float | None
    s_hi: float | None
    notes: list[str] = field(default_factory=list)
    #: OCV slope (V per unit SOC) used at each end: the steeper end is the firmer anchor
    slope_lo: float = float("nan")
    slope_hi: float = float("nan")


def voltage_limit_ends(test: TestAnalysis, v_min: float, v_max: float, *,
                       max_extrapolation: float = 0.05, slope_window: float = 0.01) -> LimitEnds:
    """SOC (in *test.soc* units) at which the OCV would reach *v_max* and *v_min*.

    The coulomb count of a test runs between a fully charged state (end of a
    CV charge, where the current is small but not zero) and a loaded cut-off
    (where the over-potential ``I R`` leaves charge in the cell): neither end
    is exactly where the relaxed voltage equals the limit.  Anchoring SOC 0 and
    1 at the OCV limits, the missing charge at each end is extrapolated:

    * top: from the highest OCV point along the secant of the two highest points;
    * bottom: from the OCV point of the rest after the last discharge to the cut-off,
      along the slope of the *loaded* voltage over the last ``slope_window`` of
      SOC of that discharge (the OCV is steepest there and the loaded curve
      follows its slope; the secant of two 10 % apart OCV points would not).

    An end farther than *max_extrapolation* from a measured point is not used (None).
    """
    pts = test.ocv_points
    notes: list[str] = []
    if pts is None or len(pts) < 2:
        return LimitEnds(None, None, ["fewer than two OCV points"])
    p = pts[np.isfinite(pts["ocv_V"].to_numpy(float))].sort_values("soc")
    s_pts, v_pts = p["soc"].to_numpy(float), p["ocv_V"].to_numpy(float)
    s_hi = None
    slope_hi = slope_lo = float("nan")
    top = int(np.argmax(s_pts))
    below = np.nonzero(s_pts < s_pts[top] - 0.02)[0]
    v_top = float(v_pts[top])
    v_top_raw = v_top
    br = p["branch"].astype(str).to_numpy()
    if br[top] == "charge":
        # the top point is on the charge branch: move it to the mean curve with the
        # hysteresis measured at the highest SOC where both branches were seen
        chg, dch = p[br == "charge"], p[br == "discharge"]
        if len(chg) >= 2 and len(dch) >= 1:
            s_h = float(min(chg["soc"].iloc[:-1].max() if len(chg) > 1 else np.nan, dch["soc"].max()))
            if np.isfinite(s_h):
                h = float(np.interp(s_h, chg["soc"], chg["ocv_V"]) - np.interp(s_h, dch["soc"], dch["ocv_V"]))
                if 0 <= h < 0.05:
                    v_top -= 0.5 * h
    if below.size:
        j = int(below[-1])
        slope = (v_top - v_pts[j]) / (s_pts[top] - s_pts[j])
        if slope > 0:
            ds = max(v_max - v_top, 0.0) / slope
            if ds <= max_extrapolation:
                s_hi = float(s_pts[top] + ds)
                slope_hi = float(slope)
            else:
                notes.append(f"highest OCV point {v_pts[top]:.3f} V is {ds:.3f} SOC below {v_max:.3f} V")
    # If the top point rests after a CV charge, its tail says more than the secant (which
    # misses a steep top, e.g. LFP): late in the CV the current follows I ~ (v_max - OCV)/R,
    # so it reaches 0 -- the (charge-branch) OCV reaches v_max -- a charge I_end / |dI/dq|
    # after the CV end.  The mean curve lies half the hysteresis further (secant slope).
    cv_ds = cv_tail_extension(test, int(p["step"].iloc[top]))
    if cv_ds is not None and s_hi is not None:
        h_ds = max(v_top_raw - v_top, 0.0) / slope_hi if np.isfinite(slope_hi) and slope_hi > 0 else 0.0
        if cv_ds + h_ds <= max_extrapolation:
            s_hi = float(s_pts[top] + cv_ds + h_ds)
    s_lo = None
    st = test.steps
    kinds = st["kind"].astype(str).to_numpy()
    cand = [k for k in range(len(st) - 1) if kinds[k] in ("cc_discharge", "pulse_discharge")
            and abs(float(st["v_end_V"].iloc[k]) - v_min) <= 0.02 and kinds[k + 1] == "rest"]
    steps_with_ocv = set(p["step"].astype(int).tolist())
    cand = [k for k in cand if int(st["step"].iloc[k + 1]) in steps_with_ocv]
    if cand:
        k = cand[-1]
        a, b = int(st["start_row"].iloc[k]), int(st["stop_row"].iloc[k])
        soc_k = test.soc[a:b]
        v_k = test.df["voltage_volt"].to_numpy(float)[a:b]
        m = soc_k <= soc_k[-1] + slope_window
        row = p[p["step"].astype(int) == int(st["step"].iloc[k + 1])].iloc[0]
        if m.sum() >= 5 and np.ptp(soc_k[m]) > 0:
            slope = float(np.polyfit(soc_k[m], v_k[m], 1)[0])
            if slope > 0:
                ds = max(float(row["ocv_V"]) - v_min, 0.0) / slope
                if ds <= max_extrapolation:
                    s_lo = float(row["soc"] - ds)
                    slope_lo = slope
                else:
                    notes.append(f"OCV after the last discharge {row['ocv_V']:.3f} V is {ds:.3f} SOC above "
                                 f"{v_min:.3f} V")
    else:
        notes.append("no rest after a discharge to the lower cut-off")
    return LimitEnds(s_lo, s_hi, notes, slope_lo, slope_hi)


def common_capacity(tests: list[TestAnalysis], capacity_Ah: float | None, t_ref_C: float, partial: bool,
                    flags: list[str]) -> tuple[float, float]:
    """Capacity (Ah) and coulombic efficiency for the SOC of every test.

    The user's capacity (with the median measured efficiency), else the estimate
    of the test nearest *t_ref_C* (degC), so SOC is on one scale at all temperatures.
    """
    if capacity_Ah is not None:
        etas = [t.capacity.coulombic_efficiency for t in tests if t.capacity is not None]
        return float(capacity_Ah), float(np.median(etas)) if etas else 1.0
    have = [t for t in tests if t.capacity is not None and np.isfinite(t.capacity.capacity_Ah)]
    if not have:
        raise DataError("the capacity could not be determined from any file (no full discharge between "
                        "voltage limits): give --capacity-Ah")
    ref = min(have, key=lambda t: abs(t.temperature_C - t_ref_C))
    for t in tests:
        if t.capacity is None:
            flags.append(f"{t.label}: capacity not measurable in this test; "
                         f"{ref.capacity.capacity_Ah:.4g} Ah from the {ref.label} test used")
    eta = float(ref.capacity.coulombic_efficiency)
    measured = [t for t in have if any("full cycle" in n and "from" in n for n in t.capacity.notes)]
    if ref not in measured and measured:
        # the efficiency is the cell's: measured in another test, it still counts the charge here
        eta = float(np.median([t.capacity.coulombic_efficiency for t in measured]))
        flags.append(f"coulombic efficiency {eta:.4f} (charge counted in / out over a full cycle of the "
                     f"{', '.join(t.label for t in measured)} test(s)) applied to the charge of every test, so "
                     "that coulomb counting does not drift between the record's empty and full states")
    return float(ref.capacity.capacity_Ah), eta


def anchor_voltage_limits(tests: list[TestAnalysis], cap: float, user_capacity: bool, t_ref_C: float,
                          flags: list[str]) -> float:
    """Put SOC 1 and 0 where the OCV reaches the highest and lowest voltage of the tests.

    Each test's SOC trace and OCV points are rescaled in place (anchored at the
    steeper end where both are seen, see :func:`voltage_limit_ends`); returns
    the capacity (Ah) between the limits in the test nearest *t_ref_C* (degC),
    or *cap* where the user gave it or no anchor was found.  Without a bottom
    anchor, SOC 0 is the deepest discharge of the tests.
    """
    have = [t for t in tests if t.soc is not None and t.ocv_points is not None and len(t.ocv_points)]
    if not have:
        return cap
    v_all = np.concatenate([t.df["voltage_volt"].to_numpy(float) for t in have])
    v_min, v_max = float(np.nanmin(v_all)), float(np.nanmax(v_all))
    # the upper limit is the CV level where there is one (a single sample's max carries its noise)
    cv = []
    for t in have:
        st = t.steps
        for k in np.nonzero(st["kind"].astype(str).to_numpy() == "cv_charge")[0]:
            a, b = int(st["start_row"].iloc[k]), int(st["stop_row"].iloc[k])
            vv = t.df["voltage_volt"].to_numpy(float)[a:b]
            cv.append(float(np.median(vv[vv >= np.nanmax(vv) - 0.005])))
    if cv:
        v_max = float(np.median(cv))
    ends = {id(t): voltage_limit_ends(t, v_min, v_max) for t in have}
    new_cap = cap
    not_anchored = None
    if not user_capacity:
        ref = min(have, key=lambda t: abs(t.temperature_C - t_ref_C))
        e = ends[id(ref)]
        if e.s_lo is not None and e.s_hi is not None and e.s_hi > e.s_lo:
            new_cap = cap * (e.s_hi - e.s_lo)
            flags.append(f"capacity {new_cap:.4g} Ah: the charge between the states where the OCV reaches "
                         f"{v_min:.3f} / {v_max:.3f} V ({ref.label} test; its counted full discharge gave "
                         f"{cap:.4g} Ah, which stops short of them by the over-potential at the test current). "
                         "The OCV table itself ends at the measured rests. Give --capacity-Ah to use the rated value")
        else:
            if getattr(getattr(ref, "capacity", None), "method", None) == "charge_span":
                # no full discharge at all: the number is what this record happened to move
                not_anchored = (f"capacity {cap:.4g} Ah is only the charge the {ref.label} test moved (no "
                                f"discharge from full to the cut-off in it; voltage {v_min:.3f}..{v_max:.3f} V), a "
                                "lower bound of the cell's capacity: every SOC in the tables is on that scale. "
                                "Give the rated or measured capacity with --capacity-Ah (and --soc0 where the "
                                "record does not start full)")
            else:
                not_anchored = (f"capacity {cap:.4g} Ah from the counted full discharge of the {ref.label} test, "
                                f"not extended to the OCV limits ({'; '.join(e.notes)}): SOC 0 and 1 are the "
                                "test's own empty and full states. A rest after the discharge to the cut-off would "
                                "place SOC 0 where the relaxed voltage is the cut-off; --capacity-Ah overrides")
    for t in have:
        e = ends[id(t)]
        top = e.s_hi if e.s_hi is not None else 1.0
        if (e.s_lo is not None and not user_capacity and e.s_hi is not None
                and e.slope_lo > e.slope_hi and abs(1.0 - (top - e.s_lo) * cap / new_cap) < 0.02):
            # both ends seen: anchor at the steeper one (a mV of OCV error moves it least;
            # the entropic change of the OCV with temperature shifts the flat end most)
            top = e.s_lo + new_cap / cap
        if e.s_hi is not None:
            t.ocv_at_1_V = v_max
        if e.s_lo is not None and not user_capacity and abs(1.0 - (top - e.s_lo) * cap / new_cap) < 0.01:
            t.ocv_at_0_V = v_min
        t.soc = 1.0 - (top - t.soc) * cap / new_cap
        t.ocv_points = t.ocv_points.copy()
        t.ocv_points["soc"] = 1.0 - (top - t.ocv_points["soc"].to_numpy(float)) * cap / new_cap
        if e.s_hi is None:
            t.flags.append(f"{t.label}: SOC 1 is the end of the CV charge ({'; '.join(e.notes)}): a rest after "
                           "the full charge would let it be placed where the relaxed voltage is the upper limit")
    grown = False
    if not user_capacity and new_cap == cap:
        # no OCV anchor at the bottom: SOC 0 is the deepest state any test reached (a test
        # that starts or ends below the reference's loaded cut-off would leave the tables)
        lo = min(float(np.nanmin(t.soc)) for t in have)
        if lo < -0.005:
            grow = 1.0 - lo
            for t in have:
                t.soc = 1.0 - (1.0 - t.soc) / grow
                t.ocv_points["soc"] = 1.0 - (1.0 - t.ocv_points["soc"].to_numpy(float)) / grow
            flags.append(f"capacity {cap * grow:.4g} Ah: SOC 0 is the deepest discharge reached in any of the "
                         f"tests; the reference test's counted full discharge ({cap:.4g} Ah) ends "
                         f"{-lo * cap:.3g} Ah above it. All tests then share one SOC scale; --capacity-Ah overrides")
            new_cap = cap * grow
            grown = True
    if not grown and not user_capacity and not_anchored:
        flags.append(not_anchored)
    return new_cap
