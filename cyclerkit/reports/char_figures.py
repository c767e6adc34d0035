"""Figures of a characterisation report, drawn from the SAVED results (:class:`.load.Results`).

Each ``draw_*(fig, res, ...)`` draws into a matplotlib Figure or SubFigure, so the same
drawing serves the HTML (an SVG per figure) and the PDF (a region of an A4 page).  Units are on
every axis; every marker kind used has a legend entry; a line joins two or more consecutive
measured points only; hollow markers are rows taken from the nearest measured point
(``extrapolated``); a red x is a fit parameter at a bound.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from .load import Results
from .style import colour, legend_below, note, plain_log, proxy, series, temperature_label

GAS_CONSTANT = 8.314462618  # J/(mol K)
AT_BOUND = dict(marker="x", color="#C00000", ms=7, mew=1.6, ls="none")

#: step kinds shaded in the record overviews: (kinds, colour, legend label)
STEP_SHADES = ((("cc_charge", "cv_charge", "pulse_charge"), "#56B4E9", "charging step"),
               (("cc_discharge", "pulse_discharge"), "#E69F00", "discharging step"),
               (("dynamic",), "#CC79A7", "dynamic (varying current)"))


def tables(res: Results) -> list[tuple[str, float, pd.DataFrame]]:
    """(label, temperature °C, table) in ascending temperature."""
    out = []
    for lab, df in res.tables.items():
        t = pd.to_numeric(df.get("temperature_C", pd.Series([np.nan])), errors="coerce")
        out.append((lab, float(t.iloc[0]) if len(t) else np.nan, df))
    return sorted(out, key=lambda x: (np.isnan(x[1]), x[1]))


def col(df: pd.DataFrame, name: str, scale: float = 1.0) -> np.ndarray:
    if name not in df.columns:
        return np.full(len(df), np.nan)
    return pd.to_numeric(df[name], errors="coerce").to_numpy(float) * scale


def flag_col(df: pd.DataFrame, name: str) -> np.ndarray:
    if name not in df.columns:
        return np.zeros(len(df), bool)
    s = df[name]
    if s.dtype == bool:
        return s.to_numpy(bool)
    return s.astype(str).str.lower().isin(("true", "1", "yes")).to_numpy()


def at_bound(df: pd.DataFrame, param: str) -> np.ndarray:
    """Rows whose fits had *param* (``r1``, ``tau2``, ...) at a bound."""
    if "at_bound" not in df.columns:
        return np.zeros(len(df), bool)
    s = df["at_bound"].astype("string").fillna("")
    return s.apply(lambda x: param in [p.strip() for p in x.split(",")]).to_numpy(bool)


def n_rc(res: Results) -> int:
    try:
        return int((res.params or {}).get("n_rc", 0)) or max(
            (int(c[1]) for _, _, df in tables(res) for c in df.columns
             if c.startswith("tau") and c.endswith("_s") and c[3:-2].isdigit()), default=1)
    except (TypeError, ValueError):
        return 1


def _temperature_handles(tabs) -> list:
    return [proxy(color=colour(k), marker="s", ms=6, label=temperature_label(T)) for k, (_, T, _) in
            enumerate(tabs)]


# ------------------------------------------------------------------ raw record

def draw_record(fig, res: Results, label: str) -> None:
    """Voltage, current (and temperature) vs time of one test, steps shaded, pulses marked."""
    rec = res.frame("records", label)
    temp = rec is not None and np.isfinite(rec["temperature_C"].to_numpy(float)).any()
    axes = fig.subplots(3 if temp else 2, 1, sharex=True, gridspec_kw={"hspace": 0.12})
    th = rec["time_s"].to_numpy(float) / 3600.0
    y = [("voltage_V", "voltage / V", 1.0), ("current_A", "current / A\n(> 0 charges)", 1.0)]
    if temp:
        y.append(("temperature_C", "temperature / °C", 1.0))
    # no line across a stretch the cycler did not log (records joined from several files, unlogged
    # SOC moves): a line there would draw data that does not exist
    dt = np.diff(th) * 3600.0
    cut = np.flatnonzero(dt > max(300.0, 10.0 * float(np.median(dt)))) + 1 if dt.size else np.array([], int)
    for ax, (c, lab, sc) in zip(axes, y):
        ax.plot(np.insert(th, cut, np.nan), np.insert(rec[c].to_numpy(float) * sc, cut, np.nan), lw=0.7,
                color="0.15")
        ax.set_ylabel(lab)
    handles = [proxy(color="0.15", ls="-", lw=1.0, label="measured (min/max envelope)")]
    steps = res.frame("steps", label)
    if steps is not None:
        kinds = steps["kind"].astype(str).to_numpy()
        t0, t1 = steps["t_start_s"].to_numpy(float) / 3600, steps["t_end_s"].to_numpy(float) / 3600
        for ks, c, lab in STEP_SHADES:
            m = np.isin(kinds, ks) & np.isfinite(t0) & np.isfinite(t1)
            if m.any():
                for ax in axes:
                    ax.broken_barh(list(zip(t0[m], np.maximum(t1[m] - t0[m], 1e-6))), (0, 1),
                                   transform=ax.get_xaxis_transform(), color=c, alpha=0.22, lw=0)
                handles.append(proxy(marker="s", ms=8, color=c, alpha=0.5, label=lab))
    edges = res.frame("edges", label)
    if edges is not None and "edge" in edges.columns:
        on = edges[edges["edge"].astype(str) == "on"]
        for d, mk, c in (("discharge", "v", "#D55E00"), ("charge", "^", "#0072B2")):
            e = on[on["direction"].astype(str) == d]
            if len(e):
                axes[1].plot(e["t_edge_s"].to_numpy(float) / 3600, np.full(len(e), 1.02), ls="none",
                             marker=mk, ms=4, color=c, transform=axes[1].get_xaxis_transform(), clip_on=False)
                handles.append(proxy(marker=mk, color=c, label=f"{d} pulse or CC edge (R0 measured)"))
    axes[-1].set_xlabel("time / h")
    legend_below(fig, handles, 3, top=0.95)


# ------------------------------------------------------------------ OCV

def draw_ocv(fig, res: Results) -> None:
    """OCV branches and measured rests vs SOC; hysteresis where measured."""
    tabs = tables(res)
    a1, a2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1.3], "hspace": 0.1})
    pts = res.data.get("ocv_points")
    used: dict[str, object] = {}
    for k, (lab, T, df) in enumerate(tabs):
        c = colour(k)
        s = col(df, "soc")
        derived = df.get("ocv_branch_derived", pd.Series([""] * len(df))).astype("string").fillna("").to_numpy(str)
        for br, ls in (("charge", "-"), ("discharge", "--")):
            v = col(df, f"ocv_{br}_V")
            meas = np.where(derived == br, np.nan, v)
            if series(a1, s, meas, colour=c, ls=ls, marker="", ms=0):
                used[f"{br} branch"] = proxy(color="0.3", ls=ls, lw=1.2, label=f"{br} branch (table)")
            der = np.where(derived == br, v, np.nan)
            if np.isfinite(der).any():
                a1.plot(s, der, ls=":", lw=1.0, color=c, alpha=0.8)
                used["derived"] = proxy(color="0.3", ls=":", lw=1.0,
                                        label="branch derived from the other + nearest hysteresis")
        loaded = flag_col(df, "ocv_from_loaded_curve")
        if loaded.any():
            a1.plot(s[loaded], col(df, "ocv_V")[loaded], ls="none", marker="s", ms=4, mfc="white", mec=c)
            used["loaded"] = proxy(marker="s", mfc="white", mec="0.3", label="knee from IR-corrected loaded voltage")
        if pts is not None:
            p = pts[pts["test"].astype(str) == lab]
            for br, mk in (("charge", "^"), ("discharge", "v")):
                q = p[p["branch"].astype(str) == br]
                if len(q):
                    a1.plot(q["soc"], q["ocv_V"], ls="none", marker=mk, ms=5, color=c, mec="k", mew=0.4)
                    used[f"rest {br}"] = proxy(marker=mk, color="0.5", mec="k", mew=0.4,
                                               label=f"measured rest after {br}")
        h = col(df, "hysteresis_mV")
        if series(a2, s, h, colour=c, marker="o", ms=5):
            used["hyst"] = proxy(marker="o", color="0.3", label="hysteresis measured (both branches rested)")
        diff = (col(df, "ocv_charge_V") - col(df, "ocv_discharge_V")) * 1e3
        diff = np.where(np.isfinite(h), np.nan, diff)
        if np.isfinite(diff).any() and (np.nanmax(np.abs(diff)) > 0):
            a2.plot(s, diff, ls=":", lw=1.0, color=c)
            used["hdiff"] = proxy(ls=":", color="0.3", label="charge − discharge table branches (incl. derived)")
    a1.set_ylabel("OCV / V")
    a2.set_ylabel("hysteresis / mV")
    if not a2.lines:
        a2.text(0.5, 0.5, "hysteresis not measured: no SOC with a rest after charge and one after discharge",
                transform=a2.transAxes, ha="center", va="center", fontsize=7.5, color="0.35")
    a2.set_xlabel("SOC / –")
    nh = [int(np.isfinite(col(df, "hysteresis_mV")).sum()) for _, _, df in tabs]
    if nh and max(nh) <= 1:
        a2.text(0.01, 0.92, f"measured at {max(nh)} SOC point per temperature only: both branches "
                "rested at that SOC", transform=a2.transAxes, fontsize=7, va="top", color="0.3")
    hv = np.concatenate([col(df, "hysteresis_mV") for _, _, df in tabs]) if tabs else np.zeros(0)
    if np.isfinite(hv).any() and np.nanmin(hv) > 0:
        a2.set_ylim(0, 1.25 * np.nanmax(hv))
    legend_below(fig, _temperature_handles(tabs) + list(used.values()), 2, top=0.98)


# ------------------------------------------------------------------ resistances and RC pairs

def _c_stderr(df: pd.DataFrame, k: int) -> np.ndarray:
    """Standard error of C_k = tau_k / R_k (F), from those of R_k and tau_k taken as independent."""
    r, tau = col(df, f"r{k}_ohm"), col(df, f"tau{k}_s")
    sr, st = col(df, f"r{k}_stderr_ohm"), col(df, f"tau{k}_stderr_s")
    with np.errstate(all="ignore"):
        return np.abs(tau / r) * np.sqrt((sr / r) ** 2 + (st / tau) ** 2)


def draw_r0(fig, res: Results) -> None:
    """R0 vs SOC (mean with standard errors, charge and discharge edges)."""
    tabs = tables(res)
    ax = fig.subplots()
    used = {}
    edges = res.data.get("edges")
    for k, (lab, T, df) in enumerate(tabs):
        c = colour(k)
        s = col(df, "soc")
        ext = flag_col(df, "extrapolated")
        if series(ax, s, col(df, "r0_ohm", 1e3), colour=c, err=col(df, "r0_stderr_ohm", 1e3), hollow=ext):
            used["mean"] = proxy(marker="o", color="0.3", ls="-", label="R0: mean of charge and discharge ± s.e.")
        for br, mk in (("charge", "^"), ("discharge", "v")):
            if series(ax, s, col(df, f"r0_{br}_ohm", 1e3), colour=c, marker=mk, ls="none", ms=3.5):
                used[br] = proxy(marker=mk, color="0.3", label=f"R0 of the {br} edges (table)")
        if ext.any():
            used["ext"] = proxy(marker="o", mfc="white", mec="0.3", label="extrapolated row (nearest measured value)")
        if edges is not None and "r0_ohm" in edges.columns:
            e = edges[(edges["test"].astype(str) == lab)]
            ok = e["flag"].astype("string").fillna("") == "" if "flag" in e.columns else np.ones(len(e), bool)
            if len(e[ok]):
                ax.plot(e["soc"][ok], e["r0_ohm"][ok] * 1e3, ls="none", marker=".", ms=2.5, color=c, alpha=0.45)
                used["edges"] = proxy(marker=".", color="0.4", label="individual edges used")
    ax.set_xlabel("SOC / –")
    ax.set_ylabel("R0 / mΩ")
    legend_below(fig, _temperature_handles(tabs) + list(used.values()), 2, top=0.97)


def draw_rc(fig, res: Results) -> None:
    """R_k, tau_k, C_k vs SOC per RC pair, with standard errors and at-bound marks."""
    tabs = tables(res)
    n = n_rc(res)
    axes = np.atleast_2d(fig.subplots(n, 3, sharex=True, gridspec_kw={"hspace": 0.25, "wspace": 0.38}))
    used = {}
    for k in range(1, n + 1):
        row = axes[k - 1]
        for j, (name, lab, sc, err, bound) in enumerate((
                (f"r{k}_ohm", f"R{k} / mΩ", 1e3, f"r{k}_stderr_ohm", (f"r{k}",)),
                (f"tau{k}_s", f"τ{k} / s", 1.0, f"tau{k}_stderr_s", (f"tau{k}",)),
                (f"c{k}_F", f"C{k} / kF", 1e-3, None, (f"r{k}", f"tau{k}")))):
            ax = row[j]
            drawn = False
            for q, (_, T, df) in enumerate(tabs):
                c = colour(q)
                s, y = col(df, "soc"), col(df, name, sc)
                e = col(df, err, sc) if err else _c_stderr(df, k) * sc
                ext = flag_col(df, "extrapolated")
                drawn |= series(ax, s, y, colour=c, err=e, hollow=ext)
                if ext.any() and np.isfinite(y[ext]).any():
                    used["ext"] = proxy(marker="o", mfc="white", mec="0.3",
                                        label="extrapolated row (nearest measured value)")
                b = np.zeros(len(df), bool)
                for p in bound:
                    b |= at_bound(df, p)
                b &= np.isfinite(y)
                if b.any():
                    ax.plot(s[b], y[b], **AT_BOUND, zorder=5)
                    used["bound"] = proxy(**AT_BOUND, label="fit parameter at a bound (see the flags)")
            if not drawn:
                note(ax, f"{lab.split(' /')[0]} not measured")
                continue
            ax.set_ylabel(lab)
            ys = np.concatenate([col(df, name, sc) for _, _, df in tabs])
            ys = ys[np.isfinite(ys) & (ys > 0)]
            if name.startswith("tau") and ys.size and ys.max() / ys.min() > 30:
                ax.set_yscale("log")
                plain_log(ax, "y")
    for ax in axes[-1]:
        ax.set_xlabel("SOC / –")
    used["mean"] = proxy(marker="o", color="0.3", ls="-", label="table value ± standard error")
    legend_below(fig, _temperature_handles(tabs) + list(used.values()), 3, top=0.97)


def draw_bandwidth(fig, res: Results) -> None:
    """Measured and model bandwidth vs SOC."""
    tabs = tables(res)
    ax = fig.subplots()
    used = {}
    for k, (_, T, df) in enumerate(tabs):
        c = colour(k)
        s = col(df, "soc")
        if series(ax, s, col(df, "bandwidth_Hz"), colour=c, marker="o", hollow=flag_col(df, "extrapolated")):
            used["m"] = proxy(marker="o", color="0.3", ls="-", label="measured: spectrum of the relaxation")
        if series(ax, s, col(df, "bandwidth_model_Hz"), colour=c, marker="", ls="--", ms=0):
            used["f"] = proxy(color="0.3", ls="--", label="fitted RC pairs, same definition")
    ys = np.concatenate([np.concatenate((col(df, "bandwidth_Hz"), col(df, "bandwidth_model_Hz")))
                         for _, _, df in tabs]) if tabs else np.zeros(0)
    ys = ys[np.isfinite(ys) & (ys > 0)]
    if ys.size and ys.max() / ys.min() > 10:
        ax.set_yscale("log")
        plain_log(ax, "y")
    ax.set_xlabel("SOC / –")
    ax.set_ylabel("bandwidth / Hz")
    legend_below(fig, _temperature_handles(tabs) + list(used.values()), 3, top=0.97)
