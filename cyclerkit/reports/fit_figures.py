"""Figures of the fits of a characterisation: per-pulse relaxations, Arrhenius, spectra and the
validation trace (drawn from the saved results, like :mod:`.char_figures`)."""
from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.ticker import FixedFormatter, FixedLocator, MaxNLocator

from .char_figures import GAS_CONSTANT, col, tables
from .load import Results
from .style import colour, legend, legend_below, plain_log, proxy, runs, temperature_label

#: Relaxation panels per figure (columns x rows).
PANEL_COLS, PANEL_ROWS = 4, 4


# ------------------------------------------------------------------ per-pulse relaxations

def pulse_steps(res: Results, label: str, max_panels: int = PANEL_COLS * PANEL_ROWS) -> list[int]:
    """Rest steps with a saved relaxation, by SOC; at most *max_panels*, evenly spread."""
    rel = res.frame("relaxations", label)
    if rel is None:
        return []
    first = rel.groupby("step", sort=False)["soc"].first().sort_values(ascending=False)
    steps = [int(s) for s in first.index]
    if len(steps) > max_panels:
        steps = [steps[int(i)] for i in np.linspace(0, len(steps) - 1, max_panels)]
    return steps


def draw_pulses(fig, res: Results, label: str, steps: list[int]) -> None:
    """One panel per rest: measured relaxation and the fit (ΔV from the fitted OCV), residual below."""
    rel = res.frame("relaxations", label)
    fits = res.pulses.get(label)
    info = {}
    if fits is not None and "step" in fits.columns:
        f = fits[fits.get("method", pd.Series(["lmfit"] * len(fits))).astype(str) == "lmfit"]
        info = {int(r["step"]): r for _, r in f.iterrows() if pd.notna(r.get("step"))}
    rows = max(1, int(np.ceil(len(steps) / PANEL_COLS)))
    h_in = fig.bbox.height / fig.figure.dpi
    outer = fig.add_gridspec(rows, PANEL_COLS, hspace=0.62, wspace=0.42, top=1 - 0.25 / h_in,
                             bottom=0.62 / h_in, left=0.08, right=0.98)
    for n, step in enumerate(steps[:PANEL_COLS * PANEL_ROWS]):
        g = outer[n // PANEL_COLS, n % PANEL_COLS].subgridspec(2, 1, height_ratios=[2.2, 1], hspace=0.08)
        av = fig.add_subplot(g[0])
        ar = fig.add_subplot(g[1], sharex=av)
        d = rel[rel["step"] == step]
        t = np.maximum(d["time_s"].to_numpy(float), 1e-3)
        v, m = d["voltage_V"].to_numpy(float), d["model_V"].to_numpy(float)
        r = info.get(step)
        ocv = float(r["ocv_V"]) if r is not None and np.isfinite(r.get("ocv_V", np.nan)) else float(m[-1])
        # log time drawn as log10(t) on a linear axis with decade ticks: a log scale's tick
        # machinery was most of the drawing time of 32 small axes
        lt = np.log10(t)
        av.plot(lt, (v - ocv) * 1e3, ls="none", marker=".", ms=2.2, color="0.35")
        av.plot(lt, (m - ocv) * 1e3, color="#D55E00", lw=1.1)
        ar.plot(lt, (v - m) * 1e3, color="#0072B2", lw=0.8)
        ar.axhline(0, color="0.5", lw=0.5)
        dec = np.arange(np.ceil(lt.min() - 1e-9), np.floor(lt.max() + 1e-9) + 1)
        if dec.size < 2:
            dec = np.array([np.floor(lt.min()), np.ceil(lt.max())])
        for ax in (av, ar):
            ax.tick_params(labelsize=6)
            ax.xaxis.set_major_locator(FixedLocator(dec))
            ax.xaxis.set_major_formatter(FixedFormatter([f"{10 ** k:g}" for k in dec]))
            ax.yaxis.set_major_locator(MaxNLocator(3 if ax is ar else 4))
        av.tick_params(labelbottom=False)
        if n % PANEL_COLS == 0:
            av.set_ylabel("V − OCV / mV", fontsize=6.5)
            ar.set_ylabel("resid. / mV", fontsize=6.5)
        if n + PANEL_COLS >= len(steps):  # bottom panel of its column
            ar.set_xlabel("time after the edge / s", fontsize=6.5)
        soc = float(d["soc"].iloc[0])
        title = f"SOC {soc:.2f} {d['direction'].iloc[0][:3]}."
        bound = ""
        if r is not None:
            rm = r.get("rmse_mV", np.nan)
            title += f"  RMSE {rm:.2f} mV" if np.isfinite(rm) else ""
            bound = str(r.get("at_bound", "") if pd.notna(r.get("at_bound", "")) else "")
        # a text, not a title: titles re-measure every axes on each draw (slow with 24 small axes)
        av.text(0.0, 1.04, title, transform=av.transAxes, fontsize=6.5, va="bottom")
        if bound:
            av.text(0.98, 0.06, f"at bound: {bound}", transform=av.transAxes, ha="right", va="bottom",
                    fontsize=5.8, color="#C00000")
    legend(fig, [proxy(marker=".", color="0.35", label="measured (log-decimated)"),
                 proxy(ls="-", color="#D55E00", label="RC fit"),
                 proxy(ls="-", color="#0072B2", label="residual = measured − fit")],
           loc="lower center", ncol=3, bbox_to_anchor=(0.5, 0.0))  # the grid's bottom margin leaves room


# ------------------------------------------------------------------ Arrhenius

def arrhenius_points(res: Results, element: str) -> tuple[pd.DataFrame, float, float, float]:
    """Per SOC and temperature: ``ln(R / R_ref(SOC))`` and 1/T; with Ea, its s.e. (J/mol), Tref (°C).

    ``R_ref(SOC)`` is the fit's reference resistance where report_data has it, else the value
    that puts each SOC's points on the fitted line on average (the per-SOC prefactor of the fit,
    unweighted)."""
    arr = (res.params or {}).get("arrhenius") or {}
    el = (arr.get("elements") or {}).get(element) or (arr if element == "r0" else {})
    ea, se = el.get("ea_J_per_mol"), el.get("ea_stderr_J_per_mol")
    t_ref = float(arr.get("t_ref_C", 25.0) or 25.0)
    rows = []
    for _, T, df in tables(res):
        if not np.isfinite(T):
            continue
        for s, r in zip(col(df, "soc"), col(df, f"{element}_ohm")):
            if np.isfinite(s) and np.isfinite(r) and r > 0:
                rows.append((round(float(s), 6), T, float(r)))
    pts = pd.DataFrame(rows, columns=["soc", "temperature_C", "r_ohm"])
    if ea is None or not len(pts):
        return pts.iloc[0:0], np.nan, np.nan, t_ref
    pts["x"] = 1.0 / (pts["temperature_C"] + 273.15) - 1.0 / (t_ref + 273.15)
    ctx = ((res.context or {}).get("arrhenius") or {}).get(element) or {}
    ref = {}
    if ctx.get("soc") and ctx.get("r_ref_ohm"):
        ref = {round(float(s), 6): r for s, r in zip(ctx["soc"], ctx["r_ref_ohm"]) if r is not None and r > 0}
    ln = np.log(pts["r_ohm"].to_numpy(float))
    line = float(ea) / GAS_CONSTANT * pts["x"].to_numpy(float)
    off = pd.Series(ln - line).groupby(pts["soc"].to_numpy()).transform("mean").to_numpy()
    ln_ref = np.array([np.log(ref[s]) if s in ref else o for s, o in zip(pts["soc"], off)])
    pts["y"] = ln - ln_ref
    n_t = pts.groupby("soc")["temperature_C"].transform("nunique")
    return pts[n_t >= 2].reset_index(drop=True), float(ea), float(se) if se is not None else np.nan, t_ref


def draw_arrhenius(fig, res: Results) -> None:
    """ln(R/R_ref(SOC)) vs 1000/T per element, the fitted line and its ±1 s.e. band."""
    arr = (res.params or {}).get("arrhenius") or {}
    elements = list((arr.get("elements") or {"r0": {}}).keys())
    axes = np.atleast_1d(fig.subplots(1, len(elements), sharey=True, gridspec_kw={"wspace": 0.08}))
    temps = sorted({T for _, T, _ in tables(res) if np.isfinite(T)})
    for ax, e in zip(axes, elements):
        pts, ea, se, t_ref = arrhenius_points(res, e)
        ax.set_xlabel("1000 / T / K⁻¹")
        if not len(pts) or not np.isfinite(ea):
            ax.text(0.5, 0.5, f"{e.upper()}: no values at two temperatures", ha="center", transform=ax.transAxes, fontsize=8)
            continue
        x = 1000.0 / (pts["temperature_C"].to_numpy(float) + 273.15)
        for k, T in enumerate(temps):
            m = pts["temperature_C"].to_numpy(float) == T
            jitter = (np.linspace(-1, 1, m.sum()) * 0.004) if m.sum() > 1 else 0.0
            ax.plot(x[m] + jitter, pts["y"][m], ls="none", marker="o", ms=2.8, alpha=0.45, color=colour(k))
            y = pts["y"][m].to_numpy(float)
            if y.size:
                sem = y.std(ddof=1) / np.sqrt(y.size) if y.size > 1 else np.nan
                ax.errorbar([x[m][0]], [y.mean()], yerr=[sem] if np.isfinite(sem) else None, fmt="D", ms=5,
                            color=colour(k), mec="k", mew=0.5, capsize=3, zorder=4)
        tt = np.linspace(min(temps) - 3, max(temps) + 3, 60)
        xx = 1.0 / (tt + 273.15) - 1.0 / (t_ref + 273.15)
        ax.plot(1000 / (tt + 273.15), ea / GAS_CONSTANT * xx, color="k", lw=1.1)
        if np.isfinite(se):
            ax.fill_between(1000 / (tt + 273.15), (ea - se) / GAS_CONSTANT * xx, (ea + se) / GAS_CONSTANT * xx,
                            color="0.5", alpha=0.25, lw=0)
        ax.text(0.04, 0.96, f"{e.upper()}: Ea = {ea / 1e3:.1f} ± {se / 1e3:.1f} kJ/mol" if np.isfinite(se)
                else f"{e.upper()}: Ea = {ea / 1e3:.1f} kJ/mol", transform=ax.transAxes, va="top", fontsize=8,
                bbox=dict(fc="white", ec="0.7", lw=0.5))
        top = ax.secondary_xaxis("top", functions=(lambda v: 1000.0 / np.maximum(v, 1e-9) - 273.15,
                                                   lambda c: 1000.0 / (np.asarray(c) + 273.15)))
        top.set_xlabel("T / °C", fontsize=7.5)
        top.set_xticks(temps)
    axes[0].set_ylabel("ln(R / R_ref(SOC))  / –")
    hs = [proxy(marker="o", color="0.5", alpha=0.6, label="one SOC point at one temperature"),
          proxy(marker="D", color="0.5", mec="k", mew=0.5, label="mean per temperature ± s.e."),
          proxy(ls="-", color="k", label="fit: one Ea for all SOC (R_ref per SOC)"),
          proxy(marker="s", ms=8, color="0.5", alpha=0.4, label="± 1 standard error of Ea")]
    hs += [proxy(marker="s", ms=6, color=colour(k), label=temperature_label(T)) for k, T in enumerate(temps)]
    legend_below(fig, hs, 3, top=0.84)


# ------------------------------------------------------------------ spectra

def draw_spectra(fig, res: Results, max_curves: int = 7) -> None:
    """Normalised amplitude spectra of the relaxations, one panel per temperature, coloured by SOC."""
    import matplotlib as mpl
    sp = res.data["spectra"]
    tabs = [(lab, T) for lab, T, _ in tables(res)] or [(lab, np.nan) for lab in sp["test"].unique()]
    tabs = [(lab, T) for lab, T in tabs if (sp["test"].astype(str) == lab).any()]
    ncol = min(len(tabs), 3)
    nrow = int(np.ceil(len(tabs) / ncol))
    axes = np.atleast_1d(fig.subplots(nrow, ncol, sharey=True, squeeze=False).ravel())
    cmap = mpl.colormaps["viridis"]
    thr = float(sp["threshold"].iloc[0]) if "threshold" in sp.columns else 0.1
    for ax, (lab, T) in zip(axes, tabs):
        d = sp[sp["test"].astype(str) == lab]
        per = d.groupby("step", sort=False).first().sort_values("soc")
        steps = list(per.index)
        if len(steps) > max_curves:
            steps = [steps[int(i)] for i in np.linspace(0, len(steps) - 1, max_curves)]
        for st in steps:
            q = d[d["step"] == st]
            c = cmap(float(np.clip(q["soc"].iloc[0], 0, 1)))
            ax.loglog(q["frequency_Hz"], q["amplitude"], color=c, lw=0.9)
            if np.isfinite(q["model_amplitude"].to_numpy(float)).any():
                ax.loglog(q["frequency_Hz"], q["model_amplitude"], color=c, lw=0.9, ls="--")
            bw = float(q["bandwidth_Hz"].iloc[0])
            if np.isfinite(bw):
                ax.plot([bw], [thr], marker="o", ms=5, mfc=c, mec="k", mew=0.6, ls="none", zorder=5)
        ax.axhline(thr, color="k", lw=0.7)
        ax.text(0.02, thr * 1.12, f"threshold {thr:g}", transform=ax.get_yaxis_transform(), fontsize=7)
        ax.set_ylim(1e-3, 1.6)
        plain_log(ax)
        ax.set_xlabel("frequency / Hz")
        ax.set_title(f"{temperature_label(T) if np.isfinite(T) else lab}: {len(steps)} of {len(per)} rests",
                     fontsize=8.5)
    for ax in axes[len(tabs):]:
        ax.axis("off")
    axes[0].set_ylabel("normalised amplitude / –")
    # margins first: the colour bar takes its room from the axes as they are then
    fig.subplots_adjust(top=0.92, right=0.97, left=0.1)
    legend_below(fig, [proxy(ls="-", color="0.3", label="measured relaxation"),
                       proxy(ls="--", color="0.3", label="fitted RC model"),
                       proxy(marker="o", mfc="0.7", mec="k", label="measured bandwidth (last crossing ≥ threshold)"),
                       proxy(ls="-", color="k", lw=0.7, label="threshold")], 2)
    sm = mpl.cm.ScalarMappable(norm=mpl.colors.Normalize(0, 1), cmap=cmap)
    cb = fig.colorbar(sm, ax=list(axes[:len(tabs)]), fraction=0.03, pad=0.02)
    cb.set_label("SOC of the rest / –")


# ------------------------------------------------------------------ validation

def draw_validation(fig, res: Results, label: str) -> None:
    """Measured and simulated voltage, and the error, over the whole record."""
    tr = res.frame("validation", label)
    a1, a2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1], "hspace": 0.1})
    th = tr["time_s"].to_numpy(float) / 3600
    a1.plot(th, tr["voltage_V"], lw=0.8, color="0.15")
    a1.plot(th, tr["model_V"], lw=0.8, color="#D55E00", alpha=0.9)
    a2.plot(th, tr["error_mV"], lw=0.6, color="#0072B2")
    a2.axhline(0, color="0.5", lw=0.5)
    hs = [proxy(ls="-", color="0.15", label="measured"), proxy(ls="-", color="#D55E00", label="fitted ECM"),
          proxy(ls="-", color="#0072B2", label="error = model − measured")]
    if "in_ocv_range" in tr.columns:
        out = ~tr["in_ocv_range"].to_numpy(bool)
        if out.any():
            for a, b in runs(out):
                for ax in (a1, a2):
                    ax.axvspan(th[a], th[min(b, len(th) - 1)], color="0.6", alpha=0.25, lw=0)
            hs.append(proxy(marker="s", ms=8, color="0.6", alpha=0.5,
                            label="SOC outside the measured OCV range (model extrapolates)"))
    a1.set_ylabel("voltage / V")
    a2.set_ylabel("error / mV")
    a2.set_xlabel("time / h")
    legend_below(fig, hs, 2, top=0.97)
