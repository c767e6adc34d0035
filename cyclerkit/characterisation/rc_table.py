"""RC pairs of the per-temperature table: each value from data that identify it.

Two families of fits give RC pairs (and, for pulse sets, R0):

* the **relaxation fits** of single rests (:mod:`.rc_fit`): exact where a rest is
  long and logged fast enough for both pairs (the paper's 1 h rests), one pair
  at a time otherwise;
* the **pulse-set fits** (:mod:`.rc_pulse_set`): R0 and all pairs shared over a
  whole pulse set, the fast pair seen in the fast-logged pulses and short
  rests, the slow one in the long rest.

A pair is *identified* by a fit when neither its resistance nor its time
constant sits at a bound, their relative standard errors are at most 30 %
(tau) and 50 % (R), and (pulse sets) a rest or pulse of the set lasts two
time constants and was logged three times per time constant after its edge.
All pairs of a SOC point come from one fit (two pairs are one decomposition
of the relaxation; mixing fits would mix decompositions): the family used
is the relaxation fits where they identify every pair at three or more SOC
points, else the pulse-set fits; points the family does not identify are
interpolated linearly in SOC from the identified neighbours and flagged
(``rc_interpolated``), not taken from a fit that hit a bound.  Only where a
pair is identified nowhere does the table fall back to the 1-RC refits of
short rests (pair 1) or, flagged ``at_bound``, to the bounded fits.

Per row: ``rk_identified`` / ``tauk_identified`` (bool), ``rc_interpolated``
(comma list of the parameters filled from neighbours), ``at_bound``,
``rc_source`` (family per pair), ``rc_from`` (the fits the row was built
from: rest or pulse-set steps and their SOC), ``n_rc_fits``,
``n_rc_supported`` (BIC) and ``n_rc_aic``.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from .analysis import TestAnalysis, rc_columns
from .grid import points_to_grid

#: Relative standard errors above which a relaxation-fit pair is not identified.
MAX_REL_SE_TAU = 0.3
MAX_REL_SE_R = 0.5


def _relaxation_candidates(fits: pd.DataFrame | None, n_rc: int) -> pd.DataFrame | None:
    """Relaxation fits as candidate points with per-pair identification flags."""
    if fits is None or not len(fits):
        return None
    f = fits[np.isfinite(fits["r1_ohm"].to_numpy(float)) & np.isfinite(fits["tau1_s"].to_numpy(float))].copy()
    if not len(f):
        return None
    ab = [{x for x in str(a or "").split(",") if x} for a in f.get("at_bound", pd.Series([""] * len(f)))]
    for k in range(1, n_rc + 1):
        r, tau = f[f"r{k}_ohm"].to_numpy(float), f[f"tau{k}_s"].to_numpy(float)
        se_r = f.get(f"r{k}_stderr_ohm", pd.Series(np.nan, index=f.index)).to_numpy(float)
        se_t = f.get(f"tau{k}_stderr_s", pd.Series(np.nan, index=f.index)).to_numpy(float)
        with np.errstate(divide="ignore", invalid="ignore"):
            ok = np.isfinite(r) & np.isfinite(tau) & (r > 0) & (se_t / tau <= MAX_REL_SE_TAU) & \
                (se_r / r <= MAX_REL_SE_R)
        f[f"pair{k}_identified"] = ok & np.array([not ({f"r{k}", f"tau{k}"} & a) for a in ab])
        f[f"pair{k}_usable"] = f[f"pair{k}_identified"]
    f["label"] = [f"rest step {int(s)} (SOC {x:.3f})" for s, x in zip(f["step"], f["soc"])]
    f["family"] = "relaxation fits"
    return f.reset_index(drop=True)


def _set_candidates(sets: pd.DataFrame | None, n_rc: int) -> pd.DataFrame | None:
    """Pulse-set fits as candidate points."""
    if sets is None or not len(sets) or "r1_ohm" not in sets.columns:
        return None
    f = sets.copy()
    ab = [{x for x in str(a or "").split(",") if x} for a in f.get("at_bound", pd.Series([""] * len(f)))]
    for k in range(1, n_rc + 1):
        if f"tau{k}_identified" not in f.columns:
            return None
        f[f"pair{k}_identified"] = f[f"tau{k}_identified"].astype(bool) & f[f"r{k}_identified"].astype(bool)
        # a set's pair that its data do not identify but that no neighbour describes better
        # (:func:`.rc_pulse_set._fill_from_neighbours`) is used, flagged; one at a bound is not
        f[f"pair{k}_usable"] = np.isfinite(f[f"r{k}_ohm"].to_numpy(float)) & \
            np.array([not ({f"r{k}", f"tau{k}"} & a) for a in ab]) & \
            (f["kind"].astype(str) != "open_start").to_numpy() if "kind" in f.columns else \
            np.isfinite(f[f"r{k}_ohm"].to_numpy(float))
    f["label"] = [f"pulse set steps {int(a)}-{int(b)} (SOC {x:.3f})" for a, b, x in
                  zip(f["first_step"], f["last_step"], f["soc"])]
    f["family"] = "pulse-set fits"
    f["n_rc_supported"] = f.get("n_rc_bic", np.nan)
    return f.reset_index(drop=True)


def _all_pairs(c: pd.DataFrame, n_rc: int, what: str = "identified") -> np.ndarray:
    return np.all([c[f"pair{k}_{what}"].to_numpy(bool) for k in range(1, n_rc + 1)], axis=0)


def _relaxation_misses_pulses(sets: pd.DataFrame | None) -> str | None:
    """Why the relaxation fits do not describe the pulse sets (their RMSE over the sets' pulses
    more than 1.25 x + 0.3 mV that of the sets' own fits, median over the sets), else None."""
    if sets is None or "rmse_pulses_relaxation_mV" not in sets.columns:
        return None
    a = sets["rmse_pulses_relaxation_mV"].to_numpy(float)
    b = sets["rmse_pulses_mV"].to_numpy(float)
    if not np.isfinite(a).any() or not np.isfinite(b).any():
        a, b = sets["rmse_relaxation_mV"].to_numpy(float), sets["rmse_mV"].to_numpy(float)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return None
    ma, mb = float(np.median(a[ok])), float(np.median(b[ok]))
    if ma <= 1.25 * mb + 0.3:
        return None
    return f"median RMSE over the pulse sets {ma:.2f} mV with the relaxation fits, {mb:.2f} mV with the set fits"


def choose_family(test: TestAnalysis, n_rc: int) -> tuple[pd.DataFrame | None, str]:
    """Candidate fits of the family the table's RC pairs come from, and why.

    The relaxation fits where they identify every pair at >= 3 SOC points (and at least as
    many as the pulse-set fits), else the pulse-set fits where they identify every pair
    somewhere, else whichever identifies more pairs."""
    rel = _relaxation_candidates(test.rc_fits, n_rc)
    sets = _set_candidates(getattr(test, "set_fits", None), n_rc)
    n_rel = int(_all_pairs(rel, n_rc).sum()) if rel is not None else 0
    n_set = int(_all_pairs(sets, n_rc).sum()) if sets is not None else 0
    if rel is not None and n_rel >= 3 and n_rel >= 0.75 * n_set:
        worse = _relaxation_misses_pulses(sets)
        if worse is None:
            return rel, f"relaxation fits identify all {n_rc} pair(s) at {n_rel} rests"
        n_use = int(_all_pairs(sets, n_rc, "usable").sum()) if sets is not None else 0
        if n_use < 3:
            return rel, f"relaxation fits identify all {n_rc} pair(s) at {n_rel} rests ({worse})"
        return sets, f"pulse-set fits identify all {n_rc} pair(s) at {n_set} sets; the single rests' fits " \
                     f"do not describe the pulses: {worse}"
    if sets is not None and n_set >= 1:
        return sets, f"pulse-set fits identify all {n_rc} pair(s) at {n_set} sets (single rests at {n_rel})"
    if rel is None and sets is None:
        return None, "no RC fit"
    score = {id(c): sum(int(c[f"pair{k}_identified"].sum()) for k in range(1, n_rc + 1))
             for c in (rel, sets) if c is not None}
    best = max((c for c in (rel, sets) if c is not None), key=lambda c: score[id(c)])
    return best, f"no fit identifies all {n_rc} pairs at one SOC; {best['family'].iloc[0]} identify the most"


def rc_pair_columns(out: pd.DataFrame, test: TestAnalysis, grid: np.ndarray, n_rc: int,
                    max_extrapolation: float) -> np.ndarray:
    """R, tau, C of each pair, standard errors, identification flags, provenance, fit RMSE
    and BIC support into *out* (the module docstring); returns the extrapolated rows."""
    ext = np.zeros(grid.size, bool)
    for c in rc_columns(n_rc):
        out[c] = np.nan
    for k in range(1, n_rc + 1):
        out[f"r{k}_stderr_ohm"] = np.nan
        out[f"tau{k}_stderr_s"] = np.nan
    for c, v in (("fit_rmse_mV", np.nan), ("at_bound", ""), ("n_rc_fits", 0), ("n_rc_supported", np.nan),
                 ("n_rc_aic", np.nan), ("rc_source", ""), ("rc_from", ""), ("rc_interpolated", "")):
        out[c] = v
    for k in range(1, n_rc + 1):
        out[f"r{k}_identified"] = False
        out[f"tau{k}_identified"] = False
    cand, why = choose_family(test, n_rc)
    if cand is None:
        return ext
    test.rc_family = cand["family"].iloc[0]
    s_all = cand["soc"].to_numpy(float)
    interp = [set() for _ in range(grid.size)]
    bounded = [set() for _ in range(grid.size)]
    from_ = [set() for _ in range(grid.size)]
    sources = []
    use_all = _all_pairs(cand, n_rc, "usable")
    for k in range(1, n_rc + 1):
        ok_k = use_all if use_all.sum() >= 2 else cand[f"pair{k}_usable"].to_numpy(bool)
        id_k = cand[f"pair{k}_identified"].to_numpy(bool) & ok_k
        src = cand["family"].iloc[0]
        use, flag_bound = cand[ok_k], False
        if ok_k.sum() < 2:
            use, src, flag_bound = _fallback(test, cand, k, n_rc)
        sources.append(f"pair {k}: {src}")
        s_use = use["soc"].to_numpy(float)
        for par, sec in ((f"r{k}_ohm", f"r{k}_stderr_ohm"), (f"tau{k}_s", f"tau{k}_stderr_s")):
            se = use[sec].to_numpy(float) if sec in use.columns else None
            val, vse, e, n, left, right = points_to_grid(s_use, use[par].to_numpy(float), grid, stderr=se,
                                                         max_extrapolation=max_extrapolation)
            out[par] = val
            out[sec] = vse
            if k == 1 and par == "r1_ohm":
                out["n_rc_fits"] = points_to_grid(s_all, np.ones(s_all.size), grid)[3]
                ext |= e & np.isfinite(val)
        out[f"c{k}_F"] = out[f"tau{k}_s"] / out[f"r{k}_ohm"]
        # a row is identified when the fits its value is built from identify it (a short rest that
        # cannot see tau2 does not un-identify the long rest at the same SOC whose value the row holds)
        if ok_k.sum() >= 2:
            id_use = id_k[ok_k]
        else:  # the fallback's fits: the other family's are identified ones, refits and bounded fits are not
            id_use = np.full(len(use), "does not identify pair" in src)
        ident = _row_identified(grid, s_use, id_use, np.isfinite(out[f"r{k}_ohm"].to_numpy(float)))
        out[f"r{k}_identified"] = ident
        out[f"tau{k}_identified"] = ident
        labels = use["label"].to_numpy() if "label" in use.columns else np.array([""] * len(use))
        ab = use["at_bound"].fillna("").astype(str).to_numpy() if "at_bound" in use.columns else \
            np.array([""] * len(use))
        order = np.argsort(s_use, kind="stable")
        r_k, s_o, labels_o, ab_o = out[f"r{k}_ohm"].to_numpy(float), s_use[order], labels[order], ab[order]
        for j in range(grid.size):
            if not np.isfinite(r_k[j]):
                continue
            if not ident[j]:
                interp[j] |= {f"r{k}", f"tau{k}"}
            for m in _bracket(grid[j], s_o):
                from_[j].add(labels_o[m])
                if flag_bound:
                    bounded[j] |= {x for x in ab_o[m].split(",") if x} & {f"r{k}", f"tau{k}"}
    out["rc_interpolated"] = [",".join(sorted(x)) for x in interp]
    out["at_bound"] = [",".join(sorted(x)) for x in bounded]
    out["rc_from"] = ["; ".join(sorted(x)) for x in from_]
    out["rc_source"] = "; ".join(sources) + f" ({why})"
    good = cand[use_all] if use_all.sum() >= 2 else cand
    if "rmse_mV" in good.columns and len(good):
        out["fit_rmse_mV"] = points_to_grid(good["soc"].to_numpy(float), good["rmse_mV"].to_numpy(float), grid,
                                            max_extrapolation=max_extrapolation)[0]
    for col, src in (("n_rc_supported", "n_rc_supported"), ("n_rc_aic", "n_rc_aic")):
        if src in cand.columns:
            out[col] = points_to_grid(s_all, cand[src].to_numpy(float), grid,
                                      max_extrapolation=max_extrapolation)[0].round()
    ident_all = _all_pairs(cand, n_rc)
    # a fit that does not identify a pair matters only where no identified fit lies at its SOC
    s_id = s_all[ident_all]
    covered = np.array([bool(np.any(np.abs(s_id - x) <= 0.02)) for x in s_all], bool)
    ident_all = ident_all | covered
    n_bad = int((~ident_all).sum())
    if n_bad:
        held = ~use_all & ~covered
        reasons = sorted({r for r in (_why(cand, j) for j in np.flatnonzero(~ident_all)) if r})
        test.flags.append(
            f"{test.label}: RC pairs not identified by the data at {n_bad} of {len(cand)} {cand['family'].iloc[0]} "
            f"(SOC {', '.join(f'{x:.2f}' for x in s_all[~ident_all])}): " + ("; ".join(reasons[:3]) or "see why") +
            ". There the table " + (f"interpolates from the neighbouring SOC points ({int(held.sum())})" if held.any()
                                    else "") + (" and " if held.any() and (~ident_all & use_all).any() else "") +
            (f"keeps the set's own values where no neighbour describes it as well ({int((~ident_all & use_all).sum())})"
             if (~ident_all & use_all).any() else "") +
            "; the rows are marked in rc_interpolated. A rest of at least two time constants after those pulses, "
            "logged three times per time constant after its edge, would identify them")
    return ext


def _why(cand: pd.DataFrame, j: int) -> str:
    """The first reason a candidate fit's time constants are not identified ('' if none given)."""
    import re
    w = str(cand["why"].iloc[j]) if "why" in cand.columns else ""
    for part in re.split(r"; (?=(?:tau\d|r\d+): )", w):
        if part.startswith("tau") and ": " in part:
            reason = part.split(": ", 1)[1].split("; held at")[0].strip()
            if reason and not reason.startswith("held at"):
                return reason
    ab = str(cand["at_bound"].iloc[j]) if "at_bound" in cand.columns else ""
    return f"at a bound ({ab})" if ab else ""


def _fallback(test: TestAnalysis, cand: pd.DataFrame, k: int, n_rc: int) -> tuple[pd.DataFrame, str, bool]:
    """Fits for pair *k* when its family identifies it at fewer than two points: the other
    family, the 1-RC refits of short rests (pair 1), else the bounded fits (flagged)."""
    others = [c for c in (_relaxation_candidates(test.rc_fits, n_rc),
                          _set_candidates(getattr(test, "set_fits", None), n_rc))
              if c is not None and c["family"].iloc[0] != cand["family"].iloc[0]]
    for o in others:
        ok = o[f"pair{k}_identified"].to_numpy(bool)
        if ok.sum() >= 2:
            return o[ok], f"{o['family'].iloc[0]} (the first family does not identify pair {k})", False
    fast = test.fast_fits
    if k == 1 and fast is not None and len(fast):
        fast = fast[(fast["at_bound"].astype(str) == "") & np.isfinite(fast["r1_ohm"].to_numpy(float))]
        if len(fast) >= 2:
            fast = fast.copy()
            fast["label"] = [f"1-RC refit of rest step {int(s)} (SOC {x:.3f})" for s, x in
                             zip(fast["step"], fast["soc"])]
            return fast, "1-RC refits of short rests (tau up to the rest length)", False
    test.flags.append(f"{test.label}: RC pair {k} is identified by no fit: the table holds the values of fits "
                      "with a parameter at a bound (at_bound); longer rests or faster logging would identify it")
    return cand, "fits with bounded parameters", True


def _bracket(g: float, s_sorted: np.ndarray, tol: float = 0.02) -> list[int]:
    """Indices (into *s_sorted*) of the points a grid value at *g* is interpolated from."""
    if not s_sorted.size:
        return []
    near = np.flatnonzero(np.abs(s_sorted - g) <= tol)
    if near.size:
        return near.tolist()
    j = int(np.searchsorted(s_sorted, g))
    return [m for m in (j - 1, j) if 0 <= m < s_sorted.size]


def _row_identified(grid: np.ndarray, s_cand: np.ndarray, ok: np.ndarray, finite: np.ndarray,
                    tol: float = 0.02) -> np.ndarray:
    """Rows whose value lies on identified data: next to an identified point (within *tol*)
    or between two neighbouring candidate points that are both identified."""
    out = np.zeros(grid.size, bool)
    if not s_cand.size:
        return out
    o = np.argsort(s_cand, kind="stable")
    s, k = s_cand[o], ok[o]
    for j, g in enumerate(grid):
        if not finite[j]:
            continue
        near = np.abs(s - g) <= tol
        if near.any():
            out[j] = bool(k[near].all())
            continue
        i = int(np.searchsorted(s, g))
        if 0 < i < s.size:
            out[j] = bool(k[i - 1] and k[i])
    return out
