"""summary.txt: what a characterisation found, written for the battery engineer who ran the test.

Every section says where its numbers come from and how far to trust them; a
value the data could not identify is named as such (with what the test would
need) instead of being printed as a result; the closing flags each say what
they mean for this record and what to change (longer rests, faster logging,
``--rc 1`` / ``--rc 3``).  Built from a :class:`.result.CharacterisationResult`
(duck-typed: this module imports no result class, so the result can import it).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd


def _fmt(x, spec=".3g", unit=""):
    return "n/a" if x is None or not np.isfinite(x) else f"{x:{spec}}{unit}"


def _range(tab: pd.DataFrame, col: str, mask: np.ndarray, scale: float = 1.0, spec: str = ".3g") -> str:
    x = tab[col].to_numpy(float)[mask] * scale
    x = x[np.isfinite(x)]
    return "n/a" if not x.size else f"{np.min(x):{spec}} .. {np.max(x):{spec}}"


def _at(tab: pd.DataFrame, col: str, soc: float, scale: float = 1.0) -> float:
    s = tab["soc"].to_numpy(float)
    y = tab[col].to_numpy(float)
    ok = np.isfinite(y)
    return float(np.interp(soc, s[ok], y[ok]) * scale) if ok.any() else np.nan


def _families(test) -> list[str]:
    """Rest / pulse families of a test: '19 rests of 39 s logged every 1 s after 30 s pulses'."""
    st = test.steps
    kinds = st["kind"].astype(str).to_numpy()
    dur = st["duration_s"].to_numpy(float)
    dt = st["dt_median_s"].to_numpy(float)
    out = []
    # a one-sample "rest" is current and voltage logged out of step at an edge, not a rest
    rest = np.flatnonzero((kinds == "rest") & (np.arange(len(kinds)) > 0) & np.isfinite(dt) & (dur > 0))
    if not rest.size:
        return out
    prev = np.array([dur[k - 1] for k in rest])
    key = np.round(np.log2(np.maximum(dur[rest], 1.0)))
    for kk in np.unique(key):
        m = key == kk
        out.append(f"{int(m.sum())} rests of ~{np.median(dur[rest][m]):.4g} s logged every "
                   f"{np.median(dt[rest][m]):.3g} s (after loads of ~{np.median(prev[m]):.4g} s)")
    return out


def _rc_section(test, n_rc: int) -> list[str]:
    tab = test.table
    L = []
    fam = getattr(test, "rc_family", "")
    fin = np.isfinite(tab["r1_ohm"].to_numpy(float))
    if not fam or not fin.any():
        return ["  RC pairs: none fitted (no rest or pulse of this test can identify a time constant; "
                "the flags below say what the data lack)"]
    src = str(tab["rc_source"].iloc[0]) if "rc_source" in tab.columns and len(tab) else ""
    why = src[src.find("(") + 1:src.rfind(")")] if "(" in src else ""
    L.append(f"  RC pairs from the {fam}" + (f": {why}" if why else ""))
    for k in range(1, n_rc + 1):
        ident = tab[f"tau{k}_identified"].to_numpy(bool) if f"tau{k}_identified" in tab.columns else fin
        n_id = int((ident & fin).sum())
        L.append(f"  pair {k}: R{k} {_range(tab, f'r{k}_ohm', ident, 1e3, '.4g')} mOhm, tau{k} "
                 f"{_range(tab, f'tau{k}_s', ident, 1, '.4g')} s where identified ({n_id} of {int(fin.sum())} table "
                 f"rows; at SOC 0.50: R{k} {_fmt(_at(tab, f'r{k}_ohm', 0.5, 1e3), '.4g')} mOhm, tau{k} "
                 f"{_fmt(_at(tab, f'tau{k}_s', 0.5), '.4g')} s)")
    sets = getattr(test, "set_fits", None)
    if sets is not None and len(sets) and "why" in sets.columns and fam == "pulse-set fits":
        bad = sets[sets["why"].astype(str).str.contains("tau")]
        for _, b in bad.head(4).iterrows():
            reason = str(b["why"]).split("; r")[0].split(": ", 1)[-1]
            L.append(f"    not identified at SOC {b['soc']:.2f} (pulse set steps {int(b['first_step'])}-"
                     f"{int(b['last_step'])}): {reason}")
    return L


def _model_choice(test, n_rc: int) -> list[str]:
    src = getattr(test, "set_fits", None)
    col = "n_rc_bic"
    if src is None or not len(src) or col not in src.columns or getattr(test, "rc_family", "") != "pulse-set fits":
        src, col = test.rc_fits, "n_rc_supported"
    if src is None or not len(src) or col not in src.columns:
        return []
    n = src[col].to_numpy(float)
    n = n[np.isfinite(n) & (n > 0)]
    if not n.size:
        return []
    counts = {int(k): int((n == k).sum()) for k in (1, 2, 3) if (n == k).any()}
    L = ["  RC pairs the data support (BIC, per pulse set or rest): " +
         ", ".join(f"{k}: {v} of {n.size}" for k, v in counts.items())]
    more = sum(v for k, v in counts.items() if k > n_rc)
    less = sum(v for k, v in counts.items() if k < n_rc)
    if more > n.size / 2:
        L.append(f"    -> the relaxation spans more time scales than {n_rc} pair(s) hold: the {n_rc}-RC values "
                 f"are effective ones (they move with the pulse lengths of this test); --rc {n_rc + 1} fits "
                 "closer" if n_rc < 3 else "    -> even 3 pairs leave structure (diffusion)")
    elif less > n.size / 2:
        L.append(f"    -> fewer pairs describe these data as well: --rc {max(1, n_rc - 1)} gives a simpler, "
                 "better-determined model")
    return L


def _bandwidth_section(test) -> list[str]:
    rb = getattr(test, "rest_bandwidths", None)
    if rb is None or not len(rb):
        return []
    L = []
    fam = rb.assign(key=np.round(np.log2(np.maximum(rb["pulse_s"], 1.0))))
    bands = []
    for _, g in fam.groupby("key"):
        bands.append(f"{_fmt(g['band_low_Hz'].min() * 1e3, '.3g')}-{_fmt(g['band_high_Hz'].max() * 1e3, '.3g')} mHz "
                     f"(rests after ~{g['pulse_s'].median():.4g} s loads)")
    L.append("  frequency band the rests resolve (1/record .. Nyquist of the logging after the edge): " +
             "; ".join(bands))
    ok = rb[np.isfinite(rb["measured_Hz"]) & rb["inside"]]
    if len(ok):
        both = ok[np.isfinite(ok["model_Hz"])]
        d = np.abs(both["model_Hz"] / both["measured_Hz"] - 1).to_numpy()
        da = np.abs(both["model_Hz"] / both["analytic_Hz"] - 1).to_numpy()
        cmp = (f"; the fitted model seen through the same rests differs by {100 * np.median(d):.0f} % (median of "
               f"{len(both)}), and from its analytic value by {100 * np.median(da):.0f} % (what the sampling and the "
               "record length do to the measurement)") if len(both) else \
            "; the fitted model's relaxation does not settle within these rests (its slow pair)"
        L.append(f"  bandwidth (amplitude 0.1 of DC) measured at {len(ok)} rests: {_fmt(ok['measured_Hz'].min() * 1e3)}"
                 f" .. {_fmt(ok['measured_Hz'].max() * 1e3)} mHz (tau_min {_fmt(1 / ok['measured_Hz'].max())} .. "
                 f"{_fmt(1 / ok['measured_Hz'].min())} s)" + cmp)
    lim = rb.loc[~np.isfinite(rb["measured_Hz"]), "limit"].value_counts().to_dict()
    if lim:
        words = {"record_length": "the relaxation has not settled within the rest (a longer rest would show it)",
                 "nyquist": "the logging is too slow for the crossing (faster logging after the edge)",
                 "no_response": "the relaxation is within a few ADC steps"}
        L.append("  bandwidth not measurable at " + "; ".join(f"{v} rests: {words.get(k, k)}" for k, v in lim.items()))
    return L


def _validation_lines(result) -> list[str]:
    L = []
    for r in result.validation.itertuples():
        L.append(f"validation {Path(r.file).name}: RMSE {r.rmse_mV:.2f} mV over the whole record (max |error| "
                 f"{r.max_error_mV:.1f} mV, {r.n_samples} samples); {_fmt(r.rmse_in_ocv_range_mV, '.2f', ' mV')} within "
                 f"the measured OCV range (SOC {r.ocv_soc_range}); {_fmt(r.rmse_pulses_mV, '.2f', ' mV')} over the pulse "
                 f"sets, each simulated from its relaxed start ({r.n_pulse_samples} samples)")
    return L


def summary_text(result: Any) -> str:
    """Readable account of what the data supported and what was flagged (summary.txt)."""
    n_rc = result.n_rc
    L = [f"cyclerkit characterisation: {len(result.source_files)} file(s), {len(result.tests)} test "
         f"temperature(s), {n_rc}-RC model",
         f"capacity {result.capacity_Ah:.4g} Ah, coulombic efficiency {result.coulombic_efficiency:.4f}"]
    for t in result.tests:
        L.append("")
        L.append(f"[{t.temperature_C:.1f} degC, {t.temperature_source}] " + ", ".join(Path(f).name for f in t.files))
        if t.protocol is not None:
            L.append(f"  protocol: {t.protocol.kind} ({t.protocol.directions}); " +
                     "; ".join(getattr(t.protocol, "notes", [])[:2]))
        if t.steps is not None:
            L += [f"  {x}" for x in _families(t)]
        if t.capacity is not None:
            L.append(f"  capacity counted in this test: {t.capacity.capacity_Ah:.4g} Ah ({t.capacity.method})")
        tab = t.table
        if tab is None:
            L.append("  no table (see the flags)")
            continue
        pts = t.ocv_points
        ok = np.isfinite(tab["ocv_V"].to_numpy(float))
        if pts is not None and len(pts) and ok.any():
            hyst = tab["hysteresis_mV"].to_numpy(float)
            h = (f"hysteresis median {np.nanmedian(hyst):.1f} mV" if np.isfinite(hyst).any() else
                 "hysteresis not measured (long rests on one side only: both branches are the measured one)")
            L.append(f"  OCV from {len(pts)} rests of >= 10 min, SOC {pts['soc'].min():.2f} .. {pts['soc'].max():.2f} "
                     f"({pts['ocv_V'].min():.4f} .. {pts['ocv_V'].max():.4f} V); between rests from the IR-corrected "
                     f"loaded curves ({int(tab['ocv_from_loaded_curve'].sum())} rows); {h}")
        src = tab["r0_source"].mode().iloc[0] if "r0_source" in tab.columns and len(tab) else "edges"
        delay = t.r0_points["sample_delay_s"].median() if t.r0_points is not None and len(t.r0_points) else np.nan
        L.append(f"  R0 {_range(tab, 'r0_ohm', np.ones(len(tab), bool), 1e3, '.4g')} mOhm (at SOC 0.50: "
                 f"{_fmt(_at(tab, 'r0_ohm', 0.5, 1e3), '.4g')}), from the {src} (first sample {_fmt(delay, '.2g')} s "
                 "after each edge: faster dynamics are inside R0)")
        L += _rc_section(t, n_rc)
        L += _model_choice(t, n_rc)
        cd = getattr(t, "current", None)
        if cd is not None:
            L.append(f"  current dependence: tables at {cd.c_rate[0]:.2g} C; resistance factors at " +
                     ", ".join(f"{c:.2g} C" for c in cd.c_rate[1:]) + ": " +
                     "; ".join(f"{e.upper()} " + " / ".join(_fmt(x, '.2f') for x in f[1:]) for e, f in cd.factor.items())
                     + " (charge transfer: the resistance falls as the current grows)")
        if np.isfinite(tab["fit_rmse_mV"].to_numpy(float)).any():
            L.append(f"  fit RMSE median {np.nanmedian(tab['fit_rmse_mV']):.3f} mV, max {np.nanmax(tab['fit_rmse_mV']):.3f} mV")
        L += _bandwidth_section(t)
        if t.thermal is not None:
            L.append("  " + t.thermal.report())
    L.append("")
    if result.arrhenius:
        T = result.temperatures_C
        for e, f in result.arrhenius.items():
            rel = f.ea_stderr_J_per_mol / f.ea_J_per_mol if f.ea_J_per_mol else np.inf
            note = "" if np.isfinite(rel) and abs(rel) < 0.3 else \
                " (uncertain: the tests span too few kelvin for this element; a third, colder test would fix it)"
            L.append(f"Arrhenius {e}: Ea = {f.ea_J_per_mol / 1e3:.2f} +- {_fmt(f.ea_stderr_J_per_mol / 1e3, '.2f')} kJ/mol "
                     f"(Tref {f.t_ref_C:g} degC, {min(T):.0f}..{max(T):.0f} degC, {f.n_points} points){note}")
    else:
        L.append("Arrhenius: not fitted (needs tests at two or more temperatures)")
    L.append(result.thermal.report())
    L += _validation_lines(result)
    if result.flags:
        L.append("")
        L.append("flags (what each means for this record, and what to do):")
        L += [f"  - {f}" for f in result.flags]
    return "\n".join(L)
