"""The per-temperature parameter table on the SOC grid (METHOD.md §3-4).

:func:`build_table` maps what one test measured onto the SOC grid, one block
of columns at a time:

* **OCV** (:func:`_ocv_columns`): both branches from the rests (PCHIP,
  :func:`.ocv.ocv_table`, never extrapolated silently), between the rests of
  each pulse set the OCV its fit found, elsewhere the knees next to the ends
  from the IR-corrected loaded voltage (:mod:`.pseudo_ocv`); both flagged
  ``ocv_from_loaded_curve``.  Nothing beyond the measured rests and loaded
  curves: the voltage limits are not written at SOC 0 / 1 (the nearest
  measured value is held within ``max_extrapolation``, flagged
  ``extrapolated``); a branch not measured at a SOC is derived from the other
  with the nearest measured hysteresis (``ocv_branch_derived``);
* **R0** (:func:`_r0_columns`): charge / discharge edges and their mean,
  implausible edges left out (flagged);
* **RC pairs** (:func:`_rc_pair_columns`): from the fits with no parameter at
  a bound where there are enough, else per pair from the fits resolving it,
  the 1-RC refits of short rests, or (flagged) the bounded fits; ``at_bound``
  names the bounded parameters of the fits a row was built from;
* **bandwidth** (:func:`_bandwidth_columns`): measured, and the model's.

Point values are interpolated linearly in SOC (:func:`.grid.points_to_grid`);
a grid point up to ``max_extrapolation`` outside the measured range takes the
nearest value and is flagged ``extrapolated``; further out it is NaN.  The
table is built twice: the second pass uses the first pass's R0 / RC columns
for the over-potential of the loaded OCV knees.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from . import spectrum as _spectrum
from ..errors import DataError
from .analysis import TestAnalysis
from .grid import points_to_grid
from .pseudo_ocv import loaded_pseudo_ocv
from .rc_table import rc_pair_columns


def build_table(test: TestAnalysis, grid: np.ndarray, n_rc: int, *,
                max_extrapolation: float = 0.05, threshold: float = _spectrum.DEFAULT_THRESHOLD) -> pd.DataFrame:
    """Per-temperature table of *test* on the SOC *grid* (fractions).

    Parameters
    ----------
    test : TestAnalysis
        A test with its SOC, OCV points, R0 points and RC fits.
    grid : ndarray
        SOC grid (fractions, ascending).
    n_rc : int
        RC pairs of the table.
    max_extrapolation : float
        SOC distance (fraction) outside the measured points within which the
        nearest value is used (flagged ``extrapolated``); NaN beyond.
    threshold : float
        Normalised amplitude that defines the model bandwidth (see :mod:`.spectrum`).

    Returns
    -------
    DataFrame
        One row per grid point; columns described in docs/parameters.md.
    """
    # the first pass only gives the R0 / RC by SOC for the loaded-curve over-potential (no OCV
    # columns: they do not enter R0 / RC); its flags are dropped, the second pass raises them again
    n_flags = len(test.flags)
    first = _table_pass(test, grid, n_rc, max_extrapolation=max_extrapolation, threshold=threshold,
                        model_tab=None, bandwidth=False, ocv=False)
    del test.flags[n_flags:]
    keep = ["soc", "r0_ohm"] + [c for k in range(1, n_rc + 1) for c in (f"r{k}_ohm", f"tau{k}_s")]
    out = _table_pass(test, grid, n_rc, max_extrapolation=max_extrapolation, threshold=threshold,
                      model_tab=first[keep])
    test.flags[:] = list(dict.fromkeys(test.flags))
    return out


def _table_pass(test: TestAnalysis, grid: np.ndarray, n_rc: int, *, max_extrapolation: float, threshold: float,
                model_tab: pd.DataFrame | None, bandwidth: bool = True, ocv: bool = True) -> pd.DataFrame:
    """One pass of :func:`build_table`; *model_tab* (R0 / RC by SOC) gives the loaded-curve
    over-potential; *bandwidth* / *ocv* False leave the bandwidth / OCV columns out."""
    out = pd.DataFrame({"soc": grid})
    extrapolated = _ocv_columns(out, test, grid, max_extrapolation, model_tab) if ocv else np.zeros(grid.size, bool)
    rc = pd.DataFrame({"soc": grid})
    ext_rc = rc_pair_columns(rc, test, grid, n_rc, max_extrapolation)
    extrapolated |= _r0_columns(out, test, grid, max_extrapolation)
    for c in rc.columns[1:]:
        out[c] = rc[c].to_numpy()
    extrapolated |= ext_rc
    if bandwidth:
        _bandwidth_columns(out, test, grid, n_rc, max_extrapolation, threshold)
    out["extrapolated"] = extrapolated
    out.insert(0, "temperature_C", test.temperature_C)
    return out


# ------------------------------------------------------------------------------------------ OCV

def _ocv_columns(out: pd.DataFrame, test: TestAnalysis, grid: np.ndarray, max_extrapolation: float,
                 model_tab: pd.DataFrame | None) -> np.ndarray:
    """OCV branches, mean and hysteresis into *out*; returns the rows held from a far point."""
    ext = np.zeros(grid.size, bool)
    for c in ("ocv_V", "ocv_charge_V", "ocv_discharge_V", "hysteresis_mV"):
        out[c] = np.nan
    out["n_ocv"] = 0
    out["ocv_branch_derived"] = ""
    pts = test.ocv_points
    if pts is not None and len(pts):
        pts = pts[np.isfinite(pts["ocv_V"].to_numpy(float)) & np.isfinite(pts["soc"].to_numpy(float))]
    if pts is None or not len(pts):
        return ext
    chg, dch, ext = _branch_curves(test, pts, grid, max_extrapolation)
    out["ocv_from_loaded_curve"] = False
    covered = _fill_from_pulse_sets(out, test, grid, chg, dch)
    _fill_knees_from_loaded_curve(out, test, pts, grid, chg, dch, model_tab, skip=covered)
    loaded = out["ocv_from_loaded_curve"].to_numpy(bool)
    chg, dch = _rising(chg, loaded), _rising(dch, loaded)
    h_at = _measured_hysteresis(pts, grid, chg, dch)
    chg, dch, derived = _derive_missing_branches(pts, grid, chg, dch, h_at)
    out["ocv_charge_V"], out["ocv_discharge_V"] = chg, dch
    # the mean of the two curves (a derived branch carries the nearest measured hysteresis,
    # 0 where none was measured, so the mean is then the measured branch)
    out["ocv_V"] = 0.5 * (chg + dch)
    anchored = np.zeros(grid.size, bool)
    for s_end, v_end in ((0.0, test.ocv_at_0_V), (1.0, test.ocv_at_1_V)):
        if v_end is not None:
            anchored |= np.abs(grid - s_end) < 1e-9
    out["hysteresis_mV"] = np.where((derived == "") & ~anchored, (chg - dch) * 1e3, np.nan)
    out["ocv_branch_derived"] = derived
    out["n_ocv"] = points_to_grid(pts["soc"].to_numpy(float), np.ones(len(pts)), grid)[3]
    return ext


def _branch_curves(test: TestAnalysis, pts: pd.DataFrame, grid: np.ndarray, max_extrapolation: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Charge and discharge OCV (V) on the grid from the rests, and the extrapolated rows."""
    from . import ocv as _ocv
    ext = np.zeros(grid.size, bool)
    try:
        tab = _ocv.ocv_table(pts, grid)
    except DataError as exc:
        test.flags.append(f"{test.label}: OCV table: {exc}")
        tab = None
    br_cols = {}
    for branch, c in (("charge", "ocv_charge_V"), ("discharge", "ocv_discharge_V")):
        col = np.full(grid.size, np.nan)
        br = pts[pts["branch"].astype(str) == branch]
        if len(br):
            bs = br["soc"].to_numpy(float)
            if tab is not None and c in tab.columns:
                col = np.interp(grid, tab["soc"].to_numpy(float), tab[c].to_numpy(float))
            # PCHIP must not extrapolate silently: nearest value within the margin, flagged; NaN beyond
            val, _, e, _, _, _ = points_to_grid(bs, br["ocv_V"].to_numpy(float), grid,
                                                max_extrapolation=max_extrapolation)
            outside = (grid < bs.min() - 1e-9) | (grid > bs.max() + 1e-9)
            col[outside] = val[outside]
            if bs.size == 1:
                col = val
            ext |= e & np.isfinite(col)
        br_cols[c] = col
    return br_cols["ocv_charge_V"], br_cols["ocv_discharge_V"], ext


def _fill_from_pulse_sets(out: pd.DataFrame, test: TestAnalysis, grid: np.ndarray, chg: np.ndarray,
                          dch: np.ndarray) -> np.ndarray:
    """Between the rests of each pulse set, the OCV its fit found (the CC move's loaded voltage
    corrected by the fitted over-potential, :func:`.rc_pulse_set.set_ocv_curves`), in place;
    returns the rows set (flagged ``ocv_from_loaded_curve``)."""
    done = np.zeros(grid.size, bool)
    # where sets overlap (the record's first and last discharges into the cut-off, whose SOC
    # the coulomb count places a little apart), the set closed by measured rests wins
    rank = {"closed": 0, "after_gap": 0, "open_start": 1, "open_end": 2}
    for c in sorted(getattr(test, "set_ocv_curves", []) or [], key=lambda c: rank.get(c.get("kind"), 3)):
        s, v = c["soc"], c["ocv_V"]
        m = (grid >= s.min() - 1e-9) & (grid <= s.max() + 1e-9) & ~done
        if not m.any():
            continue
        col = chg if c["branch"] == "charge" else dch
        col[m] = np.interp(grid[m], s, v)
        done |= m
    out.loc[done, "ocv_from_loaded_curve"] = True
    return done


def _rising(v: np.ndarray, loaded: np.ndarray) -> np.ndarray:
    """*v* (one branch's OCV along the ascending grid) made non-decreasing by weighted
    isotonic least squares (pool-adjacent-violators): where loaded-curve pieces of two sets
    meet (an open start's charge from empty and the final discharge into the cut-off, their
    SOC a coulomb count apart) the join can step down; the rests' values (weight 1e6) stay."""
    out = np.asarray(v, float).copy()
    ok = np.flatnonzero(np.isfinite(out))
    if ok.size < 2 or np.all(np.diff(out[ok]) >= 0):
        return out
    val, wt, n = [], [], []
    for x, w in zip(out[ok], np.where(loaded[ok], 1.0, 1e6)):
        val.append(x), wt.append(w), n.append(1)
        while len(val) > 1 and val[-2] > val[-1]:
            w2 = wt[-2] + wt[-1]
            val[-2] = (val[-2] * wt[-2] + val[-1] * wt[-1]) / w2
            wt[-2], n[-2] = w2, n[-2] + n[-1]
            del val[-1], wt[-1], n[-1]
    out[ok] = np.repeat(val, n)
    return out


def _fill_knees_from_loaded_curve(out: pd.DataFrame, test: TestAnalysis, pts: pd.DataFrame, grid: np.ndarray,
                                  chg: np.ndarray, dch: np.ndarray, model_tab: pd.DataFrame | None,
                                  skip: np.ndarray | None = None) -> None:
    """Fill the OCV knees next to the ends (in *chg* / *dch*, in place) from the loaded voltage.

    The knee between the bottom (top) rest and the rest above (below) it, 10 %
    apart where the curve bends most, comes from the loaded voltage of the CC
    (CC-CV) step joining them, IR-corrected: pseudo-OCV = V + eta.
    """
    for col, pc in ((dch, loaded_pseudo_ocv(test, pts, "discharge", model_tab=model_tab)),
                    (chg, loaded_pseudo_ocv(test, pts, "charge", top=True, model_tab=model_tab))):
        if pc is None:
            continue
        ps, pv, s_start = pc
        m = (grid > ps[0] + 1e-9) & (grid < ps[-1] - 1e-9)
        pv = pv + _knee_offset(test, col is chg, ps, pv)
        if skip is not None:
            m &= ~skip
        # near the rest the step started from (the flat side) the rests' PCHIP is as good;
        # blend into the loaded curve over 0.05 SOC towards the knee
        w = np.clip(np.abs(grid[m] - s_start) / 0.05, 0.0, 1.0)
        old_v = col[m]
        new_v = np.interp(grid[m], ps, pv)
        col[m] = np.where(np.isfinite(old_v), w * new_v + (1 - w) * old_v, new_v)
        out.loc[m, "ocv_from_loaded_curve"] = True


def _knee_offset(test: TestAnalysis, charge: bool, ps: np.ndarray, pv: np.ndarray) -> float:
    """Shift (V) that joins a loaded-curve knee to a pulse-set OCV curve overlapping its range
    (the set's own fit of the same data is the firmer one), 0 where none overlaps."""
    for c in getattr(test, "set_ocv_curves", []) or []:
        if (c["branch"] == "charge") != charge:
            continue
        s, v = c["soc"], c["ocv_V"]
        lo, hi = max(s.min(), ps.min()), min(s.max(), ps.max())
        if hi <= lo:
            continue
        # at the overlap's end nearest the knee's far end (the cut-off side)
        at = lo if abs(lo - ps.min()) >= abs(hi - ps.max()) else hi
        return float(np.interp(at, s, v) - np.interp(at, ps, pv))
    return 0.0


def _measured_hysteresis(pts: pd.DataFrame, grid: np.ndarray, chg: np.ndarray, dch: np.ndarray
                         ) -> Callable[[float], float]:
    """``h(soc)``: charge - discharge OCV (V) interpolated between the grid points where
    both branches were measured around (not held from a far point); 0 where never."""
    both = np.isfinite(chg) & np.isfinite(dch)
    for branch in ("charge", "discharge"):
        bs_ = pts[pts["branch"].astype(str) == branch]["soc"].to_numpy(float)
        if bs_.size:
            both &= (grid >= bs_.min() - 1e-9) & (grid <= bs_.max() + 1e-9)
    hyst = np.where(both, chg - dch, np.nan)

    def h_at(sv: float) -> float:
        if not both.any():
            return 0.0
        return float(np.interp(sv, grid[both], hyst[both]))
    return h_at


def _derive_missing_branches(pts: pd.DataFrame, grid: np.ndarray, chg: np.ndarray, dch: np.ndarray,
                             h_at: Callable[[float], float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both branches everywhere either is known: ``(chg, dch, derived)``, *derived*
    naming the branch derived from the other at each row ('' where both measured).

    Beyond a branch's own last rest the other branch (with the nearest measured
    hysteresis) is a better guess than interpolating towards the anchored limit;
    a branch not measured at a SOC is derived from the other with the nearest
    measured hysteresis (0 when the test never showed both): the model needs both curves.
    """
    derive_c = np.zeros(grid.size, bool)
    derive_d = np.zeros(grid.size, bool)
    bc = pts[pts["branch"].astype(str) == "charge"]["soc"].to_numpy(float)
    bd = pts[pts["branch"].astype(str) == "discharge"]["soc"].to_numpy(float)
    interior = (np.abs(grid) > 1e-9) & (np.abs(grid - 1) > 1e-9)
    if bc.size and bd.size:
        derive_c = interior & (grid < bc.min() - 1e-9) & (grid >= bd.min() - 1e-9) & np.isfinite(dch)
        derive_d = interior & (grid > bd.max() + 1e-9) & (grid <= bc.max() + 1e-9) & np.isfinite(chg)
        hh = np.array([h_at(x) for x in grid])
        chg[derive_c] = dch[derive_c] + hh[derive_c]
        dch[derive_d] = chg[derive_d] - hh[derive_d]
    derived = np.array([""] * grid.size, dtype=object)
    h_fill = np.array([h_at(x) for x in grid])
    dc = ~np.isfinite(chg) & np.isfinite(dch)
    dd = ~np.isfinite(dch) & np.isfinite(chg)
    chg = np.where(dc, dch + h_fill, chg)
    dch = np.where(dd, chg - h_fill, dch)
    derived[dc | derive_c] = "charge"
    derived[dd | derive_d] = "discharge"
    return chg, dch, derived


# ------------------------------------------------------------------------------------------- R0

def _r0_columns(out: pd.DataFrame, test: TestAnalysis, grid: np.ndarray, max_extrapolation: float) -> np.ndarray:
    """R0 per direction, their mean and its standard error into *out*; returns the extrapolated rows."""
    ext = np.zeros(grid.size, bool)
    out["r0_ohm"] = np.nan
    out["r0_charge_ohm"] = np.nan
    out["r0_discharge_ohm"] = np.nan
    out["r0_stderr_ohm"] = np.nan
    out["n_r0"] = 0
    r0 = test.r0_points
    if r0 is None or not len(r0):
        return ext
    r0 = _plausible_r0_edges(test, r0)
    both_dirs = []
    for d in ("charge", "discharge"):
        sub = r0[r0["direction"] == d]
        if len(sub):
            val, se, e, n, _, _ = points_to_grid(sub["soc"].to_numpy(float), sub["r0_ohm"].to_numpy(float),
                                                 grid, max_extrapolation=max_extrapolation)
            out[f"r0_{d}_ohm"] = val
            both_dirs.append((val, se, e))
    vals = np.vstack([b[0] for b in both_dirs])
    out["r0_ohm"] = np.nanmean(np.where(np.isfinite(vals), vals, np.nan), axis=0) \
        if np.isfinite(vals).any() else np.nan
    _, se_all, ext_all, n_all, _, _ = points_to_grid(r0["soc"].to_numpy(float), r0["r0_ohm"].to_numpy(float),
                                                     grid, max_extrapolation=max_extrapolation)
    out["r0_stderr_ohm"] = se_all
    out["n_r0"] = n_all
    out["r0_edges_ohm"] = out["r0_ohm"].to_numpy(float)
    out["r0_source"] = "edges"
    _r0_from_pulse_sets(out, test, grid, float(np.median(r0["r0_ohm"])), max_extrapolation)
    return ext | (ext_all & np.isfinite(out["r0_ohm"].to_numpy(float)))


def _r0_from_pulse_sets(out: pd.DataFrame, test: TestAnalysis, grid: np.ndarray, r0_edges: float,
                        max_extrapolation: float) -> None:
    """Where the table's RC pairs come from the pulse-set fits, R0 comes from them too (one
    decomposition: the set fit's R0 is what its pairs were fitted with; the edge value also
    holds the RC response during the first sample's delay).  Only set values within a factor
    1.5 of the edges' median are used; ``r0_edges_ohm`` keeps the edge value."""
    sets = getattr(test, "set_fits", None)
    if getattr(test, "rc_family", "") != "pulse-set fits" or sets is None or "r0_identified" not in sets.columns:
        return
    # every set whose pairs the table uses (its R0 identified, or held at the edges' value by
    # the fit, which then fitted its pairs to it) and within a factor 1.5 of the edges
    ok = np.isfinite(sets["r0_ohm"].to_numpy(float)) & \
        (sets["r0_ohm"].between(r0_edges / 2.5, r0_edges * 2.5)).to_numpy()
    if "kind" in sets.columns:
        ok &= (sets["kind"].astype(str) != "open_start").to_numpy()
    if ok.sum() < 2:
        return
    use = sets[ok]
    val, se, _, _, _, _ = points_to_grid(use["soc"].to_numpy(float), use["r0_ohm"].to_numpy(float), grid,
                                         stderr=use["r0_stderr_ohm"].to_numpy(float),
                                         max_extrapolation=max_extrapolation)
    have = np.isfinite(val)
    out.loc[have, "r0_ohm"] = val[have]
    out.loc[have, "r0_stderr_ohm"] = se[have]
    out.loc[have, "r0_source"] = "pulse-set fits"


def _plausible_r0_edges(test: TestAnalysis, r0: pd.DataFrame) -> pd.DataFrame:
    """The R0 edges used for the table: positive, unflagged (where >= 2 are), within 3x the median."""
    n_all = len(r0)
    late = int(r0["flag"].fillna("").astype(str).eq("long_sample_delay").sum()) if "flag" in r0.columns else 0
    r0 = r0[np.isfinite(r0["r0_ohm"]) & (r0["r0_ohm"] > 0)]
    if "flag" in r0.columns and (r0["flag"].fillna("").astype(str) == "").sum() >= 2:
        r0 = r0[r0["flag"].fillna("").astype(str) == ""]
    n_ok = len(r0)
    if len(r0) >= 3:
        # an edge whose first loaded sample was logged out of step with the current gives
        # a value far from the rest (LG M50 'off' edges at ~0): keep the plausible band
        med = float(np.median(r0["r0_ohm"]))
        r0 = r0[(r0["r0_ohm"] > med / 3) & (r0["r0_ohm"] < med * 3)]
    if len(r0) < n_all:
        why = []
        if late:
            why.append(f"{late} were first logged much later than the typical edge (e.g. the first sample of a "
                       "rest logged every minute): their step holds RC relaxation too, not only R0")
        if n_ok - len(r0):
            why.append(f"{n_ok - len(r0)} were beyond 3x the median (current and voltage logged out of step)")
        rest = n_all - len(r0) - late - (n_ok - len(r0))
        if rest > 0:
            why.append(f"{rest} were not positive")
        test.flags.append(f"{test.label}: {n_all - len(r0)} of {n_all} R0 edges not used: " + "; ".join(why) +
                          ". The others give R0; to use every edge, log the first sample within ~1 s of each "
                          "current change")
    return r0


# ------------------------------------------------------------------------------------ bandwidth

def _bandwidth_columns(out: pd.DataFrame, test: TestAnalysis, grid: np.ndarray, n_rc: int,
                       max_extrapolation: float, threshold: float) -> None:
    """Measured bandwidth (Hz), the model's as the data would show it, the analytic one and the
    band the data resolve (:mod:`.bandwidth`)."""
    from .bandwidth import bandwidth_columns
    bandwidth_columns(out, test, grid, n_rc, threshold, max_extrapolation)


# -------------------------------------------------------------------------------------- checks

def check_table(t: TestAnalysis, partial: bool) -> None:
    """Raise :class:`DataError` (flag under *partial*) naming what the table lacks and what data would give it."""
    tab = t.table
    what = []
    if not np.isfinite(tab["ocv_V"]).any():
        what.append("no OCV point (needs rests of >= 10 min after a charge or discharge)")
    if not np.isfinite(tab["r0_ohm"]).any():
        what.append("no R0 (needs current steps from or to rest)")
    if not np.isfinite(tab["r1_ohm"]).any():
        what.append("no RC fit (needs rests after pulses, sampled several times within the fastest time constant)")
    else:
        f = t.rc_fits
        s = np.unique(np.round(f["soc"].to_numpy(float)[np.isfinite(f["r1_ohm"].to_numpy(float))] / 0.05))
        if s.size < 3:
            kind = getattr(t.protocol, "kind", "unknown")
            what.append(f"RC fits at only {s.size} SOC point(s) (protocol: {kind}): SOC-dependent tables need "
                        "pulses or CC steps followed by rests at several SOC (pulse/rest, HPPC or GITT test)")
    if what:
        msg = f"{', '.join(Path(f).name for f in t.files)} ({t.temperature_C:.1f} degC): " + "; ".join(what)
        if not partial:
            raise DataError(msg)
        t.flags.append(msg)
