"""Pulse sets of a record and the pulse-set fit of each (:mod:`.rc_pulse_set`).

:func:`pulse_set_windows` cuts a record into pulse sets: everything from the
end of a long rest to the end of the next (``closed``), the first steps of a
record that starts at rest up to the first long rest (``open_start``: the
first rest is taken as relaxed), and everything after the last long rest
(``open_end``: a record that ends with pulses and a discharge to the
cut-off, or pulses before a logging gap), and from the first rest after a
logging gap that skipped a SOC move (``after_gap``: the Panasonic HPPC files
omit the SOC-decrement discharges; the cell rested in the gap).  :func:`fit_pulse_sets` fits each (``n`` = 1, 2, 3 pairs for the
BIC/AIC comparison, one local optimum for the whole test, unidentified pairs
held at their neighbours' values where that describes the set as well) and
:func:`set_ocv_curves` gives the OCV each fit found between its rests, which
the table uses there (the IR-corrected loaded curve of the set's CC move).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ..errors import DataError
from .rc_pulse_set import _CONST_KINDS, PulseSetFit, fit_pulse_set, hat_basis, interval_current


@dataclass
class PulseSetWindow:
    """One pulse set: rows ``[start_row, stop_row)`` (the first is the last sample of the
    rest before it), the steps it spans (``first_step`` .. ``last_step``, positions in the
    step table; ``last_step`` is the long rest after it unless ``open_end``), the SOC at its
    start / end and at its extreme, and what kind of set it is."""

    start_row: int
    stop_row: int
    first_step: int
    last_step: int
    soc_start: float
    soc_end: float
    has_pulses: bool
    segments: list[dict[str, Any]] = field(default_factory=list)
    #: "closed" (long rest to long rest), "open_start" (from the record's first rest),
    #: "after_gap" (from the first rest after a logging gap), "open_end" (no long rest after it)
    kind: str = "closed"
    soc_extreme: float = float("nan")

    @property
    def open_end(self) -> bool:
        return self.kind == "open_end"

    @property
    def soc(self) -> float:
        """SOC the set's parameters are assigned to: the pulses' SOC where the set has pulses
        (HPPC), else the SOC of the rest at its end (a CC move and its rest)."""
        return self.soc_start if self.has_pulses or self.open_end else self.soc_end


def pulse_set_windows(steps: pd.DataFrame, soc: np.ndarray, time_s: np.ndarray, *,
                      long_rest_s: float = 600.0, max_soc_move: float = 0.25) -> list[PulseSetWindow]:
    """Every pulse set of a record (module docstring), with no logging gap inside and a SOC
    span of at most *max_soc_move* (a full charge is not a pulse set; an open end longer than
    that keeps its pulses only).  Each segment (a step of the set) carries its duration and
    the sampling interval right after its edge (median of its first five intervals)."""
    kinds = steps["kind"].astype(str).to_numpy()
    dur = steps["duration_s"].to_numpy(float)
    a = steps["start_row"].to_numpy(int)
    b = steps["stop_row"].to_numpy(int)
    gap = steps["gap_before"].to_numpy(bool) if "gap_before" in steps.columns else np.zeros(len(kinds), bool)
    cur = steps["current_mean_A"].to_numpy(float)
    t = np.asarray(time_s, float)
    s = np.asarray(soc, float)
    long_rest = (kinds == "rest") & (dur >= long_rest_s)
    pulse = np.char.startswith(kinds.astype(str), "pulse")

    def make(k0: int, j1: int, kind: str) -> PulseSetWindow | None:
        """Set from the end of step k0 (a rest) through step j1."""
        if j1 <= k0 or gap[k0 + 1:j1 + 1].any() or (kinds[k0 + 1:j1 + 1] == "rest").all():
            return None
        r0, r1 = int(b[k0] - 1), int(b[j1])
        span = s[r0:r1]
        if not np.isfinite(span).all() or np.ptp(span) > max_soc_move:
            return None
        segs = []
        for j in range(k0 + 1, j1 + 1):
            d = np.diff(t[a[j]:min(a[j] + 6, b[j])])
            d = d[d > 0]
            dt_edge = float(np.median(d)) if d.size else float(t[a[j]] - t[a[j] - 1])
            segs.append({"step": int(steps["step"].iloc[j]), "kind": kinds[j], "duration_s": float(dur[j]),
                         "dt_edge_s": dt_edge, "current_A": float(cur[j])})
        ext = float(span[np.argmax(np.abs(span - span[0]))])
        return PulseSetWindow(r0, r1, int(k0 + 1), int(j1), float(s[r0]), float(s[r1 - 1]),
                              bool(pulse[k0 + 1:j1 + 1].any()), segs, kind, ext)

    out: list[PulseSetWindow] = []
    if not long_rest.any():
        return out
    # where a set may start: the end of a long rest, of the record's first rest, or of the
    # first rest after a logging gap that skipped a SOC move (the cell rested in the gap)
    starts = [(int(k), "closed") for k in np.flatnonzero(long_rest)]
    if kinds[0] == "rest" and not long_rest[0] and b[0] - a[0] >= 3:
        starts.append((0, "open_start"))
    for k in np.flatnonzero(gap & (kinds == "rest") & ~long_rest):
        if b[k] - a[k] >= 3:
            starts.append((int(k), "after_gap"))
    for k0, kind in sorted(starts):
        j = k0 + 1
        while j < len(kinds) and not gap[j] and not long_rest[j]:
            j += 1
        if j < len(kinds) and long_rest[j] and not gap[j]:
            w = make(k0, j, kind)
        else:
            # no long rest before the next gap or the record end: an open set
            w = make(k0, j - 1, "open_end") if kind == "closed" else None
            if w is None and kind == "closed":
                # too long a SOC span (a full discharge at the end): the pulses after the rest
                jp = k0 + 1
                while jp < len(kinds) and not gap[jp] and (pulse[jp] or kinds[jp] == "rest"):
                    jp += 1
                w = make(k0, jp - 1, "open_end") if jp - 1 > k0 and pulse[k0 + 1:jp].any() else None
        if w is not None:
            out.append(w)
    return out


def ocv_path(ocv_points: pd.DataFrame, steps: pd.DataFrame, win: PulseSetWindow, soc_w: np.ndarray,
             v_start: float | None = None) -> np.ndarray | None:
    """OCV (V) at each sample of *win* (SOC *soc_w*): from the OCV of the rest before the set
    (*v_start* for an open start) to that of the rest after it, along the PCHIP shape of the
    end rest's branch (linear in SOC where the branch has too few points or is flat); an
    open end keeps the start OCV (its course is fitted).  None when a rest of the set that
    should give an OCV point has none."""
    from scipy.interpolate import PchipInterpolator
    if ocv_points is None or not len(ocv_points):
        return None
    st = steps["step"].to_numpy(int)
    s_before, s_after = int(st[win.first_step - 1]), int(st[win.last_step])
    p = ocv_points.drop_duplicates("step")
    p = p.set_index(p["step"].astype(int))
    if win.kind in ("open_start", "after_gap"):
        if v_start is None or s_after not in p.index:
            return None
        v0 = float(v_start)
    elif s_before not in p.index or (s_after not in p.index and not win.open_end):
        return None
    else:
        v0 = float(p.loc[s_before, "ocv_V"])
    if win.open_end:
        return np.full(len(soc_w), v0)
    s0, s1 = win.soc_start, win.soc_end
    branch = str(p.loc[s_after, "branch"])
    br = ocv_points[ocv_points["branch"].astype(str) == branch].sort_values("soc")
    bs, bv = br["soc"].to_numpy(float), br["ocv_V"].to_numpy(float)
    keep = np.concatenate(([True], np.diff(bs) > 1e-4)) if bs.size else np.zeros(0, bool)
    bs, bv = bs[keep], bv[keep]
    v1 = float(p.loc[s_after, "ocv_V"])
    g = (np.asarray(soc_w, float) - s0) / (s1 - s0) if abs(s1 - s0) > 1e-9 else np.zeros(len(soc_w))
    lo, hi = sorted((s0, s1))
    if win.kind in ("closed", "after_gap") and bs.size >= 3 and bs.min() <= lo + 1e-3 and bs.max() >= hi - 1e-3 and \
            abs(s1 - s0) > 2e-3:
        f = PchipInterpolator(bs, bv)
        p0, p1 = float(f(s0)), float(f(s1))
        if abs(p1 - p0) > 2e-4:
            g = (f(np.asarray(soc_w, float)) - p0) / (p1 - p0)
    return v0 + (v1 - v0) * g


def _consistent(first: dict[int, PulseSetFit], rerun) -> dict[int, PulseSetFit]:
    """The same local optimum at every SOC.  A cell whose relaxation spreads over more time
    scales than there are RC pairs has several optima (e.g. tau 2 s / 40 s or 20 s / 400 s), and
    neighbouring SOC points in different ones make a table that is no model at all.  The
    per-set optima are clustered (in log tau); every set is refitted from the median of the
    largest cluster with a soft prior (sigma: a factor 3) towards it, which moves a set to
    another optimum only where its own data insist."""
    if len(first) < 3:
        return first
    logs = {k: np.log(np.asarray(f.tau_s)) for k, f in first.items() if np.all(np.isfinite(f.tau_s))}
    clusters: list[list[int]] = []
    for k in sorted(logs, key=lambda k: tuple(logs[k])):
        for c in clusters:
            if np.max(np.abs(logs[k] - np.median([logs[j] for j in c], axis=0))) < np.log(3.0):
                c.append(k)
                break
        else:
            clusters.append([k])
    if len(clusters) < 2:
        return first
    big = max(clusters, key=len)
    ref = np.exp(np.median([logs[j] for j in big], axis=0))
    out = rerun([ref], ref, {k: float(np.std(f.residuals_V)) for k, f in first.items()})
    return {k: out.get(k, f) for k, f in first.items()}


def _fill_from_neighbours(fits: dict[int, PulseSetFit], socs: dict[int, float], kinds: dict[int, str], n_rc: int,
                          refit, r0_ref=None) -> dict[int, PulseSetFit]:
    """Sets whose data cannot identify a pair (a short rest and a slow pair, a sub-second pair
    at the sampling bound): that pair's time constant (and, if its resistance is then not
    identified either, its resistance) is held at the value interpolated in SOC between the
    closed sets that identify every pair (log-linear; the nearest beyond them), and the set
    is refitted for the rest.  A pair at a bound is always held; an unidentified one only
    where the held values describe the set about as well (RMSE within 1.5 x + 0.2 mV):
    otherwise the set's own values stay, flagged not identified, because its neighbours'
    would misrepresent it (the steep end of the SOC range).

    R0 further than a factor 1.5 from the current edges' *r0_ref(soc)* (a sub-second pair
    taking part of it) is held at the edges' value.  An ``open_start`` set (the record's first
    steps, from a short rest into the cut-off) keeps only its OCV: its pairs and R0 are held
    at its neighbours' values, so that the discharge into the cut-off shows up as the OCV knee
    it is and not as a resistance the cell does not have on charge."""
    ref = {k: f for k, f in fits.items() if kinds.get(k) in ("closed", "after_gap")
           and all(f.identified.get(f"tau{j + 1}", False) for j in range(n_rc))}
    if not ref:
        return fits
    ks = sorted(ref, key=lambda k: socs[k])
    s_ok = np.array([socs[k] for k in ks])
    lt = np.log(np.array([ref[k].tau_s for k in ks]))
    lr = np.log(np.maximum(np.array([ref[k].r_ohm for k in ks]), 1e-12))
    r0s = np.array([ref[k].r0_ohm for k in ks])

    def tau_at(sv, j):
        return float(np.exp(np.interp(sv, s_ok, lt[:, j])))

    def r_at(sv, j):
        return float(np.exp(np.interp(sv, s_ok, lr[:, j])))

    def implausible(g: PulseSetFit, sv: float) -> bool:
        return r0_ref is not None and "r0" not in g.fixed and np.isfinite(r0_ref(sv)) and \
            abs(np.log(max(g.r0_ohm, 1e-12) / r0_ref(sv))) > np.log(1.5)

    out = dict(fits)
    for k, f in fits.items():
        sv = socs[k]
        r0_fix = float(r0_ref(sv)) if implausible(f, sv) else None
        if kinds.get(k) == "open_start":
            g = refit(k, [tau_at(sv, j) for j in range(n_rc)], [r_at(sv, j) for j in range(n_rc)],
                      float(np.interp(sv, s_ok, r0s)))
            if g is not None:
                out[k] = g
            continue
        bad = {j for j in range(n_rc) if not f.identified.get(f"tau{j + 1}", False)}
        if (not bad or k in ref) and r0_fix is None:
            continue
        bounded = any(nm.startswith("tau") or nm.startswith("r") for nm in f.at_bound) or r0_fix is not None
        g = None
        tau_fix: list = [None] * n_rc
        for _ in range(n_rc):
            tau_fix = [tau_at(sv, j) if j in bad else None for j in range(n_rc)]
            g = refit(k, tau_fix, [None] * n_rc, r0_fix)
            if g is None:
                break
            # a freed pair that now sits at a bound: hold every pair
            if not any(nm.startswith("tau") and nm not in g.fixed for nm in g.at_bound) or len(bad) == n_rc:
                break
            bad = set(range(n_rc))
        if g is None:
            continue
        if implausible(g, sv):
            r0_fix = float(r0_ref(sv))
            g = refit(k, tau_fix, [None] * n_rc, r0_fix) or g
        if any(not g.identified.get(f"r{j + 1}", False) and f"tau{j + 1}" in g.fixed for j in range(n_rc)):
            # the held pairs' resistances are not identified either: hold them too
            g = refit(k, tau_fix, [r_at(sv, j) if j in bad else None for j in range(n_rc)], r0_fix) or g
        if bounded or g.rmse_mV <= 1.5 * f.rmse_mV + 0.2:
            # keep why the set's own fit could not identify what is now held
            for nm in g.fixed:
                if nm in f.why:
                    g.why[nm] = f"{f.why[nm]}; held at the neighbouring SOC points' value"
            out[k] = g
    return out


def _relaxation_check(prepared: list, steps: pd.DataFrame, rc_fits: pd.DataFrame | None, n_rc: int, r0_ref
                      ) -> dict[int, tuple[float, float]]:
    """How well the relaxation fit of each set's own rests describes the whole set: the set
    simulated with that fit's pairs and the edges' R0, nothing fitted but the OCV between
    the rests (``(rmse_mV, rmse_pulses_mV)`` per set).  A linear cell gives the set fit's
    own RMSE; a cell whose pulses show more than its rests (charge transfer, hysteresis)
    does not, and the table then takes the pulse-set fits (:mod:`.rc_table`)."""
    if rc_fits is None or not len(rc_fits) or r0_ref is None:
        return {}
    st = steps["step"].to_numpy(int)
    by_step = rc_fits.set_index(rc_fits["step"].astype(int))
    out = {}
    for k, w, arrays, kw in prepared:
        rests = [int(st[j]) for j in range(w.last_step, w.first_step - 1, -1) if int(st[j]) in by_step.index]
        for s_ in rests:
            f = by_step.loc[s_]
            if isinstance(f, pd.DataFrame):
                f = f.iloc[0]
            ab = {x for x in str(f.get("at_bound", "") or "").split(",") if x}
            tau = [float(f.get(f"tau{j}_s", np.nan)) for j in range(1, n_rc + 1)]
            r = [float(f.get(f"r{j}_ohm", np.nan)) for j in range(1, n_rc + 1)]
            if ab or not np.all(np.isfinite(tau + r)):
                continue
            try:
                g = fit_pulse_set(*arrays, n_rc=n_rc, tau_fixed_s=tau, r_fixed_ohm=r, r0_fixed_ohm=float(r0_ref(w.soc)),
                                  n_grid=0, **kw)
            except DataError:
                continue
            out[k] = (g.rmse_mV, g.rmse_pulses_mV)
            break
    return out


#: A loaded step at least this long (s) is a SOC move, whatever its kind (a CC move cut short at
#: the voltage limit is classified a pulse: the reference cell's last HPPC move at 0 degC, 243 s)
MIN_MOVE_S = 120.0


def fit_pulse_sets(df: pd.DataFrame, steps: pd.DataFrame, soc: np.ndarray, ocv_points: pd.DataFrame, *,
                   n_rc: int = 2, compare_n: tuple[int, ...] = (1, 2, 3), capacity_Ah: float | None = None,
                   warm_tau_s: list[np.ndarray] | None = None, long_rest_s: float = 600.0,
                   fit_kw: dict | None = None, r0_points: pd.DataFrame | None = None,
                   rc_fits: pd.DataFrame | None = None) -> tuple[pd.DataFrame, dict[int, PulseSetFit]]:
    """:func:`fit_pulse_set` on every pulse set of a record (:func:`pulse_set_windows`), with
    ``n`` in *compare_n* pairs for the BIC comparison.

    Returns one row per set (``set`` index, ``soc`` it is assigned to, ``soc_start``,
    ``soc_end``, ``first_step``, ``last_step`` (rest after it), ``has_pulses``, ``r0_ohm``,
    ``r1_ohm`` ... with standard errors and ``*_identified`` flags, ``ocv_correction_max_mV``, ``rmse_mV``,
    ``rmse_pulses_mV``, ``bic_n1..3``, ``aic_n1..3``, ``n_rc_bic``, ``n_rc_aic`` (RC pairs the
    criteria prefer), ``why`` (what is not identified and why)) and the *n_rc* fit of each set.
    """
    t = df["test_time_second"].to_numpy(float)
    v = df["voltage_volt"].to_numpy(float)
    i = np.nan_to_num(df["current_ampere"].to_numpy(float))
    wins = pulse_set_windows(steps, soc, t, long_rest_s=long_rest_s)
    kinds = steps["kind"].astype(str).to_numpy()
    dur = steps["duration_s"].to_numpy(float)
    a_st = steps["start_row"].to_numpy(int)
    b_st = steps["stop_row"].to_numpy(int)
    prepared = []
    for k, w in enumerate(wins):
        a, b = w.start_row, w.stop_row
        bnd = a_st[w.first_step:w.last_step + 1] - a
        spans = [(int(a_st[j] - a), int(b_st[j] - a)) for j in range(w.first_step, w.last_step + 1)
                 if kinds[j] in _CONST_KINDS]
        tw = t[a:b] - t[a]
        c = interval_current(tw, i[a:b], bnd, spans)
        q = np.concatenate(([0.0], np.cumsum(c * np.diff(tw)))) / 3600.0
        if w.open_end:
            # no rest at the end: the OCV is corrected from the start to the extreme SOC reached
            soc_w = np.asarray(soc[a:b], float)
            moved = abs(w.soc_extreme - w.soc_start) > 2e-3
            x = (soc_w - w.soc_start) / (w.soc_extreme - w.soc_start) if moved else np.zeros(q.size)
        else:
            # the OCV between the rests is corrected only along a SOC move (a CC or CV step, or a
            # load of MIN_MOVE_S or more: its loaded curve is what the rests' PCHIP path misses).
            # A set of pulses alone (the Panasonic HPPC: the moves are in logging gaps) keeps the
            # rests' path: a correction there is free along the pulses themselves and takes up
            # the over-potential the pairs should explain (10-66 mV at 25 degC), which no table
            # model reproduces
            cc_move = any(kinds[j].startswith(("cc_", "cv_")) or (kinds[j] != "rest" and dur[j] >= MIN_MOVE_S)
                          for j in range(w.first_step, w.last_step + 1))
            moved = cc_move and abs(w.soc_end - w.soc_start) > 2e-3 and abs(q[-1]) > 1e-12
            x = q / q[-1] if moved else np.zeros(q.size)
            soc_w = w.soc_start + q / capacity_Ah if capacity_Ah and not moved else \
                w.soc_start + x * (w.soc_end - w.soc_start)
        ocv = ocv_path(ocv_points, steps, w, soc_w, v_start=float(v[a]))
        if ocv is None:
            continue
        # rows of the pulses: up to the start of the last loaded step when it is a long CC move
        loads = [j for j in range(w.first_step, w.last_step + 1) if kinds[j] != "rest"]
        last_load = loads[-1]
        if kinds[last_load].startswith("cc_") and last_load > w.first_step:
            pulse_rows = int(a_st[last_load] - a)
        else:
            pulse_rows = b - a if w.has_pulses else None
        # voltage-clamped steps (CV, a regen pulse at the upper limit) are simulated, not fitted
        held = [(int(a_st[j] - a), int(b_st[j] - a)) for j in range(w.first_step, w.last_step + 1)
                if kinds[j] in ("cv_charge", "cv_discharge", "dynamic")]
        kw = dict(boundary_rows=bnd, const_spans=spans, segments=w.segments, exclude_spans=held, cache={},
                  charge_fraction=x if moved else None, pulse_rows=pulse_rows, ocv_free_end=w.open_end,
                  **(fit_kw or {}))
        prepared.append((k, w, (t[a:b], i[a:b], v[a:b], ocv), kw))

    def run(n: int, warm: list[np.ndarray], grid: bool, prior: np.ndarray | None = None,
            noise: dict[int, float] | None = None) -> dict[int, PulseSetFit]:
        out_fits: dict[int, PulseSetFit] = {}
        last = None
        for k, w, arrays, kw in prepared:
            starts = list(warm) + ([last] if last is not None and grid else [])
            pn = (noise or {}).get(k)
            try:
                f = fit_pulse_set(*arrays, n_rc=n, warm_tau_s=starts, n_grid=7 if grid else 0, tau_prior_s=prior,
                                  prior_noise_V=pn if pn and pn > 0 else None, **kw)
            except DataError:
                continue
            out_fits[k] = f
            last = np.asarray(f.tau_s)
        return out_fits

    by_n: dict[int, dict[int, PulseSetFit]] = {}
    for n in sorted(set(compare_n) | {n_rc}, key=lambda n: (n != n_rc, n)):
        if n != n_rc and n_rc in by_n:
            # the other pair counts, for the BIC comparison: started from the n_rc fit (a faster or
            # a slower pair added, or each of its time constants alone), no grid
            out_n: dict[int, PulseSetFit] = {}
            for k, w, arrays, kw in prepared:
                base = by_n[n_rc].get(k)
                if base is None:
                    continue
                tb = np.asarray(base.tau_s)
                if n > n_rc:
                    starts = [np.sort(np.concatenate((tb, tb.min() / 8 ** np.arange(1, n - n_rc + 1)))),
                              np.sort(np.concatenate((tb, tb.max() * 5 ** np.arange(1, n - n_rc + 1))))]
                else:
                    starts = [np.array(c) for c in itertools.combinations(tb, n)] + \
                        [np.geomspace(tb.min(), tb.max(), n)]
                try:
                    out_n[k] = fit_pulse_set(*arrays, n_rc=n, warm_tau_s=starts, n_grid=0, **kw)
                except DataError:
                    continue
            by_n[n] = out_n
            continue
        first = run(n, [wt for wt in (warm_tau_s or []) if len(wt) == n], True)
        by_n[n] = _consistent(first, lambda warm, prior, noise, n=n: run(n, warm, False, prior, noise)) \
            if n == n_rc and n > 1 else first
    socs = {k: w.soc for k, w, _, _ in prepared}
    wkinds = {k: w.kind for k, w, _, _ in prepared}

    def refit(k: int, tau_fixed: list, r_fixed: list, r0_fixed: float | None = None) -> PulseSetFit | None:
        _, _, arrays, kw = next(p for p in prepared if p[0] == k)
        try:
            return fit_pulse_set(*arrays, n_rc=n_rc, tau_fixed_s=tau_fixed, r_fixed_ohm=r_fixed,
                                 r0_fixed_ohm=r0_fixed, warm_tau_s=[np.asarray(by_n[n_rc][k].tau_s)], **kw)
        except DataError:
            return None
    r0_ref = None
    if r0_points is not None and len(r0_points) and np.isfinite(r0_points["r0_ohm"]).sum() >= 2:
        e = r0_points[np.isfinite(r0_points["r0_ohm"].to_numpy(float))].sort_values("soc")
        es, ev = e["soc"].to_numpy(float), e["r0_ohm"].to_numpy(float)

        def r0_ref(sv: float) -> float:
            near = np.abs(es - sv) <= 0.03
            return float(np.median(ev[near])) if near.any() else float(np.interp(sv, es, ev))
    by_n[n_rc] = _fill_from_neighbours(by_n[n_rc], socs, wkinds, n_rc, refit, r0_ref)
    relax = _relaxation_check(prepared, steps, rc_fits, n_rc, r0_ref)
    at_ref = _at_reference_tau(prepared, steps, by_n[n_rc], n_rc, refit)
    rows, fits = [], {}
    for k, w, arrays, kw in prepared:
        res = {n: f[k] for n, f in by_n.items() if k in f}
        pulse_i = max((abs(sg["current_A"]) for sg in w.segments if sg["kind"].startswith("pulse")),
                      default=max((abs(sg["current_A"]) for sg in w.segments), default=np.nan))
        row: dict[str, Any] = {"set": k, "soc": w.soc, "soc_start": w.soc_start, "soc_end": w.soc_end,
                               "open_end": w.open_end, "kind": w.kind, "pulse_current_A": pulse_i,
                               "c_rate": pulse_i / capacity_Ah if capacity_Ah else np.nan,
                               "first_step": int(steps["step"].iloc[w.first_step]),
                               "last_step": int(steps["step"].iloc[w.last_step]), "has_pulses": w.has_pulses,
                               "duration_s": float(arrays[0][-1] - arrays[0][0])}
        row["rmse_relaxation_mV"], row["rmse_pulses_relaxation_mV"] = relax.get(k, (np.nan, np.nan))
        if n_rc not in res:
            continue
        f = res[n_rc]
        fits[k] = f
        row["r0_ohm"] = f.r0_ohm
        row["r0_stderr_ohm"] = f.stderr.get("r0", np.nan)
        row["r0_identified"] = f.identified.get("r0", False)
        for kk in range(1, n_rc + 1):
            row[f"r{kk}_ohm"] = f.r_ohm[kk - 1]
            row[f"r{kk}_stderr_ohm"] = f.stderr.get(f"r{kk}", np.nan)
            row[f"tau{kk}_s"] = f.tau_s[kk - 1]
            row[f"tau{kk}_stderr_s"] = f.stderr.get(f"tau{kk}", np.nan)
            row[f"c{kk}_F"] = f.c_F[kk - 1]
            row[f"r{kk}_identified"] = f.identified.get(f"r{kk}", False)
            row[f"tau{kk}_identified"] = f.identified.get(f"tau{kk}", False)
        g = at_ref.get(k)
        row["r0_ref_tau_ohm"] = g.r0_ohm if g is not None else np.nan
        for kk in range(1, n_rc + 1):
            row[f"r{kk}_ref_tau_ohm"] = g.r_ohm[kk - 1] if g is not None else np.nan
        row["rmse_ref_tau_mV"] = g.rmse_mV if g is not None else np.nan
        row["ocv_correction_max_mV"] = float(np.max(np.abs(f.ocv_knots_V))) * 1e3
        row["rmse_mV"] = f.rmse_mV
        row["rmse_pulses_mV"] = f.rmse_pulses_mV
        row["at_bound"] = ",".join(f.at_bound)
        for n in (1, 2, 3):
            row[f"bic_n{n}"] = res[n].bic if n in res else np.nan
            row[f"aic_n{n}"] = res[n].aic if n in res else np.nan
        row["n_rc_bic"] = min(res, key=lambda n: res[n].bic)
        row["n_rc_aic"] = min(res, key=lambda n: res[n].aic)
        row["why"] = "; ".join(f"{nm}: {msg}" for nm, msg in f.why.items())
        row["message"] = f.message
        rows.append(row)
    return pd.DataFrame(rows), fits


def _at_reference_tau(prepared: list, steps: pd.DataFrame, fits: dict[int, PulseSetFit], n_rc: int, refit
                      ) -> dict[int, PulseSetFit]:
    """Each set refitted with its level's reference time constants held (R0 and the pairs'
    resistances free): the reference is the closed set of the lowest pulse current at the
    same level (the sets between two SOC moves or logging gaps, :func:`.current.level_of_step`).

    Several C-rates at one level (the Panasonic HPPC) give sets whose free fits each split
    the over-potential into pairs their own way; the ratio of one set's R1 to the
    reference's is then as much the decomposition as the current.  With the reference's
    time constants the resistances are on one decomposition, the table's, and their ratios
    are the current factors the table model needs (:mod:`.current`)."""
    from .current import level_of_step
    lev = level_of_step(steps)
    by_level: dict[int, list] = {}
    for k, w, arrays, kw in prepared:
        if k in fits:
            by_level.setdefault(int(lev[w.first_step]), []).append((k, w))
    out: dict[int, PulseSetFit] = {}
    for members in by_level.values():
        if len(members) < 2:
            continue
        cur = {k: max((abs(sg["current_A"]) for sg in w.segments if sg["kind"].startswith("pulse")), default=np.nan)
               for k, w in members}
        closed = [k for k, w in members if w.kind == "closed" and np.isfinite(cur[k])
                  and np.all(np.isfinite(fits[k].tau_s))]
        if not closed:
            continue
        ref = min(closed, key=lambda k: cur[k])
        tau = [float(x) for x in fits[ref].tau_s]
        for k, _ in members:
            g = fits[k] if k == ref else refit(k, tau, [None] * n_rc)
            if g is not None:
                out[k] = g
    return out


#: Relative error of a pulse set's modelled over-potential along its CC move: R0..Rn are held
#: constant over the set while the cell's resistance changes with SOC and with its own warming
#: (Arrhenius with Ea ~ 30 kJ/mol: -5 % of R per kelvin at 0 degC).  The reference NMC cell's
#: paper test (C/2 moves, 1 h rests 10 % apart; OCV error max over SOC 0.25-0.9 at 0.7 / 25 / 40
#: degC): loaded curve in full 5.3 / 1.6 / 0.8 mV, rests' PCHIP alone 1.0 / 1.6 / 0.7 mV, this
#: weighting 1.5 / 1.6 / 0.6 mV, with the knees (corrections of 40-50 mV) kept from the curve.
LOADED_OCV_REL_ERROR = 0.06


def _set_overpotential_V(df: pd.DataFrame, w: PulseSetWindow, f: PulseSetFit) -> float:
    """Steady over-potential (V) of the set's loaded steps: median |I| of its loaded samples
    times R0 + sum R_k of its fit (the scale of the loaded curve's model error)."""
    i = np.abs(df["current_ampere"].to_numpy(float)[w.start_row:w.stop_row])
    i = i[i > 1e-3 * max(float(i.max(initial=0.0)), 1e-12)]
    if not i.size:
        return 0.0
    return float(np.median(i)) * (float(f.r0_ohm) + float(np.sum(f.r_ohm)))


def _correction_weight(knots_V: np.ndarray, eta_V: float) -> np.ndarray:
    """Weight (0..1) of each fitted OCV correction knot against the rests' PCHIP path:
    ``c^2 / (c^2 + s^2)`` with ``s`` the loaded curve's error (:data:`LOADED_OCV_REL_ERROR`
    x over-potential).  A correction well above that error (the knee the 10 % apart rests
    cannot show) is kept; one of the size of the error is mostly model error and the
    relaxed rests' PCHIP shape is the better estimate there."""
    s2 = (LOADED_OCV_REL_ERROR * eta_V) ** 2
    c2 = np.asarray(knots_V, float) ** 2
    return np.where(c2 + s2 > 0, c2 / np.maximum(c2 + s2, 1e-30), 1.0)


def set_ocv_curves(df: pd.DataFrame, steps: pd.DataFrame, soc: np.ndarray, ocv_points: pd.DataFrame,
                   fits: dict[int, PulseSetFit], *, n: int = 201) -> list[dict[str, Any]]:
    """The OCV between the rests of every pulse set with a SOC move, as its fit found it: the
    rests' PCHIP path plus the fitted correction, on *n* points over the set's SOC span.

    Returns dicts with ``branch`` (of the rest after the set; of the rest before an open
    end), ``soc`` and ``ocv_V`` (ascending SOC) and ``kind``: the IR-corrected loaded curve
    of the set's CC move."""
    if not fits:
        return []
    wins = pulse_set_windows(steps, soc, df["test_time_second"].to_numpy(float))
    pts = ocv_points.drop_duplicates("step").set_index(ocv_points.drop_duplicates("step")["step"].astype(int))
    st = steps["step"].to_numpy(int)
    v_all = df["voltage_volt"].to_numpy(float)
    out = []
    for k, f in fits.items():
        if k >= len(wins) or len(f.ocv_knots_V) < 2:
            continue
        w = wins[k]
        s_end = w.soc_extreme if w.open_end else w.soc_end
        ref = int(st[w.first_step - 1] if w.open_end else st[w.last_step])
        if ref not in pts.index or abs(s_end - w.soc_start) < 2e-3:
            continue
        x = np.linspace(0.0, 1.0, n)
        sw = w.soc_start + x * (s_end - w.soc_start)
        path = ocv_path(ocv_points, steps, w, sw, v_start=float(v_all[w.start_row]))
        if path is None:
            continue
        knots = f.ocv_knots_V[1:1 + (len(f.ocv_knots_x) - 2) + int(w.open_end)]
        if not w.open_end:
            knots = knots * _correction_weight(knots, _set_overpotential_V(df, w, f))
        v = path + hat_basis(x, len(f.ocv_knots_x) - 2, w.open_end) @ knots
        o = np.argsort(sw)
        out.append({"branch": str(pts.loc[ref, "branch"]), "soc": sw[o], "ocv_V": v[o], "kind": w.kind})
    return out
